"""The modified ISOMAP with temporal neighbours: the motion model's latent space (paper eq. 5)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import scipy.sparse

from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, TransformerMixin
from sklearn.utils.validation import validate_data

from ._isomap_core import EmbeddingOutMixin, classical_mds, geodesic_distances, positive_weights
from ._validation import Interval, check_is_fitted, check_time, validate_params

__all__ = ["TemporalIsomap"]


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
        rows, cols, ws = [], [], []
        for lag in range(1, min(self.s, n - 1) + 1):  # eq. (5): temporal neighbours only
            rows.append(np.arange(n - lag))
            cols.append(np.arange(lag, n))
            ws.append(np.linalg.norm(X[lag:] - X[:-lag], axis=1))
        w = np.concatenate(ws)
        scale = float(np.median(w[w > 0])) if np.any(w > 0) else 1.0
        graph = scipy.sparse.coo_matrix(
            (positive_weights(w, scale), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
        ).tocsr()
        # A temporal band is always connected (consecutive samples are joined); the check stays for safety.
        G = geodesic_distances(graph, owner="TemporalIsomap", fix="Increase s.")
        Y, ev = classical_mds(G, self.n_components)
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
