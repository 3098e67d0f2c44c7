"""The pen lands on the paper without bouncing: the plan's approach speed, and the ink a rehearsal leaves."""

from __future__ import annotations

import numpy as np
import pytest

from isac_handwriting.skill import _PD as PD, _limit_acceleration, _soft_landing  # the test looks inside
from isac_skill_writing.skill import WritingSkill


def test_the_last_millimetre_is_slow_and_the_touch_down_on_time():
    # a stroke after a 10 mm lift, sampled at 100 Hz, 0.4 s of pen-up before it
    pen = np.r_[np.ones(20, bool), np.zeros(40, bool), np.ones(20, bool)]
    z = np.where(pen, 0.0, 10.0)
    out = _soft_landing(z, pen, k=8, z_down=-0.1, lift_min=1.5, k_lift=2, hover=1.0)
    a = 60  # the second stroke's first pen-down sample
    assert np.all(out[pen] == -0.1) and out[a - 1] > -0.1  # down exactly when the stroke begins
    seg = out[20:a + 1]  # from the first stroke's end to the second's touch-down
    speed = -np.diff(seg) * 100.0  # mm/s, descending positive
    low = seg < 1.0
    # below the hover height the pen comes down at under 2 * 1.1 mm / 0.08 s; one drop from 10 mm was ~140 mm/s
    assert speed[low[:-1] | low[1:]].max() < 28.0
    assert out[20:a].min() > -0.1 and out[25:45].min() >= 1.5  # clear of the paper between strokes


def test_a_flick_is_slowed_where_it_happens_and_nowhere_else():
    # 1 s along x at 100 mm/s, with a flick 9 mm out and back in 40 ms at 0.5 s (as at the end of a 5's bar)
    hz = 100.0
    t = np.arange(0.0, 1.0 + 1e-9, 1.0 / hz)
    x = 100.0 * t + 9.0 * np.exp(-(((t - 0.5) / 0.012) ** 2))
    Y = np.c_[x, np.zeros_like(t), np.zeros_like(t)]
    pen = np.ones(len(t), bool)
    tn, Yn, pen_n, tq = _limit_acceleration(t, Y, pen, t.copy(), 30_000.0, hz)
    acc = lambda P: np.linalg.norm(np.diff(P, 2, axis=0), axis=1) * hz * hz  # noqa: E731
    assert acc(Y).max() > 2.5 * 30_000.0 and acc(Yn).max() < 1.5 * 30_000.0  # 90 000 mm/s^2 before, 37 000 after
    assert 1.02 < tn[-1] < 1.3  # slower by the flick's slowing only
    far = tq < 0.3  # the first 0.3 s, far from the flick: the teacher's own timing (within the stretch to a
    # whole number of plan steps)
    np.testing.assert_allclose(tn[far], tq[far], rtol=0.01, atol=1e-9)
    np.testing.assert_allclose(Yn[-1], Y[-1], atol=1e-6)
    assert pen_n.all()
    # a path with no such acceleration comes back as it was
    same = _limit_acceleration(t, np.c_[100.0 * t, 0 * t, 0 * t], pen, t, 30_000.0, hz)
    assert same[0] is t


@pytest.mark.slow
def test_rehearsed_digits_leave_their_teachers_path_in_one_stroke_of_ink_per_planned_stroke():
    # real teaching, learning, planning and a private MuJoCo rehearsal of 20 held-out digits (the shipped
    # subset, every fifth); a bounce at touch-down is an extra stroke. Before the two-phase landing this
    # count was 6 in 50 digits, after it 0 and 1 in two sets of 50 (measured with the same rehearsal).
    from isac_arch.agents.rehearsal import rehearse
    from isac_arch.skills import Episode, Goal, StoredModel
    from isac_handwriting.strokes import load_characters, teacher_path
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.page import PageObserver
    from isac_handwriting.teaching import teach

    from isac_skill_writing.bench.writing import ink_metrics

    skill = WritingSkill({"use_tesseract": False})
    ph, rp = BodyPhysics.of(), BodyPhysics.of()
    extra, coverage, precision = [], [], []
    for d in load_characters()[2::5]:
        ph.reset()
        ep = teach(ph, teacher_path(d))
        learned = skill.learn(Episode(id=d.id, kind="demonstration", meta={},
                                      arrays={"theta": ep.theta(), "contact": ep.contact, "force": ep.force}))
        model = StoredModel(id="m", label=d.label, meta=learned.meta, arrays=learned.arrays)
        ph.reset()
        ctx = {"q": ph.qpos.tolist(), "tip": ph.tool_position().tolist(), "observers": {"page": PageObserver().status(ph)}}
        plan = skill.plan(Goal(action="write", object=d.label, words=f"write {d.label}"), [model], ctx)
        if len(extra) < 2:  # the pen path's DMP kept with the model plans what a DMP fitted when asked plans
            assert learned.meta["pen_dmp"] and any(k.startswith(PD) for k in learned.arrays)
            old = StoredModel(id="m", label=d.label, meta={**learned.meta, "pen_dmp": None},
                              arrays={k: v for k, v in learned.arrays.items() if not k.startswith(PD)})
            again = skill.plan(Goal(action="write", object=d.label, words=f"write {d.label}"), [old], ctx)
            np.testing.assert_allclose(again.tip, plan.tip, rtol=0, atol=1e-9)
        out = rehearse(rp, np.asarray(ctx["q"]), {"t": plan.t, "q": plan.q, "tip": plan.tip, "force": plan.force},
                       observers={"page": PageObserver()})
        planned = int((np.diff(np.r_[0, plan.tool_contact.astype(np.int8)]) == 1).sum())
        ink = [np.asarray(s, float) for s in out["observations"]["page"]["strokes"]]
        extra.append(len(ink) - planned)
        assert out["tracking_rms_mm"] < 1.0, d.id
        # both ways, as a reader sees it (issue 13): the teacher's path under ink, the ink on his path
        m = ink_metrics(ink, [s[:, :2] for s in teacher_path(d).strokes_mm()])
        coverage.append(m["coverage"])
        precision.append(m["precision"])
    assert min(extra) >= 0  # no planned stroke is left out
    assert sum(extra) <= 1, extra
    # measured on these 20: median coverage and precision 100 % at 0.5 mm, the least 85.5 % / 87.5 % (before the
    # DMP, tracker and friction work of issue 13: about 70 %)
    assert np.median(coverage) >= 0.97 and np.median(precision) >= 0.97, (coverage, precision)
    assert min(coverage) >= 0.7 and min(precision) >= 0.7, (coverage, precision)
