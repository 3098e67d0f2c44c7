"""arm7, the seven-joint body: its declaration, kinematics, home, reach, teaching and tracking, measured."""

from __future__ import annotations

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from isac_arch.agents.rehearsal import rehearse
from isac_arch.body import discover_bodies
from isac_arch.body import kinematics as kin
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.teaching import TeachParams
from isac_arch.loops.tracking import TrackerConfig
from isac_body_arm7 import BODY, HOME_Q, REACH_MM
from isac_body_arm7.design import PEN_UP_WORLD, find_home, pen_axis, reach_margin

HOME = np.asarray(HOME_Q)


@pytest.fixture(scope="module")
def model() -> pin.Model:
    return kin.build_model(BODY)


def _reach_centre() -> tuple[float, float]:
    x0, y0, x1, y1 = REACH_MM
    return (x0 + x1) / 2.0, (y0 + y1) / 2.0


# ---------------------------------------------------------------------------------------------- declaration
def test_the_declaration_loads_and_is_installed_as_arm7():
    ph = BodyPhysics(BODY)
    assert ph.n_joints == 7 and ph.model.nu == 7
    assert tuple(ph.model.joint(i).name for i in range(7)) == BODY.joints
    assert discover_bodies()["arm7"] == BODY
    lo, hi = ph.joint_limits.T
    assert np.all(hi - lo > 1.0)


def test_the_paper_and_its_contact_are_the_isac_arms():
    """The same sheet at the same place with the same contact and step, which the ink depends on."""
    isac = discover_bodies().get("isac")
    if isac is None:
        pytest.skip("the ISAC arm (isac-sim) is not installed")
    a, b = BodyPhysics(BODY), BodyPhysics(isac)
    oa, Ra = a.surface_placement()
    ob, Rb = b.surface_placement()
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(Ra, Rb)
    assert BODY.surface().size_mm == isac.surface().size_mm
    for ma, mb in ((a.model, b.model),):
        for field in ("timestep", "integrator", "cone"):
            assert getattr(ma.opt, field) == getattr(mb.opt, field)
        for ga, gb in (("paper", "paper"), ("pen_tip_geom", "pen_tip_geom"), ("table", "table")):
            ia, ib = ma.geom(ga).id, mb.geom(gb).id
            for f in ("geom_friction", "geom_solref", "geom_solimp", "geom_size", "geom_condim"):
                np.testing.assert_array_equal(getattr(ma, f)[ia], getattr(mb, f)[ib], err_msg=f"{ga}: {f}")
        np.testing.assert_array_equal(a.data.geom_xpos[ma.geom("paper").id], b.data.geom_xpos[mb.geom("paper").id])


# ---------------------------------------------------------------------------------------------- kinematics
def test_pinocchio_fk_of_the_tool_equals_mujocos_site(model):
    ph = BodyPhysics(BODY)
    data = model.createData()
    lo, hi = ph.joint_limits.T
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = rng.uniform(lo, hi)
        ph.data.qpos[:] = q
        mujoco.mj_kinematics(ph.model, ph.data)
        oMtool = kin.tool_placement(model, data, q)
        assert np.linalg.norm(oMtool.translation - ph.tool_position()) < 1e-9
        assert np.abs(oMtool.rotation - ph.tool_rotation()).max() < 1e-9
        # and the Jacobians (the tracker's and the teacher's) agree
        mujoco.mj_forward(ph.model, ph.data)
        np.testing.assert_allclose(kin.tool_jacobian(model, data, q), ph.tool_jacobian(), atol=1e-9)


def test_gravity_compensation_holds_the_arm_still_in_teach_mode():
    ph = BodyPhysics(BODY)
    rng = np.random.default_rng(3)
    lo, hi = ph.joint_limits.T
    for q in (HOME, rng.uniform(lo + 0.3, hi - 0.3)):
        ph.reset(q)
        ph.teach_mode()
        ph.step(1000)  # one second, nobody touching it
        assert np.abs(ph.qpos - q).max() < 1e-6
        assert np.abs(ph.qvel).max() < 1e-6


# ---------------------------------------------------------------------------------------------- home and reach
def test_home_is_a_few_millimetres_above_the_page_inside_the_joint_margins(model):
    ph = BodyPhysics(BODY)
    x, y, z = ph.tool_on_surface()
    assert 2.0 <= z <= 8.0
    assert np.hypot(x - _reach_centre()[0], y - _reach_centre()[1]) < 1.0
    lo, hi = ph.joint_limits.T
    assert np.min(np.minimum(HOME - lo, hi - HOME)) >= 0.3
    j = {n: i for i, n in enumerate(BODY.joints)}
    assert HOME[j["elbow"]] > 0.8  # bent
    # away from the shoulder's and the wrist's singularities (their roll axes in line at pitch 0)
    assert abs(HOME[j["sh_pitch"]]) > 0.5 and abs(HOME[j["wr_pitch"]]) > 0.5
    # the pen held like a person's: ISAC's home pen, 57 deg above the page
    a = pen_axis(model, model.createData(), HOME)
    assert a @ PEN_UP_WORLD / np.linalg.norm(PEN_UP_WORLD) > np.cos(np.radians(1.0))
    assert 50.0 < np.degrees(np.arcsin(a[2])) < 65.0
    assert np.linalg.cond(kin.tool_jacobian(model, model.createData(), HOME)) < 30.0


def test_the_committed_home_is_what_find_home_finds():
    np.testing.assert_allclose(find_home(BODY), HOME, atol=2e-3)


def test_a_40_mm_digit_is_reachable_everywhere_in_the_reach_with_margin():
    x0, y0, x1, y1 = REACH_MM
    assert x1 - x0 >= 150.0 and y1 - y0 >= 60.0
    rep = reach_margin(BODY, HOME, REACH_MM, digit_mm=40.0, step_mm=10.0)
    assert rep.n_points > 300
    assert rep.min_margin_rad >= 0.05, rep  # measured: 0.258 rad (sh_pitch, at the far right, near the writer)


# ---------------------------------------------------------------------------------------------- teaching
@pytest.fixture(scope="module")
def taught(model):
    from isac_handwriting.strokes import load_characters, teacher_path
    from isac_handwriting.ink import InkRecorder
    from isac_handwriting.teaching import teach

    digit = load_characters()[30]  # a held-out "3", as tests/writing/test_teaching.py teaches the ISAC arm
    path = teacher_path(digit, size_mm=40.0, at=_reach_centre())
    out = {}
    for name, prm in (("held", TeachParams()), ("free", TeachParams(nullspace_stiffness=0.0, nullspace_damping=0.0))):
        ph = BodyPhysics(BODY)
        ink = InkRecorder()
        ep = teach(ph, path, sample_hz=100.0, ink=ink, model=model, params=prm)
        out[name] = (ph, ep, ink)
    return path, out


def _fk_rms_mm(ph, model, ep) -> float:
    fk = ph.world_to_surface(kin.tool_position(model, model.createData(), ep.q))
    m = ep.teacher_pen_down
    return float(np.sqrt(np.mean(((fk[m] - ep.teacher_xyz[m]) ** 2).sum(1))))


def test_a_digit_taught_through_the_arm_is_recorded_by_its_encoders(taught, model):
    from isac_skill_writing.bench.teaching import polyline_rms_mm

    path, out = taught
    ph, ep, ink = out["held"]
    assert ep.q.shape[1] == 7 and ep.theta().shape[1] == 8
    assert _fk_rms_mm(ph, model, ep) <= 1.0  # measured 0.10 mm (the ISAC arm: 0.09 on this digit)
    pd = ep.teacher_pen_down
    assert ep.contact[pd].mean() >= 0.95  # measured 0.99
    assert np.mean(ep.contact == pd) >= 0.95
    assert polyline_rms_mm(ink.strokes, path.strokes_mm()) <= 1.0
    assert 0.5 < ep.force[ep.contact].mean() < 4.0
    lo, hi = ph.joint_limits.T
    assert np.all(ep.q >= lo) and np.all(ep.q <= hi)
    assert np.abs(np.diff(ep.q, axis=0)).max() < 0.1  # dragged, continuously


def test_the_elbow_stays_where_the_pose_path_puts_it_while_taught(taught, model):
    """The teacher holds only the pen's pose: the elbow's swivel is the arm's to hold (its null-space posture
    hold in teach mode); without it the swivel drifts and the demonstration is further from the teacher's path."""
    path, out = taught
    data = model.createData()

    def swivel_drift(ep) -> float:
        # the null-space part of the recorded angles' distance from the joint path IK gives the same tool poses
        R0 = kin.tool_placement(model, data, HOME).rotation
        q, worst = HOME.copy(), 0.0
        for k in range(0, len(ep.q), 5):
            q = kin.inverse_kinematics(model, data, pin.SE3(R0, ep.teacher_tip[k]), q, tol=1e-8, max_iter=50)
            J = kin.tool_jacobian(model, data, ep.q[k])
            N = np.eye(7) - np.linalg.pinv(J) @ J
            worst = max(worst, float(np.linalg.norm(N @ (ep.q[k] - q))))
        return worst

    held, free = swivel_drift(out["held"][1]), swivel_drift(out["free"][1])
    assert held < 0.03  # rad
    assert free > 2 * held
    assert _fk_rms_mm(out["held"][0], model, out["held"][1]) < _fk_rms_mm(out["free"][0], model, out["free"][1])


# ---------------------------------------------------------------------------------------------- tracking
def _line_from(q0: np.ndarray, direction, duration_s: float = 0.6):
    ph = BodyPhysics(BODY)
    ph.reset(q0)
    p0 = ph.tool_position()
    t = np.arange(0.0, duration_s + 1e-9, 0.01)
    s = t / duration_s
    s = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum jerk over 60 mm: peak speed 1.9 x 0.1 m/s
    tip = p0 + np.outer(s, np.asarray(direction, float) * 0.06)
    return {"t": t, "q": np.repeat(HOME[None], len(t), 0), "tip": tip}


@pytest.fixture(scope="module")
def q_4mm(model) -> np.ndarray:
    """Home's pen 4 mm above the page."""
    data = model.createData()
    oM = kin.tool_placement(model, data, HOME)
    ph = BodyPhysics(BODY)
    p = ph.surface_to_world(np.r_[ph.tool_on_surface()[:2], 4.0])
    return kin.inverse_kinematics(model, data, pin.SE3(oM.rotation, p), HOME, tol=1e-10)


@pytest.mark.parametrize("direction", [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)], ids=["across", "away"])
def test_a_fast_line_4_mm_above_the_page_is_tracked_within_half_a_millimetre(q_4mm, model, direction):
    plan = _line_from(q_4mm, direction)
    assert BodyPhysics(BODY).world_to_surface(plan["tip"])[:, 2] == pytest.approx(4.0, abs=1e-6)
    out = rehearse(BodyPhysics(BODY), q_4mm, plan, tracker_model=model)
    assert out["problems"] == []
    assert out["tracking_rms_mm"] < 0.5  # measured 0.17 mm (0.6 s, 190 mm/s at the peak)
    assert np.linalg.norm(out["arrays"]["tip"][-1] - plan["tip"][-1]) < 1e-3
    assert not out["arrays"]["contact"].any()


def test_the_trackers_null_space_brings_a_swivelled_elbow_back_to_the_reference(model):
    """Started with the elbow swivelled 0.1 rad (the same pen pose), the tracker's null-space term brings the arm
    to the posture it reaches from home; without it the swivel stays."""
    data = model.createData()
    oM = kin.tool_placement(model, data, HOME)
    q, prev = HOME.copy(), None
    for _ in range(10):  # along the null space of the pen's pose, 0.01 rad a step
        n = np.linalg.svd(kin.tool_jacobian(model, data, q))[2][-1]
        n = -n if prev is not None and n @ prev < 0 else n
        prev = n
        q = kin.inverse_kinematics(model, data, oM, q + 0.01 * n, tol=1e-10)
    assert np.linalg.norm(q - HOME) == pytest.approx(0.1, abs=0.01)
    plan = _line_from(HOME, (1.0, 0.0, 0.0), duration_s=1.0)
    q_end = rehearse(BodyPhysics(BODY), HOME, plan, tracker_model=model)["arrays"]["q"][-1]
    held = rehearse(BodyPhysics(BODY), q, plan, tracker_model=model)
    free = rehearse(BodyPhysics(BODY), q, plan, tracker_model=model, tracker_config=TrackerConfig(nullspace_gain=0.0))
    assert held["problems"] == [] and held["tracking_rms_mm"] < 1.0
    assert np.linalg.norm(held["arrays"]["q"][-1] - q_end) < 1e-3
    assert np.linalg.norm(free["arrays"]["q"][-1] - q_end) > 0.05
