"""The encoder agent cuts demonstrations from the sensor streams it hears on Zenoh, whatever the order of arrival."""

from __future__ import annotations

import queue
import time
from typing import Any

import numpy as np
import pytest

from isac_arch.memory.client import LtmClient
from isac_arch.messages import Event, ForceState, JointState

pytestmark = pytest.mark.slow


def _streams(bb, t_from: float, t_to: float):
    """500 Hz encoder and force streams; the pen touches the paper from 10.04 s to 10.118 s."""
    for i in range(int(round((t_to - t_from) / 0.002)) + 1):
        t = round(t_from + i * 0.002, 6)
        bb.publish(bb.key("sensor.force"), ForceState(t_sim=t, force=[0.0, 0.0, -2.0], torque=[0.0] * 3,
                                                      contact=10.04 <= t < 10.12, contact_force=2.0))
        bb.publish(bb.key("sensor.joint_state"), JointState(t_sim=t, q=[0.01 * (t - 10.0)] * 6, qd=[0.0] * 6))


def _finished(bb, tid: str, t0: float, t1: float):
    bb.publish(bb.key("event", name="teach_finished"),
               Event(name="teach_finished", data={"id": tid, "ok": True, "t_sim_from": t0, "t_sim_to": t1,
                                                  "teacher": "digits", "skill": "writing",
                                                  "meta": {"sample": "test#1", "label": "1"}}, request_id=tid))


def _listen(g, *keyexprs) -> queue.Queue:
    """One queue of everything on ``keyexprs``, once the subscriptions have reached the router."""
    q: queue.Queue = queue.Queue()
    for k in keyexprs:
        g.bb.subscribe(k, q)
    time.sleep(0.3)
    return q


@pytest.fixture(scope="module")
def g(tmp_path_factory):
    from isac_arch.testing import running_group

    with running_group(tmp_path_factory.mktemp("encoder"), agents=["ltm", "encoder"],
                       overrides={"agents.encoder.params.settle_s": 1.0}) as group:
        yield group


def test_the_window_is_cut_from_the_streams_even_when_the_event_arrives_first(g):
    # zenoh-python delivers each key in order but not the keys among themselves: here teach_finished is
    # heard before any sample of its window, the worst case of that
    q = _listen(g, g.bb.pattern("event"), g.bb.pattern("error"))
    _finished(g.bb, "teach-early", 10.0, 10.15)
    _streams(g.bb, 9.9, 10.3)
    ev = g.wait_for(lambda m: m.env.kind == "event" and m.payload.name == "episode_stored"
                       and m.payload.request_id == "teach-early", 10, inbox=q)
    info, arrays = LtmClient(g.bb).get(ev.payload.data["id"])
    assert info["meta"]["teach_id"] == "teach-early" and info["meta"]["teacher_label"] == "1"
    assert info["meta"]["teacher_sample"] == "test#1" and info["meta"]["teacher"] == "digits"
    theta = arrays["theta"]
    assert theta.shape == (16, 7) and np.allclose(np.diff(theta[:, 6]), 0.01)  # 10.00 .. 10.15 s at 100 Hz
    assert np.allclose(theta[:, 0], 0.01 * np.arange(16) * 0.01)
    assert arrays["contact"].sum() == 8  # 10.04 .. 10.11 s
    assert not [m for m in list(q.queue) if m.env.kind == "error" and m.payload.request_id == "teach-early"]


def test_a_window_whose_samples_never_come_is_refused_not_stored_and_the_agent_goes_on(g):
    q = _listen(g, g.bb.pattern("error"), g.bb.pattern("event"))
    _streams(g.bb, 30.0, 30.1)
    _finished(g.bb, "teach-gap", 30.0, 30.6)  # the streams stop at 30.1 s (the encoder restarted, say)
    err = g.wait_for(lambda m: m.env.kind == "error" and m.payload.request_id == "teach-gap", 10, inbox=q)
    assert err.payload.code == "demonstration_incomplete" and "30.000-30.100 s" in err.payload.message
    assert "not stored" in err.payload.message
    # a complete demonstration after it is stored: the refusal was of that one, and the agent goes on
    _finished(g.bb, "teach-after", 31.0, 31.1)
    _streams(g.bb, 31.0, 31.3)
    g.wait_for(lambda m: m.env.kind == "event" and m.payload.name == "episode_stored"
               and m.payload.request_id == "teach-after", 10, inbox=q)
    assert not [m for m in list(q.queue) if m.env.kind == "event" and m.payload.name == "episode_stored"
                and m.payload.request_id == "teach-gap"]
    assert all(a["alive"] for a in g.ps()["agents"])


def test_a_window_with_a_gap_inside_is_refused(g):
    q = _listen(g, g.bb.pattern("error"))
    _streams(g.bb, 40.0, 40.1)
    _streams(g.bb, 40.3, 40.5)  # 0.2 s of readings lost in the middle
    _finished(g.bb, "teach-hole", 40.0, 40.5)
    err = g.wait_for(lambda m: m.env.kind == "error" and m.payload.request_id == "teach-hole", 10, inbox=q)
    assert err.payload.code == "demonstration_incomplete" and "gap of 0.200 s" in err.payload.message


def test_a_clock_that_goes_back_is_said_and_sampling_follows_the_new_clock(g):
    q = _listen(g, g.bb.pattern("error"), g.bb.key("percept.joint_state"))
    err = None
    # the percepts of the new clock may come before the error (order holds per key only): noted as they pass
    new_clock: list[float] = []

    def jump(m: Any) -> bool:
        if m.env.kind == "joint_state" and m.payload.t_sim < 6.0:
            new_clock.append(m.payload.t_sim)
        return m.env.kind == "error" and m.payload.code == "clock_jump"

    for _ in range(5):  # again if this test's subscriptions had not reached the router yet (a loaded machine)
        _streams(g.bb, 50.0, 50.05)
        _streams(g.bb, 5.0, 5.05)  # a restarted arm whose clock started again
        try:
            err = g.wait_for(jump, 4, inbox=q)
            break
        except TimeoutError:
            continue
    assert err is not None, "the encoder never said that the clock went back"
    assert "went back" in err.payload.message
    if not new_clock:
        g.wait_for(lambda m: m.env.kind == "joint_state" and m.payload.t_sim < 6.0, 10, inbox=q)


def test_the_encoders_ring_keeps_the_last_readings_in_order():
    """The encoder's buffer (a numpy ring, issue 26): after it wraps, the last ``capacity`` readings, oldest
    first, and a window's bounds inclusive."""
    from isac_arch.agents.perception import _Ring

    r = _Ring(5, 0, t_col=-1)
    assert len(r) == 0 and r.last_t() == float("-inf") and r.window(0, 9).shape[0] == 0
    for k in range(8):
        r.append([10.0 * k, 0.25 * k])  # times exact in binary: the bounds are compared exactly
    assert len(r) == 5 and r.last_t() == 1.75
    w = r.window(0.0, 9.0)
    assert w[:, 0].tolist() == [30.0, 40.0, 50.0, 60.0, 70.0]
    assert r.window(1.0, 1.5)[:, 0].tolist() == [40.0, 50.0, 60.0]
    w[0, 0] = -1.0  # a copy: the ring is not changed
    assert r.window(0.75, 0.75)[:, 0].tolist() == [30.0]
    r.clear()
    assert len(r) == 0 and r.window(0, 9).shape[0] == 0
