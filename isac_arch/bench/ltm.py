"""Benchmark: long-term memory writes and reads per second, through the LTM agent and direct on the store.

An entry is behaviour-model sized: a (300, 7) float64 trajectory (theta_s), a (25, 6) float64 weight matrix
W of the RBF map, (25, 2) centres and (25,) widths, and ~2 kB of meta. "agent" launches a real group with
only the LTM agent (router, spawned agent, SQLite in a temporary directory) and sends every ``put`` and
``get`` as an ``ltm.query`` request from this process, one at a time, waiting for each reply; "direct"
calls :class:`~isac_arch.memory.LtmStore` in this process on a second file. Both use the store's default
durability (``synchronous=FULL``: one fsync per committed write).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from ..memory.ltm import LtmStore

__all__ = ["bench_ltm", "model_sized_entry"]


def model_sized_entry(i: int, rng: np.random.Generator) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Meta (~2 kB of JSON) and arrays of one behaviour-model-sized entry.

    Returns
    -------
    meta : dict
    arrays : dict
        ``theta`` (300, 7), ``W`` (25, 6), ``centres`` (25, 2), ``widths`` (25,), all float64.
    """
    arrays = {
        "theta": rng.standard_normal((300, 7)),
        "W": rng.standard_normal((25, 6)),
        "centres": rng.standard_normal((25, 2)),
        "widths": rng.random(25) + 0.1,
    }
    meta = {
        "i": i,
        "skill_version": "0.1.0",
        "n_basis": 25,
        "isomap": {"s": 5, "n_components": 2, "residual_variance": [round(float(x), 6) for x in rng.random(8)]},
        "gp": {"length_scale": round(float(rng.random()), 6), "noise": 1e-4,
               "train_error": [round(float(x), 6) for x in rng.random(60)]},
        "dmp": {"alpha_z": 25.0, "beta_z": 6.25, "n_weights": 30,
                "goal": [round(float(x), 6) for x in rng.random(6)]},
        "recognition": {"label": str(i % 10), "confidence": 0.93,
                        "scores": {str(d): round(float(x), 6) for d, x in enumerate(rng.random(10))}},
        "source": f"ep-{i:06d}",
        "notes": "behaviour model learned from one kinesthetic demonstration " * 12,
    }
    return meta, arrays


def _stats(seconds: list[float]) -> dict[str, float]:
    s = np.asarray(seconds)
    return {"per_s": float(len(s) / s.sum()), "ms_p50": float(1e3 * np.median(s)),
            "ms_p95": float(1e3 * np.percentile(s, 95)), "ms_mean": float(1e3 * s.mean())}


def _same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> bool:
    return a.keys() == b.keys() and all(a[k].dtype == b[k].dtype and a[k].shape == b[k].shape
                                        and a[k].tobytes() == b[k].tobytes() for k in a)


def bench_ltm(n: int = 200, *, seed: int = 0) -> dict[str, Any]:
    """Write ``n`` behaviour-model-sized entries then read each back, through the agent and direct.

    Parameters
    ----------
    n : int, default 200
        Entries per mode.
    seed : int, default 0

    Returns
    -------
    dict
        ``n``, ``entry_array_bytes``, ``entry_meta_bytes``, and for ``agent`` and ``direct``:
        ``write`` and ``read`` (each ``per_s``, ``ms_p50``, ``ms_p95``, ``ms_mean``) and ``bit_identical``
        (every array read back equals the one written, byte for byte); ``agent_over_direct_write`` and
        ``agent_over_direct_read``: how many times slower a round trip through the agent is.
    """
    from ..testing import running_group

    if n < 1:
        raise ValueError(f"bench_ltm: n must be >= 1; got {n}.")
    rng = np.random.default_rng(seed)
    entries = [model_sized_entry(i, rng) for i in range(n)]
    result: dict[str, Any] = {
        "n": n,
        "entry_array_bytes": int(sum(a.nbytes for a in entries[0][1].values())),
        "entry_meta_bytes": len(json.dumps(entries[0][0])),
    }
    with tempfile.TemporaryDirectory(prefix="isac-bench-ltm-") as tmp:
        tmp_path = Path(tmp)
        # direct: this process, its own store
        with LtmStore(tmp_path / "direct.sqlite") as store:
            ids, w = [], []
            for meta, arrays in entries:
                t0 = time.perf_counter()
                ids.append(store.put("procedural", "behaviour_model", meta=meta, arrays=arrays, skill="bench",
                                     label=meta["recognition"]["label"]))
                w.append(time.perf_counter() - t0)
            r, same = [], True
            for entry_id, (_, arrays) in zip(ids, entries):
                t0 = time.perf_counter()
                back = store.get(entry_id).arrays
                r.append(time.perf_counter() - t0)
                same &= _same(arrays, back)
        result["direct"] = {"write": _stats(w), "read": _stats(r), "bit_identical": bool(same)}
        # agent: a real group with only the LTM agent
        (tmp_path / "group").mkdir()
        with running_group(tmp_path / "group", agents=["ltm"]) as g:
            ids, w = [], []
            for meta, arrays in entries:
                t0 = time.perf_counter()
                rep = g.request("ltm.query", "put", {"memory": "procedural", "kind": "behaviour_model",
                                                     "meta": meta, "skill": "bench",
                                                     "label": meta["recognition"]["label"]}, arrays=arrays)
                w.append(time.perf_counter() - t0)
                if not rep.ok:
                    raise RuntimeError(f"bench_ltm: put through the agent failed: {rep.error}")
                ids.append(rep.data["id"])
            r, same = [], True
            for entry_id, (_, arrays) in zip(ids, entries):
                t0 = time.perf_counter()
                rep = g.request("ltm.query", "get", {"id": entry_id})
                back = {k: v.to_numpy() for k, v in rep.arrays.items()}
                r.append(time.perf_counter() - t0)
                same &= rep.ok and _same(arrays, back)
        result["agent"] = {"write": _stats(w), "read": _stats(r), "bit_identical": bool(same)}
    result["agent_over_direct_write"] = result["direct"]["write"]["per_s"] / result["agent"]["write"]["per_s"]
    result["agent_over_direct_read"] = result["direct"]["read"]["per_s"] / result["agent"]["read"]["per_s"]
    return result
