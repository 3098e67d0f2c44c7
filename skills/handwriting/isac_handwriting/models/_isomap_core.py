"""Numeric core shared by the two ISOMAPs: graph geodesics and classical MDS (paper eq. 2-4)."""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.linalg.blas import dsymm as _symm
from scipy.linalg.lapack import dsyevr as _syevr
from scipy.sparse.csgraph import connected_components, shortest_path

__all__ = ["geodesic_distances", "classical_mds", "positive_weights", "squared_column_means", "EmbeddingOutMixin"]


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


def geodesic_distances(graph: scipy.sparse.csr_matrix, *, owner: str, fix: str, symmetric: bool = False
                       ) -> np.ndarray:
    """All-pairs shortest-path lengths over an undirected weighted graph (eq. 2).

    Parameters
    ----------
    graph : sparse matrix of shape (N, N)
        Edge lengths (upper or lower triangle, or both).
    owner : str
        Estimator name for the error message.
    fix : str
        What the user should change when the graph is disconnected.
    symmetric : bool, default=False
        Every edge is stored both ways: the search then reads the graph as it is (as undirected, scipy
        would add its transpose and see each edge twice; measured 1.6 against 2.4 s CPU at N = 3000, k = 10).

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
    # Floyd-Warshall, O(N^3), or Dijkstra from every node, O(N E log N), whichever is cheaper: measured with
    # scipy 1.17 on k = 10 graphs of the learning bench (one core, CPU ms, FW / Dijkstra): N = 300 7.4 / 11.5,
    # 500 33.9 / 36.5, 700 82.8 / 76.3, 1000 298 / 168, i.e. FW's constant is ~4.5x smaller, so FW while
    # N^2 < 4.5 E log2 N (N < ~550 at k = 10)
    n = graph.shape[0]
    method = "FW" if n * n < 4.5 * graph.nnz * np.log2(max(n, 2)) else "D"
    return shortest_path(graph, method=method, directed=not symmetric)


#: Rows of G squared at a time when S = G**2 is not formed (a 2 MB scratch block): a fresh N x N array costs
#: its page faults on every fit (above glibc's 32 MB mmap threshold, N > 2000, ~0.7 s for N = 3000 here)
_BLOCK_BYTES = 1 << 21


def _squared_rows(G: np.ndarray):
    """``(r0, G[r0:r0 + len(b)] ** 2)``, a block of rows at a time in one reused scratch block ``b``."""
    n = G.shape[0]
    step = max(1, _BLOCK_BYTES // (8 * G.shape[1]))
    buf = np.empty((min(step, n), G.shape[1]))
    for r0 in range(0, n, step):
        b = buf[: min(step, n - r0)]
        np.multiply(G[r0:r0 + step], G[r0:r0 + step], out=b)
        yield r0, b


def squared_column_means(G: np.ndarray) -> np.ndarray:
    """``(G * G).mean(axis=0)`` without forming ``G * G``."""
    acc = np.zeros(G.shape[1])
    for _, b in _squared_rows(G):
        acc += b.sum(axis=0)
    return acc / G.shape[0]


def _top_eigenpairs_centred(M: np.ndarray, k: int, *, squared: bool = True, lower: bool = False,
                            tol: float = 1e-11) -> tuple[np.ndarray, np.ndarray]:
    """Leading ``k`` eigenpairs of tau = -1/2 H S H (eq. 3-4) by block Krylov (block Lanczos) iteration.

    tau is never formed: ``tau V = -1/2 H (S (H V))``, and H is the subtraction of column means, so each
    step is one pass over S (a matrix product with ``k + 6`` columns). The basis is kept orthonormal by
    two rounds of Gram-Schmidt against all earlier blocks (full reorthogonalisation); the Ritz pairs of
    the basis are accepted once every residual ``|tau u - theta u|`` is at most ``tol`` times the largest
    Ritz value. On the learning bench's graphs (k = 10 and the temporal band, N = 300-3000) that is 4-6
    passes, against the O(N^3) tridiagonalisation of a dense ``eigh`` (even with ``subset_by_index``);
    the eigenvalues agree with it to 1e-15 and the embedding to 1e-11 of its scale. A fixed seed makes
    the start block, hence the result, deterministic. Small N, or a basis that would reach N columns
    without converging, fall back to the dense solver (exact).

    ``M`` is S itself (``squared=True``) or the distances G (``squared=False``): then S is never formed
    either, each product squares G a block of rows at a time (no N x N temporary). ``lower=True`` (with
    ``squared``): only the lower triangle of S is set; the products are BLAS symm on it, and the upper
    triangle is never written (symm is slower per pass than a full product, ~2x in OpenBLAS here, but the
    transposed copy it saves costs as much: band + eigenpairs took the same time either way, N = 300-1000).
    """
    n = M.shape[0]
    p = k + 6
    if lower:
        if not squared:
            raise ValueError("lower=True needs squared=True")
        if n <= 200:
            return _dense_top_eigenpairs(_symmetric_from_lower(M), k)
    elif n <= 200:
        return _dense_top_eigenpairs(M if squared else M * M, k)
    m_max = n // 2  # basis columns before the dense solver is cheaper
    # column-major: a column block is contiguous, and the columns never reached are never touched
    Q = np.empty((n, m_max + p), order="F")
    AQ = np.empty((n, m_max + p), order="F")
    if lower:
        Mt = M.T  # column-major with S in its upper triangle: what symm reads, without a copy

        def times_s(V: np.ndarray) -> np.ndarray:
            return _symm(1.0, Mt, V, side=0, lower=0)
    elif squared:
        def times_s(V: np.ndarray) -> np.ndarray:
            return M @ V
    else:
        def times_s(V: np.ndarray) -> np.ndarray:
            out = np.empty((n, V.shape[1]))
            for r0, b in _squared_rows(M):
                np.matmul(b, V, out=out[r0:r0 + len(b)])
            return out

    def tau_into(j0: int, j1: int) -> None:
        V = Q[:, j0:j1]
        Z = times_s(V - V.mean(axis=0))
        AQ[:, j0:j1] = -0.5 * (Z - Z.mean(axis=0))

    Z0 = times_s(np.random.default_rng(0).standard_normal((n, p)))
    Q[:, :p] = np.linalg.qr(Z0 - Z0.mean(axis=0))[0]
    m = p
    while True:
        tau_into(m - p, m)
        if m >= 3 * p:  # Rayleigh-Ritz once the basis is 3 blocks deep (it converges at 4-6 here)
            T = Q[:, :m].T @ AQ[:, :m]
            # only the k leading Ritz pairs, by LAPACK directly (numpy's eigh: all m, and its wrapper's overhead)
            theta, y, _, _, info = _syevr(0.5 * (T + T.T), compute_v=1, range="I", il=m - k + 1, iu=m, lower=1)
            if info != 0:
                return _dense_top_eigenpairs(_dense_input(M, squared, lower), k)
            theta, y = theta[:k][::-1], y[:, :k][:, ::-1]
            U = Q[:, :m] @ y
            res = np.linalg.norm(AQ[:, :m] @ y - U * theta[None, :], axis=0)
            scale = max(float(np.abs(theta).max()), 1e-300)
            if res.max() <= tol * scale:
                return theta, U
        else:
            scale = max(float(np.abs(AQ[:, :m]).max()), 1e-300)
        if m + p > m_max:
            return _dense_top_eigenpairs(_dense_input(M, squared, lower), k)
        Z = AQ[:, m - p:m].copy()
        for _ in range(2):  # full reorthogonalisation, twice (classical Gram-Schmidt is not enough once)
            Z -= Q[:, :m] @ (Q[:, :m].T @ Z)
        W, R = np.linalg.qr(Z)
        if np.abs(np.diag(R)).min() <= 1e-12 * scale * np.sqrt(n):
            # a (nearly) invariant subspace: dense is exact and this is rare (tiny or degenerate inputs)
            return _dense_top_eigenpairs(_dense_input(M, squared, lower), k)
        Q[:, m:m + p] = W
        m += p


def _symmetric_from_lower(M: np.ndarray) -> np.ndarray:
    S = np.tril(M)
    S += np.tril(M, -1).T
    return S


def _dense_input(M: np.ndarray, squared: bool, lower: bool) -> np.ndarray:
    if lower:
        return _symmetric_from_lower(M)
    return M if squared else M * M


def _dense_top_eigenpairs(S: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    n = S.shape[0]
    # eq. (3): H S H with H = I - 11^T/N is double centring; done with row/column means, O(N^2).
    row = S.mean(axis=1)
    tau = -0.5 * (S - row[:, None] - row[None, :] + row.mean())
    w, V = scipy.linalg.eigh(tau, subset_by_index=[n - k, n - 1], overwrite_a=True, check_finite=False,
                             driver="evr")
    return w[::-1], V[:, ::-1]


def classical_mds(G: np.ndarray, n_components: int, *, overwrite: bool = False, squared: bool = False,
                  lower: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Classical MDS of a distance matrix: tau = -1/2 H S H, S = G**2 (eq. 3), top eigenpairs (eq. 4).

    Parameters
    ----------
    G : ndarray of shape (N, N)
        Symmetric distances.
    n_components : int
        Number of leading eigenpairs kept.
    overwrite : bool, default=False
        Square ``G`` in place (it then holds S), when the caller no longer needs G; otherwise S is never
        formed (squared a block at a time in each product).
    squared : bool, default=False
        ``G`` already holds the squared distances S.
    lower : bool, default=False
        Only the lower triangle of ``G`` is set (with ``squared``; the upper one is never read).

    Returns
    -------
    Y : ndarray of shape (N, n_components)
        Embedding ``v_p * sqrt(lambda_p)``, leading dimension first.
    eigenvalues : ndarray of shape (n_components,)
        The kept eigenvalues of tau, descending.
    """
    # eq. (4): only the leading eigenpairs are needed: a few-vector Krylov solver, not the full spectrum
    if squared:
        w, V = _top_eigenpairs_centred(G, n_components, lower=lower)
    elif overwrite:
        w, V = _top_eigenpairs_centred(np.multiply(G, G, out=G), n_components)
    else:
        w, V = _top_eigenpairs_centred(G, n_components, squared=False)
    # Non-Euclidean geodesics can give tiny negative eigenvalues: those axes carry nothing.
    Y = V * np.sqrt(np.clip(w, 0.0, None))[None, :]
    return np.ascontiguousarray(Y), np.array(w, dtype=float)
