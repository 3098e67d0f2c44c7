"""The gesture skill: a wave or a circle of the hand in the air, taught kinesthetically and recalled by name.

Learning, from the demonstration's joint angles alone (theta_s, N x 7): what the gesture was is found from
the path of the tool tip (forward kinematics of the recorded joints, Pinocchio): its two principal spreads
and how often it turns back along the first. A wave goes back and forth along one line (many reversals, a
flat spread); a circle spreads over two axes and turns back about once per round. The movement itself is
learned as a :class:`~isac_skill_gesture.dmp.JointDMP` over the six joints, and replayed from wherever the
arm is when "wave hello" or "do a circle" is heard.

:class:`GestureTeacher` is the person's side: it drags the tip (through the actuator's teaching mode, like
any teacher) along a wave or a circle above the work surface, never touching it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel

from isac_arch.skills import (
    Episode, Execution, Goal, Learned, Outcome, Plan, Skill, SkillError, StoredModel, Teacher, TeachingPath)

from .dmp import JointDMP

__all__ = ["GestureSkill", "GestureTeacher", "GestureModel", "recognise_gesture", "GESTURES"]

#: the gestures, and the words for them
GESTURES = {"wave": ["hello", "goodbye", "bye", "wave"], "circle": ["circle", "round", "loop"]}


class GestureModel(BaseModel):
    n_samples: int
    duration_s: float
    reversals: int
    flatness: float


def _tip_path(body: Any, q: np.ndarray) -> np.ndarray:
    """The tool's path (N, 3), m, for the joint angles ``q`` (N, n_joints) of ``body``."""
    from isac_arch.body import kinematics as kin

    model = _model(body)
    data = model.createData()
    return np.array([kin.tool_position(model, data, qi) for qi in q])


_MODELS: dict[str, Any] = {}


def _model(body: Any) -> Any:
    from isac_arch.body import kinematics as kin

    if body.name not in _MODELS:
        _MODELS[body.name] = kin.build_model(body)  # the constant model, built once per process
    return _MODELS[body.name]


def recognise_gesture(tip: np.ndarray) -> tuple[str | None, float, dict[str, Any]]:
    """What a tip path (N, 3) in metres was: ``(label or None, confidence, evidence)``.

    The shape is read in the horizontal plane (world x, y: the lift to the gesture's height and back is
    not part of it). Flatness is the second principal spread over the first (0: a line, 1: a round shape);
    reversals are the turns back along the first principal axis (a wave: 4 or more; a circle: 1 or 2).
    """
    xy = np.asarray(tip, float)[:, :2]
    P = xy - np.mean(xy, axis=0)
    _, sv, Vt = np.linalg.svd(P, full_matrices=False)
    if sv[0] < 1e-3 * np.sqrt(len(P)):  # under a millimetre of spread: it did not move
        return None, 0.0, {"reason": "the tip hardly moved", "spread_mm": float(sv[0] / np.sqrt(len(P)) * 1e3)}
    flat = float(sv[1] / sv[0])
    u = P @ Vt[0]
    du = np.diff(u)
    big = np.abs(du) > 1e-5
    sign = np.sign(du[big])
    reversals = int(np.count_nonzero(np.diff(sign) != 0))
    ev = {"flatness": flat, "reversals": reversals, "spread_mm": float(sv[0] / np.sqrt(len(P)) * 1e3)}
    if flat < 0.35 and reversals >= 3:
        return "wave", float(min(1.0, (0.35 - flat) / 0.35 + 0.5)), ev
    if flat > 0.6:
        return "circle", float(min(1.0, flat)), ev
    return None, 0.0, {**ev, "reason": "neither a wave (flat, turning back) nor a circle (round)"}


class GestureSkill(Skill):
    name = "gesture"
    version = "0.1.0"
    description = "Gestures in the air (a wave, a circle), taught through the arm, learned as a joint-space DMP."
    lexicon = {"action": {"gesture": ["wave", "gesture", "do", "make"]},
               "object": {k: v for k, v in GESTURES.items()}}
    episode_kinds = ("gesture_demonstration",)
    model_schema = GestureModel

    def __init__(self, config: dict[str, Any] | None = None, *, body: Any = None):
        super().__init__(config, body=body)
        self.n_basis = int(self.config.get("n_basis", 40))
        self.max_tracking_mm = float(self.config.get("max_tracking_mm", 5.0))

    def _body(self) -> Any:
        """The body it moves: the executive's, else (a skill made outside a group) the default body."""
        if self.body is None:
            from isac_arch.body import load_body

            self.body = load_body()
        return self.body

    def learn(self, episode: Episode) -> Learned:
        n = self._body().n_joints
        theta = np.asarray(episode.arrays.get("theta", np.zeros((0, n + 1))), float)
        if theta.ndim != 2 or theta.shape[1] != n + 1 or len(theta) < 20:
            raise SkillError(f"a gesture needs theta of shape (N >= 20, {n + 1}) (the body's {n} joints and "
                             f"time), got {theta.shape}")
        if not np.isfinite(theta).all():
            raise SkillError("the demonstration has NaN or infinite joint angles")
        t, q = theta[:, n], theta[:, :n]
        if not np.all(np.diff(t) > 0):
            raise SkillError("the demonstration's time stamps do not increase")
        label, conf, ev = recognise_gesture(_tip_path(self._body(), q))
        dmp = JointDMP(self.n_basis).fit(t, q)
        meta = GestureModel(n_samples=len(theta), duration_s=float(t[-1] - t[0]),
                            reversals=int(ev.get("reversals", 0)), flatness=float(ev.get("flatness", 0.0)))
        return Learned(label=label, confidence=conf, meta=meta.model_dump(), evidence=ev,
                       arrays={**{f"dmp_{k}": v for k, v in dmp.to_arrays().items()}, "t": t})

    def plan(self, goal: Goal, models: list[StoredModel], context: dict[str, Any]) -> Plan:
        if not models:
            raise SkillError(f"no gesture model for {goal.object!r}")
        a = models[-1].arrays
        dmp = JointDMP.from_arrays({k[4:]: v for k, v in a.items() if k.startswith("dmp_")})
        q_now = np.asarray(context["q"], float)
        speed = float(goal.modifiers.get("speed", 1.0))
        if not 0.25 <= speed <= 4.0:
            raise SkillError(f"speed factor {speed} is outside 0.25-4")
        t, q = dmp.generate(q_now, dt=0.01, settle=0.3)
        # the movement starts where the arm is: the DMP's start is the arm's angles now
        lim = np.asarray(context.get("joint_limits", [[-np.inf, np.inf]] * q.shape[1]), float)
        if np.any(q < lim[:, 0]) or np.any(q > lim[:, 1]):
            raise SkillError("the gesture would take a joint past its limit from the pose the arm is in")
        return Plan(t=t / speed, q=q, tip=_tip_path(self._body(), q), tool_contact=np.zeros(len(t), bool),
                    meta={"gesture": goal.object})

    def outcome(self, goal: Goal, plan: Plan, execution: Execution) -> Outcome:
        rms = execution.report.get("tracking_rms_mm")
        data = {"tracking_rms_mm": rms}
        if not execution.ok:
            return Outcome(False, execution.reason or "the gesture did not finish", data)
        if rms is None or not np.isfinite(rms) or rms > self.max_tracking_mm:
            return Outcome(False, f"the hand went {rms} mm off the gesture (limit {self.max_tracking_mm} mm)", data)
        return Outcome(True, "", data)


class GestureTeacher(Teacher):
    """A person moving the arm's hand through a gesture in the air, above the work surface."""

    name = "gestures"
    skill = "gesture"
    episode_kind = "gesture_demonstration"
    items = {"wave": "three waves of the hand, side to side, 40 mm above the work surface",
             "circle": "one circle of the hand in the air, 40 mm above the work surface"}
    description = "moves the hand through a gesture in the air (it never touches the surface)"
    example = ("wave", "wave hello")

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        from isac_arch.body.teaching import check_reachable

        if item not in self.items:
            raise ValueError(f"the gesture teacher teaches one of {', '.join(self.items)}; got {item!r}")
        size = float(args.get("size_mm", 60.0)) / 1000.0
        height = float(args.get("height_mm", 40.0)) / 1000.0
        if not 0.01 <= size <= 0.2 or not 0.01 <= height <= 0.15:
            raise ValueError("size_mm must be within 10-200 and height_mm within 10-150")
        dt = 0.01
        origin, R = physics.surface_placement()
        up = R[:, 2]  # the surface's normal
        side = R[:, 0]
        p0 = physics.tool_position()
        lift_T, T = 0.6, (3.0 if item == "wave" else 2.5)
        s = np.arange(0, lift_T, dt) / lift_T
        mj = 10 * s**3 - 15 * s**4 + 6 * s**5
        lift = p0 + mj[:, None] * (height * up)
        top = p0 + height * up
        u = np.arange(0, T + 1e-9, dt) / T
        env = np.sin(np.pi * u) ** 2  # starts and ends at rest
        if item == "wave":
            body = top + (0.5 * size * env * np.sin(2 * np.pi * 3 * u))[:, None] * side
        else:
            ang = 2 * np.pi * (10 * u**3 - 15 * u**4 + 6 * u**5)
            fwd = np.cross(up, side)
            body = top + 0.5 * size * ((np.cos(ang) - 1)[:, None] * side + np.sin(ang)[:, None] * fwd)
        down = top - mj[:, None] * (height * up)
        tip = np.r_[lift, body, down]
        tp = TeachingPath(t=np.arange(len(tip)) * dt, tip=tip, press=np.zeros(len(tip)),
                          meta={"label": item, "size_mm": size * 1000.0})
        check_reachable(physics, tp)
        return tp
