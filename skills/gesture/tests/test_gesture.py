"""The gesture skill: its DMP and recogniser on real teaching through the simulated arm, and the whole path
through a running group (taught, learned, stored, recalled by a command, executed by the routine loop)."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from isac_arch.skills import Episode, Goal, StoredModel
from isac_skill_gesture import GestureSkill, GestureTeacher, JointDMP, recognise_gesture


def _taught(item: str):
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.body.teaching import teach

    ph = BodyPhysics.of()
    ph.reset()
    ep = teach(ph, GestureTeacher().path(ph, item, {}))
    return ph, ep


def test_dmp_reproduces_and_survives_a_goal_equal_to_its_start():
    t = np.linspace(0, 2, 201)
    env = np.sin(np.pi * t / 2) ** 2  # at rest at both ends, as a gesture is
    Y = np.c_[env * np.sin(2 * np.pi * t), 0.3 * np.sin(np.pi * t) ** 2]  # both end where they began
    d = JointDMP(40).fit(t, Y)
    _, Yg = d.generate(dt=0.01)
    assert np.all(np.isfinite(Yg)) and np.abs(Yg[:len(Y)] - Y).max() < 0.05
    _, Ys = d.generate(Y[0] + 0.2, dt=0.01)  # from elsewhere: the same shape, shifted
    assert np.abs((Ys - 0.2)[:len(Y)] - Y).max() < 0.05
    with pytest.raises(ValueError, match="increasing"):
        JointDMP().fit(t[::-1], Y)


@pytest.mark.parametrize("item", ["wave", "circle"])
def test_a_demonstration_through_the_arm_is_recognised_and_reproduced(item):
    ph, ep = _taught(item)
    assert not ep.contact.any()  # in the air: the tool never touched the surface
    skill = GestureSkill()
    learned = skill.learn(Episode("e", "gesture_demonstration", {}, {"theta": ep.theta(), "contact": ep.contact,
                                                                     "force": ep.force}))
    assert learned.label == item, learned.evidence
    plan = skill.plan(Goal("gesture", item), [StoredModel("m", item, learned.meta, learned.arrays)],
                      {"q": ep.q[0].tolist(), "joint_limits": ph.joint_limits.tolist()})
    assert np.abs(plan.q[:len(ep.q)] - ep.q).max() < 0.02  # the joints of the demonstration, within 0.02 rad
    assert not plan.tool_contact.any() and plan.tip.shape == (len(plan.t), 3)


def test_a_still_arm_is_no_gesture():
    label, conf, ev = recognise_gesture(np.zeros((100, 3)) + [0.4, 0.0, 0.1])
    assert label is None and conf == 0.0 and "hardly moved" in ev["reason"]


def test_taught_recalled_and_executed_through_the_group(tmp_path):
    from isac_arch.memory.client import LtmClient
    from isac_arch.testing import running_group

    with running_group(tmp_path, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        r = g.cli("teach", "wave", "--json")
        out = json.loads(r.stdout)
        assert out["result"] == "model_learned" and out["label"] == "wave", out
        ltm = LtmClient(g.bb)
        ep, _ = ltm.get(out["episode"])
        assert ep["kind"] == "gesture_demonstration" and ep["meta"]["teacher_label"] == "wave"
        model, _ = ltm.get(out["model"])
        assert model["skill"] == "gesture" and model["label"] == "wave"
        q0 = np.asarray(g.request("actuator.query", "state").data["q"])
        js = g.listen("sensor/joint_state")
        r = g.cli("say", "wave hello", "--json", check=False)
        env = json.loads(r.stdout)
        assert r.returncode == 0 and env["payload"]["data"]["ok"], env
        seen = []
        while not js.empty():
            seen.append(np.asarray(js.get_nowait().payload.q))
        assert seen and max(np.abs(q - q0).max() for q in seen) > 0.05  # the arm moved through the gesture
        execs = ltm.list(memory="episodic", kind="execution", skill="gesture")
        assert execs and execs[0]["status"] == "succeeded" and execs[0]["label"] == "wave"
        assert g.request("actuator.query", "state").data["estopped"] is None
        r = g.cli("say", "make circle", check=False)  # not taught yet: answered, nothing moves
        assert r.returncode == 1 and "no behaviour model for 'circle'" in r.stdout


def test_the_skill_is_listed_with_its_teacher():
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "skills", "--json"], capture_output=True,
                       text=True, timeout=120)
    skills = {s["name"]: s for s in json.loads(r.stdout)}
    assert skills["gesture"]["lexicon"]["object"]["wave"][0] == "hello"
    assert skills["gesture"]["episode_kinds"] == ["gesture_demonstration"]
