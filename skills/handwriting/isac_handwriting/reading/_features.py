"""Online-handwriting features of a knowledge model's ink (the order of writing kept).

The ink is resampled by arc length to a fixed number of points along the whole path, pen-up
moves between strokes included as straight jumps marked by a pen-up flag, so that the order
of writing (which stroke first, which way round) is part of the description. Each point has
``(x, y, cos a, sin a, up)``: normalised position, direction of writing, and pen-up flag.
Under an element ``M`` of the dihedral group, position and direction both map by ``M`` and the
flag is unchanged, so the 8 orientations of a feature sequence are cheap to make.
"""

from __future__ import annotations

import numpy as np

from ._d4 import D4
from ._ink import normalise_strokes

__all__ = ["N_POINTS", "N_FEATURES", "path_features", "orient_features", "dtw_distances"]

N_POINTS = 40
"""Points per resampled path."""
N_FEATURES = 5
"""Features per point: x, y, cos(direction), sin(direction), pen-up flag."""


def path_features(strokes: list[np.ndarray], n_points: int = N_POINTS) -> np.ndarray:
    """Resample strokes by arc length and describe each point.

    Parameters
    ----------
    strokes : list of arrays of shape (n_i, 2)
        Pen-down strokes in time order (any scale/offset).
    n_points : int
        Number of points of the resampled path.

    Returns
    -------
    feats : array of shape (n_points, 5)
        ``x, y`` (bounding box centred, larger side 1), unit direction of writing, pen-up flag.
    """
    strokes = normalise_strokes(strokes)
    pts, up = [], []
    for k, st in enumerate(strokes):
        if k > 0:
            # pen-up jump from the previous stroke's end: the points on it are flagged
            pts.append(st[:1])
            up.append(np.array([True]))
        pts.append(st)
        up.append(np.zeros(len(st), bool))
        if k > 0:
            up[-1][0] = False
    P = np.concatenate(pts)
    U = np.concatenate(up)  # U[i]: the segment from P[i-1] to P[i] is a pen-up move
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    total = float(s[-1])
    if total <= 1e-12:
        q = np.repeat(P[:1], n_points, 0)
        return np.concatenate([q, np.tile([1.0, 0.0, 0.0], (n_points, 1))], 1)
    sq = np.linspace(0, total, n_points)
    x = np.interp(sq, s, P[:, 0])
    y = np.interp(sq, s, P[:, 1])
    q = np.stack([x, y], 1)
    # segment index of each resampled point -> its pen state
    seg_idx = np.clip(np.searchsorted(s, sq, side="right"), 1, len(P) - 1)
    flag = U[seg_idx].astype(float)
    # direction of writing: central difference of the resampled path
    d = np.gradient(q, axis=0)
    nrm = np.linalg.norm(d, axis=1, keepdims=True)
    d = np.where(nrm > 1e-12, d / np.maximum(nrm, 1e-12), [[1.0, 0.0]])
    return np.concatenate([q, d, flag[:, None]], 1)


def orient_features(feats: np.ndarray) -> np.ndarray:
    """All 8 orientations of feature sequences.

    Parameters
    ----------
    feats : array of shape (..., n_points, 5)

    Returns
    -------
    out : array of shape (8, ..., n_points, 5)
        ``out[k]`` has position and direction mapped by ``D4[k]``.
    """
    out = np.empty((8,) + feats.shape, dtype=feats.dtype)
    for k in range(8):
        M = D4[k].astype(feats.dtype)
        out[k, ..., 0:2] = feats[..., 0:2] @ M.T
        out[k, ..., 2:4] = feats[..., 2:4] @ M.T
        out[k, ..., 4] = feats[..., 4]
    return out


def dtw_distances(a: np.ndarray, b: np.ndarray, weights: np.ndarray, band: int) -> np.ndarray:
    """Dynamic time warping distances between pairs of feature sequences, vectorised.

    Parameters
    ----------
    a, b : arrays of shape (m, n_points, n_features)
        ``a[i]`` is compared with ``b[i]``.
    weights : array of shape (n_features,)
        Weight of each feature in the squared local distance.
    band : int
        Sakoe-Chiba band half-width (points): |i - j| <= band.

    Returns
    -------
    dist : array of shape (m,)
        Mean local distance along the best warping path (normalised by ``2 n_points``).
    """
    m, n, _ = a.shape
    # local cost c[p, i, j] = sum_f w_f (a[p,i,f] - b[p,j,f])^2
    diff = a[:, :, None, :] - b[:, None, :, :]
    c = np.einsum("pijf,f->pij", diff * diff, weights)
    inf = np.inf
    D = np.full((m, n + 1, n + 1), inf)
    D[:, 0, 0] = 0.0
    for i in range(1, n + 1):
        lo, hi = max(1, i - band), min(n, i + band)
        for j in range(lo, hi + 1):
            # symmetric step pattern: a diagonal step counts its cost twice (normalisable)
            D[:, i, j] = np.minimum(np.minimum(D[:, i - 1, j] + c[:, i - 1, j - 1],
                                               D[:, i, j - 1] + c[:, i - 1, j - 1]),
                                    D[:, i - 1, j - 1] + 2 * c[:, i - 1, j - 1])
    return D[:, n, n] / (2 * n)
