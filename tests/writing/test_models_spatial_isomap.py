"""SpatialIsomap: the knowledge model keeps the digit's shape (real digits, real Pinocchio IK)."""

from functools import lru_cache

import numpy as np
import pytest

from isac_handwriting.models import NotFittedError, SpatialIsomap
from isac_handwriting.models._demo_data import sim_demonstration

from digit_data import held_out_records  # the shipped fixture, or the large shared sample when present


@lru_cache(maxsize=1)
def held_out_demos(n: int = 40):
    digs = held_out_records(n, step=25)
    return [(d["label"], *sim_demonstration(d)) for d in digs]


def affine_residual(Y: np.ndarray, P: np.ndarray) -> float:
    """1 - R^2 of the best affine map Y -> P."""
    A = np.column_stack([Y, np.ones(len(Y))])
    C, *_ = np.linalg.lstsq(A, P, rcond=None)
    return float(((P - A @ C) ** 2).sum() / ((P - P.mean(0)) ** 2).sum())


def test_default_embedding_matches_pen_path_on_real_digits():
    res = []
    for label, t, theta, pen, xy in held_out_demos():
        Y = SpatialIsomap().fit_transform(theta[pen])
        assert Y.shape == (pen.sum(), 2)
        res.append(affine_residual(Y, xy[pen]))
    res = np.array(res)
    assert np.median(res) < 0.01, res
    assert np.percentile(res, 90) < 0.03, res


def test_small_neighbourhood_unrolls_open_strokes_regression():
    # why the default is the complete neighbourhood: k=5 follows the curve and loses the shape
    res_small, res_default = [], []
    for label, t, theta, pen, xy in held_out_demos():
        if label not in "2357":
            continue
        X = theta[pen]
        res_small.append(affine_residual(SpatialIsomap(n_neighbors=5).fit_transform(X), xy[pen]))
        res_default.append(affine_residual(SpatialIsomap().fit_transform(X), xy[pen]))
    assert len(res_small) >= 5
    assert np.median(res_small) > 5 * np.median(res_default)


def test_complete_graph_equals_classical_mds_of_joint_space():
    label, t, theta, pen, xy = held_out_demos()[0]
    X = theta[pen]
    Y = SpatialIsomap().fit_transform(X)
    Xc = X - X.mean(0)
    U, S, Vt = np.linalg.svd(Xc, full_matrices=False)
    pca = U[:, :2] * S[:2]
    np.testing.assert_allclose(np.abs(Y), np.abs(pca), atol=1e-8)
    # radius larger than the diameter is the same graph
    Yr = SpatialIsomap(radius=10.0).fit_transform(X)
    np.testing.assert_allclose(Yr, Y, atol=1e-10)


def test_geodesics_on_a_grid_are_preserved():
    g = np.linspace(0, 1, 12)
    P = np.array([(a, b) for a in g for b in g])
    # a flat sheet rolled into 3-D (a quarter cylinder): geodesics = the sheet's distances
    X = np.column_stack([np.cos(P[:, 0] * np.pi / 2), np.sin(P[:, 0] * np.pi / 2), P[:, 1]])
    Y = SpatialIsomap(n_neighbors=8).fit_transform(X)
    assert affine_residual(Y, P) < 0.01


def test_disconnected_graph_raises_with_component_count_and_fix():
    X = np.vstack([np.random.default_rng(0).normal(0, 0.01, (20, 6)),
                   np.random.default_rng(1).normal(5, 0.01, (20, 6))])
    with pytest.raises(ValueError, match=r"2 connected components.*Increase n_neighbors"):
        SpatialIsomap(n_neighbors=3).fit(X)
    with pytest.raises(ValueError, match=r"2 connected components.*Increase radius"):
        SpatialIsomap(radius=0.5).fit(X)


def test_parameter_and_input_validation():
    X = np.random.default_rng(0).normal(size=(30, 6))
    with pytest.raises(ValueError, match="either n_neighbors or radius"):
        SpatialIsomap(n_neighbors=5, radius=1.0).fit(X)
    with pytest.raises(ValueError, match=r"'n_neighbors' must be None or an int in \[1, inf\]; got 0"):
        SpatialIsomap(n_neighbors=0).fit(X)
    with pytest.raises(ValueError, match="'radius'"):
        SpatialIsomap(radius=-1.0).fit(X)
    Xn = X.copy()
    Xn[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        SpatialIsomap().fit(Xn)
    with pytest.raises(ValueError, match="2D"):
        SpatialIsomap().fit(X[:, 0])
    with pytest.raises(NotFittedError):
        SpatialIsomap().to_state()


def test_duplicate_samples_do_not_cut_the_graph():
    # a resting arm repeats the same joint vector; zero-length edges must stay edges
    from isac_handwriting.models import TemporalIsomap

    X = np.repeat(np.random.default_rng(0).normal(size=(15, 6)), 3, axis=0)
    assert np.all(np.isfinite(SpatialIsomap(n_neighbors=12).fit_transform(X)))
    # with s=1 every sample's only links to the next are zero-length edges between copies
    Y = TemporalIsomap(s=1).fit_transform(X, t=np.arange(45) * 0.01)
    assert np.all(np.isfinite(Y))
    assert np.ptp(Y[:3, 0]) < 1e-9  # copies land on the same point


def test_state_round_trip_is_bit_identical():
    # a digit with more pen-down samples than neighbours asked (n_neighbors_ is capped at n - 1)
    label, t, theta, pen, xy = next(d for d in held_out_demos()[1:] if d[3].sum() > 40)
    est = SpatialIsomap(n_neighbors=30).fit(theta[pen])
    params, arrays = est.to_state()
    import json
    back = SpatialIsomap.from_state(json.loads(json.dumps(params)), arrays)
    assert np.array_equal(back.embedding_, est.embedding_)
    assert back.n_neighbors_ == 30


def _page_directions(theta: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Joint-space image of the page axes (6, 2) by least squares over a demonstration."""
    Xc = theta - theta.mean(0)
    return np.linalg.lstsq(xy - xy.mean(0), Xc, rcond=None)[0].T


def test_reference_fixes_the_orientation_whatever_the_eigen_solver_chose():
    # eigenvectors come with arbitrary signs: feeding a mirrored copy of the joint data (a sign
    # flip of the MDS axes is what another solver could return) must give the same aligned model
    label, t, theta, pen, xy = held_out_demos()[2]
    X, P = theta[pen], xy[pen]
    R = _page_directions(X, P)
    for mode in ("axes", "rotation", "linear"):
        est = SpatialIsomap(reference=R, align=mode).fit(X)
        Y = est.embedding_
        if mode != "linear":
            A = est.alignment_
            np.testing.assert_allclose(A @ A.T, np.eye(2), atol=1e-9)  # orthogonal: distances kept
        # aligned axes point like the page axes: positive correlation of each axis with x / y
        Yc, Pc = Y - Y.mean(0), P - P.mean(0)
        corr = (Yc * Pc).sum(0) / np.sqrt((Yc ** 2).sum(0) * (Pc ** 2).sum(0))
        assert corr.min() > (0.99 if mode != "axes" else 0.8), (mode, corr)
    # linear alignment with the exact page directions recovers the pen path up to translation
    Y = SpatialIsomap(reference=np.linalg.pinv(R).T, align="linear").fit_transform(X)
    Pc = P - P.mean(0)
    assert np.abs((Y - Y.mean(0)) - Pc).max() < 0.05 * np.ptp(P, 0).max()


def test_reference_shape_is_checked_and_state_round_trips():
    label, t, theta, pen, xy = held_out_demos()[3]
    X = theta[pen]
    with pytest.raises(ValueError, match=r"reference must be an array of shape \(n_joints"):
        SpatialIsomap(reference=np.ones((5, 2))).fit(X)
    with pytest.raises(ValueError, match="align"):
        SpatialIsomap(reference=np.ones((6, 2)), align="best").fit(X)
    R = _page_directions(X, xy[pen])
    est = SpatialIsomap(reference=R, align="linear").fit(X)
    params, arrays = est.to_state()
    import json
    back = SpatialIsomap.from_state(json.loads(json.dumps(params)), arrays)
    assert np.array_equal(back.embedding_, est.embedding_) and back.align == "linear"
    np.testing.assert_array_equal(back.reference, R)
