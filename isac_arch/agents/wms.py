"""Working memory agent: the task-related chunks of the current goal."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["WorkingMemoryAgent"]


class WorkingMemoryAgent(Agent):
    role = "working memory: current goal, retrieved model, planned trajectory"
    writes = ("wms.changed", "error")
    serves = ("wms.query",)
