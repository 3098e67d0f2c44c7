"""The modified ISOMAP with temporal neighbours: the motion model's latent space (paper eq. 5)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, TransformerMixin
from sklearn.utils.validation import validate_data

from ._isomap_core import EmbeddingOutMixin, classical_mds, positive_weights
from ._validation import Interval, check_is_fitted, check_time, validate_params

__all__ = ["TemporalIsomap"]


def _band_geodesics(w: list[np.ndarray], n: int, s: int, *, squared: bool = False, full: bool = True
                    ) -> np.ndarray:
    """All-pairs shortest paths over the temporal band graph (eq. 2 on the graph of eq. 5), exactly.

    ``w[l - 1][i]`` is the length of the edge (i, i + l), l = 1..s. The edge lengths are Euclidean
    distances (floored at a tiny positive length, which keeps the triangle inequality), so a shortest path
    never turns back in time: where a path u -> a -> b turns at a (u and b both before a, or both after it),
    u and b lie within s of a on the same side, so within s of each other, and the edge u -> b is no longer
    than the detour. Shortest paths are then monotone, with steps
    of at most s, and follow a 1-D recursion D[i, i + m] = min_l D[i, i + m - l] + w(i + m - l, i + m)
    (for s = 1, the chain, this is the cumulative sum of the edge lengths). Every such path from i to
    j > i also visits each window of s consecutive samples between them, so with windows every B samples
    (B ~ sqrt(N)):

    * near pairs (j - i <= B + s) come from the recursion, run over all sources at once (B + s steps);
    * sources to window samples come from window to window, D[i, c'] = min_c D[i, c] + D[c, c'];
    * far pairs go through the last window before j: D[i, j] = min_c D[i, c] + D[c, j].

    That is O(N^2 s) work in O(s sqrt(N)) vector steps, instead of Dijkstra's heap from every sample; the
    result equals Dijkstra's to rounding (tests compare them). Returns the full symmetric (N, N) matrix, or
    with ``full=False`` only its lower triangle (the upper one is left unset: for ``classical_mds(...,
    lower=True)``, which reads no more); with ``squared=True`` the squared distances S = G**2 of eq. (3),
    each block squared as it is finished, while it is in cache.
    """
    s = min(s, n - 1)
    B = max(s, int(round(np.sqrt(n))))
    L = B + s
    Wp = np.full((s, n + L + 1), np.inf)
    for l in range(1, s + 1):
        Wp[l - 1, l:n] = w[l - 1]  # Wp[l - 1, j]: the edge (j - l, j)
    # R[m, i] = D[i, i + m], the near pairs: the recursion over m, for all sources i at once. Offset-major, so
    # every step is a few passes over contiguous rows (source-major, each step gathered strided columns)
    R = np.full((L + 1, n), np.inf)
    R[0] = 0.0
    row = np.empty(n)
    for m in range(1, L + 1):
        r = R[m]
        np.add(R[m - 1], Wp[0, m:m + n], out=r)
        for l in range(2, min(s, m) + 1):
            np.add(R[m - l], Wp[l - 1, m:m + n], out=row)
            np.minimum(r, row, out=r)
    # The far pairs go to the lower triangle, D[j, i] for j > i: a target's row is then contiguous over the
    # sources, where the upper triangle wrote blocks of B columns into rows of N
    D = np.empty((n, n))
    K = (n - s) // B
    if K >= 1 and n - 1 > L:
        q = np.arange(s)
        Pt = np.full((K + 1, s, n), np.inf)  # Pt[k, q, i] = D[i, c_k + q], sources i <= c_k = k B
        tmp = np.empty((B, n))
        for k in range(1, K + 1):
            c, cp = k * B, (k - 1) * B
            ii = np.arange(cp, c + 1)
            Pt[k, :, cp:c + 1] = R[c + q[:, None] - ii[None, :], ii[None, :]]
            if cp > 0:  # sources before window k - 1 reach window k through it
                M = R[B + q[None, :] - q[:, None], cp + q[:, None]]  # M[q, q'] = D[cp + q, c + q']
                np.min(Pt[k - 1, :, None, :cp] + M[:, :, None], axis=0, out=Pt[k, :, :cp])
            # far targets of window k: j = c + s - 1 + r, r in [0, B); sources i <= c
            j0 = c + s - 1
            j1 = min(j0 + B, n)
            if j0 >= n:
                continue
            r_ = np.arange(j1 - j0)
            Mw = R[s - 1 + r_[None, :] - q[:, None], c + q[:, None]]  # Mw[q, r] = D[c + q, j0 + r]
            out = D[j0:j1, :c + 1]
            t = tmp[:j1 - j0, :c + 1]
            np.add(Mw[0][:, None], Pt[k, 0, None, :c + 1], out=out)
            for qq in range(1, s):
                np.add(Mw[qq][:, None], Pt[k, qq, None, :c + 1], out=t)
                np.minimum(out, t, out=out)
            if squared:
                np.multiply(out, out, out=out)
    flat = D.reshape(-1)
    if squared:
        np.multiply(R, R, out=R)
    for m in range(0, min(L, n - 1) + 1):
        flat[m * n::n + 1][: n - m] = R[m, : n - m]  # D[i + m, i], the m-th subdiagonal
    if not full:
        return D
    # upper triangle from the lower, in blocks of rows (no N x N temporaries)
    bs = 64
    for b0 in range(0, n, bs):
        b1 = min(b0 + bs, n)
        D[:b0, b0:b1] = D[b0:b1, :b0].T
        blk = D[b0:b1, b0:b1]
        iu = np.triu_indices(b1 - b0, 1)
        blk[iu] = blk.T[iu]
    return D



class TemporalIsomap(EmbeddingOutMixin, ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator):
    """ISOMAP whose neighbours are temporal only (eq. 5): the latent x of the motion model.

    Two samples are neighbours iff they are at most ``s`` samples apart in time, ``|i - j| <= s``
    (eq. 5 with ``|t_i - t_j| <= s`` counted in samples); the edge length is their joint-space
    distance. Geodesics (shortest paths) then run along the movement, so the first MDS axis is the
    progress along the movement: the embedding starts and ends at opposite ends of its first axis
    (the paper's property 2), even for digits that end where they begin (0, 8), where a spatial
    neighbourhood would join the two ends.

    ``s`` is counted in samples rather than seconds so the graph is connected whatever the rate
    (a window in seconds shorter than one sample period would cut every edge). At ISAC's 100 Hz,
    the default ``s = 5`` is a 50 ms window.

    The rows of ``X`` must be in time order; the time stamps themselves (``t``) do not enter the graph and
    are kept only as ``t_``. There is no ``transform``: a new sample has no place in time among the training
    ones (scikit-learn's ``MDS`` and ``TSNE`` have only ``fit_transform`` for the same reason).

    Parameters
    ----------
    n_components : int, default=2
        Embedding dimension.
    s : int, default=5
        Temporal neighbourhood half-width in samples (>= 1).

    Attributes
    ----------
    embedding_ : ndarray of shape (n_samples, n_components)
        The latent trajectory; column 0 increases from the first to the last sample.
    eigenvalues_ : ndarray of shape (n_components,)
        Leading eigenvalues of tau.
    t_ : ndarray of shape (n_samples,)
        The time stamps given to ``fit`` (the sample indices when none were given).
    n_features_in_ : int
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "n_components": Interval("int", 1, None),
        "s": Interval("int", 1, None),
    }

    def __init__(self, *, n_components: int = 2, s: int = 5) -> None:
        self.n_components = n_components
        self.s = s

    def fit(self, X: Any, y: Any = None, *, t: Any = None) -> "TemporalIsomap":
        """Embed a demonstration.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_joints)
            Joint angles (rad), in time order.
        y : ignored
            Not used, present for the scikit-learn API (unsupervised).
        t : array-like of shape (n_samples,) or None
            Strictly increasing time stamps (s), kept as ``t_``; None: the sample indices.

        Returns
        -------
        self : TemporalIsomap
        """
        validate_params(self, self._parameter_constraints)
        X = validate_data(self, X, dtype=np.float64, ensure_min_samples=self.n_components + 2)
        t = np.arange(X.shape[0], dtype=float) if t is None else check_time(t, n=X.shape[0], owner="TemporalIsomap")
        n = X.shape[0]
        ws = [np.linalg.norm(X[lag:] - X[:-lag], axis=1) for lag in range(1, min(self.s, n - 1) + 1)]  # eq. (5)
        w = np.concatenate(ws)
        scale = float(np.median(w[w > 0])) if np.any(w > 0) else 1.0
        # A temporal band is always connected (consecutive samples are joined by positive lengths).
        # S = G**2, lower triangle: squared block by block as the geodesics are found, read as symmetric
        S = _band_geodesics([positive_weights(x, scale) for x in ws], n, self.s, squared=True, full=False)
        Y, ev = classical_mds(S, self.n_components, squared=True, lower=True)
        # Orientation: axis 0 runs from the first sample to the last; other axes: largest |value| positive.
        sign = np.sign(Y[np.argmax(np.abs(Y), axis=0), np.arange(Y.shape[1])])
        if Y[-1, 0] != Y[0, 0]:
            sign[0] = np.sign(Y[-1, 0] - Y[0, 0])
        sign[sign == 0] = 1.0
        self.embedding_ = Y * sign[None, :]
        self.eigenvalues_ = ev
        self.t_ = t
        return self

    def fit_transform(self, X: Any, y: Any = None, *, t: Any = None) -> np.ndarray:
        """``fit(X, t=t)`` and return ``embedding_`` of shape (n_samples, n_components)."""
        return self.fit(X, t=t).embedding_

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["embedding_"])
        return ({"n_components": self.n_components, "s": self.s, "n_features_in_": self.n_features_in_},
                {"embedding_": self.embedding_.copy(), "eigenvalues_": self.eigenvalues_.copy(),
                 "t_": self.t_.copy()})

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "TemporalIsomap":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(n_components=params["n_components"], s=params["s"])
        est.n_features_in_ = params["n_features_in_"]
        for k in ("embedding_", "eigenvalues_", "t_"):
            setattr(est, k, np.array(arrays[k], dtype=np.float64))
        return est
