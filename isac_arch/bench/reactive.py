"""Benchmark: from an over-limit contact percept on the blackboard to the arm's stop.

A real group with the actuator agent (real MuJoCo, 500 Hz control in real time); a client publishes a
force percept above the limit and waits for the ``estop`` event. The latency is measured by the actuator
at the moment it stops the arm (wall time since the percept's envelope time ``t``, same host clock), and
converted to control steps at the control rate; the actuator also counts the control steps it ran between
the percept's arrival in its process and the stop. Each round resets the arm first.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..messages import Control, ForceState

__all__ = ["bench_reactive"]


def bench_reactive(*, rounds: int = 50) -> dict[str, Any]:
    from ..testing import running_group

    with tempfile.TemporaryDirectory() as d, running_group(Path(d), agents=["actuator"]) as g:
        st = g.request("actuator.query", "state").data
        hz = float(st["control_hz"])
        limit = 15.0
        lat, q_drift, in_steps = [], [], []
        estops = g.listen("event/estop")
        for i in range(rounds):
            g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
            time.sleep(0.05)
            g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                                 contact_force=limit * 2, t_sim=0.0))
            m = g.bb.wait_for(lambda m: m.payload.name == "estop", 10, inbox=estops)
            lat.append(float(m.payload.data["latency_s"]))
            in_steps.append(int(m.payload.data["steps_since_percept"]))
            q_stop = np.asarray(m.payload.data["q"])
            time.sleep(0.05)
            q_now = np.asarray(g.request("actuator.query", "state").data["q"])
            q_drift.append(float(np.abs(q_now - q_stop).max()))
        lat_ms = np.asarray(lat) * 1e3
        steps = lat_ms / (1e3 / hz)
        return {
            "rounds": rounds, "control_hz": hz,
            "latency_ms": {"p50": float(np.percentile(lat_ms, 50)), "p99": float(np.percentile(lat_ms, 99)),
                           "max": float(lat_ms.max())},
            "latency_control_steps": {"p50": float(np.percentile(steps, 50)),
                                      "p99": float(np.percentile(steps, 99)), "max": float(steps.max())},
            "held_still_rad_after_50ms": float(max(q_drift)),
            # counted by the actuator: control steps it ran between the percept's arrival and the stop
            "steps_since_percept_max": int(max(in_steps)),
        }
