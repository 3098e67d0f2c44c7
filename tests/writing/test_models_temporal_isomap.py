"""TemporalIsomap and normalise_unit_square on real demonstrations (Pinocchio IK)."""

import json
from functools import lru_cache

import numpy as np
import pytest

from isac_handwriting.models import TemporalIsomap, UnitSquareTransform, normalise_unit_square
from isac_handwriting.models._demo_data import sim_demonstration

from digit_data import held_out_records  # the shipped fixture, or the large shared sample when present


@lru_cache(maxsize=1)
def held_out_demos(n: int = 100):
    digs = held_out_records(n, step=10)
    return [(d["label"], *sim_demonstration(d)) for d in digs]


def test_property_2_start_and_end_at_opposite_ends_of_first_axis():
    demos = held_out_demos()
    labels = {d[0] for d in demos}
    assert len(labels) == 10  # every digit is covered
    for label, t, theta, pen, xy in demos:
        x, _ = normalise_unit_square(TemporalIsomap().fit_transform(theta, t=t))
        assert x[0, 0] < 0.02 and x[-1, 0] > 0.98, (label, x[0, 0], x[-1, 0])


def test_zero_and_eight_are_not_closed_by_the_temporal_graph():
    for label, t, theta, pen, xy in held_out_demos():
        if label in "08":
            Y = TemporalIsomap().fit_transform(theta, t=t)
            # start and end are close in joint space but far apart in the embedding
            span = np.ptp(Y[:, 0])
            assert abs(Y[-1, 0] - Y[0, 0]) > 0.98 * span


def test_first_axis_is_arc_length_like():
    # geodesics along time ~ joint-space arc length: axis 0 is monotone where the arm moves
    label, t, theta, pen, xy = held_out_demos()[0]
    Y = TemporalIsomap(s=1).fit_transform(theta, t=t)
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(theta, axis=0), axis=1))])
    r = np.corrcoef(Y[:, 0], arc)[0, 1]
    assert r > 0.99


def test_validation():
    th = np.random.default_rng(0).normal(size=(20, 6))
    t = np.arange(20) * 0.01
    with pytest.raises(ValueError, match=r"'s' must be an int in \[1, inf\]; got 0.5"):
        TemporalIsomap(s=0.5).fit(th, t=t)
    with pytest.raises(ValueError, match="strictly increasing"):
        TemporalIsomap().fit(th, t=t[::-1])
    with pytest.raises(ValueError, match="one entry per sample"):
        TemporalIsomap().fit(th, t=t[:-1])
    th[4, 4] = np.inf
    with pytest.raises(ValueError, match="infinity|NaN"):
        TemporalIsomap().fit(th, t=t)


def test_state_round_trip_is_bit_identical():
    label, t, theta, pen, xy = held_out_demos()[2]
    est = TemporalIsomap(s=7).fit(theta, t=t)
    p, a = est.to_state()
    back = TemporalIsomap.from_state(json.loads(json.dumps(p)), a)
    assert np.array_equal(back.embedding_, est.embedding_) and back.s == 7


def test_normalise_unit_square_per_axis_and_keep_aspect():
    rng = np.random.default_rng(0)
    Y = rng.normal(size=(50, 2)) * [3.0, 0.2] + [5, -1]
    Y01, tf = normalise_unit_square(Y)
    np.testing.assert_allclose(Y01.min(0), 0, atol=1e-15)
    np.testing.assert_allclose(Y01.max(0), 1, atol=1e-15)
    np.testing.assert_allclose(tf.inverse(Y01), Y, atol=1e-12)
    Ya, tfa = normalise_unit_square(Y, keep_aspect=True)
    np.testing.assert_allclose(np.ptp(Ya, 0), np.ptp(Y, 0) / np.ptp(Y, 0).max(), rtol=1e-12)
    np.testing.assert_allclose((Ya.min(0) + Ya.max(0)) / 2, 0.5, atol=1e-12)  # centred
    # a flat axis goes to 0.5, no division by zero
    Yf, _ = normalise_unit_square(np.column_stack([np.arange(5.0), np.ones(5)]))
    assert np.all(Yf[:, 1] == 0.5)
    p, a = tf.to_state()
    assert np.array_equal(UnitSquareTransform.from_state(p, a).apply(Y), Y01)


@pytest.mark.parametrize("n,s", [(3, 5), (12, 5), (40, 1), (41, 3), (257, 5), (300, 7)])
def test_band_geodesics_equal_dijkstra(n, s):
    # the monotone-path recursion with windows is exact: the same distances as Dijkstra on the band graph
    import scipy.sparse
    from scipy.sparse.csgraph import shortest_path

    from isac_handwriting.models._temporal_isomap import _band_geodesics

    rng = np.random.default_rng(n + s)
    X = np.cumsum(rng.standard_normal((n, 4)), axis=0) * rng.uniform(0.1, 3.0, (n, 1))
    X[n // 2] = X[n // 2 - 1]  # a resting arm: a zero-length edge, floored as the estimator floors it
    lags = range(1, min(s, n - 1) + 1)
    w = [np.maximum(np.linalg.norm(X[lag:] - X[:-lag], axis=1), 1e-12) for lag in lags]
    g = scipy.sparse.coo_matrix((np.concatenate(w), (np.concatenate([np.arange(n - lag) for lag in lags]),
                                                     np.concatenate([np.arange(lag, n) for lag in lags]))),
                                shape=(n, n)).tocsr()
    G = _band_geodesics(w, n, s)
    np.testing.assert_allclose(G, shortest_path(g, method="D", directed=False), rtol=1e-12, atol=1e-12)
    # the estimator's form: S = G**2 in the lower triangle only
    S = _band_geodesics(w, n, s, squared=True, full=False)
    np.testing.assert_array_equal(np.tril(S), np.tril(G * G))


def test_krylov_mds_equals_dense_eigh():
    # the few-vector solver gives the dense solver's leading eigenpairs (the real demonstration's geodesics)
    from isac_handwriting.models._isomap_core import _dense_top_eigenpairs, _top_eigenpairs_centred
    from isac_handwriting.models._temporal_isomap import _band_geodesics

    t, theta = held_out_demos()[0][1:3]
    theta = np.concatenate([theta, held_out_demos()[1][2]])  # > 200 samples, so the Krylov path runs
    n = len(theta)
    assert n > 200
    G = _band_geodesics([np.linalg.norm(theta[lag:] - theta[:-lag], axis=1) for lag in range(1, 6)], n, 5)
    w, V = _top_eigenpairs_centred(G * G, 2)
    w0, V0 = _dense_top_eigenpairs(G * G, 2)
    np.testing.assert_allclose(w, w0, rtol=1e-10)
    np.testing.assert_allclose(np.abs(V.T @ V0), np.eye(2), atol=1e-8)
    # from the lower triangle alone (BLAS symm; the upper one holds anything, here NaN)
    S = np.tril(G * G) + np.triu(np.full((n, n), np.nan), 1)
    w1, V1 = _top_eigenpairs_centred(S, 2, lower=True)
    np.testing.assert_allclose(w1, w0, rtol=1e-10)
    np.testing.assert_allclose(np.abs(V1.T @ V0), np.eye(2), atol=1e-8)
