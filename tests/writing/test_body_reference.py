"""The knowledge model's reference comes from the body's kinematics: any body, any number of joints.

The skill aligns the knowledge model (MDS of the joint samples) with ``body_reference(body)``, the joint-space
directions of the surface's axes for the motion that keeps the tool's orientation (models/_reference.py). On the
ISAC arm it is the reference the first calibration fitted from 1,000 demonstrations; on arm7 (seven joints), where
no calibration was ever made, a digit taught through the arm must come out upright and be read as written.
"""

from __future__ import annotations

import numpy as np
import pytest

from isac_arch.body import discover_bodies
from isac_arch.body import kinematics as kin
from isac_handwriting.models import body_reference, reference_from_jacobian

BODIES = discover_bodies()


def _surface_jacobian(spec, q):
    model = kin.build_model(spec)
    J = kin.tool_jacobian(model, model.createData(), q)
    R = kin.surface_placement(spec).rotation
    return np.vstack((R.T @ J[:3], R.T @ J[3:]))


@pytest.mark.parametrize("name", sorted(BODIES))
def test_joint_motion_along_the_surface_maps_back_to_it(name):
    """Xc @ reference = U for the joint motion P U that moves the tool by U along the surface, orientation held."""
    spec = BODIES[name]
    ref = body_reference(spec)
    assert ref.shape == (spec.n_joints, 2)
    Js = _surface_jacobian(spec, np.asarray(spec.home))
    P = np.linalg.pinv(Js)[:, :2]
    np.testing.assert_allclose(P.T @ ref, np.eye(2), atol=1e-9)
    # the motion P u moves the tool along the surface only, its orientation and height held
    np.testing.assert_allclose(Js @ P, np.vstack((np.eye(2), np.zeros((4, 2)))), atol=1e-9)


@pytest.mark.parametrize("name", sorted(BODIES))
def test_the_reference_aligns_a_small_digit_drawn_by_ik_upright(name):
    """A 20 mm 'L' drawn at home by IK (orientation held) comes out as drawn, not mirrored or turned."""
    from isac_handwriting.models import KnowledgeModel

    spec = BODIES[name]
    model = kin.build_model(spec)
    data = model.createData()
    oMs = kin.surface_placement(spec)
    home = np.asarray(spec.home)
    oMt = kin.tool_placement(model, data, home)
    s = np.linspace(0, 1, 40)
    uv = np.r_[np.c_[np.zeros(40), 0.02 * (1 - s)], np.c_[0.012 * s, np.zeros(40)]]  # down, then right (m)
    q, out = home, []
    import pinocchio as pin

    for u in uv:
        target = pin.SE3(oMt.rotation, oMt.translation + oMs.rotation @ np.r_[u - uv.mean(0), 0.0])
        q = kin.inverse_kinematics(model, data, target, q0=q)
        out.append(q)
    km = KnowledgeModel.learn(np.array(out), reference=body_reference(spec), align="linear")
    Y = km.embedding01_
    drawn = (uv - uv.min(0)) / np.ptp(uv, axis=0).max()
    assert np.abs(Y - (drawn - drawn.mean(0) + Y.mean(0))).max() < 0.05


def test_a_singular_jacobian_is_refused_naming_it():
    with pytest.raises(ValueError, match=r"shape \(6, n_joints\)"):
        reference_from_jacobian(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="rank 1"):
        reference_from_jacobian(np.r_[np.eye(1, 6), np.zeros((5, 6))])


@pytest.mark.skipif("arm7" not in BODIES, reason="the arm7 body (isac-body-arm7) is not installed")
def test_clear_digits_taught_through_arm7_are_labelled_right():
    """The demo's digits (the most typical OK-quality one of each, writers the templates never saw), taught
    through the seven-joint arm and learned by the skill of that body, are each labelled as written."""
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.skills import Episode
    from isac_handwriting.teacher import typical
    from isac_handwriting.strokes import load_characters, teacher_path
    from isac_skill_writing.skill import WritingSkill
    from isac_handwriting.teaching import reach_centre_mm, teach

    ph = BodyPhysics.of("arm7")
    skill = WritingSkill({"use_tesseract": False}, body=ph.spec)
    seen = skill.recogniser.training_writers
    digits = [d for d in load_characters() if d.writer not in seen and d.quality == "OK"]
    at = reach_centre_mm(ph.spec)
    got = {}
    for lab in "0378":  # round, straight, two-bowled: the orientation and the aspect both matter
        d = typical([d for d in digits if d.label == lab])
        ph.reset()
        ep = teach(ph, teacher_path(d, at=at))
        learned = skill.learn(Episode(id=d.id, kind="demonstration", meta={},
                                      arrays={"theta": ep.theta(), "contact": ep.contact, "force": ep.force}))
        got[lab] = learned.label
    assert got == {lab: lab for lab in got}, got
