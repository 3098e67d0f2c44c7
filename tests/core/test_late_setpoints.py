"""Realtime pacing with late setpoints: the arm goes on along the plan's open-loop trajectory."""

from __future__ import annotations

import os
import signal
import time

import numpy as np


def test_stalled_loop_leaves_the_arm_on_its_plan_aged_setpoints_go_by_age_bad_references_refused(group_factory):
    from isac_arch.body import load_body
    from isac_arch.body.kinematics import build_model, tool_position

    over = {"agents.actuator.params.pacing": "realtime", "agents.actuator.params.stall_hold_s": 60.0}
    with group_factory(agents=["actuator", "routine"], overrides=over) as g:
        bad = {"t": np.arange(3.0), "q": np.zeros((2, 6)), "qd": np.zeros((3, 6)), "tau": np.zeros((3, 6))}
        r = g.request("actuator.query", "reference", {"id": "x"}, arrays=bad)
        assert not r.ok and "a reference is t (n,), q, qd, tau (n, 6)" in r.error, r.error
        r = g.request("actuator.query", "reference", {"id": "x"}, arrays={"t": np.arange(3.0)})
        assert not r.ok and "q is missing" in r.error, r.error

        # a slow sweep of the tip, 1.5 s, planned from where the arm is
        q0 = np.asarray(g.request("actuator.query", "state").data["q"])
        t = np.linspace(0.0, 1.5, 151)
        q = q0 + np.outer(0.5 - 0.5 * np.cos(np.pi * t / 1.5), [0.25, -0.15, 0.1, 0.0, 0.0, 0.0])
        model = build_model(load_body("isac"))
        data = model.createData()
        tip = np.array([tool_position(model, data, qk) for qk in q])
        done = g.listen("event/execution_done")
        r = g.request("routine.query", "execute", {"id": "sweep", "q0": q0.tolist()},
                      arrays={"t": t, "tip": tip, "q": q})
        assert r.ok, r.error
        stalls0 = g.request("actuator.query", "state").data["stalls"]
        routine = g.agent("routine")["pid"]
        os.kill(routine, signal.SIGSTOP)  # the routine loop descheduled: no setpoint comes meanwhile
        try:
            time.sleep(0.4)
        finally:
            os.kill(routine, signal.SIGCONT)
        m = g.wait_for(lambda m: m.payload.request_id == "sweep", 60, inbox=done)
        st = g.request("actuator.query", "state").data
        assert m.payload.data["ok"], m.payload.data
        assert st["stalls"] > stalls0, st  # the arm went on along the reference while the loop was stopped
        # and it ended where the plan ends, not where the loop stopped
        assert np.abs(np.asarray(st["q"]) - q[-1]).max() < 0.01, (st["q"], q[-1].tolist())

        # a setpoint computed from a sample 3 s old is carried along the reference by its age: the arm ends a
        # 6 s joint sweep 3 s of its own clock sooner than it would from a setpoint sent fresh (measured: 5.6 s
        # fresh, 2.6 s aged; the bound leaves the setpoint 2.7 s of the arm's clock to arrive)
        from isac_arch.messages import Setpoint

        q1 = np.asarray(g.request("actuator.query", "state").data["q"])
        tg = np.arange(3001) * 0.002
        s = 0.5 - 0.5 * np.cos(np.pi * tg / 6.0)
        sd = 0.5 * np.pi / 6.0 * np.sin(np.pi * tg / 6.0)
        step = np.array([-0.2, 0.1, -0.1, 0.0, 0.0, 0.0])
        ref = {"t": tg, "q": q1 + np.outer(s, step), "qd": np.outer(sd, step), "tau": np.zeros((len(tg), 6))}
        assert g.request("actuator.query", "reference", {"id": "aged"}, arrays=ref).ok
        joints = g.listen("sensor/joint_state")
        t_now = g.request("actuator.query", "state").data["t_sim"]
        g.inject("cmd/actuator", Setpoint(q=ref["q"][1].tolist(), qd=ref["qd"][1].tolist(), tau=[0.0] * 6,
                                          t_plan=0.0, t_sim=t_now - 3.0, request_id="aged"))
        m = g.wait_for(lambda m: np.abs(np.asarray(m.payload.q) - ref["q"][-1]).max() < 2e-3, 60, inbox=joints)
        assert m.payload.t_sim - t_now < 5.4, (m.payload.t_sim, t_now)
