"""The learning models are scikit-learn estimators: scikit-learn's own checks, clone, params, NotFittedError.

``check_estimator`` runs in full on the embeddings and the RBF map; the models of one movement in time (the
DMP, the motion model) declare the checks that cannot apply to them, each with why
(:data:`TIME_SERIES_EXPECTED_FAILURES`), and so does the GP (a 1-D array of time stamps is its ordinary
input, so the two checks that want 1-D input refused do not apply). A check that fails for another reason,
or a declared one that starts passing, fails the test.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from sklearn.base import clone, is_classifier, is_regressor
from sklearn.exceptions import NotFittedError as SkNotFittedError
from sklearn.utils.estimator_checks import check_estimator

from isac_handwriting.models import (
    DMP, KnowledgeModel, LatentGP, LatentToJoint, MotionModel, NotFittedError, SpatialIsomap, TemporalIsomap)
from isac_handwriting.models._validation import TIME_SERIES_EXPECTED_FAILURES

_GP_1D = ("the GP's input is time, and time stamps of shape (n_samples,) are its ordinary input (read as one "
          "column), so a 1-D X is not refused")
EXPECTED = {
    "SpatialIsomap": {},
    "TemporalIsomap": {},
    "LatentToJoint": {},
    "KnowledgeModel": {},
    "LatentGP": {"check_fit1d": _GP_1D, "check_fit2d_predict1d": _GP_1D},
    "DMP": TIME_SERIES_EXPECTED_FAILURES,
    "MotionModel": TIME_SERIES_EXPECTED_FAILURES,
}
ESTIMATORS = [SpatialIsomap(), TemporalIsomap(), LatentToJoint(), KnowledgeModel(), LatentGP(),
              DMP(n_basis=10), MotionModel(dmp_basis=10)]


@pytest.mark.parametrize("est", ESTIMATORS, ids=lambda e: type(e).__name__)
def test_check_estimator(est):
    expected = EXPECTED[type(est).__name__]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        results = check_estimator(est, expected_failed_checks=expected, on_fail=None)
    failed = sorted({r["check_name"] for r in results if r["status"] == "failed"})
    xfail = {r["check_name"] for r in results if r["status"] == "xfail"}
    assert failed == [], f"{type(est).__name__}: scikit-learn checks failed: {failed}"
    # a declared failure must still be one (else the declaration is stale: remove it)
    assert xfail == set(expected), f"declared but passing: {sorted(set(expected) - xfail)}"
    assert sum(r["status"] == "passed" for r in results) >= 20


def test_kinds_params_and_clone():
    assert is_regressor(LatentGP()) and is_regressor(LatentToJoint()) and is_regressor(DMP())
    assert is_regressor(MotionModel())
    iso = SpatialIsomap(n_neighbors=12, align="linear")
    assert iso.get_params()["n_neighbors"] == 12
    c = clone(iso.set_params(n_neighbors=9))
    assert c.get_params() == iso.get_params() and c is not iso and not hasattr(c, "embedding_")
    mm = clone(MotionModel(s=3, gp_kwargs={"n_restarts": 0}))
    assert mm.get_params()["s"] == 3 and mm.get_params()["gp_kwargs"] == {"n_restarts": 0}
    assert "SpatialIsomap(align='linear', n_neighbors=9)" == repr(iso)


def test_one_not_fitted_error_scikit_learns():
    assert NotFittedError is SkNotFittedError
    for est, call in ((SpatialIsomap(), lambda e: e.transform(np.zeros((3, 6)))),
                      (LatentGP(), lambda e: e.predict(np.zeros(3))),
                      (LatentToJoint(), lambda e: e.predict(np.zeros((3, 2)))),
                      (DMP(), lambda e: e.generate()),
                      (MotionModel(), lambda e: e.reconstruct(np.zeros(3))),
                      (KnowledgeModel(), lambda e: e.transform(np.zeros((3, 6))))):
        with pytest.raises(SkNotFittedError):
            call(est)


def test_spatial_isomap_places_new_samples_where_fit_put_them():
    rng = np.random.default_rng(1)
    s = np.linspace(0, 2 * np.pi, 120)
    X = np.column_stack([np.cos(s), np.sin(s), 0.3 * np.cos(2 * s)]) @ rng.normal(size=(3, 6))
    for est in (SpatialIsomap(), SpatialIsomap(n_neighbors=8)):
        est.fit(X)
        np.testing.assert_allclose(est.transform(X), est.embedding_, atol=1e-8)
        # a sample between two training neighbours lands between their embeddings
        mid = est.transform((X[10:11] + X[11:12]) / 2)[0]
        assert np.linalg.norm(mid - (est.embedding_[10] + est.embedding_[11]) / 2) < 0.05 * np.ptp(est.embedding_)
    back = SpatialIsomap.from_state(*est.to_state())
    np.testing.assert_allclose(back.transform(X[:5]), est.transform(X[:5]), atol=1e-10)


def test_learn_is_fit_and_the_old_names_still_read():
    rng = np.random.default_rng(2)
    t = np.linspace(0, 1.2, 90)
    theta = np.column_stack([np.sin(2 * t + k) for k in range(6)]) + 0.01 * rng.normal(size=(90, 6))
    a = MotionModel.learn(t, theta, s=4)
    b = MotionModel(s=4).fit(t, theta)
    np.testing.assert_array_equal(a.reconstruct(t), b.predict(t))
    assert a.gp is a.gp_ and a.x is a.x_ and a.dmp is a.dmp_ and a.t is a.t_
    km = KnowledgeModel.learn(theta, pen_down=np.arange(90) % 7 != 0)
    assert km.isomap is km.isomap_ and km.embedding01_.shape == (77, 2)
    np.testing.assert_allclose(km.transform(theta[np.arange(90) % 7 != 0]), km.embedding01_, atol=1e-8)
    # the skill's DMP calls: keyword constructor, fit(t, Y), generate(...), to_state/from_state
    smooth = np.column_stack([np.sin(2 * t + k) for k in range(3)])
    d = DMP(n_basis=30).fit(t, smooth)
    tg, Y = d.generate(start=smooth[0], scale=1.0, duration=1.2, dt=1.2 / 89)
    assert np.abs(Y[-1] - smooth[-1]).max() < 1e-3
    np.testing.assert_allclose(DMP.from_state(*d.to_state()).predict(t), d.predict(t))
    np.testing.assert_allclose(d.predict(t), Y, atol=1e-9)  # predict is generate at the demonstration's times
