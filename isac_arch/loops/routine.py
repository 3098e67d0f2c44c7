"""The routine loop: a well-defined task from working memory, executed at the control rate.

The central executive hands over a planned trajectory (``execute``); from then on every encoder sample the
actuator publishes (``sensor/joint_state``, at the control rate) is answered with the next joint setpoint
(``cmd/actuator``), computed by the Jacobian tracker (:mod:`isac_arch.loops.tracking`) from the SENSED
angles. This is the whole loop: sensor → tracker → setpoint → actuator, through the blackboard. When the
plan's time has run out (plus a short settle), ``execution_done`` reports the tracking error.

While it executes nothing the loop takes no joint states: its subscription to ``sensor/joint_state`` is
paused (``Blackboard.pause``: the router forwards nothing of the stream to it). An execution resumes it and
demands the stream at the control rate (``Blackboard.want``: the actuator publishes it decimated while nobody
does); its end pauses and releases it again. Tracking starts at the first sample after the actuator took the
plan's reference: from then on the actuator sends every control step, so the plan's clock never skips.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any, Iterator

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming, QueryFailed
from ..messages import Event, ExecuteArgs, JointState, NoArgs, Reply, Setpoint

if TYPE_CHECKING:
    from .tracking import Tracker

__all__ = ["RoutineLoopAgent", "request_of"]


def request_of(exec_id: str | None) -> str | None:
    """The command an execution is of: the central executive names its executions ``REQUEST:INDEX`` (its
    goals in order), and the work done for one is logged under the request's id (``[req REQUEST]``)."""
    if not exec_id:
        return None
    head, sep, index = exec_id.rpartition(":")
    return head if sep and head and index.isdigit() else exec_id


class RoutineLoopAgent(Agent):
    role = "routine loop: tracks a planned trajectory from working memory at the control rate"
    reads = ("sensor.joint_state", "event")
    intake = {"sensor.joint_state": "latest"}  # the tracker wants the arm's angles now, not a backlog
    writes = ("cmd.actuator", "event", "error", "wms.query", "actuator.query")
    events = ("execution_done",)
    serves = ("routine.query",)
    shared_imports = ("numpy", "scipy.interpolate", "pinocchio")  # the tracker
    op_args = {"execute": ExecuteArgs, "abort": NoArgs, "state": NoArgs, "ping": NoArgs}

    def setup(self) -> None:
        self.dt = 1.0 / float(self.params.get("control_hz", 500.0))
        self.settle_s = float(self.params.get("settle_s", 0.1))
        self._tracker_params = dict(self.params.get("tracker", {}))  # checked with the config (TrackerParams)
        self._kin_model: Any = None
        self.tracker: Tracker | None = None
        self.exec_id: str | None = None
        self.t0_sim: float | None = None
        self.last_q: list[float] | None = None  # the arm's angles in the last sample of this execution
        self.t_request = 0.0
        self.first_setpoint_s: float | None = None
        self.last_tau = 0.0
        self.fetching = False  # a plan is on its way from working memory
        #: the largest step of the sensed clock between two samples taken as the same run of the arm
        self.max_clock_step_s = float(self.params.get("max_clock_step_s", 1.0))
        self.tracking = False  # the actuator took the plan's reference (or refused it): samples are tracked
        # idle: no joint states (the framework subscribed the stream before setup)
        self._joints = self.bb.pattern("sensor.joint_state")
        self._want: Any = None
        self._listen(False)

    def _listen(self, on: bool) -> None:
        """Take the arm's joint states at the control rate (an execution), or none at all (idle)."""
        if on:
            if self._want is None:
                self._want = self.bb.want("sensor.joint_state")
            self.bb.resume(self._joints)
        else:
            self.bb.pause(self._joints)
            if self._want is not None:
                self._want.release()
                self._want = None

    @property
    def tcfg(self) -> Any:
        """The tracker's configuration (:class:`~isac_arch.loops.tracking.TrackerConfig`)."""
        from .tracking import TrackerConfig

        return TrackerConfig(**self._tracker_params)

    @property
    def kin_model(self) -> Any:
        """The constant Pinocchio model every plan's tracker shares, built at the first execution: a routine loop
        that executes nothing carries no Pinocchio, SciPy or MuJoCo (the tracker's modules load with it)."""
        if self._kin_model is None:
            from ..body import load_body
            from ..body.kinematics import build_model

            self._kin_model = build_model(load_body(self.cfg.body))
        return self._kin_model

    def op_execute(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Iterator[Any]:
        """Take a plan (its arrays, or ``wms_key`` in working memory) and track it; answered once tracking starts."""
        if self.tracker is not None or self.fetching:
            return Reply(ok=False, error=f"busy executing {self.exec_id}: abort it first")
        self._listen(True)  # first: the subscription and the demand reach the router while the plan comes
        try:
            out = yield from self._execute(args, arrays)
        finally:
            if self.tracker is None:  # refused, or failed before tracking could start
                self._listen(False)
        return out

    def _execute(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Iterator[Any]:
        if "t" not in arrays and args.get("wms_key"):
            # the task is in working memory: take the planned trajectory from there (without waiting)
            self.fetching = True
            try:
                r = yield self.call("wms.query", "get", {"key": args["wms_key"], "arrays": True}, timeout=5.0)
            except QueryFailed as exc:
                return Reply(ok=False, error=f"working memory did not answer for task {args['wms_key']!r}: {exc}")
            finally:
                self.fetching = False
            if not r.ok:
                return Reply(ok=False, error=f"working memory has no task {args['wms_key']!r}: {r.error}")
            arrays = {k: v.to_numpy() for k, v in r.arrays.items()}
        try:
            q0 = np.asarray(args["q0"], float) if args.get("q0") is not None else None
            from .tracking import Tracker

            self.tracker = Tracker(arrays["t"], arrays["tip"], arrays["q"], self.dt, self.tcfg, q0=q0,
                                   force=arrays.get("force"), q_solved=arrays.get("q_solved"), model=self.kin_model)
        except (KeyError, ValueError) as exc:
            return Reply(ok=False, error=f"bad plan: {exc} (need arrays t (M,), tip (M, 3), q (M, "
                                        f"{self.kin_model.nq}))")
        self.exec_id = exec_id = str(args.get("id", ""))
        self.tracking = False
        self.t0_sim = None
        self.t_request = time.perf_counter()
        self.first_setpoint_s = None
        self.last_tau = 0.0
        duration = self.tracker.duration
        # the plan as an open-loop trajectory for the arm, to go on along when setpoints are late (realtime
        # pacing; ~4 ms for a handwritten character). Tracking starts once the actuator has it: an arm that
        # rested sent its samples decimated until then, and a plan clocked from such a sample would skip ahead
        try:
            r = yield self.call("actuator.query", "reference", {"id": exec_id}, arrays=self.tracker.reference(),
                                timeout=5.0)
            if not r.ok:
                self.log.warning("the actuator refused the plan's reference: %s", r.error)
        except QueryFailed as exc:
            self.log.warning("the actuator took no reference for %s: %s", exec_id, exc)
        if self.tracker is not None and self.exec_id == exec_id:
            self.tracking = True
            self.log_work(request_of(exec_id), "execution %s started: %.2f s of plan, %d samples", exec_id,
                          float(duration), len(arrays["t"]))
        return Reply(ok=True, data={"id": exec_id, "duration_s": duration})

    def op_abort(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        was = self.exec_id
        if self.tracker is not None:
            if self.last_q is not None:
                # the arm holds where it is now, without feed-forward, instead of waiting for a next setpoint
                # (fast pacing) and dropping its pressing force seconds later, after the task was answered
                self.bb.publish(self.bb.key("cmd.actuator"), Setpoint(q=self.last_q, qd=None, tau=None,
                                                                      t_plan=self.last_tau, request_id=was))
            self._finish(False, "aborted")
        return {"aborted": was}

    def op_state(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        return {"executing": self.exec_id, "tau": self.last_tau, "listening": not self.bb.paused(self._joints),
                "wants": self.bb.wanted()}

    def _finish(self, ok: bool, reason: str = "", t_end: float | None = None) -> None:
        tr = self.tracker
        assert tr is not None
        rms = tr.rms_error_mm()
        self.log_work(request_of(self.exec_id), "execution %s ended %s after %.2f s (plan %.2f s), tracking RMS %s",
                      self.exec_id, "ok" if ok else f"NOT ok ({reason})", float(self.last_tau), float(tr.duration),
                      "-" if rms is None else f"{rms:.2f} mm")
        self.publish_event("execution_done", {
            "ok": ok, "reason": reason, "tracking_rms_mm": rms,
            "duration_s": self.last_tau, "t_sim_from": self.t0_sim, "t_sim_to": t_end,
            "first_setpoint_latency_s": self.first_setpoint_s, "plan_duration_s": tr.duration,
        }, request_id=self.exec_id)
        self.tracker = None
        self.exec_id = None
        self.last_q = None
        self.tracking = False
        self._listen(False)

    def on_agent_exited(self, name: str, data: dict[str, Any]) -> None:
        # a restarted arm is a new simulation (its clock, its surfaces): nothing of this plan may run on it
        if name == "actuator" and self.tracker is not None:
            self._finish(False, "the actuator agent exited during the execution; the plan is dropped")

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if isinstance(p, Event):
            if p.name == "estop" and self.tracker is not None:
                self._finish(False, f"emergency stop: {p.data.get('reason')}")
            return
        if not isinstance(p, JointState) or self.tracker is None or not self.tracking:
            return
        if self.t0_sim is None:
            self.t0_sim = p.t_sim
        tau = p.t_sim - self.t0_sim
        if tau < self.last_tau - 1e-9 or tau > self.last_tau + self.max_clock_step_s:
            # the arm's clock went back or leapt (a restarted actuator, a forged sample): the plan's time base
            # is gone, and tracking on would move the arm on stale state
            self._finish(False, f"the simulation clock jumped from {self.t0_sim + self.last_tau:.3f} s to "
                         f"{p.t_sim:.3f} s during the execution; the plan is dropped", t_end=p.t_sim)
            return
        self.last_tau = tau
        self.last_q = list(p.q)
        if tau > self.tracker.duration + self.settle_s:
            # the last setpoint holds the arm where it is, with no feed-forward: the trajectory is over (in fast
            # pacing the arm's steps wait for setpoints while feed-forward is in flight)
            self.bb.publish(self.bb.key("cmd.actuator"), Setpoint(q=list(p.q), qd=None, tau=None, t_plan=tau,
                                                                  request_id=self.exec_id))
            self._finish(True, t_end=p.t_sim)
            return
        cmd = self.tracker.command(np.asarray(p.q), None if p.qd is None else np.asarray(p.qd), tau)
        self.bb.publish(self.bb.key("cmd.actuator"), Setpoint(
            q=cmd.q.tolist(), qd=None if cmd.qd is None else cmd.qd.tolist(),
            tau=None if cmd.tau is None else cmd.tau.tolist(), t_plan=tau, t_sim=p.t_sim, request_id=self.exec_id))
        if self.first_setpoint_s is None:
            self.first_setpoint_s = time.perf_counter() - self.t_request
