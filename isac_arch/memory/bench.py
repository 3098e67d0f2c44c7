"""Throughput of the long-term memory store, measured directly on the SQLite file (no agent, no Zenoh)."""

from __future__ import annotations

import os
import tempfile
import time
from typing import Any, Literal

import numpy as np

from .ltm import LtmStore

__all__ = ["bench_ltm_store"]


def bench_ltm_store(
    n: int = 200,
    array_shape: tuple[int, ...] = (300, 7),
    *,
    synchronous: Literal["FULL", "NORMAL"] = "FULL",
    path: str | os.PathLike[str] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Write then read back ``n`` behaviour-model-sized entries and time both.

    Each entry is a procedural ``behaviour_model`` with a small meta dict and one float64 array of
    ``array_shape`` (the default is a 300-sample, 7-column trajectory, 16.8 kB). Each write is its own
    committed transaction, as the agent does; each read is ``get(id)`` with the array.

    Parameters
    ----------
    n : int, default 200
        Entries to write and read.
    array_shape : tuple of int, default (300, 7)
    synchronous : {"FULL", "NORMAL"}, default "FULL"
        Durability level of the store under test.
    path : path-like, optional
        Store file; default a fresh file in a temporary directory, removed afterwards.
    seed : int, default 0

    Returns
    -------
    dict
        ``n``, ``array_shape``, ``array_bytes``, ``synchronous``, ``writes_per_s``, ``reads_per_s``,
        ``write_ms_mean``, ``write_ms_p95``, ``read_ms_mean``, ``read_ms_p95``, ``file_bytes`` and
        ``bit_identical`` (every array read back equals the one written, byte for byte).
    """
    if n < 1:
        raise ValueError(f"bench_ltm_store: n must be >= 1; got {n}.")
    rng = np.random.default_rng(seed)
    data = [rng.standard_normal(array_shape) for _ in range(n)]
    with tempfile.TemporaryDirectory(prefix="isac-ltm-bench-") as tmp:
        file = os.fspath(path) if path is not None else os.path.join(tmp, "ltm.sqlite")
        with LtmStore(file, synchronous=synchronous) as store:
            ids, write_s = [], []
            for i, arr in enumerate(data):
                t0 = time.perf_counter()
                ids.append(
                    store.put("procedural", "behaviour_model", meta={"i": i, "n_basis": 25},
                              arrays={"weights": arr}, skill="bench", label=str(i % 10))
                )
                write_s.append(time.perf_counter() - t0)
            read_s, identical = [], True
            for entry_id, arr in zip(ids, data):
                t0 = time.perf_counter()
                back = store.get(entry_id).arrays["weights"]
                read_s.append(time.perf_counter() - t0)
                identical &= back.dtype == arr.dtype and back.shape == arr.shape and back.tobytes() == arr.tobytes()
            file_bytes = sum(os.path.getsize(file + s) for s in ("", "-wal") if os.path.exists(file + s))
    w, r = np.asarray(write_s), np.asarray(read_s)
    return {
        "n": n,
        "array_shape": list(array_shape),
        "array_bytes": int(data[0].nbytes),
        "synchronous": synchronous,
        "writes_per_s": float(n / w.sum()),
        "reads_per_s": float(n / r.sum()),
        "write_ms_mean": float(1e3 * w.mean()),
        "write_ms_p95": float(1e3 * np.percentile(w, 95)),
        "read_ms_mean": float(1e3 * r.mean()),
        "read_ms_p95": float(1e3 * np.percentile(r, 95)),
        "file_bytes": int(file_bytes),
        "bit_identical": bool(identical),
    }
