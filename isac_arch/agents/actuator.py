"""The actuator agent: the group's body (its MuJoCo simulation), driven by joint setpoints from the blackboard.

The body is the config's ``body`` (an ``isac_arch.bodies`` entry point, :mod:`isac_arch.body`): its joints, tool,
surfaces, cameras and limits come from its declaration, never from a constant here.

Every control step (default 500 Hz, one physics step of 2 ms): the latest setpoint goes to the joint servos,
the physics steps, the observers look (skills' :class:`~isac_arch.skills.Observer` entry points: what a
skill's tool leaves on the work surface, say), the reactive loop checks the limits, and the encoder and force sensors are published on
``sensor/*`` (the encoder perceptual agent samples them into percepts).

Marks: an observer with a ``marks_since(cursor)`` method (a skill's observer may have one) is
asked at most ``marks_hz`` times a second of the wall clock (default 10) what it saw laid since, and each layer
with new points (or cleared since) goes out on ``marks/<observer>`` (:class:`~isac_arch.messages.Marks`): what a
viewer (``isac view``) and a recording see of the work as it is done, which otherwise stays in the observer.

Kinesthetic teaching is a mode of the same control step: ``teach`` asks a skill's teacher
(:class:`~isac_arch.skills.Teacher` entry points) for the path a person would drag the arm along, checks
it is reachable before anything moves, and the demonstration then advances one control step at a time in
the loop, with the safety checks on (contact force and joint limits; the wrist sensor is not checked while
the teacher holds the tool, since it measures the teacher's own hand), so a ``stop``, a ``reset`` or a
query is answered while the teacher drags the arm, and an over-limit contact stops it within one step. The
``teach`` query is answered when the demonstration ends (or is stopped: then nothing is stored).

Pacing (``params.pacing``): ``"realtime"`` steps at the control rate of the wall clock; ``"fast"`` steps as
soon as the next setpoint arrives (lock-step with the routine loop: as fast as the loop can go; while a
trajectory's feed-forward is in flight it waits for the next one), and slowly while idle (an arm let go while it
moves first brakes and settles at full speed, so that it rests when the task is answered); a demonstration in
fast pacing runs as fast as the physics goes, in slices of ``teach_slice_s`` of wall time between which messages are handled.

Streams on demand: ``sensor/joint_state`` and ``sensor/force`` go out every control step only while someone
consumes them at that rate: a consumer's ``demand`` liveliness token (``Blackboard.want``: the routine loop
while it executes, ``isac record``, ``isac watch``, a test), a demonstration (and ``demo_tail_s`` after it, so
that the encoder sees both streams pass its end), a trajectory's feed-forward in flight, or a command (a
setpoint, a control, a reference, a teaching) within the last ``rest_after_s`` (0.5 s of wall time).
Otherwise each is decimated to ``rest_publish_hz`` of the simulation clock (of the wall clock in fast
pacing, whose idle arm steps at a tenth of real time). The default, 5 Hz: the short-term memory registers
proprioception at most at 2 Hz and the encoder turns every sample into a percept, so each registration still
finds a sample newer than its period, the arm's state never more than 0.2 s old; every sample costs the
actuator, the encoder and the STM a message each, the resting group's largest cost after the physics. A
change of the tool's contact is published at once. The demand tokens come from a liveliness subscriber
whose callback only queues the change.

The resting arm (realtime pacing): when no stream is due at full rate and the joints have settled
(``settle_qd_rad_s``), the loop stops ticking at the control rate. A timer of its own wakes it
``rest_publish_hz`` times a second to step the physics in one batch covering the simulation time elapsed on the
wall clock (MuJoCo's ``nstep``: the joint servos are MuJoCo actuators and their targets are held, so a batch
is the same simulation as its steps one by one), run the observers and the safety checks, and publish.
Setpoints and controls, polled from Zenoh's ring buffers while the arm moves (a flood costs the control loop
nothing), come by callback at rest, so their arrival wakes the loop at once (a percept's does anyway): the arm
catches up to the wall clock and the control loop runs again from that moment. ``op_state`` says ``resting``
(else ``awake_because``) and how many samples each stream sent.
"""

from __future__ import annotations

import json
import os
import threading
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..agent import Agent, Deferred
from ..blackboard import DemandChange, Incoming, QueryIn
from ..loops.reactive import SafetyLimits, SpikeFilter, check_safety
from ..loops.routine import request_of
from ..messages import (
    Control, ForceState, JointState, MarkRun, Marks, NdArray, NoArgs, ObserveArgs, ReferenceArgs, RenderArgs, Reply,
    Setpoint, TeachArgs)
from ..skills import ObserverContext, discover_observers, discover_teachers

if TYPE_CHECKING:
    from ..body.physics import BodyPhysics

__all__ = ["ActuatorAgent"]

#: the streams the actuator sends on demand (``keys.KeySpec.on_demand``)
_STREAMS = ("sensor.joint_state", "sensor.force")


class _RestTick:
    """Put into the inbox by the rest timer: the resting arm's next batch is due (handed to ``on_message``)."""

    key = ""

    @property
    def payload(self) -> "_RestTick":
        return self


_REST_TICK = _RestTick()


@dataclass
class _Demonstration:
    """A demonstration under way."""

    id: str
    teacher: str
    item: str
    session: Any  # isac_arch.body.teaching.TeachingSession
    answer: Deferred
    meta: dict[str, Any]
    t_sim0: float
    wall0: float
    #: who is teaching (``isac teach --by``), None if unnamed: it travels to the episode and its models
    person: str | None = None


class ActuatorAgent(Agent):
    role = "actuator agent: the body's MuJoCo arm, its observers, its reactive safety loop, kinesthetic teaching"
    reads = ("cmd.actuator", "percept.force")
    writes = ("sensor.joint_state", "sensor.force", "marks", "event", "error")
    events = ("estop", "arm_held", "reset", "teach_started", "teach_finished")
    serves = ("actuator.query",)
    shared_imports = ("numpy", "scipy.interpolate", "pinocchio", "mujoco")  # its physics and the teacher's path
    default_rate_hz = 500.0
    # the control step must never wait long behind messages: a bounded intake between two steps, and bounded
    # queues (a flood is refused or superseded, never buffered)
    max_intake = 64
    inbox_limit = 256
    # an over-limit percept from one source is seen even while another floods the key
    intake = {"percept.force": "latest_by_source"}

    @classmethod
    def polled_keys(cls, params: dict[str, Any]) -> tuple[str, ...]:
        # at realtime pacing the loop comes round every control step, so setpoints and controls are taken from
        # Zenoh's ring buffers then: a flood on them costs the control loop nothing. Fast pacing steps on each
        # setpoint as it arrives, so they come by callback there. Force percepts always come by callback: the
        # reactive path. Polled, a percept would wait up to a control step in the ring before the loop saw it,
        # which the stop-within-one-step goal cannot give away.
        if params.get("pacing", "realtime") == "realtime":
            return ("cmd.actuator", "cmd.control")
        return ()
    op_args = {"state": NoArgs, "teachers": NoArgs, "teach": TeachArgs, "observe": ObserveArgs,
               "render": RenderArgs, "reset": NoArgs, "ping": NoArgs, "reference": ReferenceArgs}

    def setup(self) -> None:
        from ..body import load_body
        from ..body.physics import BodyPhysics

        self.body = load_body(self.cfg.body)
        self.physics = BodyPhysics(self.body)
        # a private copy at home: teachers plan and check their paths on it (no teacher's hand: it never teaches)
        self.scratch = BodyPhysics(self.body, hand=False)
        self._kin_model: Any = None  # the teachers' kinematic model: made at the first teaching (kin_model)
        self.physics.reset()
        self.physics.data.time = self._clock_start()
        self._clock_stop = threading.Event()
        threading.Thread(target=self._note_clock, args=(self._clock_stop,), name="clock-note", daemon=True).start()
        self.physics.position_mode()
        self.control_hz = float(self.acfg.rate_hz or self.default_rate_hz)
        self.steps_per_control = max(1, int(round(1.0 / (self.control_hz * self.physics.timestep))))
        self.pacing = str(self.params.get("pacing", "realtime"))
        if self.pacing not in ("realtime", "fast"):
            raise ValueError(f"agents.{self.name}.params.pacing must be 'realtime' or 'fast', got {self.pacing!r}")
        self.idle_hz = float(self.params.get("idle_hz", 50.0))
        self.teach_slice_s = float(self.params.get("teach_slice_s", 0.02))
        # fast pacing: an arm let go while it moves (a hold, a plan's last setpoint) brakes and settles as fast
        # as the physics goes, not at idle_hz (50 steps of 2 ms a second: a tenth of real time, so a loaded
        # machine would see it still braking seconds after the task was answered); at most settle_max_s of
        # simulation time, in case a contact never lets the joints rest
        self.settle_qd = float(self.params.get("settle_qd_rad_s", 1e-3))
        self.settle_max_s = float(self.params.get("settle_max_s", 1.0))
        self.settle_until_sim = 0.0
        self.tick_hz = self.control_hz if self.pacing == "realtime" else self.idle_hz
        self.limits = SafetyLimits(**self.params.get("safety", {}))
        obs_cfg = dict(self.params.get("observers", {}))
        self.observers = {n: c(obs_cfg.get(n, {})) for n, c in discover_observers().items()}
        self.teachers = {n: c(dict(self.params.get("teachers", {})).get(n, {}))
                         for n, c in discover_teachers().items()}
        self.ctx = ObserverContext(self.cfg.data_path())
        # the marks observers saw the tool leave, published as they are laid (``marks/<observer>``, for a viewer
        # and a recording) at most marks_hz of the wall clock, only when there are new ones (0: never)
        self.marks_hz = float(self.params.get("marks_hz", 10.0))
        if self.marks_hz < 0:
            raise ValueError(f"agents.{self.name}.params.marks_hz must be >= 0 Hz (0: no marks published), "
                             f"got {self.marks_hz:g}")
        self._marks_cursor: dict[str, Any] = {}
        self._next_marks = 0.0
        self._marks_failed: set[str] = set()
        self.target = self.physics.qpos
        self.target_qd: np.ndarray | None = None
        self.target_tau: np.ndarray | None = None
        self.tau_limit = self.physics.joint_vector(self.params.get("tau_limit_nm") or self.body.tau_limit_nm,
                                                   f"agents.{self.name}.params.tau_limit_nm")
        self.estopped: str | None = None
        self.last_setpoint_wall = 0.0
        #: seconds without a setpoint (of simulation time; in fast pacing of wall time, fast_setpoint_timeout_s)
        #: after which a setpoint's feed-forward is dropped and the arm holds
        self.setpoint_timeout_s = float(self.params.get("setpoint_timeout_s", 0.05))
        # realtime pacing: the execution's plan as an open-loop joint trajectory (the routine loop sends it,
        # op_reference), and the closed-loop setpoints as corrections to it, each on the plan's own clock. A
        # setpoint was computed from a sample some control steps ago (the transport, the routine loop's turn on
        # a busy machine): applied as it came, it pulled the arm back to where the plan was then, and 4-6 ms of
        # that with jitter took the tracking from 0.15 to 0.8-1.2 mm RMS and broke strokes (a deterministic
        # offline model of the loop, issue 13). So every control step the latest setpoint is carried along the
        # reference to now (its correction kept: q_sp + q_ref[now] - q_ref[its step], the same for the velocity
        # and the torque). A routine loop that stalls (setpoints late by more than follow_after_s, counted in
        # `stalls`) leaves the arm on its plan instead of stopping in the middle of a stroke; only after
        # stall_hold_s with no setpoint does the arm hold.
        self.reference: dict[str, Any] | None = None
        self.follow_after_s = float(self.params.get("follow_after_s", 0.006))
        self.stall_hold_s = max(float(self.params.get("stall_hold_s", 0.5)), self.setpoint_timeout_s)
        self.setpoint_sim = 0.0  # the simulation time the latest setpoint was applied at
        self.setpoint_request_id: str | None = None  # the execution it belongs to
        #: the latest setpoint on the reference: (q, qd, tau) as sent, its step on the reference's grid, and the
        #: simulation time that step was due (its sample's time plus one control step)
        self.sp_on_ref: tuple[np.ndarray, np.ndarray | None, np.ndarray | None, int, float] | None = None
        self.ref_i = -1  # the reference's step the arm was last at: the plan's clock on the arm never goes back
        self.stalls = 0  # how many times the setpoints fell behind by more than follow_after_s (a state op figure)
        self.following = False
        # in fast pacing the physics waits for the next setpoint (lock-step): a loop descheduled for 50 ms on a
        # busy machine is no reason to drop its feed-forward, and stepping on without it meanwhile (the arm held,
        # its pressing force gone, then given back at once) stopped a write at 22.9 N of contact (issue 13)
        self.fast_setpoint_timeout_s = float(self.params.get("fast_setpoint_timeout_s", 2.0))
        self.steps = 0
        # monotonic times of the latest control steps: how many ran between a percept's arrival and the stop
        self.step_times: deque[float] = deque(maxlen=4096)
        self.clamped_reported = 0.0
        self.demo: _Demonstration | None = None
        self._spikes = SpikeFilter()  # a force over its limit stops the arm when seen in two steps in a row
        # streams on demand and the resting arm (see the module docstring)
        self.rest_hz = float(self.params.get("rest_publish_hz", 5.0))
        if not 0.0 < self.rest_hz <= self.control_hz:
            raise ValueError(f"agents.{self.name}.params.rest_publish_hz must be in (0, {self.control_hz:g}] Hz, "
                             f"got {self.rest_hz:g}")
        self.rest_after_s = float(self.params.get("rest_after_s", 0.5))
        self.demo_tail_s = float(self.params.get("demo_tail_s", 0.05))
        self.control_dt = self.steps_per_control * self.physics.timestep
        self.demand: dict[str, set[str]] = {k: set() for k in _STREAMS}
        self.stream_keys = {k: self.bb.key(k) for k in _STREAMS}
        self.published = {k: 0 for k in _STREAMS}
        self._next_pub = {k: 0.0 for k in _STREAMS}
        self._last_contact: bool | None = None
        self.full_until_sim = 0.0  # full rate until then (the tail of a demonstration)
        self.resting = False
        self.rests = 0  # how many times the arm came to rest (a state op figure)
        self.last_activity = time.monotonic()
        self._rest_wall0 = self._rest_sim0 = 0.0
        # realtime pacing: the simulation keeps the wall clock's time. A loop that lost the CPU for a few control
        # periods (a busy machine, a flood through the router) runs the steps it missed, at most catch_up_steps
        # more per tick, so that what arrives meanwhile (a stop, a percept) is still taken between them; a lag of
        # more than catch_up_max_s is dropped (the clock runs on from now)
        self.catch_up_steps = int(self.params.get("catch_up_steps", 1))
        self.catch_up_max_s = float(self.params.get("catch_up_max_s", 0.1))
        self.caught_up = 0  # control steps run to catch up (a state op figure)
        self.dropped_s = 0.0  # wall time the simulation gave up, too far behind to catch up (a state op figure)
        self._wall0, self._sim0 = time.monotonic(), self.physics.time
        # the keys polled while the arm moves (as the agent framework subscribed them): by callback at rest
        polled = self.polled_keys(self.params)
        self._polled_exprs = ([self.bb.pattern("cmd.actuator")] if "cmd.actuator" in polled else []) + (
            [self.bb.key("cmd.control", agent=self.name)] if "cmd.control" in polled else [])
        for k in _STREAMS:
            self.bb.watch_demand(k)
        self._rest_on = threading.Event()
        self._rest_tick_queued = False
        threading.Thread(target=self._rest_clock, args=(self._clock_stop,), name="rest-clock", daemon=True).start()

    @property
    def kin_model(self) -> Any:
        """The constant Pinocchio model the teachers' reachability checks use, built at the first teaching: an arm
        that is never taught carries no Pinocchio."""
        if self._kin_model is None:
            from ..body.kinematics import build_model

            self._kin_model = build_model(self.body)
        return self._kin_model

    def _clock_start(self) -> float:
        # the simulation clock is monotonic across restarts of this agent: everything stamped with it (the
        # encoder's buffer, a plan's time base, what the observers saw) stays in order, and a restarted arm can
        # never be mistaken for the one before. It starts past both the group's age and the last time the
        # agent before wrote down (fast pacing runs the clock ahead of the wall).
        self._clock_file = self.cfg.data_path("actuator-clock.json")
        t = max(0.0, time.time() - float(os.environ.get("ISAC_GROUP_STARTED", time.time())))
        try:
            t = max(t, float(json.loads(self._clock_file.read_text())["t_sim"]) + 1.0)
        except (OSError, ValueError, KeyError, TypeError):
            pass
        return t

    def _save_clock(self) -> None:
        tmp = self._clock_file.with_suffix(".tmp")
        try:
            self._clock_file.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps({"t_sim": self.physics.time}))
            os.replace(tmp, self._clock_file)
        except OSError as exc:
            self.log.warning("could not note the simulation clock in %s: %s", self._clock_file, exc)

    def _note_clock(self, stop: threading.Event) -> None:
        # on a thread of its own: a file write in the control step would delay a stop (it reads one float)
        while not stop.wait(1.0):
            self._save_clock()

    # -- one control step (the reactive loop lives here) -------------------------------------------------
    def control_step(self, n: int = 1, *, publish: bool = False) -> None:
        """``n`` control steps (more than one only for the resting arm's batch: its targets held throughout);
        ``publish``: its sample goes out whatever the streams' rates (the resting arm's batch)."""
        ph = self.physics
        demo = self.demo
        if demo is not None:
            demo.session.advance(self.steps_per_control)  # the teacher's drag: the same steps as step() each
            n = 1
        else:
            if self.estopped is None:
                if self.reference is not None and self.pacing == "realtime":
                    self._follow_reference()
                ph.set_joint_targets(self.target, self.target_qd, self.target_tau)
            else:
                ph.set_joint_targets(self.target)
            ph.step(self.steps_per_control * n)
        self.steps += n
        self.step_times.append(time.monotonic())
        for obs in self.observers.values():
            obs.update(ph)
        if self.marks_hz and time.monotonic() >= self._next_marks:
            self._publish_marks()
        q, touching, fn, wrench = self.publish_sensors(ph, with_qd=demo is None, every=publish)
        if self.estopped is None:
            # while the teacher holds the tool the wrist sensor measures the teacher's hand, not a danger
            reason = check_safety(self.limits, q=q, joint_limits=ph.joint_limits, contact_force=fn,
                                  wrist_force=None if demo is not None else wrench[:3])
            reason = self._spikes(reason)
            if reason:
                self.estop(reason, source="sensors")
        if self.demo is not None and self.demo.session.done:
            self._demonstration_done()

    def _publish_marks(self) -> None:
        """What each observer with a ``marks_since(cursor)`` method saw laid since its last call, on
        ``marks/<observer>``: it returns its new cursor and a list of layers ``{"layer", "generation", "runs":
        [(index, start, points), ...]}`` (surface mm) for each layer with new points or cleared since."""
        self._next_marks = time.monotonic() + 1.0 / self.marks_hz
        for name, obs in self.observers.items():
            since = getattr(obs, "marks_since", None)
            if since is None or name in self._marks_failed:
                continue
            try:
                cursor, layers = since(self._marks_cursor.get(name))
                self._marks_cursor[name] = cursor
                msgs = [Marks(observer=name, layer=str(lay["layer"]), generation=int(lay["generation"]),
                              runs=[MarkRun(index=int(i), start=int(a), points=pts) for i, a, pts in lay["runs"]],
                              t_sim=self.physics.time, t_seen=time.time()) for lay in layers]
            except Exception as exc:  # a skill's observer must not stop the arm's loop: said once, then left out
                self._marks_failed.add(name)
                self.bb.error("observer_failed", f"observer {name}: marks_since: {type(exc).__name__}: {exc}; its "
                              "marks are no longer published")
                continue
            for m in msgs:
                self.bb.publish(self.bb.key("marks", observer=name), m)

    def _full_rate(self, stream: str) -> bool:
        """Whether ``stream`` goes out every control step now: someone demands it, a demonstration (or its
        tail), a trajectory's feed-forward in flight, a command (setpoint, control, reference, teaching) within
        ``rest_after_s``."""
        return bool(self.demand[stream] or self.demo is not None or self.physics.time < self.full_until_sim
                    or self._in_flight() or time.monotonic() - self.last_activity < self.rest_after_s)

    def publish_sensors(self, ph: BodyPhysics, *, with_qd: bool,
                        every: bool = False) -> tuple[np.ndarray, bool, float, np.ndarray]:
        """Encoders and force/contact on ``sensor/*``, stamped with the simulation clock: every call for a
        stream at full rate (or with ``every``), else at ``rest_publish_hz`` of the simulation clock (a
        change of contact at once)."""
        q = ph.qpos
        touching, fn = ph.tool_contact()
        wrench = ph.wrench()
        t = ph.time
        # decimated on the simulation clock; in fast pacing on the wall's (its idle arm steps a tenth of real time)
        now = t if self.pacing == "realtime" else time.monotonic()
        touching = bool(touching)
        js, fs = _STREAMS
        if every or now >= self._next_pub[js] or self._full_rate(js):
            self._sent(js, now)
            self.bb.publish(self.stream_keys[js], JointState(
                q=q.tolist(), t_sim=t, qd=ph.qvel.tolist() if with_qd else None))
        if every or now >= self._next_pub[fs] or touching != self._last_contact or self._full_rate(fs):
            self._sent(fs, now)
            self._last_contact = touching
            self.bb.publish(self.stream_keys[fs], ForceState(
                force=wrench[:3].tolist(), torque=wrench[3:].tolist(), contact=touching,
                contact_force=float(fn), t_sim=t))
        return q, touching, float(fn), wrench

    def _sent(self, stream: str, t: float) -> None:
        self.published[stream] += 1
        # the next decimated sample one rest period on (from now, not from the last due time: no burst after
        # a stretch at full rate)
        self._next_pub[stream] = t + 1.0 / self.rest_hz - 0.5 * self.control_dt

    # -- the resting arm ---------------------------------------------------------------------------------
    def _rest_clock(self, stop: threading.Event) -> None:
        # its own thread: while the arm rests, a batch is due every rest period. It only puts a marker into
        # the inbox (at most one waiting); the batch runs on the agent's loop
        period = 1.0 / self.rest_hz
        while not stop.is_set():
            self._rest_on.wait()
            if stop.wait(period):
                return
            if self._rest_on.is_set() and not self._rest_tick_queued:
                self._rest_tick_queued = True
                self.bb.inbox.put(_REST_TICK)

    def _awake_because(self) -> str | None:
        """Why the arm may not rest now (None: it may)."""
        if self.pacing != "realtime":
            return "fast pacing"
        if self.demo is not None:
            return "a demonstration"
        if self._in_flight():
            return "an execution (feed-forward in flight)"
        wanted = sorted(k for k, v in self.demand.items() if v)
        if wanted:
            return f"demanded: {', '.join(wanted)}"
        if self.physics.time < self.full_until_sim:
            return "the tail of a demonstration"
        if time.monotonic() - self.last_activity < self.rest_after_s:
            return "a recent command"
        qd = float(np.abs(self.physics.qvel).max())
        if qd >= self.settle_qd:
            return f"the joints move ({qd:.2g} rad/s)"
        return None

    def _catch_up(self) -> None:
        """Realtime pacing: the control steps this loop missed since its clock's anchor (see ``catch_up_steps``)."""
        now = time.monotonic()
        behind = int((self._sim0 + (now - self._wall0) - self.physics.time) / self.control_dt + 1e-6)
        if behind * self.control_dt > self.catch_up_max_s:
            self.dropped_s += behind * self.control_dt
            self._wall0, self._sim0 = now, self.physics.time  # too far behind: from now on
            return
        for _ in range(min(behind, self.catch_up_steps)):
            if self.resting or self.bb.inbox.qsize():  # something to take first (a percept, a query): the loop
                return  # takes it, and the next tick catches up on
            self.control_step()
            self.caught_up += 1

    def _may_rest(self) -> bool:
        return self._awake_because() is None

    def at_rest(self) -> bool:
        """The heap is trimmed only while the arm rests (:meth:`Agent.at_rest`): never between control steps."""
        return self.resting

    def _rest(self) -> None:
        """The arm comes to rest: no more control-rate ticks; setpoints and controls wake the loop."""
        self.resting = True
        self.rests += 1
        for ke in self._polled_exprs:
            self.bb.set_polled(ke, False)
        self.tick_hz = None
        self._rest_wall0, self._rest_sim0 = time.monotonic(), self.physics.time
        self._rest_on.set()

    def _rest_batch(self, *, publish: bool = False) -> None:
        """Step the resting arm up to the wall clock, in one batch (``publish``: and send its sample)."""
        now = time.monotonic()
        behind = self._rest_sim0 + (now - self._rest_wall0) - self.physics.time
        n = int(behind / self.control_dt + 1e-6)
        cap = int(round(self.control_hz))  # at most a second: a process stopped for longer does not catch up
        if n > cap:
            self._rest_wall0, self._rest_sim0 = now, self.physics.time + cap * self.control_dt
            n = cap
        if n >= 1:
            self.control_step(n, publish=publish)

    def _activity(self) -> None:
        """A setpoint, a control, a teaching or a reference came: the arm runs at the control rate (again)."""
        self.last_activity = time.monotonic()
        self.note_work()
        self._wake()

    def _wake(self) -> None:
        """The control loop runs at the control rate again (from now: the physics catches up first)."""
        if not self.resting:
            return
        self.resting = False
        self._rest_on.clear()
        for ke in self._polled_exprs:
            self.bb.set_polled(ke, True)
        self.tick_hz = self.control_hz  # the loop's next tick was due long ago: it runs at once
        self._rest_batch()  # up to the wall clock first: what comes next happens now
        self._wall0, self._sim0 = time.monotonic(), self.physics.time

    def estop(self, reason: str, *, source: str, t_percept: float | None = None,
              received: float | None = None) -> None:
        # first the stop itself: the teacher's drag ends and the servos hold the angles the arm has now (the
        # measured latency is this moment's); then everything that can wait: the demonstration's refusal,
        # the events. Setpoints are refused until a reset.
        stopped_at, stopped_wall = time.monotonic(), time.time()
        demo = self.demo
        self.physics.position_mode()  # also takes the teacher's wrench off
        self.target = self.physics.qpos
        self.target_qd = self.target_tau = None
        self.physics.set_joint_targets(self.target)
        self.estopped = reason
        self.settle_until_sim = self.physics.time + self.settle_max_s
        data = {"reason": reason, "source": source, "q": self.target.tolist(), "t_sim": self.physics.time,
                "step": self.steps}
        if t_percept is not None:
            data["latency_s"] = stopped_wall - t_percept
        if received is not None:
            # control steps the arm took between the percept's arrival in this process and this stop, and the
            # time it waited in the inbox (the rest of the latency is the transport)
            data["steps_since_percept"] = sum(1 for t in self.step_times if t >= received)
            data["inbox_s"] = stopped_at - received
        if demo is not None:  # the teacher lets go; the demonstration is refused, not stored
            self._demonstration_stopped(f"the arm was stopped: {reason}")
        self.publish_event("estop", data)
        self.log_work(request_of(self.setpoint_request_id) or (demo.id if demo is not None else None),
                      "emergency stop (%s): %s", source, reason)
        self.bb.error("estop", f"emergency stop ({source}): {reason}; send control 'reset' to resume")
        self._activity()

    def _hold_if_abandoned(self) -> None:
        # a setpoint's velocity and torque feed-forward assume the next setpoint comes: when none has for a
        # while (the routine loop died, or stopped sending), the arm holds where it is instead of drifting on
        if not self._in_flight():
            return
        if self.pacing == "fast":  # the physics waits for setpoints: only the wall clock runs meanwhile
            gap, timeout = time.monotonic() - self.last_setpoint_wall, self.fast_setpoint_timeout_s
            if gap > timeout:
                self.hold("no setpoint for %.0f ms" % (1e3 * gap))
            return
        # realtime: on the arm's own clock (an actuator itself descheduled on a busy machine has not drifted
        # meanwhile); along a reference the arm goes on by itself, for stall_hold_s
        gap = self.physics.time - self.setpoint_sim
        timeout = self.stall_hold_s if self.sp_on_ref is not None else self.setpoint_timeout_s
        if gap > timeout:
            self.hold("no setpoint for %.0f ms of simulation time" % (1e3 * gap))

    def _in_flight(self) -> bool:
        """A trajectory is being followed: its setpoints carry feed-forward, which assumes the next one comes."""
        return self.target_qd is not None or self.target_tau is not None

    def _follow_reference(self) -> None:
        ref, sp = self.reference, self.sp_on_ref
        assert ref is not None
        if sp is None or not self._in_flight() or ref["id"] != self.setpoint_request_id:
            return
        q_sp, qd_sp, tau_sp, i_sp, due = sp
        late = self.physics.time - due
        if late > self.follow_after_s and not self.following:
            self.following = True
            self.stalls += 1
        i = max(i_sp + int(round(late * self.control_hz)), self.ref_i)
        self.ref_i = i
        if i >= len(ref["t"]):  # the plan is over: hold its last angles, as the routine loop's last setpoint does
            self.target, self.target_qd, self.target_tau = ref["q"][-1], None, None
            self.reference, self.following, self.sp_on_ref = None, False, None
            return
        if i <= i_sp:
            return  # the setpoint is for now
        lim = self.physics.joint_limits
        self.target = np.clip(q_sp + ref["q"][i] - ref["q"][i_sp], lim[:, 0], lim[:, 1])
        self.target_qd = None if qd_sp is None else qd_sp + ref["qd"][i] - ref["qd"][i_sp]
        self.target_tau = (None if tau_sp is None else
                           np.clip(tau_sp + ref["tau"][i] - ref["tau"][i_sp], -self.tau_limit, self.tau_limit))

    def _on_reference(self, p: Setpoint) -> None:
        """Note where setpoint ``p`` is on the execution's reference (realtime pacing), or that it is not on it."""
        ref = self.reference
        self.sp_on_ref = None
        if ref is None or ref["id"] != p.request_id or p.t_plan is None or (p.qd is None and p.tau is None):
            return  # a hold (no feed-forward) is never moved on
        i_sp = int(round(p.t_plan * self.control_hz)) + 1
        if not 0 <= i_sp < len(ref["t"]):
            return
        # due one control step after its sample; from a sender that does not say when its sample was: on arrival
        due = self.physics.time if p.t_sim is None else p.t_sim + 1.0 / self.control_hz
        self.sp_on_ref = (np.asarray(p.q, float), None if p.qd is None else np.asarray(p.qd, float),
                          None if p.tau is None else np.asarray(p.tau, float), i_sp, due)

    def op_reference(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply:
        """The open-loop trajectory of execution ``id``: arrays ``t`` (n,) on the control grid from the plan's
        start, ``q``, ``qd``, ``tau`` (n, n_joints). Played through late setpoints in realtime pacing."""
        self._activity()
        try:
            t = np.asarray(arrays["t"], float)
            parts = {k: np.asarray(arrays[k], float) for k in ("q", "qd", "tau")}
        except KeyError as exc:
            return Reply(ok=False, error=f"a reference needs arrays t, q, qd, tau: {exc.args[0]} is missing")
        n = len(t)
        nj = self.physics.n_joints
        if t.ndim != 1 or n < 2 or any(a.shape != (n, nj) for a in parts.values()):
            return Reply(ok=False, error=f"a reference is t (n,), q, qd, tau (n, {nj}): got t {t.shape}, "
                         + ", ".join(f"{k} {a.shape}" for k, a in parts.items()))
        if not all(np.isfinite(a).all() for a in (t, *parts.values())) or np.any(np.diff(t) <= 0):
            return Reply(ok=False, error="a reference must be finite, its times increasing")
        self.reference = {"id": str(args["id"]), "t": t, **parts}
        self.following, self.sp_on_ref, self.ref_i = False, None, -1
        self.log_work(request_of(self.reference["id"]), "reference of execution %s taken: %d steps, %.2f s",
                      self.reference["id"], n, float(t[-1] - t[0]))
        return Reply(ok=True, data={"id": self.reference["id"], "steps": n})

    def hold(self, why: str) -> None:
        self.target = self.physics.qpos
        self.target_qd = self.target_tau = None
        self.reference, self.following, self.sp_on_ref = None, False, None
        self.settle_until_sim = self.physics.time + self.settle_max_s
        self.log_work(request_of(self.setpoint_request_id), "holding the arm where it is: %s", why)
        # a trajectory cut short is seen where it stopped (what its tool left stops there)
        self.publish_event("arm_held", {"reason": why, "t_sim": self.physics.time},
                           request_id=self.setpoint_request_id)

    def on_agent_exited(self, name: str, data: dict[str, Any]) -> None:
        if name == "routine" and self._in_flight():
            self.hold("the routine loop exited")

    def tick(self, now: float) -> None:
        self._hold_if_abandoned()
        if self.demo is not None and self.pacing == "fast":
            t_end = time.monotonic() + self.teach_slice_s  # then back to the loop: messages are handled
            while self.demo is not None and time.monotonic() < t_end:
                self.control_step()
            return
        if self.pacing == "fast" and (self._in_flight() or time.monotonic() - self.last_setpoint_wall < 0.1):
            return  # setpoints are driving the steps
        self.control_step()
        if self.pacing == "realtime":
            self._catch_up()
        if self._may_rest():
            self._rest()
            return
        if self.pacing == "fast":
            t_end = time.monotonic() + self.teach_slice_s
            while (self.physics.time < self.settle_until_sim and self.demo is None and not self._in_flight()
                   and time.monotonic() < t_end):
                if float(np.abs(self.physics.qvel).max()) < self.settle_qd:
                    self.settle_until_sim = 0.0  # at rest: idle steps from now on
                    break
                self.control_step()

    # -- messages ---------------------------------------------------------------------------------------
    def on_query(self, qin: QueryIn) -> Reply:
        if self.resting:
            self._rest_batch()  # the answer is about now (an op that moves the arm also wakes it)
        return super().on_query(qin)

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if p is _REST_TICK:
            self._rest_tick_queued = False
            if self.resting:
                self._rest_batch(publish=True)
                if float(np.abs(self.physics.qvel).max()) >= self.settle_qd:
                    self._wake()  # something moves the arm: the control loop takes it again
            return
        if isinstance(p, DemandChange):
            whos = self.demand.get(p.stream)
            if whos is not None:
                if p.present:
                    whos.add(p.who)
                    self._wake()  # a consumer wants every control step from now on
                else:
                    whos.discard(p.who)
            return
        if isinstance(p, Setpoint):
            self._activity()
            self.setpoint_request_id = p.request_id
            if self.pacing == "realtime":
                self._on_reference(p)
            self.setpoint(np.asarray(p.q, float), p.qd, p.tau)  # carried along the reference in the control step
        elif isinstance(p, ForceState) and msg.key == self.bb.key("percept.force"):
            # the encoder's force percepts are samples of this actuator's own sensors, which the control step
            # already judges (with the two-step confirmation, and the teacher's hand left out of it): judging
            # them again here would stop a demonstration on a one-step contact spike the encoder happened to
            # sample. Every other force percept is judged at once.
            if self.estopped is None and msg.env.source != "encoder":
                reason = check_safety(self.limits, contact_force=p.contact_force, wrist_force=np.asarray(p.force))
                if reason:
                    self.estop(reason, source=f"percept from {msg.env.source}", t_percept=msg.env.t,
                               received=msg.received or None)

    def setpoint(self, q: np.ndarray, qd: list[float] | None = None, tau: list[float] | None = None) -> None:
        if self.estopped is not None or self.demo is not None:
            if time.monotonic() - self.clamped_reported > 1.0:
                if self.estopped is not None:
                    self.bb.error("estopped", f"setpoint refused: the arm is stopped ({self.estopped}); "
                                  "send control 'reset'")
                else:
                    self.bb.error("teaching", f"setpoint refused: a demonstration ({self.demo.id}) is under way")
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
        self.setpoint_sim = self.physics.time
        self.following = False
        self.settle_until_sim = self.physics.time + self.settle_max_s
        if self.pacing == "fast":
            self.control_step()

    def on_control(self, ctl: Control) -> None:
        self._activity()
        if ctl.command == "reset":
            was = self.estopped
            self.estopped = None
            self.target = self.physics.qpos
            self.target_qd = self.target_tau = None
            self.publish_event("reset", {"was": was})
        elif ctl.command == "home":
            if self.demo is not None:
                self._demonstration_stopped("the arm was sent home")
            self.physics.reset(keep_clock=True)  # the simulation clock runs on
            self.target = self.physics.qpos
            self.target_qd = self.target_tau = None
        else:
            super().on_control(ctl)

    # -- kinesthetic teaching -------------------------------------------------------------------------
    def _teacher_for(self, item: str, name: str | None) -> Any:
        if name:
            if name not in self.teachers:
                raise ValueError(f"no teacher {name!r} is installed: expected one of {sorted(self.teachers)}")
            return self.teachers[name]
        takers = [t for t in self.teachers.values() if item in t.items]
        if not takers:
            known = {n: sorted(t.items) for n, t in self.teachers.items()}
            raise ValueError(f"no installed teacher teaches {item!r}: the teachers know {known}"
                             if known else f"no teacher is installed, so nothing can be taught ({item!r})")
        if len(takers) > 1:
            raise ValueError(f"{item!r} is taught by several teachers ({[t.name for t in takers]}): name one "
                             "with --teacher")
        return takers[0]

    def op_teachers(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        return {"teachers": [t.describe() for t in self.teachers.values()]}

    def op_teach(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply | Deferred:
        """Start a kinesthetic demonstration of ``item`` (by ``teacher``, else the one that teaches it).

        Answered when it ends: ``{id, samples, sim_s, wall_s}``, or ``ok: false`` when it could not start or
        was stopped (an interrupted demonstration is not stored).
        """
        from ..body.teaching import TeachingSession, UnreachablePathError

        self._activity()
        if self.estopped is not None:
            return Reply(ok=False, error=f"the arm is stopped ({self.estopped}): reset it first")
        if self.demo is not None:
            return Reply(ok=False, error=f"a demonstration ({self.demo.id}) is under way: wait for it")
        teach_id = str(args.get("id") or f"teach-{int(time.time() * 1000)}")
        item = str(args.get("item", ""))
        try:
            teacher = self._teacher_for(item, args.get("teacher"))
            self.scratch.reset()  # the teacher starts from the home pose: plan and check it there
            path = teacher.path(self.scratch, item, dict(args.get("args") or {}))
        except (ValueError, KeyError, TypeError) as exc:
            code = "unreachable" if isinstance(exc, UnreachablePathError) else "bad_teaching"
            self.bb.error(code, str(exc), request_id=teach_id)
            return Reply(ok=False, error=str(exc) if isinstance(exc, ValueError) else f"bad teaching request: {exc}")
        self.physics.reset(keep_clock=True)  # percepts, observations and plans are stamped with it
        session = TeachingSession(self.physics, path, model=self.kin_model, check=False)
        self.target_qd = self.target_tau = None
        self.demo = _Demonstration(id=teach_id, teacher=teacher.name, item=item, session=session,
                                   answer=self.defer(), meta=dict(path.meta), t_sim0=self.physics.time,
                                   wall0=time.monotonic(), person=args.get("person"))
        self._tell_observers(True)
        self.log_work(teach_id, "teaching %r started (teacher %s): %.2f s of demonstration", item, teacher.name,
                      float(path.t[-1] - path.t[0]) if len(path.t) else 0.0)
        self.publish_event("teach_started", {"id": teach_id, "teacher": teacher.name, "skill": teacher.skill,
                                             "item": item, "t_sim": self.physics.time, "person": self.demo.person},
                           request_id=teach_id)
        return self.demo.answer

    def _end_demonstration(self) -> _Demonstration:
        demo = self.demo
        assert demo is not None
        self.demo = None
        self.full_until_sim = self.physics.time + self.demo_tail_s  # the encoder sees both streams pass its end
        self.last_activity = time.monotonic()
        self._tell_observers(False)
        self.physics.position_mode()
        self.target = self.physics.qpos
        self.target_qd = self.target_tau = None
        return demo

    def _tell_observers(self, active: bool) -> None:
        for name, obs in self.observers.items():
            try:
                obs.on_demonstration(active)
            except Exception as exc:  # a skill's observer must not stop the arm's loop
                self.bb.error("observer_failed", f"observer {name}: on_demonstration: {exc}")

    def _demonstration_done(self) -> None:
        demo = self._end_demonstration()
        ep = demo.session.finish()
        teacher = self.teachers[demo.teacher]
        self.log_work(demo.id, "teaching %r ended: %d samples, %.2f s simulated, %.2f s wall", demo.item,
                      len(ep.t), float(ep.sim_time_s), time.monotonic() - demo.wall0)
        self.publish_event("teach_finished", {
            "id": demo.id, "ok": True, "teacher": demo.teacher, "skill": teacher.skill,
            "episode_kind": teacher.episode_kind, "item": demo.item, "meta": demo.meta,
            "t_sim_from": ep.extra.get("t_sim_from"), "t_sim_to": ep.extra.get("t_sim_to"), "t_sim": self.physics.time,
            "duration_s": float(ep.t[-1] - ep.t[0]) if len(ep.t) else 0.0, "person": demo.person}, request_id=demo.id)
        demo.answer.resolve({"id": demo.id, "samples": int(len(ep.t)), "wall_s": time.monotonic() - demo.wall0,
                             "sim_s": ep.sim_time_s})

    def _demonstration_stopped(self, why: str) -> None:
        demo = self._end_demonstration()
        demo.session.abort()
        self.log_work(demo.id, "teaching %r stopped, not stored: %s", demo.item, why)
        self.publish_event("teach_finished", {"id": demo.id, "ok": False, "teacher": demo.teacher,
                                              "item": demo.item, "error": why}, request_id=demo.id)
        self.bb.error("demonstration_interrupted", f"demonstration {demo.id} not recorded: {why}", request_id=demo.id)
        demo.answer.fail(f"the demonstration was interrupted and is not stored: {why}")

    def shutdown(self) -> None:
        self._clock_stop.set()
        self._rest_on.set()  # the rest timer sees the stop
        self._save_clock()
        if self.demo is not None:  # the teacher's query is answered, the demonstration refused
            self._demonstration_stopped("the actuator agent was stopped")

    # -- queries ----------------------------------------------------------------------------------------
    def op_state(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        ph = self.physics
        return {"q": ph.qpos.tolist(), "t_sim": ph.time, "tip": ph.tool_position().tolist(),
                "body": self.body.describe(),
                "estopped": self.estopped, "steps": self.steps, "stalls": self.stalls, "caught_up": self.caught_up,
                "dropped_s": self.dropped_s,
                "resting": self.resting, "rests": self.rests, "rest_publish_hz": self.rest_hz,
                # braking after it was let go (fast pacing: at most settle_max_s of simulation, at once)
                "settling": self.pacing == "fast" and ph.time < self.settle_until_sim,
                "awake_because": None if self.resting else self._awake_because(),
                "published": dict(self.published), "demand": {k: sorted(v) for k, v in self.demand.items()},
                "pacing": self.pacing, "control_hz": self.control_hz, "mode": ph.mode,
                "teaching": None if self.demo is None else {"id": self.demo.id, "teacher": self.demo.teacher,
                                                            "progress": self.demo.session.progress},
                "observers": {n: o.status(ph) for n, o in self.observers.items()},
                "joint_limits": ph.joint_limits.tolist()}

    def op_observe(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply:
        """An observer's operation: ``{"observer": name, "op": "read" | "clear" | <its op_*>, "args": {...}}``."""
        name, op = str(args.get("observer", "")), str(args.get("op", "read"))
        obs = self.observers.get(name)
        if obs is None:
            return Reply(ok=False, error=f"no observer {name!r}: expected one of {sorted(self.observers)}")
        a = dict(args.get("args") or {})
        try:
            if op == "read":
                out = obs.read(a.get("t_from"), a.get("t_to"))
            elif op == "clear":
                out = obs.clear()
            elif op in obs.ops():
                out = getattr(obs, f"op_{op}")(a, self.ctx)
            else:
                return Reply(ok=False, error=f"observer {name!r} has no operation {op!r}: expected one of "
                                             f"{['read', 'clear', *obs.ops()]}")
        except (ValueError, KeyError, TypeError) as exc:
            return Reply(ok=False, error=f"{name}.{op}: {exc}")
        if isinstance(out, tuple):
            data, arrs = out
            return Reply(ok=True, data=data, arrays={k: NdArray.from_numpy(v) for k, v in arrs.items()})
        return Reply(ok=True, data=out)

    def op_render(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Reply:
        """A PNG of the arm from one of the body's cameras, as bytes (``arrays["png"]``): the client writes the file."""
        import tempfile

        from ..body.render import render_png

        camera = args.get("camera") or None
        if camera is not None and camera not in self.body.cameras:
            return Reply(ok=False, error=f"the body {self.body.name!r} has no camera {camera!r}: expected one of "
                                         f"{list(self.body.cameras)}")
        with tempfile.TemporaryDirectory() as d:
            p = Path(d) / "arm.png"
            render_png(self.physics, p, camera=camera)
            png = np.frombuffer(p.read_bytes(), dtype=np.uint8)
        return Reply(ok=True, data={"bytes": int(png.size)}, arrays={"png": NdArray.from_numpy(png)})

    def op_reset(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> dict[str, Any]:
        was = self.estopped
        self.on_control(Control(command="reset"))
        return {"estopped": self.estopped, "was": was}
