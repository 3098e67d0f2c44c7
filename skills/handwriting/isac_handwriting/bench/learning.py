"""Timing of the learning stages against scikit-learn doing the same steps.

``bench_learning`` builds realistic demonstrations (real UNIPEN digits of held-out writers, through the
simulator's teacher path and Pinocchio IK of the default body when one is installed, else the closed-form arm of
``_demo_data``), sampled at 100 Hz, concatenated/trimmed to each N, and times each stage.

Growth with N: the ISOMAPs are O(N^2) memory. The spatial one with k neighbours: a k-d tree, O(N k log N),
then all-pairs shortest paths by Floyd-Warshall, O(N^3), or Dijkstra, O(N^2 k log N), whichever is cheaper
(``_isomap_core.geodesic_distances``); the temporal one: the band's monotone-path recursion, O(N^2 s) in
O(s sqrt(N)) vector steps (``_temporal_isomap._band_geodesics``); then a block Krylov solver for the two leading
eigenpairs, a few O(N^2) passes (``_isomap_core._top_eigenpairs_centred``), where a dense ``eigh`` is O(N^3).
The GP hyperparameter search is O(n_opt_max^3) per evaluation (constant in N: one Cholesky factorisation by
LAPACK gives the likelihood, its analytic gradient and Hessian, for trust-region Newton steps) and its
conditioning O(min(N, gp_max_samples)^3); W and the DMP are O(N R^2).

scikit-learn's side: ``Isomap`` runs ``kneighbors_graph``, ``shortest_path(method="auto")`` (Dijkstra on these
graphs) and ``KernelPCA`` (ARPACK for N > 200); its GP ``GaussianProcessRegressor`` with L-BFGS-B from the same
start (ours: Newton steps with the exact Hessian; the likelihood has local optima, and the two searches need not
end in the same one: the quality figures beside the times say where they differ).

Plan for long demonstrations (N >~ 1000): (1) subsample the temporal ISOMAP input in time (x(t) is
smooth at 100 Hz; every k-th sample, k = ceil(N / 500)) and interpolate the embedding back; (2) landmark
ISOMAP (de Silva & Tenenbaum 2003): geodesics from m ~ 200 landmarks only, MDS on them and
triangulation of the rest, O(m N log N); (3) the GP is already conditioned on <= 400 samples.
scikit-learn is imported lazily, inside this module's function only (test / bench dependency).
"""

from __future__ import annotations

import itertools
import statistics
import time
from typing import Any

import numpy as np

from isac_handwriting.models._demo_data import digit_demonstration, iter_digits
from isac_handwriting.models.motion import KnowledgeModel, MotionModel
from isac_handwriting.models._latent_gp import LatentGP
from isac_handwriting.models._latent_to_joint import LatentToJoint
from isac_handwriting.models._dmp import DMP
from isac_handwriting.models._normalise import normalise_unit_square
from isac_handwriting.models._temporal_isomap import TemporalIsomap

__all__ = ["bench_demonstrations", "bench_learning"]


def _demo_of_length(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        from isac_handwriting.models._demo_data import sim_demonstration as make
        make_ok = True
    except Exception:  # pragma: no cover
        make_ok = False
    rng = np.random.default_rng(seed)
    digs = list(itertools.islice(iter_digits(held_out=True), 0, 1500))
    thetas, pens = [], []
    total = 0
    while total < n:
        d = digs[int(rng.integers(len(digs)))]
        try:
            _, th, pen, _ = make(d) if make_ok else digit_demonstration(d)[:3] + (None,)
        except Exception:
            _, th, pen, _ = digit_demonstration(d)
        thetas.append(th)
        pens.append(pen)
        total += len(th)
    theta = np.concatenate(thetas)[:n]
    pen = np.concatenate(pens)[:n]
    return np.arange(n) * 0.01, theta, pen


def _time(fn: Any, repeats: int, cpu: dict[str, float] | None = None, key: str = "") -> float:
    """Median wall-clock seconds of ``fn``; with ``cpu``, also its median CPU seconds as ``cpu[key + "_cpu"]``.

    CPU time (``time.process_time``: this process, all its threads) is what a shared machine's load does not
    inflate, so both are reported; with one BLAS thread (the bench's environment) the two measure the same work.
    """
    ts, cs = [], []
    for _ in range(repeats):
        c, w = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - w)
        cs.append(time.process_time() - c)
    if cpu is not None:
        cpu[key + "_cpu"] = statistics.median(cs)
    return statistics.median(ts)


def bench_demonstrations(n: int = 20) -> dict[str, Any]:
    """Seconds to learn both models (knowledge and motion) from each of ``n`` real demonstrations.

    Held-out digits spread over the data file (the shared sample when present, else the shipped subset),
    through the simulator's teacher path and Pinocchio IK, learned as the skill learns them. The goal
    (0.1 s median on one free core) is judged by the benchmark's rows.
    """
    from isac_handwriting.models._demo_data import sim_demonstration

    digs = list(iter_digits(held_out=True))
    digs = digs[::max(1, len(digs) // n)][:n]
    ts, sizes = [], []
    for d in digs:
        t, theta, pen, _ = sim_demonstration(d)
        c = time.perf_counter()
        MotionModel.learn(t, theta)
        KnowledgeModel.learn(theta, pen_down=pen)
        ts.append(time.perf_counter() - c)
        sizes.append(len(t))
    return {"n": len(ts), "median_s": statistics.median(ts), "max_s": max(ts), "seconds": ts,
            "n_samples_min": min(sizes), "n_samples_max": max(sizes)}


def _affine_rms(Y: np.ndarray, target: np.ndarray) -> float:
    """RMS of ``target`` left after the best affine map of ``Y`` onto it (target units)."""
    A = np.column_stack([Y, np.ones(len(Y))])
    res = target - A @ np.linalg.lstsq(A, target, rcond=None)[0]
    return float(np.sqrt((res ** 2).sum(1).mean()))


def _pen_mm(theta: np.ndarray) -> np.ndarray:
    from isac_arch.body import kinematics as kin
    from isac_arch.body import load_body

    if "pm" not in _KIN:
        _KIN["pm"] = kin.build_model(load_body())
        _KIN["pd"] = _KIN["pm"].createData()
    return np.array([kin.tool_position(_KIN["pm"], _KIN["pd"], q) for q in theta]) * 1000.0


_KIN: dict[str, Any] = {}

#: Goals of ``isac bench learning`` (issue 14): speed-up over scikit-learn doing the same work, at equal quality
LEARNING_GOALS = {"speedup_min": (">=", 10.0), "total_ms_300": ("<=", 100.0)}


def bench_learning(Ns: tuple[int, ...] = (100, 300, 1000, 3000), seed: int = 0, repeats: int = 3,
                   progress: bool = True) -> dict:
    """Median seconds per stage for each N, ours and scikit-learn doing the same work, with the quality of each.

    Equal work, stage by stage:

    * spatial ISOMAP, complete graph (our default): every pair is an edge, so the geodesics are the straight
      distances and ours skips the shortest paths; classical MDS of Euclidean distances is PCA, so
      scikit-learn's equal work is ``PCA(n_components=2)`` (also timed: ``Isomap(n_neighbors=N-1)``, which runs
      Dijkstra on the complete graph: more work, same result);
    * spatial ISOMAP, k = 10: the same k-nearest-neighbour graph, all-pairs shortest paths and two leading
      eigenpairs on both sides (``SpatialIsomap(n_neighbors=10)`` against ``Isomap(n_neighbors=10)``); the
      methods differ, the results do not: ours Floyd-Warshall below N ~ 550 (Dijkstra above, as scikit-learn's
      "auto" on these graphs) and a block Krylov solver, scikit-learn ARPACK;
    * temporal ISOMAP (eq. 5, s = 5): scikit-learn's ``Isomap`` on the same temporal band graph, given as a
      precomputed sparse distance matrix (Dijkstra); ours the band's exact monotone-path recursion
      (``_temporal_isomap._band_geodesics``), equal to Dijkstra's geodesics to rounding;
    * GP: hyperparameters fitted by maximum likelihood on the same 60 samples with the same number of starts
      (``LatentGP().n_restarts`` random draws besides the given values on both sides), the equivalent
      kernel (theta0 RBF + theta2 + theta3 t t' + noise), then conditioned on the same (at most 400) samples.

    Quality beside each time: the embeddings' RMS distance to the pen path after the best affine map (mm;
    equal on both sides when they compute the same thing), and for the GPs the motion model's
    reconstruction (the GP mean at every sample through the same RBF map) in joint space (rad) and at the
    pen (mm, forward kinematics).

    Times are medians of wall-clock seconds (the goal is judged on them); for the three compared stages the
    medians of CPU seconds are kept too (``*_cpu``, ``speedup_*_cpu``, printed beside the wall-clock ratio),
    which do not count the time a process waits for a core on a shared machine (at load 5-7 the wall-clock
    ratios of one stage varied up to 2x between runs).

    Returns
    -------
    dict
        ``{N: {stage times, "sk_*" times, quality figures, "speedup_*", "total"}, ..., "demonstrations":
        bench_demonstrations(), "judged": {...}}``.
    """
    import warnings

    import scipy.sparse
    from sklearn.decomposition import PCA
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, DotProduct, WhiteKernel
    from sklearn.manifold import Isomap

    from isac_handwriting.models._spatial_isomap import SpatialIsomap

    out: dict[Any, Any] = {}
    for n in Ns:
        if progress:
            print(f"learning bench: N = {n}", flush=True)
        t, theta, pen = _demo_of_length(n, seed)
        pen_xy = _pen_mm(theta)  # the pen path of the demonstration (forward kinematics), mm
        r = repeats if n <= 1000 else 1
        row: dict[str, float] = {}
        # spatial, complete graph
        row["spatial_isomap"] = _time(lambda: SpatialIsomap().fit(theta), r)
        row["sk_pca"] = _time(lambda: PCA(n_components=2).fit_transform(theta), r)
        # Dijkstra from every sample over all N^2 edges: O(N^3), minutes at N = 3000, so timed up to N = 1000
        row["sk_isomap_complete"] = (_time(lambda: Isomap(n_neighbors=n - 1, n_components=2).fit(theta), 1)
                                     if n <= 1000 else float("nan"))
        row["spatial_mm"] = _affine_rms(SpatialIsomap().fit(theta).embedding_, pen_xy)
        row["sk_pca_mm"] = _affine_rms(PCA(n_components=2).fit_transform(theta), pen_xy)
        # spatial, k = 10 (the same graph)
        try:
            row["spatial_isomap_k10"] = _time(lambda: SpatialIsomap(n_neighbors=10).fit(theta), r, row,
                                              "spatial_isomap_k10")
            row["spatial_k10_mm"] = _affine_rms(SpatialIsomap(n_neighbors=10).fit(theta).embedding_, pen_xy)
        except ValueError:  # a disconnected 10-NN graph: scikit-learn warns and goes on, ours refuses
            row["spatial_isomap_k10"] = row["spatial_isomap_k10_cpu"] = row["spatial_k10_mm"] = float("nan")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            row["sk_isomap_k10"] = _time(lambda: Isomap(n_neighbors=10, n_components=2).fit(theta), r, row,
                                         "sk_isomap_k10")
            row["sk_k10_mm"] = _affine_rms(Isomap(n_neighbors=10, n_components=2).fit_transform(theta), pen_xy)
        # temporal: the same band graph
        row["temporal_isomap"] = _time(lambda: TemporalIsomap().fit(theta, t=t), r, row, "temporal_isomap")
        rows_, cols_, w_ = [], [], []
        for lag in range(1, 6):
            rows_.append(np.arange(n - lag))
            cols_.append(np.arange(lag, n))
            w_.append(np.maximum(np.linalg.norm(theta[lag:] - theta[:-lag], axis=1), 1e-12))
        band = scipy.sparse.coo_matrix((np.concatenate(w_), (np.concatenate(rows_), np.concatenate(cols_))),
                                       shape=(n, n)).tocsr()
        band = band.maximum(band.T).tocsr()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            row["sk_temporal_isomap"] = _time(lambda: Isomap(n_neighbors=None, radius=np.inf, metric="precomputed",
                                                             n_components=2).fit(band), r, row,
                                              "sk_temporal_isomap")
        # GP: same samples, same starts
        x, _ = normalise_unit_square(TemporalIsomap().fit_transform(theta, t=t))
        idx = np.unique(np.linspace(0, n - 1, min(n, 400)).round().astype(int))
        row["gp"] = _time(lambda: LatentGP().fit(t[idx], x[idx]), r, row, "gp")
        gp = LatentGP().fit(t[idx], x[idx])
        tn = ((t - t[0]) / (t[-1] - t[0]))[:, None]
        sub = idx[np.unique(np.linspace(0, len(idx) - 1, 60).round().astype(int))]

        def sk_gp() -> list[Any]:
            models = []
            for d in range(2):
                kern = (C(1.0, (1e-3, 1e3)) * RBF(0.1, (1e-3, 1.0)) + C(0.1, (1e-6, 1e2))
                        + C(0.1, (1e-6, 1e2)) * DotProduct(sigma_0=0.0, sigma_0_bounds="fixed")
                        + WhiteKernel(1e-4, (1e-9, 1e-1)))
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", ConvergenceWarning)
                    k_fit = GaussianProcessRegressor(kern, alpha=1e-8, n_restarts_optimizer=LatentGP().n_restarts,
                                                     random_state=0
                                                     ).fit(tn[sub], x[sub, d]).kernel_
                    models.append(GaussianProcessRegressor(k_fit, alpha=1e-8, optimizer=None).fit(tn[idx], x[idx, d]))
            return models

        row["sk_gp"] = _time(sk_gp, 1 if n > 1000 else r, row, "sk_gp")
        sk = sk_gp()
        for name, xm in (("gp", gp.predict(t)), ("sk_gp", np.column_stack([m.predict(tn) for m in sk]))):
            th = LatentToJoint().fit(xm, theta).predict(xm)
            row[f"{name}_rad"] = float(np.sqrt(np.mean((th - theta) ** 2)))
            row[f"{name}_mm"] = float(np.sqrt(((_pen_mm(th) - pen_xy) ** 2).sum(1).mean()))
        xm = gp.predict(t)
        row["map"] = _time(lambda: LatentToJoint().fit(xm, theta), r)
        rec = LatentToJoint().fit(xm, theta).predict(xm)
        row["dmp"] = _time(lambda: DMP().fit(t, rec), r)
        # all stages, as the skill learns a demonstration: 7 runs (20-60 ms each at N <= 1000) so that the median
        # is not one load spike of a shared machine; the CPU seconds beside it do not count waiting for a core
        row["total"] = _time(lambda: (MotionModel.learn(t, theta), KnowledgeModel.learn(theta)),
                             max(r, 7) if n <= 1000 else r, row, "total")
        row["speedup_spatial_complete"] = row["sk_pca"] / row["spatial_isomap"]
        row["speedup_spatial_k10"] = row["sk_isomap_k10"] / row["spatial_isomap_k10"]
        row["speedup_temporal"] = row["sk_temporal_isomap"] / row["temporal_isomap"]
        row["speedup_isomap"] = ((row["sk_pca"] + row["sk_temporal_isomap"])
                                 / (row["spatial_isomap"] + row["temporal_isomap"]))
        row["speedup_gp"] = row["sk_gp"] / row["gp"]
        for sp, ours, theirs in (("spatial_k10", "spatial_isomap_k10", "sk_isomap_k10"),
                                 ("temporal", "temporal_isomap", "sk_temporal_isomap"), ("gp", "gp", "sk_gp")):
            row[f"speedup_{sp}_cpu"] = row[f"{theirs}_cpu"] / row[f"{ours}_cpu"]
        out[n] = row
    out["demonstrations"] = bench_demonstrations()
    sp = [min(out[n][k] for k in ("speedup_spatial_k10", "speedup_temporal", "speedup_gp"))
          for n in (300, 1000) if n in out]
    judged = {}
    if sp:
        judged["speedup_min"] = {"goal": ">= 10 (N = 300 and 1000: k = 10 spatial, temporal, GP)",
                                 "value": min(sp), "met": bool(min(sp) >= 10.0)}
    if 300 in out:
        judged["total_ms_300"] = {"goal": "<= 100", "value": out[300]["total"] * 1e3,
                                  "met": bool(out[300]["total"] * 1e3 <= 100.0)}
    out["judged"] = judged
    return out


if __name__ == "__main__":  # pragma: no cover
    res = bench_learning()
    demos = res.pop("demonstrations")
    print(res.pop("judged"))
    keys = list(next(iter(res.values())))
    print("N     " + " ".join(f"{k:>15s}" for k in keys))
    for n, row in res.items():
        print(f"{n:<5d} " + " ".join(f"{row[k]:15.4f}" for k in keys))
    print(f"{demos['n']} real demonstrations: median {demos['median_s']:.4f} s, max {demos['max_s']:.4f} s")
