"""The teaching session's fast paths (issue #26) against the plain ones they replace: the same numbers."""

import numpy as np
import pinocchio as pin
import pytest

from isac_arch.body import kinematics as kin
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.teaching import TeachingSession, UnreachablePathError, check_reachable
from isac_arch.skills import TeachingPath


def _bodies():
    names = [None]
    try:
        BodyPhysics.of("arm7")
        names.append("arm7")
    except Exception:  # the seven-joint body is a package of its own; without it the default body is checked
        pass
    return names


def _stroke(physics: BodyPhysics, duration_s: float = 0.3) -> TeachingPath:
    """A short pressed stroke on the surface at the middle of the body's reach, on the physics grid."""
    x0, y0, x1, y1 = physics.spec.surface().reach_mm
    t = np.arange(int(duration_s / physics.timestep) + 1) * physics.timestep
    s = t / t[-1]
    xyz = np.c_[(x0 + x1) / 2 + 20.0 * s, (y0 + y1) / 2 + 5.0 * np.sin(np.pi * s), np.where(s < 0.2, 5.0, 0.0)]
    return TeachingPath(t=t, tip=physics.surface_to_world(xyz), press=(s >= 0.2).astype(float))


@pytest.mark.parametrize("body", _bodies())
def test_the_batched_tool_chain_is_pinocchios_kinematics(body):
    physics = BodyPhysics.of(body)
    model = kin.build_model(physics.spec)
    data = model.createData()
    chain = kin._ToolChain.of(model)
    assert chain is not None
    q = np.random.default_rng(0).uniform(model.lowerPositionLimit, model.upperPositionLimit, size=(40, model.nq))
    p, R, J = chain.placement_and_jacobian(q)
    for i, qi in enumerate(q):
        oMf = kin.tool_placement(model, data, qi)
        np.testing.assert_allclose(p[i], oMf.translation, atol=1e-12)
        np.testing.assert_allclose(R[i], oMf.rotation, atol=1e-12)
        np.testing.assert_allclose(J[i], kin.tool_jacobian(model, data, qi), atol=1e-12)


def test_batched_ik_is_the_scalar_solver_row_by_row_and_reports_what_it_cannot_reach():
    physics = BodyPhysics.of()
    model = kin.build_model(physics.spec)
    data = model.createData()
    R0, p0, q0 = physics.tool_rotation(), physics.tool_position(), physics.qpos
    rng = np.random.default_rng(1)
    targets = p0 + rng.uniform(-0.03, 0.03, size=(12, 3))
    targets[5] = p0 + np.array([0.0, 0.0, 3.0])  # 3 m above: out of reach
    q, res = kin.inverse_kinematics_batch(model, data, targets, R0, q0, tol=1e-8, max_iter=50)
    for i, x in enumerate(targets):
        if i == 5:
            with pytest.raises(kin.InverseKinematicsError) as exc:
                kin.inverse_kinematics(model, data, pin.SE3(R0, x), q0, tol=1e-8, max_iter=50)
            assert res[i] >= 1e-8 and res[i] == pytest.approx(exc.value.residual, rel=1e-6)
            continue
        np.testing.assert_allclose(q[i], kin.inverse_kinematics(model, data, pin.SE3(R0, x), q0, tol=1e-8,
                                                                max_iter=50), atol=1e-9)
        assert res[i] < 1e-8


def test_ik_along_a_path_is_the_warm_started_continuation():
    physics = BodyPhysics.of()
    model = kin.build_model(physics.spec)
    data = model.createData()
    path = _stroke(physics, 0.5)
    R0, q = physics.tool_rotation(), physics.qpos
    qp, res = kin.inverse_kinematics_path(model, data, path.tip, R0, q, tol=1e-8, max_iter=100)
    assert np.all(res < 1e-8)
    for i in range(0, len(path.tip), 7):  # a loop warm-started from the answer before, as the check used to run
        q = kin.inverse_kinematics(model, data, pin.SE3(R0, path.tip[i]), q, tol=1e-8, max_iter=100)
        np.testing.assert_allclose(qp[i], q, atol=1e-7)


@pytest.mark.parametrize("body", _bodies())
def test_advance_is_the_same_steps_as_step_by_step(body):
    runs = []
    for chunked in (False, True):
        physics = BodyPhysics.of(body)
        model = kin.build_model(physics.spec)
        session = TeachingSession(physics, _stroke(physics), sample_hz=100.0, model=model)
        if chunked:
            while session.advance(37):  # chunks that do not line up with the encoder's samples
                pass
        else:
            while session.step():
                pass
        ep = session.finish()
        runs.append((ep, physics.qpos, physics.tool_position()))
    (a, qa, xa), (b, qb, xb) = runs
    assert len(a.t) == len(b.t) > 20
    np.testing.assert_allclose(b.q, a.q, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(b.contact, a.contact)
    np.testing.assert_allclose(b.force, a.force, rtol=0.0, atol=1e-9)
    assert b.contact.any()  # the stroke was pressed: the encoders saw the surface
    np.testing.assert_allclose(qb, qa, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(xb, xa, rtol=0.0, atol=1e-12)  # the state's queries match after advance


def test_advance_observes_the_recorded_steps_and_leaves_a_consistent_state():
    physics = BodyPhysics.of()
    session = TeachingSession(physics, _stroke(physics), model=kin.build_model(physics.spec))
    seen = []
    ran = session.advance(10**9, observe=lambda ph: seen.append(ph.tool_position()))
    assert ran == len(session.world) and session.done and session.advance(5) == 0
    assert len(seen) == session.n_rec
    # the last observed pose is the state the last step started from; afterwards the queries match the state
    model = kin.build_model(physics.spec)
    np.testing.assert_allclose(physics.tool_position(), kin.tool_position(model, model.createData(), physics.qpos),
                               atol=1e-9)


def test_an_unreachable_path_is_refused_before_anything_moves():
    physics = BodyPhysics.of()
    path = _stroke(physics)
    far = TeachingPath(t=path.t, tip=path.tip + np.array([0.0, 0.0, 2.0]) * (path.t[:, None] > 0.15),
                       press=path.press)
    q0 = physics.qpos
    with pytest.raises(UnreachablePathError, match="unreachable") as exc:
        TeachingSession(physics, far)
    with pytest.raises(UnreachablePathError) as exc2:
        check_reachable(physics, far)
    assert exc.value.index == exc2.value.index  # the session's check, in its joint path's pass, names the same point
    assert far.t[exc.value.index] > 0.15
    np.testing.assert_array_equal(physics.qpos, q0)
    assert physics.mode == "position"


def test_the_hand_holds_the_tool_through_a_soft_weld_and_the_wrist_feels_it():
    physics = BodyPhysics.of()
    assert not physics.holding and physics.model.nmocap == 1  # added at load, released
    physics.teach_mode()
    physics.step(10)
    alone = physics.wrench()  # what the wrist carries of the tool's own weight
    physics.hold_tool()
    assert physics.holding
    x0 = physics.tool_position()
    physics.step(50)
    np.testing.assert_allclose(physics.tool_position(), x0, atol=1e-6)  # held where it was taken
    assert np.linalg.norm(physics.wrench()[:3] - alone[:3]) < 0.1  # gravity compensated: the hand carries nothing
    physics.move_hand(x0 + [0.001, 0.0, 0.0])
    physics.step(2)
    assert np.linalg.norm(physics.wrench()[:3] - alone[:3]) > 1.0  # the hand pulls: the wrist's sensor feels it
    moved = physics.tool_position() - x0
    assert 0.0 < moved[0] < 0.001  # on its way, not teleported
    physics.step(100)
    np.testing.assert_allclose(physics.tool_position(), x0 + [0.001, 0.0, 0.0], atol=2e-5)
    physics.clear_applied()  # lets go
    assert not physics.holding
    x1 = physics.tool_position()
    physics.move_hand(x1 + [0.01, 0.0, 0.0])
    physics.step(50)
    assert np.linalg.norm(physics.tool_position() - x1) < 1e-4


def test_the_tool_contact_sensor_is_the_contact_list():
    physics = BodyPhysics.of()
    path = _stroke(physics)
    session = TeachingSession(physics, path, model=kin.build_model(physics.spec))
    seen = []

    def compare(ph: BodyPhysics) -> None:
        fast = (ph.tool_contact(), ph.tool_in_surface(), ph.tool_touches())
        adr, ph._tc_adr = ph._tc_adr, None  # the contacts' list, one by one
        try:
            slow = (ph.tool_contact(), ph.tool_in_surface())
        finally:
            ph._tc_adr = adr
        seen.append((fast, slow))

    session.advance(10**9, observe=compare)
    assert any(slow[0][0] for _, slow in seen) and not all(slow[1] for _, slow in seen)
    for (c, i, t), (c2, i2) in seen:
        assert c[0] == c2[0] and i == i2 and t == (c2[0] or i2)
        assert c[1] == pytest.approx(c2[1], abs=1e-12)
    xy = physics.tool_xy_on_surface()
    np.testing.assert_allclose(xy, physics.tool_on_surface()[:2], atol=1e-9)


@pytest.mark.parametrize("grip", ["hand", "wrench"])
def test_both_grips_drag_the_tool_along_the_stroke(grip, monkeypatch):
    monkeypatch.setattr(TeachingSession, "grip", grip)
    physics = BodyPhysics.of()
    model = kin.build_model(physics.spec)
    path = _stroke(physics)
    session = TeachingSession(physics, path, model=model)
    assert session.hand == (grip == "hand")
    session.advance(10**9)
    ep = session.finish()
    assert not physics.holding  # let go at the end
    tip = kin.tool_position(model, model.createData(), ep.q)
    err = np.linalg.norm(tip - ep.teacher_tip, axis=1)
    # the stroke steps down 5 mm at once onto the surface: from the third sample after that on, within half a mm
    # of the teacher's point, and on the surface
    pressed = np.flatnonzero(ep.teacher_press > 0.99)[3:]
    assert pressed.size > 15
    assert err[pressed].max() < 5e-4
    assert ep.contact[pressed].all()


def test_a_bad_grip_is_refused(monkeypatch):
    monkeypatch.setattr(TeachingSession, "grip", "glue")
    physics = BodyPhysics.of()
    with pytest.raises(ValueError, match="grip must be"):
        TeachingSession(physics, _stroke(physics))


def test_a_long_advance_held_by_the_hand_is_one_rollout_of_the_same_steps():
    runs = []
    for whole in (False, True):
        physics = BodyPhysics.of()
        session = TeachingSession(physics, _stroke(physics), sample_hz=100.0, model=kin.build_model(physics.spec))
        assert session.hand
        tracks = []
        if whole:  # one rollout (in C)
            assert session.advance(10**9, track=lambda *a: tracks.append(a)) == len(session.world)
        else:  # a step at a time, in Python, the track read from the physics after each
            while session.advance(1, track=lambda *a: tracks.append(a)):
                pass
        ep = session.finish()
        t, touching, xyz = (np.concatenate([tr[i] for tr in tracks]) for i in range(3))
        runs.append((ep, physics.qpos, physics.tool_position(), t, touching, xyz))
    (a, qa, xa, ta, ca, pa), (b, qb, xb, tb, cb, pb) = runs
    assert len(a.t) == len(b.t) > 20
    np.testing.assert_array_equal(b.q, a.q)  # bit for bit
    np.testing.assert_array_equal(b.contact, a.contact)
    np.testing.assert_allclose(b.force, a.force, rtol=0.0, atol=1e-12)
    assert b.extra == a.extra
    np.testing.assert_array_equal(qb, qa)
    np.testing.assert_allclose(xb, xa, rtol=0.0, atol=1e-15)
    # the tool's track: every recorded step, the same states
    assert len(tb) == len(ta) == len(_stroke(BodyPhysics.of()).t)
    np.testing.assert_allclose(tb, ta, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(cb, ca)
    assert cb.any() and not cb.all()
    np.testing.assert_allclose(pb, pa, rtol=0.0, atol=1e-9)


def test_a_physics_without_the_hand_teaches_with_the_wrench():
    physics = BodyPhysics.of(hand=False)
    assert not physics.has_hand and physics.model.nmocap == 0 and not physics.holding
    with pytest.raises(ValueError, match="without a hand"):
        physics.hold_tool()
    session = TeachingSession(physics, _stroke(physics), model=kin.build_model(physics.spec))
    assert not session.hand
    session.advance(10**9)
    ep = session.finish()
    assert ep.contact[np.flatnonzero(ep.teacher_press > 0.99)[3:]].all()
    physics.clear_applied()  # nothing to let go of: no error
