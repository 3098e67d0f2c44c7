"""Perceptual agents: the encoder agent samples the arm's joints and force sensor into percepts.

The actuator streams its sensors at the control rate (``sensor/*``); the encoder agent samples them at
``sample_hz`` (default 100 Hz, the article's encoder sampling) into percepts (``percept/*``). It also records
demonstrations: when the actuator's ``teach_finished`` names a demonstration's window of simulation time, the
encoder takes the encoder readings of that window, samples them on the demonstration's own clock into theta_s
(N x 7: six joint angles and time) with the contact and force of each sample, and stores the episode in
episodic long-term memory. That is all learning gets: the tool's path is never in it.

Why by time window, not between the ``teach_started`` and ``teach_finished`` events: zenoh-python runs each
subscriber's callback on its own thread, so messages on different keys can arrive in another order than they
were sent (an event can overtake the sensor samples published before it). Each stream stays in order, so the
encoder keeps the last ``buffer_s`` seconds of both streams and stores a demonstration once both have passed
its end (or after ``settle_s`` of wall time, saying how many samples are missing).

At rest the encoder costs what the decimated streams cost: the actuator sends each at its rest rate while
nobody demands it (``sensor.joint_state``'s on-demand rule, see the actuator), each sample becomes a percept
as before, and the agent ticks only while a demonstration waits for its last samples. A demonstration is
always sent at the full rate, from its first step to a short tail past its end, so its window is cut from
every sample of both streams.

The buffers are numpy rings of floats (:class:`_Ring`), not Python lists: 120 s of both streams at 500 Hz are
5 MB so, where lists of floats held 30 MB after a teaching, and kept them while the robot waits.
"""

from __future__ import annotations

import time
from typing import Any, Iterator

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming
from ..memory.client import LtmCalls, LtmError
from ..messages import Event, ForceState, JointState

__all__ = ["EncoderAgent"]


class _Ring:
    """The last ``capacity`` readings of one stream, each ``width`` floats with its time in column
    ``t_col``, in stream order (which is time order: a clock that goes back clears the ring first)."""

    def __init__(self, capacity: int, width: int, t_col: int):
        self.capacity, self.width, self.t_col = max(1, capacity), width, t_col
        self._a: np.ndarray | None = None  # made at the first reading: its pages fill as readings come
        self._next = 0  # where the next reading goes
        self._n = 0

    def __len__(self) -> int:
        return self._n

    def append(self, row: list[float]) -> None:
        if self._a is None or self._a.shape[1] != len(row):  # the width is the first reading's
            self._a = np.empty((self.capacity, len(row)))
            self._next = self._n = 0
        self._a[self._next] = row
        self._next = (self._next + 1) % self.capacity
        self._n = min(self._n + 1, self.capacity)

    def last_t(self) -> float:
        """The time of the newest reading (-inf when there is none)."""
        if not self._n or self._a is None:
            return -np.inf
        return float(self._a[self._next - 1, self.t_col])

    def window(self, t0: float, t1: float) -> np.ndarray:
        """The readings with ``t0 <= t <= t1``, oldest first (a copy)."""
        if not self._n or self._a is None:
            return np.zeros((0, self.width))
        start = (self._next - self._n) % self.capacity
        ordered = (self._a[start:start + self._n] if start + self._n <= self.capacity else
                   np.concatenate([self._a[start:], self._a[:self._next]]))
        t = ordered[:, self.t_col]
        return ordered[np.searchsorted(t, t0, "left"):np.searchsorted(t, t1, "right")].copy()

    def clear(self) -> None:
        self._next = self._n = 0


class EncoderAgent(Agent):
    role = "perceptual agent: joint encoders and force/contact, sampled into percepts; records demonstrations"
    reads = ("sensor.joint_state", "sensor.force", "event")
    inbox_limit = 8192  # every sample is kept (demonstrations are cut from them): 16 s of each stream
    writes = ("percept.joint_state", "percept.force", "event", "error", "ltm.query")
    events = ("episode_stored",)
    default_rate_hz = 10.0  # only while a demonstration waits: to end the wait of one whose last samples never come

    def setup(self) -> None:
        self.sample_hz = float(self.params.get("sample_hz", 100.0))
        self.settle_s = float(self.params.get("settle_s", 2.0))
        control_hz = float(self.params.get("control_hz", 500.0))
        n_buf = int(float(self.params.get("buffer_s", 120.0)) * control_hz)
        self.next_t: float | None = None
        self.last_force: ForceState | None = None
        self.joints = _Ring(n_buf, 0, t_col=-1)  # [q1..qn, t_sim], in stream order
        self.forces = _Ring(n_buf, 3, t_col=0)  # [t_sim, contact, force]
        self.pending: list[dict[str, Any]] = []  # finished demonstrations waiting for their last samples
        self.ltm = LtmCalls(timeout=20.0)
        self.wait_hz = self.tick_hz or self.default_rate_hz
        self.tick_hz = None  # nothing to wait for yet: no tick

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if isinstance(p, ForceState):
            self.last_force = p
            if self.forces and p.t_sim < self.forces.last_t():
                self._clock_jumped("force", self.forces.last_t(), p.t_sim)
            self.forces.append([float(p.t_sim), float(bool(p.contact)), float(p.contact_force)])
            self._settle()
            return
        if isinstance(p, JointState):
            if self.joints and p.t_sim < self.joints.last_t():
                self._clock_jumped("joint_state", self.joints.last_t(), p.t_sim)
            self.joints.append([*p.q, float(p.t_sim)])
            self._sample(p)
            self._settle()
            return
        if isinstance(p, Event) and p.name == "teach_finished" and p.data.get("ok"):
            d = p.data
            if d.get("t_sim_from") is None or d.get("t_sim_to") is None:
                self.bb.error("demonstration_not_recorded", f"demonstration {d.get('id')}: teach_finished has no "
                              "time window (t_sim_from, t_sim_to); it is not stored", request_id=p.request_id)
                return
            self.pending.append({"done": dict(d), "request_id": p.request_id,
                                 "deadline": time.monotonic() + self.settle_s})
            self.tick_hz = self.wait_hz
            self._settle()

    def tick(self, now: float) -> None:
        self._settle()

    def _clock_jumped(self, stream: str, was: float, now: float) -> None:
        # the arm's clock went back (a forged sample, or an arm whose clock did not survive a restart): what
        # is buffered belongs to another timeline, so it goes, and sampling follows the new clock at once
        self.joints.clear()
        self.forces.clear()
        self.next_t = None
        dropped = list(self.pending)
        self.pending.clear()
        self.tick_hz = None
        self.bb.error("clock_jump", f"the {stream} stream's clock went back from {was:.3f} s to {now:.3f} s: the "
                      f"buffered readings were dropped and sampling restarts on the new clock"
                      + (f"; {len(dropped)} demonstration(s) waiting for readings are not stored" if dropped else ""))
        for rec in dropped:
            self.bb.error("demonstration_incomplete", f"demonstration {rec['done'].get('id')}: the simulation "
                          "clock jumped before its readings were complete; it is not stored",
                          request_id=rec["request_id"])

    def _settle(self) -> None:
        """Store every pending demonstration whose window both streams have passed (or whose wait is over)."""
        if not self.pending:
            self.tick_hz = None
            return
        t_joint = self.joints.last_t()
        t_force = self.forces.last_t()
        now = time.monotonic()
        for rec in list(self.pending):
            # the last sample the window's sampling can use is within half a sample period past its end
            t1 = float(rec["done"]["t_sim_to"]) + 0.5 / self.sample_hz
            if (t_joint >= t1 and t_force >= t1) or now >= rec["deadline"]:
                self.pending.remove(rec)
                self.spawn(self._store(rec))
        if not self.pending:
            self.tick_hz = None

    def _sample(self, js: JointState) -> None:
        t = js.t_sim
        if self.next_t is None or t < self.next_t - 2.0 / self.sample_hz:
            self.next_t = t
        if t + 1e-9 < self.next_t:
            return
        self.next_t += 1.0 / self.sample_hz
        if self.next_t <= t:
            self.next_t = t + 1.0 / self.sample_hz
        self.bb.publish(self.bb.key("percept.joint_state"), js)
        f = self.last_force
        if f is not None:
            self.bb.publish(self.bb.key("percept.force"), f)

    def _store(self, rec: dict[str, Any]) -> Iterator[Any]:
        done = rec["done"]
        t0, t1 = float(done["t_sim_from"]), float(done["t_sim_to"])
        h = 1.0 / self.sample_hz  # a grid point takes the first reading at or after it, within h / 2
        # each reading is the body's joint angles, then its time (theta_s's rows: n_joints + 1 wide)
        raw = self.joints.window(t0 - h, t1 + h)
        if not len(raw):
            raw = np.zeros((0, 2))
        gap = float(np.diff(raw[:, -1]).max()) if len(raw) > 1 else 0.0
        if not len(raw) or raw[0, -1] > t0 + h / 2 or raw[-1, -1] < t1 - h / 2 or gap > h:
            # an interrupted record (this agent restarted during the demonstration, readings refused in a
            # flood) is not the movement the teacher made: it is refused, and the teacher told so
            cover = f"{raw[0, -1]:.3f}-{raw[-1, -1]:.3f} s" if len(raw) else "none"
            self.bb.error("demonstration_incomplete",
                          f"demonstration {done.get('id')}: the encoder readings cover {cover} of its window "
                          f"{t0:.3f}-{t1:.3f} s" + (f" with a gap of {gap:.3f} s" if gap > h else "")
                          + " (older than the buffer, or lost); it is not stored: teach it again",
                          request_id=rec["request_id"])
            return
        # the encoder samples the demonstration at sample_hz on its own clock, from its first moment (not
        # the teacher's unrecorded approach): the same demonstration always gives the same samples
        if len(raw):
            grid = np.arange(t0, t1 + 1e-9, 1.0 / self.sample_hz)
            idx = np.searchsorted(raw[:, -1], grid - 1e-7)
            ok = idx < len(raw)
            idx, grid = idx[ok], grid[ok]
            near = np.abs(raw[idx, -1] - grid) < 0.5 / self.sample_hz
            theta = raw[idx[near]]
        else:
            theta = raw[:0]
        fa = {round(float(t), 6): (bool(c), float(f)) for t, c, f in self.forces.window(t0 - h, t1 + h)}
        cf = [fa.get(round(float(t), 6), (False, 0.0)) for t in theta[:, -1]]
        contact = np.asarray([c for c, _ in cf], dtype=bool)
        force = np.asarray([f for _, f in cf], dtype=float)
        if len(theta):
            theta = theta.copy()
            theta[:, -1] -= theta[0, -1]  # time from the start of the demonstration
        # what the teacher says the demonstration was: kept for evaluation, never given to a skill
        told = {f"teacher_{k}": v for k, v in dict(done.get("meta") or {}).items()}
        meta = {"sample_hz": self.sample_hz, "n_samples": int(len(theta)), "teach_id": done.get("id"),
                "teacher": done.get("teacher"), "item": done.get("item"), **told}
        if done.get("person"):  # who taught it (``isac teach --by``): a spoken or unnamed teaching has none
            meta["person"] = done["person"]
        self.log_work(rec["request_id"], "demonstration %s cut: %d samples at %g Hz over %.3f-%.3f s (sim)",
                      done.get("id"), len(theta), self.sample_hz, t0, t1)
        try:
            eid = yield self.ltm.put("episodic", str(done.get("episode_kind") or "demonstration"), meta=meta,
                                     arrays={"theta": theta, "contact": contact, "force": force},
                                     status="unlabelled", skill=done.get("skill"))
        except LtmError as exc:
            self.bb.error("episode_not_stored", f"demonstration {done.get('id')} could not be stored: {exc}",
                          request_id=rec["request_id"])
            return
        self.log_work(rec["request_id"], "demonstration %s stored as %s", done.get("id"), eid)
        self.publish_event("episode_stored", {"id": eid, "kind": str(done.get("episode_kind") or "demonstration"),
                                              "n_samples": int(len(theta)),
                                              "teach_id": done.get("id")}, request_id=rec["request_id"])
