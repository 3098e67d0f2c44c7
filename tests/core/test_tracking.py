"""The Jacobian tracker (eq. 30-38) and the rehearsal that uses it, on the real MuJoCo arm."""

import numpy as np

from isac_arch.agents.rehearsal import rehearse
from isac_arch.loops.reactive import SafetyLimits, check_safety
from isac_arch.loops.tracking import _inv3
from isac_arch.body import load_body
from isac_arch.body.physics import BodyPhysics

ISAC = load_body("isac")
HOME_Q = np.asarray(ISAC.home)


def ArmPhysics() -> BodyPhysics:
    return BodyPhysics(ISAC)


def test_inverse_3x3_matches_lapack():
    rng = np.random.default_rng(0)
    for _ in range(20):
        J = rng.normal(size=(3, 6))
        A = J @ J.T + 1e-6 * np.eye(3)
        assert np.allclose(_inv3(A), np.linalg.inv(A), rtol=1e-9, atol=1e-12)


def test_tracker_follows_a_fast_line_above_the_page_within_half_a_millimetre():
    ph = ArmPhysics()
    ph.reset(HOME_Q)
    p0 = ph.tool_position()
    t = np.arange(0, 1.0, 0.01)
    s = 10 * t**3 - 15 * t**4 + 6 * t**5  # minimum jerk, peak speed ~0.1 m/s over 60 mm
    tip = p0 + np.outer(s, [0.06, 0.0, 0.0])
    out = rehearse(ArmPhysics(), HOME_Q, {"t": t, "q": np.repeat(HOME_Q[None], len(t), 0), "tip": tip})
    assert out["problems"] == []
    assert out["tracking_rms_mm"] < 0.5
    assert np.linalg.norm(out["arrays"]["tip"][-1] - tip[-1]) < 1e-3
    assert not out["arrays"]["contact"].any()  # 4.6 mm above the paper: the tip never touched it


def test_rehearsal_reports_a_plan_into_the_table():
    ph = ArmPhysics()
    ph.reset(HOME_Q)
    p0 = ph.tool_position()
    t = np.arange(0, 1.0, 0.01)
    tip = p0 + np.outer(t, [0.0, 0.0, -0.06])  # 60 mm down: through paper and table
    out = rehearse(ArmPhysics(), HOME_Q, {"t": t, "q": np.repeat(HOME_Q[None], len(t), 0), "tip": tip})
    assert any("touch table" in p or "reactive loop would stop" in p for p in out["problems"]), out["problems"]


def test_safety_limits():
    lim = np.array([[-1.0, 1.0]] * 6)
    L = SafetyLimits(force_limit_n=10, wrench_limit_n=50, joint_margin_rad=0.05)
    assert check_safety(L, q=np.zeros(6), joint_limits=lim, contact_force=5.0) is None
    assert "contact force" in check_safety(L, contact_force=12.0)
    assert "wrist force" in check_safety(L, wrist_force=np.array([60.0, 0, 0]))
    assert "joint 2" in check_safety(L, q=np.array([0, 0, 0.97, 0, 0, 0]), joint_limits=lim)


def test_a_force_over_its_limit_stops_only_in_two_steps_in_a_row_and_a_joint_at_once():
    from isac_arch.loops.reactive import SpikeFilter

    f = SpikeFilter()
    force, joint = "contact force 16.00 N above the limit 15.00 N", "joint 2 at 1.000 rad is within 0.02 rad"
    assert f(force) is None and f(None) is None and f(force) is None  # one-step spikes, apart
    assert f(force) == force  # the second in a row stops
    assert SpikeFilter()(joint) == joint
