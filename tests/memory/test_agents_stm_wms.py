"""The STM (Sensory EgoSphere) and WMS agents, in one real group, fed through Zenoh."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from isac_arch.memory import SensoryEgoSphere
from isac_arch.messages import ForceState, JointState, TextCommand
from isac_arch.testing import running_group

pytestmark = pytest.mark.slow

HALF_LIFE = 1.0
FORGET = 0.1  # a command (salience 1) is forgotten log2(10) = 3.3 s after it was heard


@pytest.fixture(scope="module")
def g(tmp_path_factory):
    with running_group(tmp_path_factory.mktemp("stm_wms"), agents=["stm", "wms"], overrides={
        "agents.stm.params.half_life_s": HALF_LIFE,
        "agents.stm.params.forget_below": FORGET,
        "agents.stm.params.proprio_salience": 0.5,  # lives 2.3 s: long enough to be queried
        "agents.wms.params.capacity": 3,
    }) as group:
        yield group


def _registered(g, request_id: str, q):
    return g.wait_for(lambda m: m.payload.request_id == request_id, 5, inbox=q).payload.data


def test_text_command_lands_at_its_direction_decays_and_is_forgotten(g):
    ses = SensoryEgoSphere(frequency=2)  # the agent's default geometry
    left, forward = ses.nearest_node([0, 1, 0]), ses.nearest_node([1, 0, 0])
    reg = g.listen("stm/registered")
    g.inject("percept/text", TextCommand(text="look left", direction=[0.0, 2.0, 0.0], request_id="r-left"))
    g.inject("percept/text", TextCommand(text="write six", request_id="r-none"))
    ev = _registered(g, "r-left", reg)
    assert ev["node"] == left and ev["kind"] == "text_command" and ev["payload"]["text"] == "look left"
    assert ev["direction"] == [0.0, 1.0, 0.0] and ev["salience0"] == 1.0
    ev_none = _registered(g, "r-none", reg)
    assert ev_none["node"] == forward and ev_none["direction"] is None  # no direction: the default node

    nodes = g.request("stm.query", "nodes").data
    assert nodes["n_nodes"] == 162 and nodes["default_node"] == forward
    assert np.allclose(nodes["nodes"][left]["direction"], [0, 1, 0])

    q1 = g.request("stm.query", "query", {"direction": [0, 1, 0], "kind": "text_command"}).data
    assert q1["node"] == left and [r["id"] for r in q1["records"]] == [ev["id"]]
    az = g.request("stm.query", "query", {"azimuth": math.pi / 2, "kind": "text_command"}).data
    assert [r["id"] for r in az["records"]] == [ev["id"]]
    fwd = g.request("stm.query", "query", {"direction": [1, 0, 0], "kind": "text_command"}).data
    assert [r["id"] for r in fwd["records"]] == [ev_none["id"]]  # the left one is not at the forward node
    ring = g.request("stm.query", "query", {"direction": [1, 0, 0], "neighbours": 4, "kind": "text_command"}).data
    assert ev["id"] not in [r["id"] for r in ring["records"]]  # 90 deg away: more than 4 rings of ~17 deg
    window = g.request("stm.query", "query", {"kind": "text_command", "t_from": ev["t"], "t_to": ev["t"]}).data
    assert [r["id"] for r in window["records"]] == [ev["id"]]

    time.sleep(0.6)
    q2 = g.request("stm.query", "query", {"direction": [0, 1, 0], "kind": "text_command"}).data
    s1, s2 = q1["records"][0]["salience"], q2["records"][0]["salience"]
    assert s2 == pytest.approx(s1 * 0.5 ** ((q2["now"] - q1["now"]) / HALF_LIFE), rel=1e-9) and s2 < 0.7 * s1
    g.wait_until(lambda: not g.request("stm.query", "query", {"kind": "text_command"}).data["records"], 8,
                 "both commands forgotten")
    gone_at = time.time() - ev["t"]
    assert gone_at > math.log2(1 / FORGET) * HALF_LIFE - 0.2  # never before its salience fell below the floor
    g.wait_until(lambda: g.request("stm.query", "stats").data["counts"].get("forgotten", 0) >= 2, 3,
                 "the agent's decay tick removed them")
    assert "text_command" not in g.request("stm.query", "stats").data["held_by_kind"]


def test_proprioception_is_decimated_contact_changes_are_not(g):
    before = g.request("stm.query", "stats").data["counts"]
    reg = g.listen("stm/registered")
    t0 = time.time()
    for i in range(100):  # 100 Hz for ~1 s
        g.inject("percept/joint_state", JointState(q=[0.01 * i] * 6, t_sim=0.01 * i))
        time.sleep(0.01)
    elapsed = time.time() - t0
    g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=False, t_sim=1.0))
    g.inject("percept/force", ForceState(force=[0, 0, 2.0], torque=[0, 0, 0], contact=True, contact_force=2.0,
                                         t_sim=1.01))
    ev = g.wait_for(lambda m: m.payload.data["kind"] == "force", 5, inbox=reg).payload.data
    assert ev["payload"]["contact"] is True and ev["salience0"] == 0.6
    st = g.request("stm.query", "stats").data

    def delta(k):
        return st["counts"].get(k, 0) - before.get(k, 0)

    reg_js, dec_js = delta("registered.joint_state"), delta("decimated.joint_state")
    assert reg_js + dec_js == 100  # every message arrived, and only a few were kept
    assert 1 <= reg_js <= math.ceil(elapsed * 2.0) + 1, (reg_js, elapsed)  # proprio_rate_hz = 2
    js = g.request("stm.query", "query", {"kind": "joint_state"}).data["records"]
    assert js and all(r["node"] == st["body_node"] and r["salience0"] == 0.5 for r in js)
    assert st["body_node"] == SensoryEgoSphere(frequency=2).nearest_node([0, 0, -1])
    # nothing from proprioception was announced, only the contact change
    assert all(m.payload.data["kind"] != "joint_state" for m in g.bb.drain(reg))
    bad = g.request("stm.query", "query", {"direction": [0, 0, 0]})
    assert not bad.ok and "direction" in bad.error and "[0, 0, 0]" in bad.error
    bad = g.request("stm.query", "query", {"direction": [0, 1, 0], "azimuth": 1.0})
    assert not bad.ok and "not both" in bad.error
    bad = g.request("stm.query", "query", {"neighbours": -1})
    assert not bad.ok and "'neighbours'" in bad.error and "-1" in bad.error


def test_working_memory_capacity_eviction_and_arrays(g):
    changed = g.listen("wms/changed")
    traj = np.random.default_rng(0).standard_normal((400, 6)).astype(np.float32)
    assert g.request("wms.query", "clear").ok
    for key, prio in (("goal", 3.0), ("model", 2.0), ("plan", 1.0)):
        r = g.request("wms.query", "put", {"key": key, "kind": key, "value": {"p": prio}, "priority": prio},
                      arrays={"q": traj} if key == "plan" else None)
        assert r.ok and r.data == {"key": key, "kept": True, "evicted": []}
    low = g.request("wms.query", "put", {"key": "noise", "kind": "x", "priority": 0.5}).data
    assert low == {"key": "noise", "kept": False, "evicted": ["noise"]}  # lower than everything held
    high = g.request("wms.query", "put", {"key": "estop", "kind": "goal", "value": "stop", "priority": 9}).data
    assert high == {"key": "estop", "kept": True, "evicted": ["plan"]}
    items = g.request("wms.query", "items").data
    assert items["capacity"] == 3 and [c["key"] for c in items["chunks"]] == ["estop", "goal", "model"]
    gone = g.request("wms.query", "get", {"key": "plan"})
    assert not gone.ok and "'plan'" in gone.error and "evicted" in gone.error

    assert g.request("wms.query", "put", {"key": "model", "kind": "behaviour_model", "priority": 2.0},
                     arrays={"W": traj}).data["evicted"] == []  # same key: replaced, not evicted
    got = g.request("wms.query", "get", {"key": "model"})
    w = got.arrays["W"].to_numpy()
    assert got.data["array_names"] == ["W"] and w.dtype == traj.dtype and w.tobytes() == traj.tobytes()
    assert g.request("wms.query", "remove", {"key": "goal"}).data["key"] == "goal"
    bad = g.request("wms.query", "put", {"key": "x", "kind": "x", "priority": "high"})
    assert not bad.ok and "'priority'" in bad.error and "high" in bad.error

    names = []
    deadline = time.time() + 5
    while time.time() < deadline and "removed" not in names:
        names.append(g.wait_for(lambda m: True, 5, inbox=changed).payload.name)
    assert names == ["cleared", "put", "put", "put", "evicted", "put", "evicted", "put", "removed"]
