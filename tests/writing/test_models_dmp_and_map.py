"""DMP and LatentToJoint on real demonstrations (Pinocchio IK)."""

import json
from functools import lru_cache

import numpy as np
import pytest

from isac_handwriting.models import DMP, LatentToJoint, MotionModel, reconstruction_error_vs_R
from isac_handwriting.models._demo_data import sim_demonstration

from digit_data import held_out_records  # the shipped fixture, or the large shared sample when present


@lru_cache(maxsize=1)
def demos(n: int = 30):
    digs = held_out_records(n, step=13)
    return [(d["label"], *sim_demonstration(d)) for d in digs]


@lru_cache(maxsize=1)
def smooth_trajectories():
    # the DMP is fitted to the motion model's reconstruction, which is what it sees in the pipeline
    out = []
    for label, t, theta, pen, xy in demos()[:12]:
        out.append((label, t, MotionModel.learn(t, theta).reconstruct(t)))
    return out


def test_dmp_reaches_goal_and_reproduces_demonstration():
    errs = []
    for label, t, Y in smooth_trajectories():
        dmp = DMP().fit(t, Y)
        tt, Yg = dmp.generate()
        assert Yg.shape == Y.shape
        assert np.abs(Yg[-1] - Y[-1]).max() < 1e-2, label
        _, Ys = dmp.generate(settle=dmp.tau_)  # the attractor pulls it onto the goal
        # measured worst case 1.2e-3 rad: the demonstrations end moving (see the report)
        assert np.abs(Ys[-1] - Y[-1]).max() < 2e-3, label
        errs.append(np.abs(Yg - Y).max())
        np.testing.assert_array_almost_equal(Yg, Y, decimal=1)
    # measured: median max-error 0.008 rad, worst 0.02 rad over 12 held-out digits
    assert np.median(errs) < 0.01, errs


def test_goal_equal_to_start_works():
    label, t, Y = smooth_trajectories()[0]
    dmp = DMP().fit(t, Y)
    start = Y[0]
    tt, Yg = dmp.generate(goal=start, settle=dmp.tau_)
    assert np.all(np.isfinite(Yg))
    assert np.abs(Yg[-1] - start).max() < 1e-3
    # the shape is kept: forcing term not killed (the movement still moves)
    assert np.ptp(Yg, axis=0).max() > 0.5 * np.ptp(Y, axis=0).max()
    # a closed demonstration (y0 == g exactly) is learned and reproduced
    Yc = Y.copy()
    Yc += np.linspace(0, 1, len(Y))[:, None] * (Y[0] - Y[-1])[None, :]
    dc = DMP().fit(t, Yc)
    assert np.array_equal(dc.g_, dc.y0_) or np.abs(dc.g_ - dc.y0_).max() < 1e-12
    _, Yr = dc.generate()
    # closing the demonstration costs nothing: it is reproduced as well as the open one (measured: both
    # within 0.019 rad at worst over the first 12 digits of the fixture and of the large sample)
    e_open = np.abs(dmp.generate()[1] - Y).max()
    e_closed = np.abs(Yr - Yc).max()
    assert e_closed <= 1.2 * e_open + 1e-3 and e_closed < 0.03, (e_closed, e_open)
    _, Ys = dc.generate(scale=2.0)
    np.testing.assert_allclose(Ys - Yc[0], 2.0 * (Yr - Yc[0]), atol=1e-9)


def test_rk4_beats_euler_at_the_same_dt():
    label, t, Y = smooth_trajectories()[1]
    ref = DMP(integrator="rk4").fit(t, Y).generate(n_steps=20 * (len(t) - 1))[1][::20]
    e_rk4 = np.abs(DMP(integrator="rk4").fit(t, Y).generate()[1] - ref).max()
    e_eul = np.abs(DMP(integrator="euler").fit(t, Y).generate()[1] - ref).max()
    assert e_rk4 < 0.1 * e_eul, (e_rk4, e_eul)


def test_temporal_and_spatial_scaling():
    label, t, Y = smooth_trajectories()[2]
    dmp = DMP().fit(t, Y)
    n = len(t) - 1
    t1, Y1 = dmp.generate(n_steps=n)
    t2, Y2 = dmp.generate(n_steps=n, duration=2 * dmp.tau_)
    np.testing.assert_allclose(t2, 2 * t1, rtol=1e-12)
    np.testing.assert_allclose(Y2, Y1, atol=1e-10)  # same path, twice as slow
    _, Y3 = dmp.generate(scale=0.5)
    np.testing.assert_allclose(Y3 - Y1[0], 0.5 * (Y1 - Y1[0]), atol=1e-10)
    new_start = Y[0] + 0.05
    _, Y4 = dmp.generate(start=new_start)
    np.testing.assert_allclose(Y4[0], new_start)
    _, Y4 = dmp.generate(start=new_start, settle=dmp.tau_)
    assert np.abs(Y4[-1] - (new_start + Y[-1] - Y[0])).max() < 1e-3


def test_bad_integrator_lists_the_choices():
    t = np.linspace(0, 1, 50)
    Y = np.column_stack([np.sin(t), np.cos(t)])
    with pytest.raises(ValueError, match=r"'integrator' must be one of 'euler', 'rk4'; got 'rk45'"):
        DMP(integrator="rk45").fit(t, Y)


def test_dmp_state_round_trip_is_bit_identical():
    label, t, Y = smooth_trajectories()[3]
    dmp = DMP().fit(t, Y)
    p, a = dmp.to_state()
    back = DMP.from_state(json.loads(json.dumps(p)), a)
    assert np.array_equal(back.generate(goal=Y[0], scale=1.3)[1], dmp.generate(goal=Y[0], scale=1.3)[1])


def test_reconstruction_error_decreases_with_R():
    rows = []
    for label, t, theta, pen, xy in demos()[:20]:
        mm = MotionModel.learn(t, theta)
        rows.append([e for _, e in reconstruction_error_vs_R(mm.gp.predict(t), theta)])
    med = np.median(np.array(rows), axis=0)
    assert med[0] > 3 * med[3]  # R=4 vs R=25
    assert med[3] < 0.005  # R=25 under 0.005 rad RMS
    assert med[-1] < med[3]


def test_map_validation_and_round_trip():
    x = np.random.default_rng(0).uniform(size=(80, 2))
    th = np.column_stack([np.sin(3 * x[:, 0]), x[:, 1] ** 2, x.sum(1)])
    with pytest.raises(ValueError, match="perfect square"):
        LatentToJoint(n_basis=24).fit(x, th)
    est = LatentToJoint(n_basis=36).fit(x, th)
    with pytest.raises(ValueError, match="X has 1 features, but LatentToJoint is expecting 2"):
        est.predict(x[:, :1])
    assert np.sqrt(np.mean((est.predict(x) - th) ** 2)) < 0.01
    p, a = est.to_state()
    z = np.random.default_rng(1).uniform(size=(40, 2))
    assert np.array_equal(LatentToJoint.from_state(json.loads(json.dumps(p)), a).predict(z), est.predict(z))
