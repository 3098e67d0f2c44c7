"""Kinesthetic teaching through the physics: fidelity, contact, reachability."""

import numpy as np
import pytest

from isac_arch.body import kinematics as kin
from isac_skill_writing.bench.teaching import polyline_rms_mm, rms_fk_mm
from isac_handwriting.strokes import load_characters, teacher_path
from isac_handwriting.ink import InkRecorder
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.teaching import TeachParams, TeachingSession
from isac_handwriting.teaching import UnreachablePathError, teach


@pytest.fixture(scope="module")
def taught():
    digit = load_characters()[30]  # a held-out "3", first of its label in the shipped subset
    physics = BodyPhysics.of()
    model = kin.build_model(physics.spec)
    path = teacher_path(digit, size_mm=40.0, at=(100.0, 150.0))
    ink = InkRecorder()
    q0 = physics.qpos
    ep = teach(physics, path, sample_hz=100.0, ink=ink, model=model)
    return digit, physics, model, path, ink, ep, q0


def test_episode_shapes(taught):
    digit, physics, _, path, _, ep, _ = taught
    n = len(ep.t)
    assert n == pytest.approx(path.duration * 100.0, abs=2)
    assert ep.q.shape == (n, 6) and ep.contact.shape == (n,) and ep.force.shape == (n,)
    assert ep.teacher_xyz.shape == (n, 3) and ep.teacher_pen_down.shape == (n,)
    np.testing.assert_allclose(np.diff(ep.t), 0.01)
    assert ep.theta().shape == (n, 7)
    assert ep.label == digit.label
    assert physics.mode == "teach"


def test_teaching_meets_fidelity_and_contact_goals(taught):
    _, physics, model, path, ink, ep, _ = taught
    rms3, rms_xy = rms_fk_mm(physics, model, ep)
    assert rms3 <= 0.5
    assert np.mean(ep.contact == ep.teacher_pen_down) >= 0.99
    assert polyline_rms_mm(ink.strokes, path.strokes_mm()) <= 0.5
    # light pressing while writing (the hand presses 0.05 mm into the surface: about 4 N, the 30 digits of the
    # teaching bench)
    assert 0.5 < ep.force[ep.contact].mean() < 6.0


def test_the_arm_was_dragged_not_placed(taught, monkeypatch):
    _, physics, model, path, _, ep, q0 = taught
    # joints moved, continuously (no jumps) and within limits
    assert np.abs(ep.q - q0).max() > 0.05
    assert np.abs(np.diff(ep.q, axis=0)).max() < 0.1
    lo, hi = physics.joint_limits.T
    assert np.all(ep.q >= lo) and np.all(ep.q <= hi)
    # the hand (this arm's grip) holds the pen through a soft weld: it was near the hand, not at it
    assert 0.0 < rms_fk_mm(physics, model, ep)[0]
    # the teacher's wrench with no feed-forward and a soft grip lags the teacher: the recording is physics
    monkeypatch.setattr(TeachingSession, "grip", "wrench")
    soft = TeachParams(stiffness=500.0, damping=20.0, feedforward=False)
    p2 = BodyPhysics.of()
    ep2 = teach(p2, path, params=soft, model=model)
    assert rms_fk_mm(p2, model, ep2)[0] > 3 * rms_fk_mm(physics, model, ep)[0]


def test_reachability_error_names_the_point_off_the_paper():
    digit = load_characters()[0]
    physics = BodyPhysics.of()
    path = teacher_path(digit, size_mm=40.0, at=(230.0, 150.0))  # beyond the page's right edge
    q0 = physics.qpos
    with pytest.raises(UnreachablePathError, match=r"point \d+ .*off the paper") as exc:
        teach(physics, path)
    assert exc.value.xyz_page_mm[0] > 210.0
    np.testing.assert_array_equal(physics.qpos, q0)  # nothing moved


def test_reachability_error_for_a_point_out_of_reach():
    digit = load_characters()[0]
    physics = BodyPhysics.of()
    path = teacher_path(digit, size_mm=40.0, at=(105.0, 150.0), lift_mm=300.0)  # lifts 30 cm
    with pytest.raises(UnreachablePathError, match="unreachable"):
        teach(physics, path)


def test_bad_sample_rate_is_refused():
    physics = BodyPhysics.of()
    path = teacher_path(load_characters()[0])
    with pytest.raises(ValueError, match="sample_hz"):
        teach(physics, path, sample_hz=300.0)


def test_the_bench_puts_bare_mj_step_of_the_same_arm_beside_teaching():
    from isac_skill_writing.bench.specs import _teaching_rows
    from isac_skill_writing.bench.teaching import bench_teaching

    r = bench_teaching(limit=1)
    a = r["aggregate"]
    dt = BodyPhysics.of().timestep
    assert a["bare_steps_per_s"] > 0 and a["rtf_bare"] == pytest.approx(a["bare_steps_per_s"] * dt)
    assert a["rtf_share"] == pytest.approx(a["rtf_all"] / a["rtf_bare"])
    assert r["goals"]["rtf_share"]["met"] == (a["rtf_share"] >= 0.25)
    rows = {row.figure: row for row in _teaching_rows(r)}
    share = next(row for f, row in rows.items() if f.startswith("teaching real-time factor / bare"))
    assert share.goal == "≥ 25 %" and share.met == r["goals"]["rtf_share"]["met"]
    assert any(f.startswith("bare mj_step of the same arm") for f in rows)
    assert "real-time factor, rendering off" in rows  # the existing rows stay
