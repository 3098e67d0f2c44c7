"""Benchmark of the recognisers on HELD-OUT writers through the synthetic distortion.

Usage::

    python -m isac_skill_writing.bench.recognition --data ../shared/data/unipen-1a-dev.jsonl.gz --limit 500
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from isac_skill_writing.recognition import Recogniser
from isac_handwriting.reading import distort
from isac_handwriting.strokes import is_held_out, load_characters, stratified
from isac_handwriting.reading import MIN_INK_POINTS
from isac_skill_writing.recognition._template import DEFAULT_TEMPLATES

__all__ = ["bench_recognition", "main"]


def bench_recognition(data_path: str | Path, limit: int = 500, seed: int = 0, *,
                      templates: str | Path = DEFAULT_TEMPLATES, use_tesseract: bool = True,
                      strength: float = 1.0) -> dict:
    """Recognise ``limit`` held-out digits (stratified by label, seeded) one at a time.

    Each digit is turned into a knowledge model by :func:`distort` (random orientation,
    anisotropy, shear, warp, noise, 100 Hz, pen-up samples) and labelled by one call of
    :meth:`Recogniser.recognise` (templates and one Tesseract call for its 8 pictures), timed.

    Returns
    -------
    dict
        ``n``, ``accuracy`` (combined label right, over all digits; unlabelled count as not
        right), ``accuracy_labelled`` (over labelled ones), ``accuracy_best`` (combined argmax,
        threshold ignored), ``tesseract_accuracy``, ``template_accuracy``, ``unlabelled``
        (share), ``confusion`` (10x10, rows true, columns combined argmax),
        ``tesseract_confusion`` (10x11, last column: no reading), ``median_ms``,
        ``p90_ms``, ``writers_disjoint`` (test writers not among template writers),
        ``n_test_writers``.
    """
    # the digit reader reads upright models, as the arm makes them; these stand-ins come in any of the 8
    # orientations, so this bench measures the orientation-free parts: the templates and Tesseract
    rec = Recogniser(templates, use_tesseract=use_tesseract, reader=None)
    digits = [d for d in load_characters(data_path, held_out=True)
              if sum(len(s) for s in d.strokes_mm()) >= MIN_INK_POINTS
              and float(np.ptp(np.concatenate(d.strokes_mm()), 0).max()) > 0]
    sample = stratified(digits, limit, seed)
    test_writers = {d.writer for d in sample}
    assert all(is_held_out(w) for w in test_writers)
    disjoint = not (test_writers & rec.template_.template_writers)
    rng = np.random.default_rng(seed)
    conf = np.zeros((10, 10), int)
    tconf = np.zeros((10, 11), int)
    right = right_best = right_t = right_tmpl = unlabelled = 0
    times = []
    for d in sample:
        Y, pen, _k = distort(d, rng, strength=strength)
        t0 = time.perf_counter()
        r = rec.recognise(Y, pen)
        times.append(time.perf_counter() - t0)
        y = int(d.label)
        conf[y, int(r.best)] += 1
        right += r.label == d.label
        right_best += r.best == d.label
        right_tmpl += r.template_label == d.label
        unlabelled += r.label is None
        if r.tesseract is not None:
            right_t += r.tesseract_label == d.label
            tconf[y, 10 if r.tesseract_label is None else int(r.tesseract_label)] += 1
    n = len(sample)
    return {
        "n": n, "seed": seed, "strength": strength,
        "accuracy": right / n,
        "accuracy_labelled": right / max(n - unlabelled, 1),
        "accuracy_best": right_best / n,
        "tesseract_accuracy": (right_t / n) if use_tesseract else None,
        "template_accuracy": right_tmpl / n,
        "unlabelled": unlabelled / n,
        "confusion": conf.tolist(), "tesseract_confusion": tconf.tolist(),
        "median_ms": 1e3 * float(np.median(times)), "p90_ms": 1e3 * float(np.quantile(times, .9)),
        "writers_disjoint": disjoint, "n_test_writers": len(test_writers),
        "threshold": rec.threshold_,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Benchmark recognition on held-out writers")
    ap.add_argument("--data", required=True)
    ap.add_argument("--limit", type=int, default=500)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-tesseract", action="store_true")
    ap.add_argument("--strength", type=float, default=1.0)
    a = ap.parse_args(argv)
    res = bench_recognition(a.data, a.limit, a.seed, use_tesseract=not a.no_tesseract,
                            strength=a.strength)
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
