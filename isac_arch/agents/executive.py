"""The central executive: coordinates learning (deliberative loop) and generation (routine loop)."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["CentralExecutiveAgent"]


class CentralExecutiveAgent(Agent):
    role = "central executive: learning and planning, with LTM and internal rehearsal"
    reads = ("event",)
    writes = ("event", "error")
    serves = ("executive.query", "skills.query")
