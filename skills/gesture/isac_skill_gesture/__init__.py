"""Gestures: a second skill taught through the arm by the same path as writing, with no line of the core
knowing it. See :mod:`isac_skill_gesture.skill`."""

from .dmp import JointDMP
from .skill import GestureSkill, GestureTeacher, recognise_gesture

__all__ = ["GestureSkill", "GestureTeacher", "JointDMP", "recognise_gesture"]
