"""The arm calibration (the knowledge model's joint-space reference, the orientation prior, ...) and the
helpers every recogniser is calibrated with: a threshold leaving a share unlabelled, reliability diagrams."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["DEFAULT_CALIBRATION", "fit_threshold", "load_calibration", "reliability"]

DEFAULT_CALIBRATION = Path(__file__).resolve().parent.parent / "data" / "arm_calibration.npz"
_ERR_CAL = ("arm calibration file {path} not found; rebuild it with `OPENBLAS_NUM_THREADS=1 python -m "
            "isac_skill_writing.build.calibrate_arm --data <the shared unipen-1a-dev.jsonl.gz>` "
            "or pass calibration=None")


def load_calibration(path: str | Path = DEFAULT_CALIBRATION) -> dict[str, np.ndarray]:
    """The arm calibration arrays (``orientation_prior`` (8,), ``temperature``, ``tess_channel`` (10, 11), ...).

    Its ``reference`` (6, 2) is the body's geometry, fitted on the body named by ``meta_body``: the skill uses it
    on that body only, and the reference of the body's kinematics (:func:`~isac_handwriting.models.body_reference`)
    on any other (``HandwritingSkill.reference``).
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(_ERR_CAL.format(path=path))
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def fit_threshold(proba: np.ndarray, max_unlabelled: float = 0.01) -> float:
    """Largest confidence threshold leaving at most ``max_unlabelled`` of models unlabelled.

    Parameters
    ----------
    proba : array of shape (n, 10)
        Combined probabilities on validation writers.
    max_unlabelled : float
        Share of the validation models that may be left for a person to label.
    """
    conf = np.sort(np.asarray(proba).max(1))
    k = int(np.floor(max_unlabelled * len(conf)))
    return float(conf[k]) if k > 0 else float(conf[0]) * 0.999


def reliability(confidence: np.ndarray, right: np.ndarray, bins: int = 10) -> dict[str, Any]:
    """Accuracy against confidence in equal-width bins (a reliability diagram's data) and the expected
    calibration error (the count-weighted mean gap between a bin's accuracy and its mean confidence).

    Parameters
    ----------
    confidence : array of shape (n,)
        Confidence of each decision, in [0, 1].
    right : bool array of shape (n,)
        Whether each decision was right.
    """
    conf = np.asarray(confidence, float)
    right = np.asarray(right, bool)
    edges = np.linspace(0.0, 1.0, bins + 1)
    k = np.clip(np.digitize(conf, edges[1:-1]), 0, bins - 1)
    n = np.bincount(k, minlength=bins)
    acc = np.bincount(k, right.astype(float), bins) / np.maximum(n, 1)
    mean_conf = np.bincount(k, conf, bins) / np.maximum(n, 1)
    return {"edges": edges.tolist(), "count": n.tolist(), "accuracy": acc.tolist(),
            "confidence": mean_conf.tolist(), "ece": float((n * np.abs(acc - mean_conf)).sum() / max(n.sum(), 1))}
