"""A person guiding the pen along a real handwritten character: which record (:func:`pick_record`, the most
:func:`typical` of a label by default) and the teacher's path of it through the arm (:class:`CharacterTeacher`,
the base of the digit and letter teachers; the library registers no teacher itself)."""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np

from isac_arch.skills import Teacher, TeachingPath

from .strokes import DEFAULT_SUBSET, character_from_record, iter_records, teacher_path

__all__ = ["CharacterTeacher", "pick_record", "typical"]


def typical(cands: list[Any]) -> Any:
    """The most typical of several demonstrations of one digit: the medoid of their pen paths.

    A teacher shows a clear, ordinary example of a digit, not its oddest one. Each candidate's
    pen path (ink resampled by arc length, in the order written, bounding box normalised) is
    compared lock-step with the others; the candidate with the smallest sum of distances is the
    medoid. Only the candidates themselves are used: no template, no recogniser, no label other
    than the group's own.
    """
    from isac_handwriting.reading import path_features

    if len(cands) <= 2:
        return cands[0]
    F = np.stack([path_features(d.strokes_mm())[:, :2].ravel() for d in cands])
    dist = np.linalg.norm(F[:, None] - F[None], axis=-1)
    return cands[int(np.argmin(dist.sum(1)))]


def pick_record(label: str | None, *, sample: str | None = None, file: str | Path | None = None,
               seed: int | None = None, records: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """A character record (shared format): ``sample`` by id, else a seeded random one of ``label`` (``seed``), else
    the most typical clean one of ``label``, from ``records``, ``file`` or the shipped subset."""
    recs = records if records is not None else list(iter_records(file if file is not None else DEFAULT_SUBSET))
    where = file if file is not None else ("the records given" if records is not None else "the shipped subset")
    if sample:
        for r in recs:
            if r.get("id") == sample:
                return r
        raise KeyError(f"no digit with id {sample!r} in {where}")
    cands = [r for r in recs if label is None or r.get("label") == label]
    if not cands:
        raise KeyError(f"no digit labelled {label!r} in {where}")
    if seed is not None:
        return random.Random(seed).choice(cands)
    # as the demo teaches: a teacher's clear, ordinary example (the medoid of the clean candidates' pen paths),
    # so that a first `isac teach 6` shows a 6 a person would write, not whichever came first in the file
    from isac_handwriting.teacher import typical

    clean = [r for r in cands if r.get("quality") == "OK"] or cands
    digits = [character_from_record(r, where) for r in clean]
    chosen = typical(digits)
    return next(r for r, d in zip(clean, digits) if d is chosen)


class CharacterTeacher(Teacher):
    """Drags the pen along a handwritten character: ``args["record"]`` (shared format), else ``sample`` (by id) or a
    ``seed``-ed one of ``item``, else the most typical of ``item``, from the shipped digits. A subclass names the
    teacher, its skill and its items."""

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        from .teaching import check_reachable, reach_centre_mm

        try:
            rec = args.get("record") or pick_record(item, sample=args.get("sample"), seed=args.get("seed"))
        except KeyError as exc:
            raise ValueError(str(exc.args[0])) from None
        digit = character_from_record(rec, "teach request")
        size = float(args.get("size_mm", 40.0))
        at = args.get("at") or reach_centre_mm(physics.spec)  # the middle of the body's reach on its surface
        path = teacher_path(digit, size_mm=size, at=tuple(at), lift_mm=float(args.get("lift_mm", 10.0)))
        tp = check_reachable(physics, path)
        tp.meta = {"label": item, "sample": digit.id, "writer": digit.writer, "size_mm": size}
        return tp
