"""Realtime pacing keeps the wall clock's time (issue 26): a control loop that lost the CPU runs the control
steps it missed, a few a tick, and still takes a stop between them.

Real group, real Zenoh, real MuJoCo. The actuator's process is stopped (SIGSTOP) for a stretch of control
periods while its arm is awake, as a busy machine would deschedule it; its own ``state`` figures say that it
caught up. No timing assertions: the count of catch-up steps, and the stop that follows.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from isac_arch.messages import ForceState
from isac_arch.testing import running_group

pytestmark = pytest.mark.slow


def test_a_descheduled_control_loop_catches_up_and_still_stops(tmp_path):
    with running_group(tmp_path, agents=["actuator"]) as g:
        with g.bb.want("sensor.joint_state"):  # the arm awake: it ticks at the control rate
            g.wait_until(lambda: not g.request("actuator.query", "state").data["resting"], 30, "the arm awake")
            before = g.request("actuator.query", "state").data["caught_up"]
            pid = g.agent("actuator")["pid"]
            os.kill(pid, signal.SIGSTOP)
            try:
                time.sleep(0.05)  # 25 control periods of 2 ms lost (the lag caught up is at most 0.1 s)
            finally:
                os.kill(pid, signal.SIGCONT)
            g.wait_until(lambda: g.request("actuator.query", "state").data["caught_up"] > before, 30,
                         "the missed control steps run")
            estops = g.listen("event/estop")
            g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                                 contact_force=30.0, t_sim=0.0))
            e = g.wait_for(lambda m: m.payload.name == "estop", 30, inbox=estops).payload.data
            assert e.get("steps_since_percept") is not None and e["steps_since_percept"] <= 1, e
