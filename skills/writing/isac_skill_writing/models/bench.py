"""Timing of the learning stages against scikit-learn doing the same steps.

``bench_learning`` builds realistic demonstrations (real UNIPEN digits of held-out writers, through the
simulator's teacher path and Pinocchio IK when :mod:`isac_sim` is importable, else the closed-form arm of
``_demo_data``), sampled at 100 Hz, concatenated/trimmed to each N, and times each stage.

Growth with N: the ISOMAPs are O(N^2) memory and O(N^2 log N) (Dijkstra) + O(N^2 k) (eigh subset) time;
the GP hyperparameter search is O(n_opt_max^3) per evaluation (constant in N) and its conditioning
O(min(N, gp_max_samples)^3); W and the DMP are O(N R^2).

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

from ._demo_data import digit_demonstration, iter_digits
from .motion import KnowledgeModel, MotionModel
from ._latent_gp import LatentGP
from ._latent_to_joint import LatentToJoint
from ._dmp import DMP
from ._normalise import normalise_unit_square
from ._temporal_isomap import TemporalIsomap

__all__ = ["bench_demonstrations", "bench_learning"]


def _demo_of_length(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    try:
        from ._demo_data import sim_demonstration as make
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


def _time(fn: Any, repeats: int) -> float:
    ts = []
    for _ in range(repeats):
        c = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - c)
    return statistics.median(ts)


def bench_demonstrations(n: int = 20) -> dict[str, Any]:
    """Seconds to learn both models (knowledge and motion) from each of ``n`` real demonstrations.

    Held-out digits spread over the data file (the shared sample when present, else the shipped subset),
    through the simulator's teacher path and Pinocchio IK, learned as the skill learns them. The goal
    (0.1 s median on one free core) is judged by the benchmark's rows.
    """
    from ._demo_data import sim_demonstration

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


def bench_learning(Ns: tuple[int, ...] = (100, 300, 1000, 3000), seed: int = 0, repeats: int = 3) -> dict:
    """Median seconds per stage for each N, ours and scikit-learn's, and for real demonstrations.

    Returns
    -------
    dict
        ``{N: {"spatial_isomap": s, "temporal_isomap": s, "gp": s, "map": s, "dmp": s, "total": s,
        "sk_isomap": s, "sk_gp": s, "speedup_isomap": x, "speedup_gp": x}, ..., "demonstrations":
        bench_demonstrations()}``. scikit-learn's Isomap runs with ``n_neighbors=N-1`` (our default
        spatial graph) and with ``n_neighbors=10`` for the temporal step's analogue; its GPR uses the
        equivalent kernel with one restart on all samples.
    """
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel as C, DotProduct, WhiteKernel
    from sklearn.manifold import Isomap

    out: dict[int, dict[str, float]] = {}
    for n in Ns:
        t, theta, pen = _demo_of_length(n, seed)
        r = repeats if n <= 1000 else 1
        row: dict[str, float] = {}
        row["spatial_isomap"] = _time(lambda: KnowledgeModel.learn(theta), r)
        row["temporal_isomap"] = _time(lambda: TemporalIsomap().fit(theta, t=t), r)
        x, _ = normalise_unit_square(TemporalIsomap().fit_transform(theta, t=t))
        idx = np.unique(np.linspace(0, n - 1, min(n, 400)).round().astype(int))
        row["gp"] = _time(lambda: LatentGP().fit(t[idx], x[idx]), r)
        gp = LatentGP().fit(t[idx], x[idx])
        xm = gp.predict(t)
        row["map"] = _time(lambda: LatentToJoint().fit(xm, theta), r)
        rec = LatentToJoint().fit(xm, theta).predict(xm)
        row["dmp"] = _time(lambda: DMP().fit(t, rec), r)
        row["total"] = _time(lambda: (MotionModel.learn(t, theta), KnowledgeModel.learn(theta)), r)
        row["sk_isomap"] = _time(lambda: (Isomap(n_neighbors=n - 1, n_components=2).fit(theta),
                                          Isomap(n_neighbors=10, n_components=2).fit(theta)), r)
        tn = ((t - t[0]) / (t[-1] - t[0]))[:, None]
        kern = C(1.0) * RBF(0.1) + C(0.1) + C(0.1) * DotProduct(sigma_0=0.0, sigma_0_bounds="fixed") + WhiteKernel(1e-4)
        m = min(n, 400)
        row["sk_gp"] = _time(lambda: [GaussianProcessRegressor(kern, alpha=1e-8, n_restarts_optimizer=1, random_state=0)
                                      .fit(tn[idx], x[idx, d]) for d in range(2)], 1) if m else float("nan")
        row["speedup_isomap"] = row["sk_isomap"] / (row["spatial_isomap"] + row["temporal_isomap"])
        row["speedup_gp"] = row["sk_gp"] / row["gp"]
        out[n] = row
    out["demonstrations"] = bench_demonstrations()  # type: ignore[assignment]
    return out


if __name__ == "__main__":  # pragma: no cover
    res = bench_learning()
    demos = res.pop("demonstrations")
    keys = list(next(iter(res.values())))
    print("N     " + " ".join(f"{k:>15s}" for k in keys))
    for n, row in res.items():
        print(f"{n:<5d} " + " ".join(f"{row[k]:15.4f}" for k in keys))
    print(f"{demos['n']} real demonstrations: median {demos['median_s']:.4f} s, max {demos['max_s']:.4f} s")
