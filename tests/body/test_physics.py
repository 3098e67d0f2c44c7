"""BodyPhysics on the ISAC arm: named queries, gravity compensation, servo, contact, wrist sensor."""

import numpy as np
import pytest

from isac_arch.body import load_body
from isac_arch.body.physics import BodyPhysics

ISAC = load_body("isac")
HOME_Q = np.asarray(ISAC.home)
WRITING_BAND_MM = ISAC.surface().reach_mm


def ArmPhysics() -> BodyPhysics:
    return BodyPhysics(ISAC)


def test_home_pose_is_above_the_band_centre_with_margin():
    p = ArmPhysics()
    xyz = p.tool_on_surface()
    bx0, by0, bx1, by1 = WRITING_BAND_MM
    assert abs(xyz[0] - (bx0 + bx1) / 2) < 1.0 and abs(xyz[1] - (by0 + by1) / 2) < 1.0
    assert 2.0 < xyz[2] < 8.0  # a few mm above the page
    lo, hi = p.joint_limits.T
    assert np.all(HOME_Q - lo > 0.3) and np.all(hi - HOME_Q > 0.3)
    assert p.tool_contact() == (False, 0.0)


def test_buffers_are_copies():
    p = ArmPhysics()
    q = p.qpos
    q[:] = 0.0
    assert np.allclose(p.qpos, HOME_Q)
    tip = p.tool_position()
    tip[:] = 0.0
    assert np.linalg.norm(p.tool_position()) > 0.5


@pytest.mark.parametrize("seed", [0, 1])
def test_gravity_compensation_holds_the_arm_still_in_teach_mode(seed):
    p = ArmPhysics()
    rng = np.random.default_rng(seed)
    lo, hi = p.joint_limits.T
    q0 = rng.uniform(lo + 0.3, hi - 0.3) if seed else HOME_Q
    p.reset(q0)
    p.teach_mode()
    tip0 = p.tool_position()
    p.step(round(2.0 / p.timestep))  # 2 s, no drag, no servo
    assert abs(p.time - 2.0) < 1e-9
    assert np.abs(p.qpos - q0).max() < 1e-6
    assert np.linalg.norm(p.tool_position() - tip0) < 1e-6


def test_teach_mode_is_compliant_and_gravity_would_pull_without_gravcomp():
    p = ArmPhysics()
    p.teach_mode()
    p.apply_tool_wrench([2.0, 0.0, 0.0])
    x0 = p.tool_position()[0]
    p.step(round(0.2 / p.timestep))
    assert p.tool_position()[0] - x0 > 0.005  # a 2 N push moves the free arm by > 5 mm in 0.2 s
    # the wrist force-torque sensor feels the pushing (and the hand's inertia)
    assert np.linalg.norm(p.wrench()[:3]) > 0.5


def test_position_mode_tracks_a_setpoint():
    p = ArmPhysics()
    target = HOME_Q + np.array([0.1, -0.05, 0.1, 0.1, -0.1, 0.05])
    p.set_joint_targets(target)
    p.step(round(1.5 / p.timestep))
    assert np.abs(p.qpos - target).max() < 1e-3


def test_pressing_the_pen_on_the_paper_gives_contact_force():
    p = ArmPhysics()
    p.teach_mode()
    for _ in range(round(1.0 / p.timestep)):
        v = p.tool_velocity()[:3]
        p.apply_tool_wrench(np.array([0.0, 0.0, -1.5]) - 20.0 * v)
        p.step()
    touching, force = p.tool_contact()
    assert touching
    assert 1.2 < force < 1.8  # balances the 1.5 N push
    assert p.tool_in_surface()
    assert abs(p.tool_on_surface()[2]) < 0.15  # the tip is on the paper (mm)


def test_bad_arguments_name_the_problem():
    p = ArmPhysics()
    with pytest.raises(ValueError, match="shape"):
        p.set_joint_targets([0.0, 1.0])
    with pytest.raises(ValueError, match="mode"):
        p.set_mode("limp")
    with pytest.raises(ValueError, match="positive integer"):
        p.step(0)
