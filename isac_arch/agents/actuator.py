"""The actuator agent: the simulated arm (MuJoCo), driven by joint setpoints from the blackboard.

Every control step (default 500 Hz, one physics step of 2 ms): the latest setpoint goes to the joint servos,
the physics steps, the ink is recorded, the reactive loop checks the limits, and the encoder and force
sensors are published on ``sensor/*`` (the encoder perceptual agent samples them into percepts).

Pacing (``params.pacing``): ``"realtime"`` steps at the control rate of the wall clock; ``"fast"`` steps as
soon as the next setpoint arrives (lock-step with the routine loop: as fast as the loop can go), and slowly
while idle. Teaching runs the physics as fast as it can in ``fast`` pacing and in real time otherwise.
"""

from __future__ import annotations

import json
import os
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming
from ..loops.reactive import SafetyLimits, check_safety
from ..messages import Control, ForceState, JointState, Reply, Setpoint

__all__ = ["ActuatorAgent"]


class ActuatorAgent(Agent):
    role = "actuator agent: the MuJoCo arm, its page and its reactive safety loop"
    reads = ("cmd.actuator", "percept.force")
    writes = ("sensor.joint_state", "sensor.force", "event", "error")
    serves = ("actuator.query",)
    default_rate_hz = 500.0

    def setup(self) -> None:
        from isac_sim.ink import InkRecorder
        from isac_sim.physics import HOME_Q, ArmPhysics

        from isac_sim.kinematics import build_model

        self.physics = ArmPhysics()
        self.kin_model = build_model()  # the constant model the teacher's reachability check and plan use
        self.physics.reset(HOME_Q)
        self.physics.position_mode()
        self.control_hz = float(self.acfg.rate_hz or self.default_rate_hz)
        self.steps_per_control = max(1, int(round(1.0 / (self.control_hz * self.physics.timestep))))
        self.pacing = str(self.params.get("pacing", "realtime"))
        if self.pacing not in ("realtime", "fast"):
            raise ValueError(f"agents.{self.name}.params.pacing must be 'realtime' or 'fast', got {self.pacing!r}")
        self.idle_hz = float(self.params.get("idle_hz", 50.0))
        self.tick_hz = self.control_hz if self.pacing == "realtime" else self.idle_hz
        self.limits = SafetyLimits(**self.params.get("safety", {}))
        self.ink = InkRecorder(rate_hz=float(self.params.get("ink_hz", 100.0)))
        self.stroke_t: list[float] = []  # sim time each ink stroke began
        self.target = self.physics.qpos
        self.target_qd: np.ndarray | None = None
        self.target_tau: np.ndarray | None = None
        self.tau_limit = np.asarray(self.params.get("tau_limit_nm", [60, 60, 40, 40, 10, 10]), float)
        self.estopped: str | None = None
        self.last_setpoint_wall = 0.0
        self.steps = 0
        # monotonic times of the latest control steps: how many ran between a percept's arrival and the stop
        self.step_times: deque[float] = deque(maxlen=4096)
        self.clamped_reported = 0.0
        self.stop_latency: dict[str, Any] | None = None
        self.teach_windows: list[tuple[float, float]] = []  # sim-time intervals of teaching

    # -- one control step (the reactive loop lives here) -------------------------------------------------
    def control_step(self) -> None:
        ph = self.physics
        if self.estopped is None:
            ph.set_joint_targets(self.target, self.target_qd, self.target_tau)
        else:
            ph.set_joint_targets(self.target)
        ph.step(self.steps_per_control)
        self.steps += 1
        self.step_times.append(time.monotonic())
        self.record_ink(ph)
        q, touching, fn, wrench = self.publish_sensors(ph, with_qd=True)
        if self.estopped is None:
            reason = check_safety(self.limits, q=q, joint_limits=ph.joint_limits, contact_force=fn,
                                  wrist_force=wrench[:3])
            if reason:
                self.estop(reason, source="sensors")

    def record_ink(self, ph: Any) -> None:
        """Let the ink recorder look at the pen, and stamp each new stroke with the simulation time."""
        n_before = len(self.ink._strokes)  # the count, not the copies `strokes` makes: this runs every step
        self.ink.update(ph)
        if len(self.ink._strokes) > n_before:
            self.stroke_t.append(ph.time)

    def publish_sensors(self, ph: Any, *, with_qd: bool) -> tuple[np.ndarray, bool, float, np.ndarray]:
        """Encoders and force/contact on ``sensor/*``, stamped with the simulation clock."""
        q = ph.qpos
        touching, fn = ph.pen_contact()
        wrench = ph.wrist_wrench()
        self.bb.publish(self.bb.key("sensor.joint_state"), JointState(
            q=q.tolist(), t_sim=ph.time, qd=ph.qvel.tolist() if with_qd else None))
        self.bb.publish(self.bb.key("sensor.force"), ForceState(
            force=wrench[:3].tolist(), torque=wrench[3:].tolist(), contact=bool(touching),
            contact_force=float(fn), t_sim=ph.time))
        return q, bool(touching), float(fn), wrench

    def estop(self, reason: str, *, source: str, t_percept: float | None = None,
              received: float | None = None) -> None:
        # hold still: servo on the angles the arm has now, refuse setpoints until a reset
        self.target = self.physics.qpos
        self.target_qd = self.target_tau = None
        self.physics.set_joint_targets(self.target)
        self.estopped = reason
        data = {"reason": reason, "source": source, "q": self.target.tolist(), "t_sim": self.physics.time,
                "step": self.steps}
        if t_percept is not None:
            data["latency_s"] = time.time() - t_percept
        if received is not None:
            # control steps the arm took between the percept's arrival in this process and this stop
            data["steps_since_percept"] = sum(1 for t in self.step_times if t >= received)
        self.publish_event("estop", data)
        self.bb.error("estop", f"emergency stop ({source}): {reason}; send control 'reset' to resume")

    def tick(self, now: float) -> None:
        if self.pacing == "fast" and time.monotonic() - self.last_setpoint_wall < 0.1:
            return  # setpoints are driving the steps
        self.control_step()

    # -- messages ---------------------------------------------------------------------------------------
    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if isinstance(p, Setpoint):
            self.setpoint(np.asarray(p.q, float), p.qd, p.tau)
        elif isinstance(p, ForceState) and msg.key == self.bb.key("percept.force"):
            # forces the teacher exerted while dragging the compliant arm are the teaching, not a danger
            in_teaching = any(a - 1e-9 <= p.t_sim <= b + 1e-9 for a, b in self.teach_windows[-5:])
            if self.estopped is None and not (in_teaching and msg.env.source == "encoder"):
                reason = check_safety(self.limits, contact_force=p.contact_force, wrist_force=np.asarray(p.force))
                if reason:
                    self.estop(reason, source=f"percept from {msg.env.source}", t_percept=msg.env.t,
                               received=msg.received or None)

    def setpoint(self, q: np.ndarray, qd: list[float] | None = None, tau: list[float] | None = None) -> None:
        if self.estopped is not None:
            if time.monotonic() - self.clamped_reported > 1.0:
                self.bb.error("estopped", f"setpoint refused: the arm is stopped ({self.estopped}); "
                              "send control 'reset'")
                self.clamped_reported = time.monotonic()
            return
        lim = self.physics.joint_limits
        qc = np.clip(q, lim[:, 0], lim[:, 1])
        if not np.array_equal(qc, q) and time.monotonic() - self.clamped_reported > 1.0:
            bad = np.flatnonzero(qc != q).tolist()
            self.bb.error("setpoint_clamped", f"setpoint outside the joint limits at joints {bad}: clamped to "
                          f"{np.round(qc[bad], 4).tolist()} (asked {np.round(q[bad], 4).tolist()})")
            self.clamped_reported = time.monotonic()
        self.target = qc
        self.target_qd = None if qd is None else np.asarray(qd, float)
        self.target_tau = None if tau is None else np.clip(np.asarray(tau, float), -self.tau_limit, self.tau_limit)
        self.last_setpoint_wall = time.monotonic()
        if self.pacing == "fast":
            self.control_step()

    def on_control(self, ctl: Control) -> None:
        if ctl.command == "reset":
            was = self.estopped
            self.estopped = None
            self.target = self.physics.qpos
            self.target_qd = self.target_tau = None
            self.publish_event("reset", {"was": was})
        elif ctl.command == "home":
            from isac_sim.physics import HOME_Q

            t_keep = self.physics.time
            self.physics.reset(HOME_Q)
            self.physics.data.time = t_keep  # the simulation clock runs on
            self.physics.position_mode()
            self.target = self.physics.qpos
            self.target_qd = self.target_tau = None
        else:
            super().on_control(ctl)

    # -- queries ----------------------------------------------------------------------------------------
    def _page_info(self) -> dict[str, Any]:
        from isac_sim.physics import PAGE_SIZE_MM, WRITING_BAND_MM

        origin, R = self.physics.page_placement()
        strokes = self.ink.strokes
        xs = [float(s[:, 0].max()) for s in strokes if len(s)]
        return {"origin": origin.tolist(), "rotation": R.tolist(), "size_mm": list(PAGE_SIZE_MM),
                "band_mm": list(WRITING_BAND_MM), "n_strokes": len(strokes),
                "ink_x_max_mm": max(xs) if xs else None}

    def op_state(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        ph = self.physics
        return {"q": ph.qpos.tolist(), "t_sim": ph.time, "tip": ph.pen_tip().tolist(),
                "tip_page_mm": ph.pen_tip_on_page().tolist(), "estopped": self.estopped, "steps": self.steps,
                "pacing": self.pacing, "control_hz": self.control_hz, "mode": ph.mode, "page": self._page_info(),
                "joint_limits": ph.joint_limits.tolist()}

    def op_ink(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        t_from = float(args.get("t_from", -np.inf) if args.get("t_from") is not None else -np.inf)
        t_to = float(args.get("t_to", np.inf) if args.get("t_to") is not None else np.inf)
        strokes = self.ink.strokes
        sel = [s.tolist() for s, t in zip(strokes, self.stroke_t) if t_from - 1e-9 <= t <= t_to + 1e-9]
        return {"strokes": sel, "rate_hz": self.ink.rate_hz}

    def op_ink_times(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        """Simulation time at which each ink stroke began (s), and the ink's sampling rate."""
        return {"starts": list(self.stroke_t), "rate_hz": self.ink.rate_hz}

    def op_page_save(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        from isac_sim.ink import render_page_png

        path = Path(args.get("path") or self.cfg.data_path("page.png"))
        path.parent.mkdir(parents=True, exist_ok=True)
        render_page_png(self.ink.strokes, path, region_mm=args.get("region_mm"))
        return {"path": str(path.resolve()), "n_strokes": len(self.ink.strokes)}

    def op_page_export(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        from isac_sim.ink import to_jsonl_record, write_jsonl

        rec = to_jsonl_record(self.ink.strokes, rate_hz=self.ink.rate_hz, id="sim/page#0", label="")
        if args.get("path"):
            p = write_jsonl([rec], args["path"])
            return {"path": str(Path(p).resolve()), "n_strokes": len(rec["strokes"])}
        return {"record": rec}

    def op_page_clear(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        n = len(self.ink.strokes)
        self.ink.clear()
        self.stroke_t = []
        return {"cleared_strokes": n}

    def op_render(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        from isac_sim.render import render_png

        path = Path(args.get("path") or self.cfg.data_path("arm.png"))
        path.parent.mkdir(parents=True, exist_ok=True)
        render_png(self.physics, path, camera=args.get("camera", "scene"))
        return {"path": str(path.resolve())}

    def op_reset(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        self.on_control(Control(command="reset"))
        return {"estopped": self.estopped}

    def op_teach(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply:
        """Kinesthetic teaching: a teacher drags the pen along a digit; sensors stream meanwhile."""
        from isac_sim.digits import _digit_from_record, teacher_path
        from isac_sim.teaching import UnreachablePathError, teach

        if self.estopped is not None:
            return Reply(ok=False, error=f"the arm is stopped ({self.estopped}): reset it first")
        try:
            digit = _digit_from_record(args["record"], "teach request")
            at = args.get("at")
            path = teacher_path(digit, size_mm=float(args.get("size_mm", 40.0)),
                                **({"at": tuple(at)} if at else {}), lift_mm=float(args.get("lift_mm", 10.0)))
        except (KeyError, ValueError, TypeError) as exc:
            return Reply(ok=False, error=f"bad teaching request: {exc}")
        teach_id = str(args.get("id") or f"teach-{int(time.time() * 1000)}")
        label = args.get("label")
        realtime = self.pacing == "realtime"
        wall0 = time.monotonic()
        t_sim0 = self.physics.time
        every = self.steps_per_control
        count = {"n": 0}

        def on_step(ph: Any, recording: bool) -> None:
            count["n"] += 1
            if count["n"] % every:
                return
            self.record_ink(ph)
            self.publish_sensors(ph, with_qd=False)
            if realtime:
                ahead = (ph.time - t_sim0) - (time.monotonic() - wall0)
                if ahead > 0.002:
                    time.sleep(ahead)

        try:
            from isac_sim.teaching import check_reachable

            check_reachable(self.physics, path, model=self.kin_model)
        except UnreachablePathError as exc:
            self.bb.error("unreachable", str(exc), request_id=teach_id)
            return Reply(ok=False, error=str(exc))
        from isac_sim.physics import HOME_Q

        t_keep = self.physics.time
        self.physics.reset(HOME_Q)  # the teacher starts from the home pose (the reachability check assumes it)
        # the simulation clock runs on: percepts, ink and plans are stamped with it
        self.physics.data.time = t_keep
        t_teach0 = self.physics.time
        self.publish_event("teach_started", {"id": teach_id, "label": label, "digit": digit.id,
                                             "writer": digit.writer, "t_sim": self.physics.time},
                           request_id=teach_id)
        try:
            ep = teach(self.physics, path, on_step=on_step, model=self.kin_model)
        except UnreachablePathError as exc:
            self.bb.error("unreachable", str(exc), request_id=teach_id)
            self.publish_event("teach_finished", {"id": teach_id, "ok": False, "error": str(exc)},
                               request_id=teach_id)
            return Reply(ok=False, error=str(exc))
        finally:
            self.teach_windows.append((t_teach0, self.physics.time))
            self.physics.position_mode()
            self.target = self.physics.qpos
            self.target_qd = self.target_tau = None
        self.publish_event("teach_finished", {
            "id": teach_id, "ok": True, "label": label, "digit": digit.id, "writer": digit.writer,
            "t_sim_from": ep.extra.get("t_sim_from"), "t_sim_to": ep.extra.get("t_sim_to"),
            "t_sim": self.physics.time, "size_mm": args.get("size_mm", 40.0),
            "duration_s": float(ep.t[-1] - ep.t[0]) if len(ep.t) else 0.0}, request_id=teach_id)
        return Reply(ok=True, data={"id": teach_id, "samples": int(len(ep.t)), "wall_s": ep.wall_time_s,
                                    "sim_s": ep.sim_time_s})
