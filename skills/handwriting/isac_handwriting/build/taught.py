"""Characters taught through the arm for the offline builders: the demonstrations (taught in worker processes,
saved and loaded without pickles), their knowledge models, and the writer-disjoint validation folds."""

from __future__ import annotations

import hashlib
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["fold_of", "knowledge_models", "load_taught", "save_taught", "teach_demonstrations"]


def fold_of(writer: str) -> int:
    """The writer's validation fold, 0-3 (``sha1 % 5`` minus 1); -1 for a held-out writer."""
    return int(hashlib.sha1(writer.encode()).hexdigest(), 16) % 5 - 1


_worker: dict[str, Any] = {}


def _teach_one(d: Any) -> tuple[str, np.ndarray | None, np.ndarray | None]:
    from ..strokes import teacher_path
    from ..teaching import UnreachablePathError, reach_centre_mm, teach
    from isac_arch.body.physics import BodyPhysics

    if not _worker:
        _worker.update(ph=BodyPhysics.of())  # the default body: the arm the shipped reader is built on
    ph = _worker["ph"]
    ph.reset()
    try:
        ep = teach(ph, teacher_path(d, at=reach_centre_mm(ph.spec)))
    except UnreachablePathError:
        return d.id, None, None
    return d.id, ep.theta().astype(np.float32), np.asarray(ep.contact, bool)


def teach_demonstrations(digits: list[Any], *, jobs: int = 1, log=print, every: int = 500,
                         save: Any = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Demonstrations of characters taught through the arm: by id, theta (N, n_joints + 1: joints and t) and contact (N,).

    ``save(models)`` is called every ``every`` digits (a long run keeps what it taught if stopped).
    """
    from concurrent.futures import ProcessPoolExecutor

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        for i, (key, theta, c) in enumerate(ex.map(_teach_one, digits, chunksize=16)):
            if theta is not None:
                out[key] = (theta, c)
            if (i + 1) % every == 0 or i + 1 == len(digits):
                log(f"taught {i + 1}/{len(digits)} ({time.time() - t0:.0f} s)")
                if save is not None:
                    save(out)
    return out


def save_taught(path: str | Path, taught: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    """Write taught demonstrations (:func:`teach_demonstrations`) to an ``.npz`` (no pickles)."""
    ids = sorted(taught)
    lens = np.array([len(taught[i][1]) for i in ids])
    np.savez(path, ids=np.array(ids), offsets=np.r_[0, np.cumsum(lens)],
             theta=np.concatenate([taught[i][0] for i in ids]), c=np.concatenate([taught[i][1] for i in ids]))


def load_taught(path: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Read :func:`save_taught`'s file: by id, theta (N, n_joints + 1) and contact (N,)."""
    with np.load(path, allow_pickle=False) as z:
        o, th, c = z["offsets"], z["theta"], z["c"]
        return {str(i): (th[o[k]:o[k + 1]].astype(float), c[o[k]:o[k + 1]]) for k, i in enumerate(z["ids"])}


def _km_one(item: tuple[str, np.ndarray, np.ndarray]) -> tuple[str, np.ndarray, np.ndarray] | None:
    from ..models import KnowledgeModel, body_reference
    from ..skill import embed_full

    key, theta, c = item
    if c.sum() < 5:
        return None
    # the default body's reference (cached), the body the demonstrations are taught through
    km = KnowledgeModel.learn(theta[:, :-1], pen_down=c, reference=body_reference(), align="linear")
    return key, embed_full(km.embedding01_, c).astype(np.float32), c


def knowledge_models(taught: dict[str, tuple[np.ndarray, np.ndarray]], *, jobs: int = 1
                     ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Knowledge models (Y of shape (N, 2), pen-down of shape (N,)) of taught demonstrations, with the body's
    reference (what the skill's ``learn`` makes of them), by id."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=jobs) as ex:
        res = ex.map(_km_one, [(k, th, c) for k, (th, c) in taught.items()], chunksize=64)
        return {r[0]: (r[1], r[2]) for r in res if r is not None}
