"""Agents that fail to start, for tests/core/test_supervisor.py: one crashes in its setup, one never ends it."""

import threading

from isac_arch.agent import Agent


class CrashAgent(Agent):
    role = "test: crashes in its setup"

    def setup(self) -> None:
        raise RuntimeError("boom in setup")


class StallAgent(Agent):
    role = "test: never finishes its setup"

    def setup(self) -> None:
        threading.Event().wait()  # a setup that never returns (the supervisor kills the process)
