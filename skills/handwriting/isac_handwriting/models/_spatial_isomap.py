"""The original ISOMAP on joint-angle samples: the knowledge model (paper Sec. 3.2, eq. 1-4)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import scipy.sparse
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform

from sklearn.base import BaseEstimator, ClassNamePrefixFeaturesOutMixin, TransformerMixin
from sklearn.utils.validation import validate_data

from ._isomap_core import EmbeddingOutMixin, classical_mds, geodesic_distances, positive_weights, squared_column_means
from ._validation import Interval, NoneOr, Options, check_is_fitted, validate_params

__all__ = ["SpatialIsomap", "DEFAULT_NEIGHBOR_FRACTION", "align_to_reference"]

#: Default neighbourhood when neither ``n_neighbors`` nor ``radius`` is given: each sample is joined to
#: its ``ceil(DEFAULT_NEIGHBOR_FRACTION * (N - 1))`` nearest samples. 1.0 (all of them) was chosen by
#: measurement, see the :class:`SpatialIsomap` docstring.
DEFAULT_NEIGHBOR_FRACTION = 1.0

_ERR_REFERENCE = ("SpatialIsomap: reference must be an array of shape (n_joints, n_components) = ({n}, {k}) "
                  "of joint-space directions, one column per embedding axis; got shape {got}. Take the body's "
                  "(isac_handwriting.models.body_reference(body)) or pass reference=None.")


def align_to_reference(X: np.ndarray, Y: np.ndarray, reference: np.ndarray, mode: str
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Choose the embedding's axis signs (and order, or rotation) from joint-space reference directions.

    Classical MDS fixes the embedding only up to an orthogonal map: each eigenvector's sign is the
    eigen solver's choice and the axes come in order of variance (for a tall digit the first axis is
    vertical, for a wide one horizontal). Through the arm, though, the page is always the same plane of
    joint space and "up the page" the same joint-space direction, so the map can be fixed from the
    joint samples alone: regress the centred samples on the embedding to get each axis's joint-space
    direction (the loadings ``B``), then map the axes onto the reference directions.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n_joints)
        The joint samples that were embedded.
    Y : ndarray of shape (n_samples, n_components)
        Their embedding.
    reference : ndarray of shape (n_joints, n_components)
        Joint-space direction of each wanted embedding axis.
    mode : {"sign", "axes", "rotation", "linear"}
        "sign": flip each axis so that its loading on its own reference column is positive (order by
        variance kept); "axes": the signed permutation of the axes best matching the references;
        "rotation": the orthogonal map (rotation or reflection) best matching them (Procrustes), which
        also undoes the principal axes' tilt (a slanted "1" stays slanted, as written); "linear": the
        least-squares linear map ``A = B reference`` (``Y A ~ Xc reference``), which also undoes the
        joint space's anisotropy when the reference columns are scaled to page units.

    Returns
    -------
    Y_aligned : ndarray of shape (n_samples, n_components)
    A : ndarray of shape (n_components, n_components)
        The map applied (orthogonal except for "linear"): ``Y_aligned = Y @ A``.
    """
    Xc = X - X.mean(axis=0)
    B = np.linalg.lstsq(Y, Xc, rcond=None)[0]  # (k, n_joints): Xc ~ Y B, row i = axis i in joint space
    Bn = B / np.maximum(np.linalg.norm(B, axis=1, keepdims=True), 1e-300)
    R = reference / np.maximum(np.linalg.norm(reference, axis=0, keepdims=True), 1e-300)
    M = Bn @ R  # (k, k): cosine of axis i with reference j
    k = Y.shape[1]
    if mode == "sign":
        s = np.sign(np.diag(M))
        s[s == 0] = 1.0
        A = np.diag(s)
    elif mode == "axes":
        from itertools import permutations

        best, A = -np.inf, np.eye(k)
        for perm in permutations(range(k)):
            score = sum(abs(M[i, j]) for i, j in zip(perm, range(k)))
            if score > best:
                best = score
                A = np.zeros((k, k))
                for i, j in zip(perm, range(k)):
                    A[i, j] = 1.0 if M[i, j] >= 0 else -1.0
    elif mode == "linear":
        # least squares Y A ~ Xc reference: the samples' own plane mapped by the reference
        A = B @ reference
    else:
        # orthogonal Procrustes: A maximising trace(A^T M), the new axes' loadings A^T B nearest R^T
        U, _, Vt = np.linalg.svd(M)
        A = U @ Vt
    return Y @ A, A


class SpatialIsomap(EmbeddingOutMixin, ClassNamePrefixFeaturesOutMixin, TransformerMixin, BaseEstimator):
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

    New samples are placed by :meth:`transform` with the out-of-sample formula of classical MDS
    (Gower 1968; de Silva and Tenenbaum's landmark MDS), ``y = 1/2 Lambda^-1 Y^T (mean_i S - s)``, where ``s``
    holds the new sample's squared geodesics to the training samples (through its neighbours in the graph,
    straight with the complete one); a training sample is placed exactly where ``fit`` put it.

    Parameters
    ----------
    n_components : int, default=2
        Embedding dimension.
    n_neighbors : int or None, default=None
        k of the k-nearest-neighbour graph. Give this or ``radius``, not both.
    radius : float or None, default=None
        Neighbourhood radius d in joint space (rad). Give this or ``n_neighbors``, not both.
        When both are None, ``n_neighbors = ceil(DEFAULT_NEIGHBOR_FRACTION * (N - 1))`` = all others.
    reference : array-like of shape (n_joints, n_components) or None, default=None
        Joint-space directions the embedding's axes are aligned to (see :func:`align_to_reference`):
        MDS fixes the embedding only up to an orthogonal map; with a reference the knowledge models of
        demonstrations on the same page come out in the same orientation. None: signs such that each
        axis's largest-magnitude coordinate is positive, axes by variance (orientation arbitrary).
    align : {"sign", "axes", "rotation", "linear"}, default="axes"
        How the reference is used.

    Attributes
    ----------
    embedding_ : ndarray of shape (n_samples, n_components)
        The knowledge model.
    eigenvalues_ : ndarray of shape (n_components,)
        Leading eigenvalues of tau (of the MDS axes, before any alignment).
    alignment_ : ndarray of shape (n_components, n_components)
        Orthogonal map applied to the MDS axes (identity-like signs without a reference).
    n_neighbors_ : int or None
        The k actually used (None in radius mode).
    n_features_in_ : int
        Number of joint angles seen in ``fit``.
    X_fit_ : ndarray of shape (n_samples, n_features_in_)
        The training samples (what :meth:`transform` measures new samples against).
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "n_components": Interval("int", 1, None),
        "n_neighbors": NoneOr(Interval("int", 1, None)),
        "radius": NoneOr(Interval("real", 0.0, None, closed="neither")),
        "align": Options(("sign", "axes", "rotation", "linear")),
    }

    def __init__(self, *, n_components: int = 2, n_neighbors: int | None = None,
                 radius: float | None = None, reference: Any = None, align: str = "axes") -> None:
        self.n_components = n_components
        self.n_neighbors = n_neighbors
        self.radius = radius
        self.reference = reference
        self.align = align

    def _graph(self, X: np.ndarray) -> tuple[scipy.sparse.csr_matrix | None, np.ndarray | None, int | None]:
        n = X.shape[0]
        if self.radius is None:
            k = (self.n_neighbors if self.n_neighbors is not None
                 else int(np.ceil(DEFAULT_NEIGHBOR_FRACTION * (n - 1))))
            k = min(k, n - 1)
            if k >= n - 1:
                return None, None, n - 1  # the complete graph: no distances needed (see fit)
            # eq. (1) for the k nearest other samples of each row, by a k-d tree: O(N k log N), no N x N
            # distance matrix (neighbour 0 is the sample itself, unless duplicates tie with it, harmless)
            dist, idx = cKDTree(X).query(X, k=k + 1)
            i = np.repeat(np.arange(n), k + 1)
            j = idx.ravel()
            e = dist.ravel()
            keep = i != j
            i, j, e = i[keep], j[keep], e[keep]
            scale = float(np.median(e[e > 0])) if np.any(e > 0) else 1.0
            G = scipy.sparse.coo_matrix((positive_weights(e, scale), (i, j)), shape=(n, n)).tocsr()
            return G.maximum(G.T).tocsr(), None, k  # symmetric: i is j's neighbour or j is i's
        E = squareform(pdist(X))  # eq. (1): Euclidean distances in joint space
        scale = float(np.median(E[E > 0])) if np.any(E > 0) else 1.0
        mask = E <= self.radius
        np.fill_diagonal(mask, False)
        if mask.sum() == n * (n - 1):
            return None, E, None  # complete graph: geodesics are the straight distances
        i, j = np.nonzero(np.triu(mask))
        w = positive_weights(E[i, j], scale)
        G = scipy.sparse.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
        G = G.maximum(G.T)  # symmetric: i is j's neighbour or j is i's
        return G.tocsr(), E, None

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
        X = validate_data(self, X, dtype=np.float64, ensure_min_samples=self.n_components + 2)
        graph, E, k_used = self._graph(X)
        if graph is None:
            # every pair is an edge: the shortest path is the edge itself (triangle inequality), and classical
            # MDS of Euclidean distances is PCA (Gower 1966): tau = Xc Xc^T, so its eigenpairs come from the
            # SVD of the centred samples, O(N n_joints^2) instead of O(N^2) distances and an N x N eigh
            G = None
            Xc = X - X.mean(axis=0)
            U, S, _ = np.linalg.svd(Xc, full_matrices=False)
            k = min(self.n_components, S.shape[0])
            Y = np.zeros((X.shape[0], self.n_components))
            Y[:, :k] = U[:, :k] * S[:k]
            w = np.zeros(self.n_components)
            w[:k] = S[:k] ** 2
        else:
            fix = ("Increase radius (it is in the units of X, rad)." if self.radius is not None
                   else "Increase n_neighbors (or leave both None for the complete default).")
            G = geodesic_distances(graph, owner="SpatialIsomap", fix=fix, symmetric=True)  # eq. (2)
            Y, w = classical_mds(G, self.n_components)  # eq. (3)-(4)
        if self.reference is None:
            # Deterministic signs (eigenvectors are defined up to sign): largest |coordinate| positive.
            flip = np.sign(Y[np.argmax(np.abs(Y), axis=0), np.arange(Y.shape[1])])
            flip[flip == 0] = 1.0
            A = np.diag(flip)
        else:
            ref = np.asarray(self.reference, dtype=float)
            if ref.shape != (X.shape[1], self.n_components) or not np.all(np.isfinite(ref)):
                raise ValueError(_ERR_REFERENCE.format(n=X.shape[1], k=self.n_components, got=ref.shape))
            _, A = align_to_reference(X, Y, ref, self.align)
        self.embedding_ = Y @ A
        self.alignment_ = A
        self.eigenvalues_ = w
        self.n_neighbors_ = k_used
        self.X_fit_ = X
        self._mds_axes, self._geodesics = Y, G
        self._sq_mean = None if G is None else squared_column_means(G)
        return self

    def fit_transform(self, X: Any, y: Any = None) -> np.ndarray:
        """``fit(X)`` and return ``embedding_`` of shape (n_samples, n_components)."""
        return self.fit(X).embedding_

    def _out_of_sample_state(self) -> None:
        # after from_state: the MDS axes, the column means and the geodesics again, from X_fit_
        A_inv = np.linalg.pinv(self.alignment_)
        self._mds_axes = self.embedding_ @ A_inv
        graph, _, _ = self._graph(self.X_fit_)
        G = None if graph is None else geodesic_distances(graph, owner="SpatialIsomap", fix="", symmetric=True)
        self._geodesics, self._sq_mean = G, None if G is None else squared_column_means(G)

    def transform(self, X: Any) -> np.ndarray:
        """Place new joint samples in the embedding (out-of-sample classical MDS, see the class notes).

        Parameters
        ----------
        X : array-like of shape (n_queries, n_joints)

        Returns
        -------
        Y : ndarray of shape (n_queries, n_components)
        """
        check_is_fitted(self, ["X_fit_"])
        X = validate_data(self, X, dtype=np.float64, reset=False)
        if not hasattr(self, "_mds_axes"):
            self._out_of_sample_state()
        w = self.eigenvalues_
        inv = np.where(w > 1e-12 * max(float(w.max()), 1e-300), 1.0 / np.where(w > 0, w, 1.0), 0.0)
        if self._geodesics is None:
            # the complete graph (PCA): Gower's formula reduces to projecting onto the principal axes
            return ((X - self.X_fit_.mean(axis=0)) @ (self.X_fit_ - self.X_fit_.mean(axis=0)).T
                    @ self._mds_axes * inv[None, :]) @ self.alignment_
        D = np.sqrt(np.maximum(((X[:, None, :] - self.X_fit_[None, :, :]) ** 2).sum(-1), 0.0))
        # geodesic to training sample j: through the nearest training samples (the query's neighbours)
        k = min(self.n_neighbors_ or len(self.X_fit_) - 1, len(self.X_fit_))
        if self.radius is not None:
            near = [np.flatnonzero(d <= self.radius) if np.any(d <= self.radius) else [int(np.argmin(d))]
                    for d in D]
        else:
            near = np.argpartition(D, k - 1, axis=1)[:, :k]
        D = np.array([(d[nb, None] + self._geodesics[nb]).min(axis=0) for d, nb in zip(D, near)])
        Y = 0.5 * (self._sq_mean[None, :] - D * D) @ self._mds_axes * inv[None, :]
        return Y @ self.alignment_

    # --- long-term memory -------------------------------------------------------------------------
    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["embedding_"])
        params = {"n_components": self.n_components, "n_neighbors": self.n_neighbors, "radius": self.radius,
                  "align": self.align, "n_neighbors_": self.n_neighbors_, "n_features_in_": self.n_features_in_}
        arrays = {"embedding_": self.embedding_.copy(), "eigenvalues_": self.eigenvalues_.copy()}
        if self.reference is not None:
            arrays["reference"] = np.asarray(self.reference, dtype=float).copy()
        if hasattr(self, "alignment_"):
            arrays["alignment_"] = self.alignment_.copy()
        arrays["X_fit_"] = self.X_fit_.copy()
        return params, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "SpatialIsomap":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(n_components=params["n_components"], n_neighbors=params["n_neighbors"], radius=params["radius"],
                  reference=(np.array(arrays["reference"], dtype=np.float64) if "reference" in arrays else None),
                  align=params.get("align", "axes"))
        if "alignment_" in arrays:
            est.alignment_ = np.array(arrays["alignment_"], dtype=np.float64)
        est.n_neighbors_ = params["n_neighbors_"]
        est.n_features_in_ = params["n_features_in_"]
        est.embedding_ = np.array(arrays["embedding_"], dtype=np.float64)
        est.eigenvalues_ = np.array(arrays["eigenvalues_"], dtype=np.float64)
        if "alignment_" not in arrays:
            est.alignment_ = np.eye(est.embedding_.shape[1])
        if "X_fit_" in arrays:  # models stored before transform existed cannot place new samples
            est.X_fit_ = np.array(arrays["X_fit_"], dtype=np.float64)
        return est
