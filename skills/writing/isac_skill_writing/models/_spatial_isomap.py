"""The original ISOMAP on joint-angle samples: the knowledge model (paper Sec. 3.2, eq. 1-4)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import scipy.sparse
from scipy.spatial.distance import pdist, squareform

from ._isomap_core import classical_mds, geodesic_distances, positive_weights
from ._validation import Interval, NoneOr, check_array, check_is_fitted, validate_params

__all__ = ["SpatialIsomap", "DEFAULT_NEIGHBOR_FRACTION"]

#: Default neighbourhood when neither ``n_neighbors`` nor ``radius`` is given: each sample is joined to
#: its ``ceil(DEFAULT_NEIGHBOR_FRACTION * (N - 1))`` nearest samples. 1.0 (all of them) was chosen by
#: measurement, see the :class:`SpatialIsomap` docstring.
DEFAULT_NEIGHBOR_FRACTION = 1.0


class SpatialIsomap:
    """ISOMAP with a *spatial* neighbourhood graph (eq. 1-4): the shape of what was written.

    Samples closer than ``radius`` in joint space (or each sample's ``n_neighbors`` nearest) are
    joined by edges of their Euclidean length (eq. 1); geodesic distances are shortest paths over that
    graph (eq. 2); classical MDS of the squared geodesics, ``tau = -1/2 H S H`` (eq. 3), gives the
    embedding from its two leading eigenpairs (eq. 4).

    A digit written on a plane lies, in joint space, on a smooth and nearly flat 2-D image of the page,
    but the samples only cover a *curve* on it. With a small neighbourhood the geodesics follow that
    curve and MDS unrolls an open stroke (a "2") into a line. Measured on 400 real digits of training
    writers (every 10th of the first 4,000, pen-down samples, 8 cm tall, through the arm's IK of
    ``_demo_data.arm_ik``), the affine-fit residual ``1 - R^2`` of the embedding against the pen path,
    median / 90th percentile, was:

    ==================  =================  ==================================
    neighbourhood       residual           note
    ==================  =================  ==================================
    k = 10              0.016 / 0.144      2 of 400 graphs disconnected
    k = 0.10 N          0.076 / 0.257      17 of 400 disconnected
    k = 0.25 N          0.012 / 0.089
    k = 0.50 N          0.0022 / 0.0082
    k = 0.75 N          0.0013 / 0.0023    (200 digits)
    k = N - 1 (all)     0.0011 / 0.0020    also best at 20 and 30 cm tall digits
    ==================  =================  ==================================

    The default is therefore the complete neighbourhood (``DEFAULT_NEIGHBOR_FRACTION = 1.0``, i.e. a
    radius d larger than the digit): geodesics are then the straight joint-space distances (triangle
    inequality), the shortest-path step is skipped, and ISOMAP is classical MDS of the joint samples,
    the page path up to an affine map. Give ``n_neighbors`` or ``radius`` for a true manifold graph.

    Parameters
    ----------
    n_components : int, default=2
        Embedding dimension.
    n_neighbors : int or None, default=None
        k of the k-nearest-neighbour graph. Give this or ``radius``, not both.
    radius : float or None, default=None
        Neighbourhood radius d in joint space (rad). Give this or ``n_neighbors``, not both.
        When both are None, ``n_neighbors = ceil(DEFAULT_NEIGHBOR_FRACTION * (N - 1))`` = all others.

    Attributes
    ----------
    embedding_ : ndarray of shape (n_samples, n_components)
        The knowledge model.
    eigenvalues_ : ndarray of shape (n_components,)
        Leading eigenvalues of tau.
    n_neighbors_ : int or None
        The k actually used (None in radius mode).
    n_features_in_ : int
        Number of joint angles seen in ``fit``.
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "n_components": Interval("int", 1, None),
        "n_neighbors": NoneOr(Interval("int", 1, None)),
        "radius": NoneOr(Interval("real", 0.0, None, closed="neither")),
    }

    def __init__(self, *, n_components: int = 2, n_neighbors: int | None = None,
                 radius: float | None = None) -> None:
        self.n_components = n_components
        self.n_neighbors = n_neighbors
        self.radius = radius

    def _graph(self, X: np.ndarray) -> tuple[scipy.sparse.csr_matrix | None, np.ndarray, int | None]:
        n = X.shape[0]
        E = squareform(pdist(X))  # eq. (1): Euclidean distances in joint space
        scale = float(np.median(E[E > 0])) if np.any(E > 0) else 1.0
        if self.radius is not None:
            mask = E <= self.radius
            np.fill_diagonal(mask, False)
            if mask.sum() == n * (n - 1):
                return None, E, None  # complete graph: geodesics are the straight distances
            i, j = np.nonzero(np.triu(mask))
            k_used = None
        else:
            k = (self.n_neighbors if self.n_neighbors is not None
                 else int(np.ceil(DEFAULT_NEIGHBOR_FRACTION * (n - 1))))
            k = min(k, n - 1)
            if k == n - 1:
                return None, E, k  # complete graph: geodesics are the straight distances
            # k nearest other samples of each row (column 0 of the partition is the sample itself,
            # unless duplicates tie with it, which is harmless).
            idx = np.argpartition(E, k, axis=1)[:, : k + 1]
            i = np.repeat(np.arange(n), k + 1)
            j = idx.ravel()
            keep = i != j
            i, j = i[keep], j[keep]
            k_used = k
        w = positive_weights(E[i, j], scale)
        G = scipy.sparse.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
        G = G.maximum(G.T)  # symmetric: i is j's neighbour or j is i's
        return G.tocsr(), E, k_used

    def fit(self, X: Any, y: Any = None) -> "SpatialIsomap":
        """Embed joint-angle samples.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_joints)
            Joint angles (rad), e.g. the pen-down samples of one demonstration.
        y : ignored

        Returns
        -------
        self : SpatialIsomap
        """
        validate_params(self, self._parameter_constraints)
        if self.n_neighbors is not None and self.radius is not None:
            raise ValueError(
                f"SpatialIsomap: give either n_neighbors or radius, not both; got n_neighbors="
                f"{self.n_neighbors!r} and radius={self.radius!r}. Set the other to None."
            )
        X = check_array(X, name="X", ndim=2, min_samples=self.n_components + 2, owner="SpatialIsomap")
        graph, E, k_used = self._graph(X)
        if graph is None:
            G = E  # every pair is an edge: the shortest path is the edge itself (triangle inequality)
        else:
            fix = ("Increase radius (it is in the units of X, rad)." if self.radius is not None
                   else "Increase n_neighbors (or leave both None for the complete default).")
            G = geodesic_distances(graph, owner="SpatialIsomap", fix=fix)  # eq. (2)
        Y, w = classical_mds(G, self.n_components)  # eq. (3)-(4)
        # Deterministic signs (eigenvectors are defined up to sign): largest |coordinate| positive.
        flip = np.sign(Y[np.argmax(np.abs(Y), axis=0), np.arange(Y.shape[1])])
        flip[flip == 0] = 1.0
        self.embedding_ = Y * flip[None, :]
        self.eigenvalues_ = w
        self.n_neighbors_ = k_used
        self.n_features_in_ = X.shape[1]
        return self

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """``fit(X)`` and return ``embedding_`` of shape (n_samples, n_components)."""
        return self.fit(X).embedding_

    # --- long-term memory -------------------------------------------------------------------------
    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["embedding_"])
        params = {"n_components": self.n_components, "n_neighbors": self.n_neighbors, "radius": self.radius,
                  "n_neighbors_": self.n_neighbors_, "n_features_in_": self.n_features_in_}
        return params, {"embedding_": self.embedding_.copy(), "eigenvalues_": self.eigenvalues_.copy()}

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "SpatialIsomap":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(n_components=params["n_components"], n_neighbors=params["n_neighbors"], radius=params["radius"])
        est.n_neighbors_ = params["n_neighbors_"]
        est.n_features_in_ = params["n_features_in_"]
        est.embedding_ = np.array(arrays["embedding_"], dtype=np.float64)
        est.eigenvalues_ = np.array(arrays["eigenvalues_"], dtype=np.float64)
        return est
