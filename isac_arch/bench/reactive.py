"""Benchmark: from an over-limit contact percept on the blackboard to the arm's stop, in three situations.

A real group with the actuator and routine agents (real MuJoCo, 500 Hz control in real time); a client
publishes a force percept above the limit and waits for the ``estop`` event. The arm is, in turn:

- ``idle``: standing still;
- ``teaching``: being dragged through a demonstration by an installed skill's teacher (the first item of
  the first teacher; skipped, and said so, when none is installed);
- ``moving``: tracking a planned trajectory handed to the routine loop (a joint-space sweep).

The latency is measured by the actuator at the moment it stops the arm (wall time since the percept's
envelope time ``t``, same host clock), and converted to control steps at the control rate; the actuator
also counts the control steps it ran between the percept's arrival in its process and the stop. Each
round resets the arm first.
"""

from __future__ import annotations

import tempfile
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..messages import Control, ForceState

__all__ = ["bench_reactive", "MODES"]

MODES = ("idle", "teaching", "moving")


def _summary(lat_s: list[float], in_steps: list[int], hz: float, inbox_s: list[float]) -> dict[str, Any]:
    lat_ms = np.asarray(lat_s) * 1e3
    inbox_ms = np.asarray(inbox_s) * 1e3
    steps = lat_ms / (1e3 / hz)
    return {"rounds": len(lat_s),
            "latency_ms": {"p50": float(np.percentile(lat_ms, 50)), "p99": float(np.percentile(lat_ms, 99)),
                           "max": float(lat_ms.max())},
            "latency_control_steps": {"p50": float(np.percentile(steps, 50)),
                                      "p99": float(np.percentile(steps, 99)), "max": float(steps.max())},
            "steps_since_percept_max": int(max(in_steps)),
            # of the latency, the time the percept waited in the actuator's inbox (the rest is the transport)
            "inbox_ms": {"p50": float(np.percentile(inbox_ms, 50)), "max": float(inbox_ms.max())}}


def bench_reactive(*, rounds: int = 50, teaching_rounds: int = 15, moving_rounds: int = 15) -> dict[str, Any]:
    from ..testing import running_group

    with tempfile.TemporaryDirectory() as d, running_group(Path(d), agents=["actuator", "routine"]) as g:
        st = g.request("actuator.query", "state").data
        hz = float(st["control_hz"])
        limit = 15.0
        estops = g.listen("event/estop")
        started = g.listen("event/teach_started")
        reset = Control(command="reset")
        ctl = g.key("cmd.control", agent="actuator")

        def over_limit() -> Any:
            g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                                 contact_force=limit * 2, t_sim=0.0))
            return g.wait_for(lambda m: m.payload.name == "estop", 10, inbox=estops).payload.data

        out: dict[str, Any] = {"control_hz": hz, "rounds": rounds}
        # idle
        lat, in_steps, q_drift, inbox = [], [], [], []
        for _ in range(rounds):
            g.inject(ctl, reset)
            time.sleep(0.05)
            e = over_limit()
            lat.append(float(e["latency_s"]))
            in_steps.append(int(e["steps_since_percept"]))
            inbox.append(float(e["inbox_s"]))
            q_stop = np.asarray(e["q"])
            time.sleep(0.05)
            q_drift.append(float(np.abs(np.asarray(g.request("actuator.query", "state").data["q"]) - q_stop).max()))
        idle = _summary(lat, in_steps, hz, inbox)
        out.update(idle)  # the standing arm's figures stay at the top level, as before
        out["held_still_rad_after_50ms"] = float(max(q_drift))
        out["modes"] = {"idle": idle}
        # teaching: the teacher drags the arm when the percept comes
        teachers = g.request("actuator.query", "teachers").data["teachers"]
        if not teachers:
            out["modes"]["teaching"] = {"skipped": "no teacher is installed (no skill ships one)"}
        else:
            item = next(iter(teachers[0]["items"]))
            lat, in_steps, stopped, inbox = [], [], 0, []
            for i in range(teaching_rounds):
                g.inject(ctl, reset)
                time.sleep(0.05)
                tid = f"bench-teach-{i}"
                answers: queue.Queue = queue.Queue()  # the teach query is answered when the demonstration ends
                g.bb.request_async(g.key("actuator.query"), "teach", {"item": item, "teacher": teachers[0]["name"],
                                                                      "id": tid}, timeout=120, inbox=answers)
                g.wait_for(lambda m: m.payload.request_id == tid, 30, inbox=started)
                time.sleep(0.5)  # into the drag
                e = over_limit()
                lat.append(float(e["latency_s"]))
                in_steps.append(int(e["steps_since_percept"]))
                inbox.append(float(e["inbox_s"]))
                ans = answers.get(timeout=60)
                stopped += int(ans.reply is not None and not ans.reply.ok)
            out["modes"]["teaching"] = {**_summary(lat, in_steps, hz, inbox), "teacher": teachers[0]["name"], "item": item,
                                        "demonstrations_refused": stopped}
        # moving: the routine loop tracks a joint-space sweep when the percept comes
        lat, in_steps, inbox = [], [], []
        for i in range(moving_rounds):
            g.inject(ctl, reset)
            time.sleep(0.05)
            q0 = np.asarray(g.request("actuator.query", "state").data["q"])
            t = np.linspace(0.0, 2.0, 201)
            s = 10 * (t / 2) ** 3 - 15 * (t / 2) ** 4 + 6 * (t / 2) ** 5
            q = q0 + np.outer(s, [0.15, 0.0, 0.0, 0.0, 0.0, 0.0])
            r = g.request("routine.query", "execute", {"id": f"bench-move-{i}", "q0": q0.tolist()},
                          arrays={"t": t, "q": q, "tip": np.full((len(t), 3), np.nan)})
            if not r.ok:
                raise RuntimeError(f"the routine loop refused the sweep: {r.error}")
            time.sleep(0.5)  # into the movement
            e = over_limit()
            lat.append(float(e["latency_s"]))
            in_steps.append(int(e["steps_since_percept"]))
            inbox.append(float(e["inbox_s"]))
            time.sleep(0.2)
        out["modes"]["moving"] = _summary(lat, in_steps, hz, inbox)
        return out
