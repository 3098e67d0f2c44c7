"""The actuator agent: the simulated arm (MuJoCo) driven by joint setpoints from the blackboard."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["ActuatorAgent"]


class ActuatorAgent(Agent):
    role = "actuator agent: the MuJoCo arm, its page and its reactive safety loop"
    reads = ("cmd.actuator",)
    writes = ("sensor.joint_state", "sensor.force", "event", "error")
    serves = ("actuator.query",)
