"""MuJoCo and Pinocchio read the same arm.xml and must agree."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from isac_arch.body import kinematics as kin
from isac_arch.body import load_body
from isac_arch.body.physics import BodyPhysics

ISAC = load_body("isac")
HOME_Q = np.asarray(ISAC.home)


def ArmPhysics() -> BodyPhysics:
    return BodyPhysics(ISAC)


@pytest.fixture(scope="module")
def both():
    physics = ArmPhysics()
    model = kin.build_model(ISAC)
    return physics, model, model.createData()


def test_same_joint_limits(both):
    physics, model, _ = both
    np.testing.assert_allclose(physics.joint_limits[:, 0], model.lowerPositionLimit)
    np.testing.assert_allclose(physics.joint_limits[:, 1], model.upperPositionLimit)


def test_pen_tip_pose_agrees_on_random_configurations(both):
    physics, model, data = both
    m, d = physics.model, physics.data
    sid = m.site("pen_tip").id
    rng = np.random.default_rng(0)
    lo, hi = physics.joint_limits.T
    worst_p = worst_R = 0.0
    for _ in range(200):
        q = rng.uniform(lo, hi)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        oM = kin.tool_placement(model, data, q)
        worst_p = max(worst_p, float(np.abs(oM.translation - d.site_xpos[sid]).max()))
        worst_R = max(worst_R, float(np.abs(oM.rotation - d.site_xmat[sid].reshape(3, 3)).max()))
    assert worst_p < 1e-6
    assert worst_R < 1e-6


def test_jacobian_matches_mj_jacsite_and_finite_differences(both):
    physics, model, data = both
    m, d = physics.model, physics.data
    sid = m.site("pen_tip").id
    rng = np.random.default_rng(1)
    lo, hi = physics.joint_limits.T
    for _ in range(20):
        q = rng.uniform(lo + 0.05, hi - 0.05)
        J = kin.tool_jacobian(model, data, q)
        assert J.shape == (6, 6)
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        jp, jr = np.zeros((3, 6)), np.zeros((3, 6))
        mujoco.mj_jacSite(m, d, jp, jr, sid)
        np.testing.assert_allclose(J, np.r_[jp, jr], atol=1e-9)
        # central finite differences of the position, and of the rotation (world-axis log)
        eps = 1e-6
        oM0 = kin.tool_placement(model, data, q)
        for j in range(6):
            dq = np.zeros(6)
            dq[j] = eps
            p_plus = kin.tool_placement(model, data, q + dq)
            p_minus = kin.tool_placement(model, data, q - dq)
            dp = (p_plus.translation - p_minus.translation) / (2 * eps)
            dw = pin.log3(p_plus.rotation @ p_minus.rotation.T) / (2 * eps)
            np.testing.assert_allclose(J[:3, j], dp, atol=1e-6)
            np.testing.assert_allclose(J[3:, j], dw, atol=1e-6)
        del oM0


def test_inverse_kinematics_reaches_pose_and_position(both):
    physics, model, data = both
    oM = kin.tool_placement(model, data, HOME_Q)
    target = pin.SE3(oM.rotation, oM.translation + np.array([0.06, 0.02, -0.005]))
    q = kin.inverse_kinematics(model, data, target, HOME_Q)
    got = kin.tool_placement(model, data, q)
    assert np.linalg.norm(got.translation - target.translation) < 1e-7
    assert np.linalg.norm(pin.log3(got.rotation @ target.rotation.T)) < 1e-6
    assert np.all(q >= model.lowerPositionLimit) and np.all(q <= model.upperPositionLimit)
    p = oM.translation + np.array([-0.05, 0.03, 0.0])
    q2 = kin.inverse_kinematics(model, data, p, HOME_Q)
    assert np.linalg.norm(kin.tool_position(model, data, q2) - p) < 1e-7


def test_inverse_kinematics_raises_when_out_of_reach(both):
    _, model, data = both
    far = kin.tool_position(model, data, HOME_Q) + np.array([0.6, 0.0, 0.0])
    with pytest.raises(kin.InverseKinematicsError, match="out of reach"):
        kin.inverse_kinematics(model, data, far, HOME_Q)


def test_dls_step_converges_and_is_damped(both):
    _, model, data = both
    p0 = kin.tool_position(model, data, HOME_Q)
    p_des = p0 + np.array([0.01, -0.005, 0.004])
    q = HOME_Q.copy()
    errs = []
    for _ in range(10):
        q = kin.dls_step(model, data, q, p_des, damping=1e-3)
        errs.append(np.linalg.norm(kin.tool_position(model, data, q) - p_des))
    assert errs[-1] < 1e-8
    assert all(b <= a + 1e-12 for a, b in zip(errs, errs[1:]))
    # the damped step is the argmin of ||J dq - e||^2 + lambda^2 ||dq||^2
    lam = 0.05
    J = kin.tool_jacobian(model, data, HOME_Q)[:3]
    e = p_des - p0
    dq = pin.difference(model, HOME_Q, kin.dls_step(model, data, HOME_Q, p_des, damping=lam))
    dq_ref = np.linalg.solve(J.T @ J + lam**2 * np.eye(6), J.T @ e)
    np.testing.assert_allclose(dq, dq_ref, atol=1e-12)
    assert np.linalg.norm(dq) < np.linalg.norm(np.linalg.pinv(J) @ e)


def test_page_placement_matches_physics(both):
    physics, _, _ = both
    oMp = kin.surface_placement(ISAC)
    o, R = physics.surface_placement()
    np.testing.assert_allclose(oMp.translation, o, atol=1e-12)
    np.testing.assert_allclose(oMp.rotation, R, atol=1e-12)


def test_what_only_mujoco_compiles_is_kept_and_read_back_without_mujoco(tmp_path):
    """Issue 26: the masses, inertias and the surface's pose MuJoCo's compiler makes are compiled once per MJCF and
    kept; a process that then builds the kinematic model (the routine loop) never imports MuJoCo."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path)}
    code = ("import sys; from isac_arch.body import kinematics as kin, load_body\n"
            "b = load_body('isac'); m = kin.build_model(b); s = kin.surface_placement(b)\n"
            "print('mujoco' in sys.modules, [round(float(m.inertias[j].mass), 6) for j in range(m.njoints)], "
            "[round(float(v), 6) for v in s.translation])")
    first, second = (subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                     timeout=120) for _ in range(2))
    assert first.returncode == 0 and second.returncode == 0, first.stderr + second.stderr
    assert first.stdout.startswith("True"), first.stdout  # the first compiles it
    assert second.stdout.startswith("False"), second.stdout  # the second reads what the first kept
    assert first.stdout.split(" ", 1)[1] == second.stdout.split(" ", 1)[1]
    assert len(list((tmp_path / "isac" / "bodies").glob("*.npz"))) == 1
    mj = mujoco.MjModel.from_xml_path(str(ISAC.mjcf))
    d = mujoco.MjData(mj)
    mujoco.mj_kinematics(mj, d)
    kept = kin.mujoco_compiled(ISAC.mjcf)
    for name in ("body_mass", "body_ipos", "body_iquat", "body_inertia", "dof_damping"):
        np.testing.assert_array_equal(kept[name], getattr(mj, name))
    np.testing.assert_array_equal(kept["site_xpos"], d.site_xpos)


def test_a_changed_mjcf_is_compiled_again(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    body = tmp_path / "body"
    body.mkdir()
    xml = body / "arm.xml"
    text = ISAC.mjcf.read_text()
    xml.write_text(text)
    before = kin.mujoco_compiled(xml)["body_mass"]
    assert 'mass="2.0"' in text
    xml.write_text(text.replace('mass="2.0"', 'mass="2.5"', 1))
    after = kin.mujoco_compiled(xml)["body_mass"]
    assert after.sum() == pytest.approx(before.sum() + 0.5)
    assert len(list((tmp_path / "cache" / "isac" / "bodies").glob("arm-*.npz"))) == 2


def test_an_unknown_surface_site_is_named(tmp_path, monkeypatch):
    import dataclasses

    from isac_arch.body.spec import BodyError

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    surfaces = [dataclasses.replace(ISAC.surfaces[0], site="no_such_site")]
    with pytest.raises(BodyError, match="no site named 'no_such_site'"):
        kin.surface_placement(dataclasses.replace(ISAC, surfaces=surfaces))
