"""Internal rehearsal: a plan is tried in a private copy of the simulation before the arm moves.

The same tracker as the routine loop drives a private :class:`~isac_arch.body.BodyPhysics` of the group's body from the arm's
current angles; what it reports is what the real execution would meet: joints at or near their limits,
the arm touching itself or the scene around it (anything but the contacts its body declares work), forces over the safety limits, and what the skill's observers (its
:class:`~isac_arch.skills.Observer` entry points, fresh ones for each rehearsal) saw, e.g. what the tool
would leave on the work surface. The skill that made the plan then judges it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ..agent import Agent
from ..loops.reactive import SafetyLimits, SpikeFilter, check_safety
from ..messages import NoArgs, RehearseArgs, Reply

if TYPE_CHECKING:  # MuJoCo and Pinocchio are loaded at the first rehearsal, not with the module
    from ..body.physics import BodyPhysics
    from ..loops.tracking import TrackerConfig

__all__ = ["InternalRehearsalAgent", "rehearse"]


def rehearse(physics: BodyPhysics, q0: np.ndarray, plan: dict[str, np.ndarray], *, control_hz: float = 500.0,
             limits: SafetyLimits = SafetyLimits(), tracker_config: TrackerConfig | None = None,
             settle_s: float = 0.1, observers: dict[str, Any] | None = None,
             tau_limit: np.ndarray | None = None, tracker_model: Any = None) -> dict[str, Any]:
    """Run ``plan`` from ``q0`` in ``physics`` (a private :class:`~isac_arch.body.BodyPhysics`) and report what
    happened.

    ``observers`` (name -> :class:`~isac_arch.skills.Observer`) look at every control step; their
    readings are returned under ``observations``. ``tau_limit`` (n_joints,) clips the torque feed-forward as the
    actuator clips it (default: the body's declared limits). ``tracker_config``: the routine loop's
    tracker settings (default :class:`~isac_arch.loops.tracking.TrackerConfig`).
    """
    from ..body.kinematics import build_model
    from ..loops.tracking import Tracker, TrackerConfig

    if tracker_config is None:
        tracker_config = TrackerConfig()
    observers = dict(observers or {})
    dt = 1.0 / control_hz
    steps = max(1, int(round(dt / physics.timestep)))
    if tracker_model is None:
        tracker_model = build_model(physics.spec)
    physics.collide_everything()
    physics.reset(q0)
    physics.position_mode()
    tr = Tracker(plan["t"], plan["tip"], plan["q"], dt, tracker_config, q0=np.asarray(q0, float),
                 force=plan.get("force"), model=tracker_model)
    problems: list[str] = []
    t_log, q_log, tip_log, c_log = [], [], [], []
    n = int(np.ceil((tr.duration + settle_s) / dt))
    seen: set[str] = set()
    spikes = SpikeFilter()
    lim = physics.joint_limits
    lo, hi = lim[:, 0], lim[:, 1]
    tau_hi = np.asarray(physics.spec.tau_limit_nm if tau_limit is None else tau_limit, float)
    tau_lo = -tau_hi
    for k in range(n):
        q = physics.qpos
        cmd = tr.command(q, physics.qvel, k * dt)
        q_next = cmd.q
        if (q_next < lo).any() or (q_next > hi).any():
            if "limits" not in seen:
                j = int(np.flatnonzero((q_next < lo) | (q_next > hi))[0])
                problems.append(f"joint {j} would pass its limit at t = {k * dt:.2f} s")
                seen.add("limits")
            q_next = np.minimum(np.maximum(q_next, lo), hi)
        # clipped as np.clip would, at a tenth of its call's cost
        physics.set_joint_targets(q_next, cmd.qd, None if cmd.tau is None else np.minimum(np.maximum(cmd.tau, tau_lo), tau_hi))
        physics.step(steps)
        for obs in observers.values():
            obs.update(physics)
        for g1, g2 in physics.collisions():
            key = f"collision:{g1}:{g2}"
            if key not in seen:
                link1, link2 = physics.is_link_geom(g1), physics.is_link_geom(g2)
                what = "itself" if link1 and link2 else (g2 if link1 else g1)
                problems.append(f"the arm would touch {what} ({g1} / {g2}) at t = {k * dt:.2f} s")
                seen.add(key)
        touching, fn = physics.tool_contact()
        q = physics.qpos
        # judged as the actuator's reactive loop judges the real arm: the wrist's force too (a plan passed
        # here and was stopped at 72 N on the arm), through the same filter of one-step force spikes
        reason = spikes(check_safety(limits, q=q, joint_limits=lim, contact_force=fn,
                                     wrist_force=physics.wrench()[:3]))
        if reason and "safety" not in seen:
            problems.append(f"the reactive loop would stop the arm at t = {k * dt:.2f} s: {reason}")
            seen.add("safety")
        t_log.append(k * dt)
        q_log.append(q)
        tip_log.append(physics.tool_position())
        c_log.append(touching)
    return {
        "problems": problems,
        "observations": {n: o.read() for n, o in observers.items()},
        "tracking_rms_mm": tr.rms_error_mm(),
        "arrays": {"t": np.asarray(t_log), "q": np.asarray(q_log), "tip": np.asarray(tip_log),
                   "contact": np.asarray(c_log, bool), "q_solved": tr.q_d},
    }


class InternalRehearsalAgent(Agent):
    role = "internal rehearsal: simulates a plan privately before execution"
    serves = ("rehearsal.query",)
    writes = ("error",)
    shared_imports = ("numpy", "scipy.interpolate", "pinocchio", "mujoco")  # its private simulation and tracker
    op_args = {"rehearse": RehearseArgs, "ping": NoArgs}

    def setup(self) -> None:
        from ..body import load_body

        self.body = load_body(self.cfg.body)  # the declaration only (no MuJoCo, no Pinocchio)
        #: the private simulation, the tracker's kinematic model and the installed observers, made at the first
        #: rehearsal (:meth:`_sim`): MuJoCo and Pinocchio cost this process ~70 MB and ~1 s to load, which a
        #: group that waits does not pay
        self.physics: BodyPhysics | None = None
        self.tracker_model: Any = None
        self.observer_classes: dict[str, Any] = {}
        self.observer_config = dict(self.params.get("observers", {}))
        self.control_hz = float(self.params.get("control_hz", 500.0))
        self.limits = SafetyLimits(**self.params.get("safety", {}))
        # the feed-forward torque is clipped as the group's arm clips it
        arm = self.cfg.agents.get("actuator")
        self.tau_limit = np.asarray((arm.params if arm else {}).get("tau_limit_nm") or self.body.tau_limit_nm,
                                    float)

    def _sim(self) -> tuple[BodyPhysics, Any]:
        """The private simulation of the body (never the actuator's) and its kinematic model, made once, with
        the installed observers (:attr:`observer_classes`)."""
        if self.physics is None:
            from ..body.kinematics import build_model
            from ..body.physics import BodyPhysics
            from ..skills import discover_observers

            self.observer_classes = discover_observers()
            self.tracker_model = build_model(self.body)
            self.physics = BodyPhysics(self.body, hand=False)  # it never teaches: no teacher's hand to step
        return self.physics, self.tracker_model

    def op_rehearse(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply:
        try:
            q0 = np.asarray(args["q0"], float)
            plan = {k: arrays[k] for k in ("t", "q", "tip")}
            if "force" in arrays:
                plan["force"] = arrays["force"]
        except KeyError as exc:
            return Reply(ok=False, error=f"rehearse needs args q0 and arrays t, q, tip: missing {exc}")
        physics, model = self._sim()
        names = list(args.get("observers") or [])
        unknown = [n for n in names if n not in self.observer_classes]
        if unknown:
            return Reply(ok=False, error=f"no observer {unknown}: installed are {sorted(self.observer_classes)}")
        observers = {n: self.observer_classes[n](self.observer_config.get(n, {})) for n in names}
        out = rehearse(physics, q0, plan, control_hz=self.control_hz, limits=self.limits, observers=observers,
                       tau_limit=self.tau_limit, tracker_model=model)
        from ..messages import NdArray

        arrs = out.pop("arrays")
        return Reply(ok=True, data=out, arrays={k: NdArray.from_numpy(v) for k, v in arrs.items()})
