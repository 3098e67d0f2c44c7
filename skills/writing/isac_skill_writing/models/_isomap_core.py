"""Numeric core shared by the two ISOMAPs: graph geodesics and classical MDS (paper eq. 2-4)."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.sparse.csgraph import connected_components, shortest_path

__all__ = ["geodesic_distances", "classical_mds", "positive_weights", "EmbeddingOutMixin"]


class EmbeddingOutMixin:
    """What scikit-learn asks of an ISOMAP transformer: ``n_components`` output features (named by
    ``ClassNamePrefixFeaturesOutMixin``), computed in float64 whatever the input's dtype."""

    n_components: int

    @property
    def _n_features_out(self) -> int:
        return self.n_components

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()  # type: ignore[misc]
        tags.transformer_tags.preserves_dtype = ["float64"]
        return tags


def positive_weights(w: np.ndarray, scale: float) -> np.ndarray:
    """Replace zero edge lengths by a tiny positive one.

    scipy.sparse.csgraph reads a stored zero as "no edge"; two identical samples (the arm resting at the
    start or end of a demonstration) would then cut the graph. ``scale`` is a typical edge length.
    """
    tiny = max(scale, 1e-300) * 1e-12
    return np.where(w > tiny, w, tiny)


def geodesic_distances(graph: scipy.sparse.csr_matrix, *, owner: str, fix: str) -> np.ndarray:
    """All-pairs shortest-path lengths over an undirected weighted graph (eq. 2).

    Parameters
    ----------
    graph : sparse matrix of shape (N, N)
        Edge lengths (upper or lower triangle, or both).
    owner : str
        Estimator name for the error message.
    fix : str
        What the user should change when the graph is disconnected.

    Returns
    -------
    G : ndarray of shape (N, N)
        Geodesic distances.

    Raises
    ------
    ValueError
        If the graph is disconnected (distances would be infinite and MDS would give NaNs).
    """
    n_comp, labels = connected_components(graph, directed=False)
    if n_comp > 1:
        sizes = np.bincount(labels)
        raise ValueError(
            f"{owner}: the neighbourhood graph is disconnected: {n_comp} connected components "
            f"(sizes {sorted(sizes.tolist(), reverse=True)[:10]}), so some geodesic distances are infinite. "
            f"{fix}"
        )
    # Dijkstra from every node: O(N E log N); the graphs here are sparse (k or s neighbours a node).
    return shortest_path(graph, method="D", directed=False)


def classical_mds(G: np.ndarray, n_components: int) -> tuple[np.ndarray, np.ndarray]:
    """Classical MDS of a distance matrix: tau = -1/2 H S H, S = G**2 (eq. 3), top eigenpairs (eq. 4).

    Parameters
    ----------
    G : ndarray of shape (N, N)
        Symmetric distances.
    n_components : int
        Number of leading eigenpairs kept.

    Returns
    -------
    Y : ndarray of shape (N, n_components)
        Embedding ``v_p * sqrt(lambda_p)``, leading dimension first.
    eigenvalues : ndarray of shape (n_components,)
        The kept eigenvalues of tau, descending.
    """
    n = G.shape[0]
    S = G * G
    # eq. (3): H S H with H = I - 11^T/N is double centring; done with row/column means, O(N^2).
    row = S.mean(axis=1)
    tau = -0.5 * (S - row[:, None] - row[None, :] + row.mean())
    # eq. (4): only the leading eigenpairs are needed; subset_by_index avoids the full spectrum.
    w, V = scipy.linalg.eigh(tau, subset_by_index=[n - n_components, n - 1], overwrite_a=True,
                             check_finite=False, driver="evr")
    w, V = w[::-1], V[:, ::-1]
    # Non-Euclidean geodesics can give tiny negative eigenvalues: those axes carry nothing.
    Y = V * np.sqrt(np.clip(w, 0.0, None))[None, :]
    return np.ascontiguousarray(Y), w.copy()
