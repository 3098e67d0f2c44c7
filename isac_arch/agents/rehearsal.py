"""Internal rehearsal: plans are tried in a private copy of the simulation before the arm moves."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["InternalRehearsalAgent"]


class InternalRehearsalAgent(Agent):
    role = "internal rehearsal: simulates a plan privately before execution"
    serves = ("rehearsal.query",)
    writes = ("error",)
