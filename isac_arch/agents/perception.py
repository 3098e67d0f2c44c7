"""Perceptual agents: the encoder agent samples the arm's joints and force sensor into percepts."""

from __future__ import annotations

from ..agent import Agent

__all__ = ["EncoderAgent"]


class EncoderAgent(Agent):
    role = "perceptual agent: joint encoders and force/contact, sampled into percepts"
    reads = ("sensor.joint_state", "sensor.force")
    writes = ("percept.joint_state", "percept.force", "event", "error")
