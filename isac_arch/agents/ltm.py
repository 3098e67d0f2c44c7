"""Long-term memory agent: the only writer of the SQLite store."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["LongTermMemoryAgent"]


class LongTermMemoryAgent(Agent):
    role = "long-term memory: procedural, semantic, episodic (SQLite)"
    writes = ("ltm.changed", "error")
    serves = ("ltm.query",)
