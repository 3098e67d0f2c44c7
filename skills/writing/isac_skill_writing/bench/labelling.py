"""Labelling demonstrations through the arm (``isac bench labelling``).

It teaches digits through the simulated arm (in one process, through the same functions the agents call:
:func:`isac_handwriting.teaching.teach`, :meth:`WritingSkill.learn`), and measures the recognisers on
writers that no part of the recogniser was fitted on (neither the templates nor the digit reader: the bench
enforces it by the ``writer`` field, so on the shared development file it tests its held-out writers).
The goals (:data:`GOALS`, issue 14) are judged here.
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


__all__ = ["GOALS", "bench_labelling"]

#: Goals of the labelling benchmark (issue 14), judged on writers the recogniser never saw.
GOALS: dict[str, tuple[str, float]] = {
    "accuracy_combined": (">=", 0.98),          # labelled, and right, over all digits
    "min_class_accuracy": (">=", 0.95),
    "p_all_ten": (">=", 0.80),                  # one demonstration of each digit, all ten labelled right
    "unlabelled": ("<=", 0.02),
    "accuracy_best_guess": (">=", 0.975),       # at 0 % abstention: the threshold cannot hide errors
    "median_labelling_ms": ("<=", 100.0),
}


def bench_labelling(data: str | Path | None = None, *, limit: int = 100, seed: int = 0,
                    use_tesseract: bool = True, by_writer: bool = False, progress: bool = True,
                    body: Any = None) -> dict[str, Any]:
    """Teach ``limit`` digits (stratified by label, seeded; with ``by_writer`` by writer too, see
    :func:`stratified`) of unseen writers through the arm of ``body`` (a BodySpec or an installed body's name;
    None: the default body); learn and label each.

    Returns the figures of :data:`GOALS` judged (``judged``), each recogniser alone, the confusion, the
    reliability of the combined confidence (``reliability``: accuracy against confidence, 10 bins), how
    often Tesseract was consulted and how often its vote decided the label, and one row per digit.
    """
    from isac_arch.skills import Episode
    from isac_handwriting.strokes import load_characters, teacher_path
    from isac_handwriting.bench import progress_bar
    from isac_handwriting.strokes import stratified
    from isac_handwriting.teaching import UnreachablePathError, reach_centre_mm, teach
    from isac_arch.body.physics import BodyPhysics

    from isac_handwriting.reading import reliability
    from isac_skill_writing.skill import WritingSkill
    from isac_handwriting.skill import embed_full

    ph = BodyPhysics.of(body)
    skill = WritingSkill({"use_tesseract": use_tesseract}, body=ph.spec)
    rec = skill.recogniser
    fitted_writers = rec.training_writers  # templates and reader: none of them may be tested on
    digits = load_characters(data)
    usable = [d for d in digits if d.writer not in fitted_writers]
    excluded = len(digits) - len(usable)
    sample = stratified(usable, limit, seed, by_writer=by_writer)
    assert not ({d.writer for d in sample} & fitted_writers)
    at = reach_centre_mm(ph.spec)
    rows = []
    with progress_bar("teach, learn, label", len(sample), progress) as advance:
        for d in sample:
            ph.reset()
            try:
                ep = teach(ph, teacher_path(d, at=at))
            except UnreachablePathError as exc:
                rows.append({"id": d.id, "label": d.label, "error": str(exc)})
                continue
            e = Episode(id=d.id, kind="demonstration", meta={},
                        arrays={"theta": ep.theta(), "contact": ep.contact, "force": ep.force})
            try:
                L = skill.learn(e)
            except Exception as exc:  # a demonstration that cannot be learned is a result too
                rows.append({"id": d.id, "label": d.label, "writer": d.writer, "error": str(exc)})
                continue
            # each part's own reading, outside the timed labelling (the recognition is deterministic: the
            # same as the skill's, which only keeps the combined result)
            c = np.asarray(L.arrays["contact"], bool)
            Y = embed_full(np.asarray(L.arrays["km.embedding01_"]), c)
            r = rec.recognise(Y, c)
            tess_alone = r.tesseract_label
            if use_tesseract and not r.tesseract_consulted:
                # the others were confident: read it anyway, so that "Tesseract alone" is measured on every digit
                tess_alone = rec.tesseract_.recognise(Y, c).label
            rows.append({"id": d.id, "writer": d.writer, "label": d.label, "combined": L.label,
                         "best": r.best, "confidence": L.confidence, "template": r.template_label,
                         "reader": r.reader_label, "cnn": r.cnn_label, "tesseract": tess_alone,
                         "tesseract_consulted": bool(r.tesseract_consulted),
                         "tesseract_decisive": bool(r.tesseract_decisive), "same_as_skill": r.label == L.label,
                         "learning_ms": L.meta["timings_ms"]["knowledge_ms"] + L.meta["timings_ms"]["motion_ms"],
                         "labelling_ms": L.meta["timings_ms"]["labelling_ms"], "n_samples": L.meta["n_samples"]})
            advance()
    ok = [r for r in rows if "error" not in r]
    n = max(len(ok), 1)
    labels = [str(i) for i in range(10)]
    conf = np.zeros((10, 11), int)  # last column: unlabelled
    for r in ok:
        conf[int(r["label"]), 10 if r["combined"] is None else int(r["combined"])] += 1
    # one demonstration of each digit, drawn from these writers, is all labelled right with this chance
    per_class = [conf[c, c] / conf[c].sum() if conf[c].sum() else float("nan") for c in range(10)]
    decisive = [r for r in ok if r["tesseract_decisive"]]
    writer_right: dict[str, list[bool]] = defaultdict(list)
    for r in ok:
        writer_right[r["writer"]].append(r["combined"] == r["label"])
    out = {
        "per_class_accuracy": dict(zip(labels, per_class)),
        "min_class_accuracy": float(np.nanmin(per_class)) if ok else float("nan"),
        "p_all_ten": float(np.prod(per_class)),
        "n": len(rows), "n_learned": len(ok), "errors": [r for r in rows if "error" in r],
        "writers": len({r.get("writer") for r in ok}), "excluded_fitted_writer_digits": excluded,
        "accuracy_combined": sum(r["combined"] == r["label"] for r in ok) / n,
        "accuracy_labelled": sum(r["combined"] == r["label"] for r in ok) / max(sum(r["combined"] is not None
                                                                                    for r in ok), 1),
        "accuracy_best_guess": sum(r["best"] == r["label"] for r in ok) / n,
        "accuracy_reader": sum(r["reader"] == r["label"] for r in ok) / n,
        "accuracy_template": sum(r["template"] == r["label"] for r in ok) / n,
        # None where the reader file has no network (a two-member combination)
        "accuracy_cnn": (sum(r["cnn"] == r["label"] for r in ok) / n
                         if any(r["cnn"] is not None for r in ok) else None),
        # None with --no-tesseract: it read nothing, which is no accuracy of 0 %
        "accuracy_tesseract": sum(r["tesseract"] == r["label"] for r in ok) / n if use_tesseract else None,
        "unlabelled": sum(r["combined"] is None for r in ok) / n,
        "tesseract_consulted": sum(r["tesseract_consulted"] for r in ok) / n,
        # stratified by digit alone (the default draw), a writer with many digits can weigh a lot (on the
        # development file's held-out writers one gives 268 of 1,000), so the share of the largest one and the
        # mean over writers of each writer's own figure are reported beside the pooled one (not judged)
        "draw": "label and writer" if by_writer else "label",
        "largest_writer": max(writer_right, key=lambda w: len(writer_right[w])) if ok else None,
        "largest_writer_share": max(map(len, writer_right.values())) / n if ok else float("nan"),
        "accuracy_combined_writer_mean": float(np.mean([np.mean(v) for v in writer_right.values()])) if ok
        else float("nan"),
        # the bench's own reading of each part must be the skill's: it re-reads the same model
        "readings_match_skill": all(r["same_as_skill"] for r in ok),
        "tesseract_decisive": len(decisive) / n,
        "tesseract_decisive_right": sum(r["best"] == r["label"] for r in decisive),
        "tesseract_decisive_wrong": sum(r["best"] != r["label"] for r in decisive),
        "reliability": reliability(np.array([r["confidence"] for r in ok]),
                                   np.array([r["best"] == r["label"] for r in ok])),
        "median_learning_ms": statistics.median(r["learning_ms"] for r in ok) if ok else None,
        "median_labelling_ms": statistics.median(r["labelling_ms"] for r in ok) if ok else None,
        "confusion": {"rows": labels, "cols": labels + ["unlabelled"], "counts": conf.tolist()},
        "rows": rows,
    }
    out["judged"] = {k: {"goal": f"{op} {v}", "value": out[k],
                        "met": out[k] is not None and bool(out[k] <= v if op == "<=" else out[k] >= v)}
                    for k, (op, v) in GOALS.items()}
    return out
