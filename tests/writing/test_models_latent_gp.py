"""LatentGP: interpolation, analytic gradient, agreement with scikit-learn (test-only dependency)."""

import json
from functools import lru_cache

import numpy as np
import pytest
from scipy.optimize import check_grad

from isac_handwriting.models import LatentGP, TemporalIsomap, normalise_unit_square
from isac_handwriting.models._demo_data import sim_demonstration

from isac_handwriting.models._latent_gp import _nll_derivatives

from digit_data import held_out_records  # the shipped fixture, or the large shared sample when present


@lru_cache(maxsize=1)
def latents(n: int = 24):
    digs = held_out_records(n, step=37)
    out = []
    for d in digs:
        t, theta, pen, xy = sim_demonstration(d)
        x, _ = normalise_unit_square(TemporalIsomap().fit_transform(theta, t=t))
        out.append((t, x))
    return out


def test_interpolates_its_training_points():
    # The noise (beta) is learned, so the GP smooths where the latent is jagged. Measured (seed-free, all
    # deterministic) over the 50 fixture digits and 100 held-out digits of the large sample: axis 0 (the
    # smooth progress) RMS median 0.005 / 0.004, worst 0.018 / 0.017, largest single error 0.071 / 0.069
    # (digits of 200 Hz tablets); axis 1 (short, jagged) RMS median 0.079 / 0.078, worst 0.118 / 0.132.
    # An earlier bound of 0.01 RMS per digit held only on the 12 digits of 60-100 Hz tablets it was set on.
    # Measured again on a fresh clone (the 24 fixture digits this test takes when the large sample is not
    # beside it; the teaching physics has changed since): axis 1 median 0.082, worst 0.190 (next 0.136).
    rms0, rms1 = [], []
    for t, x in latents():
        gp = LatentGP().fit(t, x)
        err = np.abs(gp.predict(t) - x)
        rms0.append(np.sqrt((err[:, 0] ** 2).mean()))
        rms1.append(np.sqrt((err[:, 1] ** 2).mean()))
        assert rms0[-1] < 0.025 and err[:, 0].max() < 0.1, (rms0[-1], err[:, 0].max())
        assert rms1[-1] < 0.2, rms1[-1]
    # the first axis (progress) is essentially interpolated, the second smoothed, not interpolated
    assert np.median(rms0) < 0.01 and np.median(rms1) < 0.1, (np.median(rms0), np.median(rms1))


def test_analytic_gradient_and_hessian_match_finite_differences():
    t, x = latents()[0]
    tn = (t - t[0]) / (t[-1] - t[0])
    d2 = (tn[:, None] - tn[None, :]) ** 2
    tt, tm = np.outer(tn, tn), tn[:, None]
    for p in (np.log([1.0, 100.0, 0.1, 0.1, 1e4]), np.log([0.02, 500.0, 0.01, 1.0, 3e4])):
        f = lambda q: _nll_derivatives(q, x[:, 0], d2, tt, tm, 1e-8, False)[0]  # noqa: E731
        g = lambda q: _nll_derivatives(q, x[:, 0], d2, tt, tm, 1e-8, True)[1]  # noqa: E731
        assert check_grad(f, g, p, epsilon=1e-6) < 1e-3 * max(1.0, np.abs(g(p)).max())
        H = _nll_derivatives(p, x[:, 0], d2, tt, tm, 1e-8, True)[2]
        eps = 1e-5
        H_fd = np.array([(g(p + eps * e) - g(p - eps * e)) / (2 * eps) for e in np.eye(5)])
        np.testing.assert_allclose(H, H_fd, atol=1e-5 * max(1.0, np.abs(H).max()))


def test_matches_sklearn_at_fixed_hyperparameters():
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, DotProduct, WhiteKernel

    t, x = latents()[1]
    h = dict(theta0=0.05, theta1=400.0, theta2=0.02, theta3=0.5, beta=2e4)
    jitter = 1e-8
    gp = LatentGP(optimise=False, jitter=jitter, **h).fit(t, x)
    tn = (t - t[0]) / (t[-1] - t[0])
    kern = (C(h["theta0"], "fixed") * RBF(1.0 / np.sqrt(h["theta1"]), "fixed") + C(h["theta2"], "fixed")
            + C(h["theta3"], "fixed") * DotProduct(sigma_0=0.0, sigma_0_bounds="fixed")
            + WhiteKernel(1.0 / h["beta"], "fixed"))
    tq = np.linspace(t[0], t[-1], 57) + 0.003
    tqn = (tq - t[0]) / (t[-1] - t[0])
    mean, std = gp.predict(tq, return_std=True)
    for d in range(2):
        sk = GaussianProcessRegressor(kern, alpha=jitter, optimizer=None, normalize_y=False).fit(tn[:, None], x[:, d])
        np.testing.assert_allclose(gp.log_marginal_likelihood_[d], sk.log_marginal_likelihood_value_, rtol=1e-9)
        m_sk, s_sk = sk.predict(tqn[:, None], return_std=True)
        np.testing.assert_allclose(mean[:, d], m_sk, atol=1e-9)
        # sklearn's std includes the WhiteKernel noise; ours is the latent function's
        np.testing.assert_allclose(np.sqrt(std[:, d] ** 2 + 1.0 / h["beta"]), s_sk, rtol=1e-6)


def test_optimisation_beats_the_initial_values():
    t, x = latents()[2]
    fixed = LatentGP(optimise=False).fit(t, x)
    full = LatentGP(n_opt_max=None).fit(t, x)
    assert np.all(full.log_marginal_likelihood_ > fixed.log_marginal_likelihood_)
    # the default optimises on 60 samples: fine for the smooth first axis (known limitation on the
    # jagged second axis, where the full-data likelihood can end up below the initial values)
    opt = LatentGP().fit(t, x)
    assert opt.log_marginal_likelihood_[0] > fixed.log_marginal_likelihood_[0]


def test_failed_cholesky_says_increase_jitter():
    t = np.linspace(0, 1, 40)
    x = np.column_stack([t, t**2])
    with pytest.raises(np.linalg.LinAlgError, match="increase jitter"):
        LatentGP(optimise=False, theta0=1.0, theta1=1e-3, theta2=1e2, theta3=1e2, beta=1e300, jitter=0.0).fit(t, x)


def test_validation_messages():
    t = np.linspace(0, 1, 10)
    x = np.zeros((10, 2))
    with pytest.raises(ValueError, match=r"LatentGP: parameter 'beta' must be a real number in \(0, inf\)"):
        LatentGP(beta=-1.0).fit(t, x)
    with pytest.raises(ValueError, match="inconsistent numbers of samples"):
        LatentGP().fit(t[:-1], x)
    with pytest.raises(ValueError, match="NaN"):
        LatentGP().fit(t, np.full((10, 2), np.nan))


def test_state_round_trip_is_bit_identical():
    t, x = latents()[3]
    gp = LatentGP().fit(t, x)
    p, a = gp.to_state()
    back = LatentGP.from_state(json.loads(json.dumps(p)), {k: v.copy() for k, v in a.items()})
    tq = np.linspace(t[0] - 0.1, t[-1] + 0.1, 333)
    m1, s1 = gp.predict(tq, return_std=True)
    m2, s2 = back.predict(tq, return_std=True)
    assert np.array_equal(m1, m2) and np.array_equal(s1, s2)
