"""Child-process bodies for the LTM tests (importable by multiprocessing's spawn start method)."""

from __future__ import annotations

import time
from multiprocessing.connection import Connection

import numpy as np

from isac_arch.memory import LtmStore


def demo_arrays(i: int, rows: int = 400) -> dict[str, np.ndarray]:
    """Deterministic arrays of entry ``i`` (so the parent can check every bit)."""
    rng = np.random.default_rng(i)
    theta = rng.standard_normal((rows, 7))
    theta[i % rows, i % 7] = np.nan
    return {"theta": theta, "mask": rng.random(rows) > 0.5, "i": np.array(i, dtype=np.int64)}


def write_burst(path: str, synchronous: str, start: int, n: int, conn: Connection) -> None:
    """Put ``n`` episodic entries, sending ``(id, i)`` after each put() returned (i.e. after its commit)."""
    with LtmStore(path, synchronous=synchronous) as store:  # type: ignore[arg-type]
        conn.send(("ready", -1))
        for i in range(start, start + n):
            entry_id = store.put("episodic", "demonstration", meta={"i": i}, arrays=demo_arrays(i), skill="burst")
            conn.send((entry_id, i))


def read_while_writing(path: str, n_expected: int, timeout_s: float, conn: Connection) -> None:
    """Poll a read-only store until it holds ``n_expected`` entries; report counts seen and any error."""
    counts: list[int] = []
    errors: list[str] = []
    checked = 0
    t_end = time.monotonic() + timeout_s
    try:
        with LtmStore(path, readonly=True) as store:
            conn.send("ready")
            while time.monotonic() < t_end:
                n = store.count()
                if not counts or counts[-1] != n:
                    counts.append(n)
                latest = store.list(limit=1, newest_first=True)
                if latest:
                    entry = store.get(latest[0].id)
                    want = demo_arrays(entry.meta["i"], rows=50)
                    for name, arr in want.items():
                        got = entry.arrays[name]
                        if got.dtype != arr.dtype or got.shape != arr.shape or got.tobytes() != arr.tobytes():
                            errors.append(f"{entry.id}/{name} differs")
                    checked += 1
                if n >= n_expected:
                    break
    except Exception as exc:  # reported to the parent, which fails the test
        errors.append(repr(exc))
    conn.send((counts, errors, checked))


def write_some(path: str, n: int, tag: str, conn: Connection) -> None:
    """Plain writer for the two-writer test."""
    ids = []
    with LtmStore(path) as store:
        for i in range(n):
            ids.append(store.put("semantic", "label", meta={"tag": tag, "i": i}, label=f"{tag}{i}"))
    conn.send(ids)
