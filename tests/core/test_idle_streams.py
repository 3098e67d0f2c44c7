"""Idle costs nothing (issue 26): the sensor streams at full rate only on demand, the resting arm, the paused
routine loop, the handover of a subscription between polled and callback delivery.

Real group (realtime pacing), real Zenoh router with the group credential, real MuJoCo. Rates are checked by
counting samples on the simulation clock (the steps of ``t_sim`` between samples) and by the actuator's own
``state`` figures, never by timing.
"""

from __future__ import annotations

import json
import queue
import time

import numpy as np
import pytest

from isac_arch.blackboard import Blackboard, Incoming
from isac_arch.messages import Event, ForceState, Setpoint
from isac_arch.testing import patience, running_group

pytestmark = pytest.mark.slow

JS, FS = "sensor.joint_state", "sensor.force"
DT = 0.002  # the control step of the default config (500 Hz)


@pytest.fixture(scope="module")
def g(tmp_path_factory):
    with running_group(tmp_path_factory.mktemp("idle"), agents=["ltm", "actuator", "routine", "encoder"]) as group:
        yield group


def _state(g) -> dict:
    return g.request("actuator.query", "state").data


def _resting(g) -> dict:
    """The actuator's state once its arm rests (nobody demands a stream, nothing in flight)."""
    last: list[dict] = []

    def rests() -> bool:
        last[:] = [_state(g)]
        return last[0]["resting"]

    try:
        g.wait_until(rests, 30, "the arm coming to rest")
    except TimeoutError as exc:
        st = last[0] if last else {}
        raise AssertionError(f"{exc}; its state: " + str({k: st.get(k) for k in (
            "awake_because", "estopped", "mode", "teaching", "demand", "rests", "steps", "t_sim")})) from None
    return _state(g)


def _samples(q: "queue.Queue", n: int) -> list:
    out = []
    deadline = time.monotonic() + 30 * patience()
    while len(out) < n:
        try:
            out.append(q.get(timeout=max(0.01, deadline - time.monotonic())).payload)
        except queue.Empty:
            raise AssertionError(f"only {len(out)} of {n} samples came") from None
    return out


def _drain(q: "queue.Queue") -> None:
    while True:
        try:
            q.get_nowait()
        except queue.Empty:
            return


def _steps(samples: list) -> np.ndarray:
    return np.diff([s.t_sim for s in samples])


def test_at_rest_the_streams_come_at_the_rest_rate_and_at_full_rate_while_demanded(g):
    st = _resting(g)
    rest_hz = st["rest_publish_hz"]
    js, fs = g.listen("sensor/joint_state"), g.listen("sensor/force")
    _drain(js)
    _drain(fs)
    rest = _samples(js, 6)
    # about one sample per rest period of the simulation clock (the batches' wake-ups jitter on a loaded
    # machine: on average), and the physics stepped in between
    assert _steps(rest).mean() >= 0.8 / rest_hz, _steps(rest)
    st1 = _state(g)
    assert st1["resting"] and st1["steps"] > st["steps"] and not any(st1["demand"].values()), st1

    w = g.bb.want(JS)  # a consumer of the joint states: every control step from now on
    try:
        g.wait_until(lambda: _state(g)["demand"][JS], 10, "the actuator hearing the demand")
        st2 = _state(g)
        assert not st2["resting"], st2
        _drain(js)
        _drain(fs)
        full = _samples(js, 300)[5:]  # a sample sent before the state was answered may still come first
        assert np.allclose(_steps(full), DT, atol=1e-6), _steps(full).max()
        # the other stream nobody demands stays decimated (one per rest period of the simulation clock)
        forces = _samples(fs, 4)
        assert _steps(forces).mean() >= 0.8 / rest_hz, _steps(forces)
    finally:
        w.release()
    st3 = _resting(g)
    assert not any(st3["demand"].values()) and st3["rests"] > st2["rests"], st3


def test_the_cli_demands_what_it_watches_through_the_routers_access_control(g):
    _resting(g)
    # `isac watch` logs in as the CLI user: its demand token passes the router's access control
    r = g.cli("watch", "sensor/joint_state", "--count", "200", "--json")
    t = [json.loads(line)["payload"]["t_sim"] for line in r.stdout.splitlines()]
    assert len(t) == 200
    steps = np.diff(t)[20:]  # the first samples may come before the actuator heard the demand
    assert np.allclose(steps, DT, atol=1e-6), steps.max()
    # and the arm rests again once the watcher is gone
    st = _resting(g)
    assert not any(st["demand"].values()), st


def test_the_recorder_demands_the_streams_and_loses_nothing(g, tmp_path):
    _resting(g)
    out = json.loads(g.cli("record", str(tmp_path / "rest.mcap"), "sensor/**", "--duration", "2", "--json").stdout)
    key = f"isac/{g.cfg.robot}/sensor/joint_state"
    # 2 s at the rest rate would be about 20 samples; the recorder's demand makes it every control step
    assert out["keys"][key] > 200 and out["lost"] == 0, out


def test_a_setpoint_wakes_the_resting_arm_at_once_and_it_rests_again(g):
    st = _resting(g)
    q0 = np.asarray(st["q"])
    target = q0.copy()
    target[3] += 0.05
    g.inject("cmd/actuator", Setpoint(q=target.tolist()))
    g.wait_until(lambda: abs(_state(g)["q"][3] - target[3]) < 2e-3, 20, "the arm reaching the setpoint")
    st1 = _resting(g)  # settled there, it rests again
    assert st1["rests"] > st["rests"] and abs(st1["q"][3] - target[3]) < 2e-3, st1
    # the simulation ran every control step, at rest too: its clock is the steps it took
    assert abs((st1["steps"] - st["steps"]) * DT - (st1["t_sim"] - st["t_sim"])) < 1e-6
    g.inject("cmd/actuator", Setpoint(q=q0.tolist()))  # back where it was, for the next test
    g.wait_until(lambda: abs(_state(g)["q"][3] - q0[3]) < 2e-3, 20, "the arm back")


def test_an_over_limit_percept_stops_the_resting_arm_within_the_step(g):
    _resting(g)
    estops = g.listen("event/estop")
    g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True, contact_force=30.0,
                                         t_sim=0.0))
    e = g.wait_for(lambda m: m.payload.name == "estop", 10, inbox=estops).payload.data
    assert e["steps_since_percept"] == 0, e  # taken on arrival, not at the next batch
    g.request("actuator.query", "reset")
    assert _state(g)["estopped"] is None


def test_the_routine_loop_takes_no_joint_states_while_idle(g):
    _resting(g)
    st = g.request("routine.query", "state").data
    assert st["listening"] is False and st["wants"] == [], st
    done = g.listen("event/execution_done")
    q0 = np.asarray(_state(g)["q"])
    t = np.linspace(0.0, 1.0, 101)
    s = 10 * t ** 3 - 15 * t ** 4 + 6 * t ** 5
    q = q0 + np.outer(s, [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    r = g.request("routine.query", "execute", {"id": "idle-sweep", "q0": q0.tolist()},
                  arrays={"t": t, "q": q, "tip": np.full((len(t), 3), np.nan)})
    assert r.ok, r.error
    st = g.request("routine.query", "state").data
    assert st["listening"] is True and st["wants"] == [JS], st  # while it executes: every sample
    assert "routine" in _state(g)["demand"][JS]
    m = g.wait_for(lambda m: m.payload.request_id == "idle-sweep", 60, inbox=done)
    assert m.payload.data["ok"], m.payload.data
    # the plan's clock ran with the arm's from its first sample: no step of it was skipped
    assert m.payload.data["t_sim_to"] - m.payload.data["t_sim_from"] == pytest.approx(
        m.payload.data["duration_s"], abs=1e-9)
    st = g.request("routine.query", "state").data
    assert st["listening"] is False and st["wants"] == [], st
    g.wait_until(lambda: not _state(g)["demand"][JS], 10, "the routine loop's demand withdrawn")
    _resting(g)


def test_a_demonstration_taught_at_rest_is_stored_complete(g):
    teachers = g.request("actuator.query", "teachers").data["teachers"]
    if not teachers:
        pytest.skip("no skill with a teacher is installed")
    teacher = teachers[0]
    item = (teacher.get("example") or [sorted(teacher["items"])[0]])[0]
    _resting(g)
    stored = g.listen("event/episode_stored")
    finished = g.listen("event/teach_finished")
    errors = g.listen("error/encoder")
    r = g.request("actuator.query", "teach", {"item": item, "teacher": teacher["name"], "id": "taught-at-rest"},
                  timeout=120)
    assert r.ok, r.error
    ev = g.wait_for(lambda m: m.payload.request_id == "taught-at-rest", 60, inbox=stored).payload.data
    done = g.wait_for(lambda m: m.payload.request_id == "taught-at-rest", 10, inbox=finished).payload.data
    # every sample of the demonstration's window at the encoder's rate: its span on the simulation clock at
    # sample_hz (100 Hz), both ends included (a sample lost, or one at the rest rate, would leave fewer)
    window = float(done["t_sim_to"]) - float(done["t_sim_from"])
    assert ev["n_samples"] == int(window * 100 + 1e-6) + 1, (ev, done)
    assert errors.empty(), [m.payload for m in list(errors.queue)]


def test_pause_resume_and_the_handover_between_polled_and_callback_lose_nothing(g):
    key = g.key("event", name="handover_probe")
    bb = Blackboard.connect(_group_cfg(g), source="probe", role="client")
    try:
        bb.subscribe(key)
        time.sleep(0.3)  # the subscription reaches the router
        seen: list[int] = []

        def take() -> None:
            for item in bb.drain():
                if isinstance(item, Incoming):
                    seen.append(int(item.payload.data["i"]))

        # paused: the router forwards nothing; resumed: everything again
        bb.pause(key)
        assert bb.paused(key)
        for i in range(20):
            g.bb.publish(key, Event(name="handover_probe", data={"i": -1}))
        time.sleep(0.3)
        take()
        assert seen == []
        bb.resume(key)
        time.sleep(0.3)
        # a steady stream while the delivery switches back and forth: every message once, none twice. In blocks
        # of 150 (the switch in the middle of each), each block taken before the next is sent: a bounded ring or
        # inbox drops what overflows it by design, and a busy machine can deliver a whole unbounded burst at once
        n, block = 3000, 150

        def taken(upto: int) -> bool:
            if bb.polls:
                bb.poll(1000)
            take()
            return len(seen) >= upto

        for start in range(0, n, block):
            for i in range(start, start + block):
                g.bb.publish(key, Event(name="handover_probe", data={"i": i}))
                if i == start + block // 2:
                    bb.set_polled(key, not bb.polls)
                taken(0)
            g.wait_until(lambda: taken(start + block), 30, f"messages {start}..{start + block - 1}")
        bb.set_polled(key, False)  # the ring's last samples go to the inbox
        g.wait_until(lambda: (take(), len(seen) >= n)[1], 30, "every message of the stream")
        take()
        assert sorted(seen) == list(range(n)), (len(seen), len(set(seen)))
    finally:
        bb.close()


def _group_cfg(g):
    from isac_arch.credential import GROUP_USER, as_user

    return as_user(g.cfg, GROUP_USER)


def test_want_refuses_a_stream_that_is_not_on_demand(g):
    with pytest.raises(ValueError, match="not an on-demand stream"):
        g.bb.want("percept.text")
