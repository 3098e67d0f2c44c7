"""Perceptual agents: the encoder agent samples the arm's joints and force sensor into percepts.

The actuator streams its sensors at the control rate (``sensor/*``); the encoder agent samples them at
``sample_hz`` (default 100 Hz, the paper's encoder sampling) into percepts (``percept/*``). During a
demonstration (between the actuator's ``teach_started`` and ``teach_finished``) it also records the
episode: theta_s (N x 7: six joint angles and time) with the contact and force of each sample, and stores it
in episodic long-term memory. That is all learning gets: the pen path is never in it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming
from ..memory.client import LtmClient, LtmError
from ..messages import Event, ForceState, JointState

__all__ = ["EncoderAgent"]


class EncoderAgent(Agent):
    role = "perceptual agent: joint encoders and force/contact, sampled into percepts; records demonstrations"
    reads = ("sensor.joint_state", "sensor.force", "event")
    writes = ("percept.joint_state", "percept.force", "event", "error", "ltm.query")

    def setup(self) -> None:
        self.sample_hz = float(self.params.get("sample_hz", 100.0))
        self.next_t: float | None = None
        self.last_force: ForceState | None = None
        self.recording: dict[str, Any] | None = None
        self.ltm = LtmClient(self.bb, timeout=20.0)

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if isinstance(p, ForceState):
            self.last_force = p
            if self.recording is not None:
                self.recording["force_at"][round(p.t_sim, 6)] = (bool(p.contact), float(p.contact_force))
            return
        if isinstance(p, JointState):
            self._sample(p)
            return
        if isinstance(p, Event):
            if p.name == "teach_started":
                self.recording = {"info": dict(p.data), "raw": [], "force_at": {}, "request_id": p.request_id}
                self.next_t = None  # sample on the demonstration's own clock from its first sample
            elif p.name == "teach_finished" and self.recording is not None:
                rec, self.recording = self.recording, None
                if p.data.get("ok"):
                    self._store(rec, p.data)

    def _sample(self, js: JointState) -> None:
        t = js.t_sim
        if self.recording is not None:
            # a demonstration keeps every encoder reading; it is sampled on its own clock when it ends
            self.recording["raw"].append([*js.q, t])
        if self.next_t is None:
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

    def _store(self, rec: dict[str, Any], done: dict[str, Any]) -> None:
        raw = np.asarray(rec["raw"], dtype=float).reshape(-1, 7)
        t0, t1 = done.get("t_sim_from"), done.get("t_sim_to")
        if t0 is None and len(raw):
            t0 = float(raw[0, 6])
        t1 = float(raw[-1, 6]) if t1 is None and len(raw) else t1
        # the encoder samples the demonstration at sample_hz on its own clock, from its first moment (not
        # the teacher's unrecorded approach): the same demonstration always gives the same samples
        if len(raw) and t0 is not None:
            grid = np.arange(float(t0), float(t1) + 1e-9, 1.0 / self.sample_hz)
            idx = np.searchsorted(raw[:, 6], grid - 1e-7)
            ok = idx < len(raw)
            idx, grid = idx[ok], grid[ok]
            near = np.abs(raw[idx, 6] - grid) < 0.5 / self.sample_hz
            theta = raw[idx[near]]
        else:
            theta = raw[:0]
        fa = rec["force_at"]
        cf = [fa.get(round(float(t), 6), (False, 0.0)) for t in theta[:, 6]]
        contact = np.asarray([c for c, _ in cf], dtype=bool)
        force = np.asarray([f for _, f in cf], dtype=float)
        if len(theta):
            theta = theta.copy()
            theta[:, 6] -= theta[0, 6]  # time from the start of the demonstration
        info = rec["info"]
        meta = {"sample_hz": self.sample_hz, "n_samples": int(len(theta)), "teach_id": info.get("id"),
                "digit": info.get("digit"), "writer": info.get("writer"), "size_mm": done.get("size_mm"),
                # what the teacher says was written: kept for evaluation, never given to a skill
                "teacher_label": info.get("label")}
        try:
            eid = self.ltm.put("episodic", "demonstration", meta=meta,
                               arrays={"theta": theta, "contact": contact, "force": force}, status="unlabelled")
        except LtmError as exc:
            self.bb.error("episode_not_stored", f"demonstration {info.get('id')} could not be stored: {exc}",
                          request_id=rec["request_id"])
            return
        self.publish_event("episode_stored", {"id": eid, "kind": "demonstration", "n_samples": int(len(theta)),
                                              "teach_id": info.get("id")}, request_id=rec["request_id"])
