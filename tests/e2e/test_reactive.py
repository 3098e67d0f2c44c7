"""The reactive loop, driven through Zenoh percepts: an over-limit contact stops the arm, which holds still."""

from __future__ import annotations

import time

import numpy as np
import pytest

from isac_arch.messages import Control, ForceState, Setpoint

pytestmark = pytest.mark.slow


def test_over_limit_contact_percept_stops_the_arm_until_reset(group_factory):
    with group_factory(agents=["actuator"]) as g:
        st = g.request("actuator.query", "state").data
        estop = g.listen("event/estop")
        errors = g.listen("error/actuator")
        g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                             contact_force=3.0, t_sim=0.0))  # under the limit: nothing
        time.sleep(0.3)
        assert g.request("actuator.query", "state").data["estopped"] is None
        g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                             contact_force=40.0, t_sim=0.0))
        m = g.wait_for(lambda m: m.payload.name == "estop", 5, inbox=estop)
        assert "contact force 40.00 N above the limit 15.00 N" in m.payload.data["reason"]
        # handled within one control step of its arrival in the actuator's process: the actuator counts the
        # control steps it ran from the arrival to the stop (its inbox is drained before every step; the
        # latency in time, transport included, is `isac bench reactive`'s figure)
        assert m.payload.data["steps_since_percept"] in (0, 1), m.payload.data
        assert m.payload.data["step"] > 0  # the control loop was running when the percept came
        q_stop = np.asarray(m.payload.data["q"])
        # setpoints are refused while stopped, and the arm holds the angles it had
        g.inject("cmd/actuator", Setpoint(q=(q_stop + 0.2).tolist()))
        err = g.wait_for(lambda m: m.payload.code == "estopped", 5, inbox=errors)
        assert "reset" in err.payload.message
        time.sleep(0.3)
        q_now = np.asarray(g.request("actuator.query", "state").data["q"])
        assert np.abs(q_now - q_stop).max() < 1e-6
        # reset: setpoints move the arm again
        g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
        g.wait_until(lambda: g.request("actuator.query", "state").data["estopped"] is None, 5, "reset")
        target = q_stop.copy()
        target[3] += 0.05
        for _ in range(50):
            g.inject("cmd/actuator", Setpoint(q=target.tolist()))
            time.sleep(0.01)
        g.wait_until(lambda: abs(g.request("actuator.query", "state").data["q"][3] - target[3]) < 5e-3, 5,
                     "the elbow reaching its setpoint")
        del st


def test_joint_near_its_limit_stops_the_arm_and_out_of_range_setpoints_are_clamped(group_factory):
    with group_factory(agents=["actuator"]) as g:
        st = g.request("actuator.query", "state").data
        lim = np.asarray(st["joint_limits"])
        estop = g.listen("event/estop")
        errors = g.listen("error/actuator")
        q = np.asarray(st["q"])
        # walk the elbow slowly (no shock on the wrist sensor) to beyond its upper limit
        for target in np.linspace(q[3], lim[3, 1] + 0.3, 150):
            q[3] = target
            g.inject("cmd/actuator", Setpoint(q=q.tolist()))
            time.sleep(0.01)
        clamp = g.wait_for(lambda m: m.payload.code == "setpoint_clamped", 5, inbox=errors)
        assert "joints [3]" in clamp.payload.message
        m = g.wait_for(lambda m: m.payload.name == "estop", 10, inbox=estop)
        assert "joint 3" in m.payload.data["reason"] and "of its limits" in m.payload.data["reason"]
        q_after = np.asarray(g.request("actuator.query", "state").data["q"])
        assert q_after[3] <= lim[3, 1]


def test_nan_setpoint_is_refused_with_an_error_and_the_actuator_lives_on(group_factory):
    with group_factory(agents=["actuator"]) as g:
        errors = g.listen("error/**")
        pid = g.agent("actuator")["pid"]
        raw = (b'{"kind":"setpoint","v":1,"source":"x","robot":"' + g.cfg.robot.encode() +
               b'","t":1.0,"seq":0,"payload":{"q":[NaN,0,0,0,0,0]}}')
        g.inject_raw("cmd/actuator", raw)
        m = g.wait_for(lambda m: m.payload.code == "bad_message", 5, inbox=errors)
        assert "finite" in m.payload.message
        assert g.agent("actuator")["pid"] == pid and g.agent("actuator")["alive"]


def test_a_teaching_path_out_of_reach_is_refused_before_anything_moves(group_factory):
    with group_factory(agents=["actuator", "encoder", "ltm"], overrides={"agents.actuator.params.pacing": "fast"}) as g:
        started = g.listen("event/teach_started")
        q_before = np.asarray(g.request("actuator.query", "state").data["q"])
        r = g.cli("teach", "3", "--at", "400,600", check=False)
        assert r.returncode == 1 and "reach" in (r.stdout + r.stderr).lower(), r.stdout + r.stderr
        time.sleep(0.3)
        assert started.empty()
        q_after = np.asarray(g.request("actuator.query", "state").data["q"])
        assert np.abs(q_after - q_before).max() < 1e-3
        assert g.request("ltm.query", "count", {"memory": "episodic"}).data["count"] == 0


def test_teaching_is_a_mode_of_the_control_loop_queries_are_answered_and_a_hard_contact_stops_it(group_factory):
    # a demonstration in real time (a few seconds): the actuator answers meanwhile, and an over-limit contact
    # percept stops the arm within one control step of its arrival; the interrupted demonstration is not stored
    import threading

    with group_factory(agents=["actuator", "encoder", "ltm"]) as g:
        started, estop, finished = g.listen("event/teach_started"), g.listen("event/estop"), g.listen("event/teach_finished")
        answer: dict = {}
        t = threading.Thread(target=lambda: answer.update(r=g.request(
            "actuator.query", "teach", {"item": "3", "id": "t-stop"}, timeout=120)), daemon=True)
        t.start()
        g.wait_for(lambda m: m.payload.request_id == "t-stop", 30, inbox=started)
        # while the teacher drags the arm: the state is answered, with the demonstration's progress
        st1 = g.request("actuator.query", "state").data
        time.sleep(0.3)
        st2 = g.request("actuator.query", "state").data
        assert st1["teaching"]["id"] == "t-stop" and st2["teaching"]["id"] == "t-stop"
        assert st2["t_sim"] > st1["t_sim"] and st2["teaching"]["progress"] >= st1["teaching"]["progress"]
        assert st2["steps"] > st1["steps"]  # the control loop runs the demonstration
        g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True,
                                             contact_force=40.0, t_sim=st2["t_sim"]))
        m = g.wait_for(lambda m: m.payload.name == "estop", 10, inbox=estop)
        assert m.payload.data["steps_since_percept"] in (0, 1), m.payload.data
        fin = g.wait_for(lambda m: m.payload.request_id == "t-stop", 10, inbox=finished)
        assert fin.payload.data["ok"] is False and "stopped" in fin.payload.data["error"]
        t.join(30)
        assert answer["r"].ok is False and "not stored" in answer["r"].error
        st = g.request("actuator.query", "state").data
        assert st["teaching"] is None and st["mode"] == "position" and st["estopped"]
        # a reset is answered at once, and nothing was stored of the interrupted demonstration
        g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
        g.wait_until(lambda: g.request("actuator.query", "state").data["estopped"] is None, 5, "reset")
        time.sleep(1.0)
        assert g.request("ltm.query", "count", {"memory": "episodic"}).data["count"] == 0


def test_stop_is_handled_while_a_demonstration_runs_and_the_teacher_gets_an_answer(group_factory):
    # the agent's `stop` control is heard in the middle of a demonstration (it used to wait for the whole
    # demonstration): the actuator leaves its loop, refuses the demonstration and answers the teach query
    import threading

    with group_factory(agents=["actuator"]) as g:
        started, finished = g.listen("event/teach_started"), g.listen("event/teach_finished")
        answer: dict = {}
        t = threading.Thread(target=lambda: answer.update(r=g.request(
            "actuator.query", "teach", {"item": "3", "id": "t-ctl"}, timeout=120)), daemon=True)
        t.start()
        g.wait_for(lambda m: m.payload.request_id == "t-ctl", 30, inbox=started)
        g.inject(g.key("cmd.control", agent="actuator"), Control(command="stop"))
        fin = g.wait_for(lambda m: m.payload.request_id == "t-ctl", 10, inbox=finished)
        assert fin.payload.data["ok"] is False and "stopped" in fin.payload.data["error"]
        t.join(30)
        assert answer["r"].ok is False and "not stored" in answer["r"].error
        # a clean stop: the process ends, and the supervisor does not restart it (policy on-failure)
        g.wait_until(lambda: not g.agent("actuator")["alive"], 10, "the actuator's process ended")
        time.sleep(1.0)
        assert not g.agent("actuator")["alive"] and g.agent("actuator")["restarts"] == 0


def test_a_command_to_a_stopped_arm_is_refused_at_once_and_reset_says_what_it_cleared(tmp_path):
    pytest.importorskip("isac_skill_writing")  # a command needs a skill; the core's own tests run without one
    from isac_arch.cli.arm import teach
    from isac_arch.testing import running_group

    with running_group(tmp_path, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        assert teach(g.bb, "1", teacher="digits").get("model")
        est = g.listen("event/estop")
        g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True, contact_force=40.0,
                                             t_sim=0.0))
        g.wait_for(lambda m: True, 10, inbox=est)
        r = g.cli("say", "write one", check=False)
        assert r.returncode == 1 and "the arm is stopped" in r.stdout and "Nothing moved" in r.stdout, r.stdout
        out = g.cli("reset").stdout
        assert "emergency stop cleared" in out and "40.00 N" in out
        assert "nothing to clear" in g.cli("reset").stdout
