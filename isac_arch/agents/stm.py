"""Short-term memory agent: the Sensory EgoSphere."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["ShortTermMemoryAgent"]


class ShortTermMemoryAgent(Agent):
    role = "short-term memory: Sensory EgoSphere of recent percepts"
    reads = ("percept.joint_state", "percept.force", "percept.text")
    writes = ("stm.registered", "error")
    serves = ("stm.query",)
