"""A minimal skill: learns the pose a demonstration ends in, and reaches it again on "reach pose".

It exists to prove that a skill plugs into isac-arch through the public interface alone.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel

from isac_arch.skills import Episode, Goal, Learned, Plan, Skill, SkillError, StoredModel

__all__ = ["PoseSkill", "PoseModel"]


class PoseModel(BaseModel):
    n_samples: int
    duration_s: float


class PoseSkill(Skill):
    name = "pose"
    version = "0.1.0"
    description = "Remembers the joint pose a demonstration ends in and reaches it again."
    lexicon = {"action": {"reach": ["reach", "go"]}, "object": {"pose": ["pose", "there"]}}
    episode_kinds = ("pose_demonstration",)
    model_schema = PoseModel

    def learn(self, episode: Episode) -> Learned:
        theta = episode.arrays["theta"]
        n = self.body.n_joints if self.body is not None else theta.shape[1] - 1  # joint angles, then time
        if theta.ndim != 2 or theta.shape[1] != n + 1 or len(theta) < 2:
            raise SkillError(f"expected theta of shape (N >= 2, {n + 1}), got {theta.shape}")
        meta = PoseModel(n_samples=len(theta), duration_s=float(theta[-1, n] - theta[0, n]))
        return Learned(label="pose", confidence=1.0, meta=meta.model_dump(),
                       arrays={"pose": theta[-1, :n].copy()})

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        q0 = np.asarray(context["q"], dtype=float)
        q1 = models[-1].arrays["pose"]
        t = np.linspace(0.0, 1.0, 101)
        s = 10 * t**3 - 15 * t**4 + 6 * t**5  # minimum jerk
        q = q0 + (q1 - q0) * s[:, None]
        return Plan(t=t, q=q, tip=np.full((len(t), 3), np.nan), tool_contact=np.zeros(len(t), bool))
