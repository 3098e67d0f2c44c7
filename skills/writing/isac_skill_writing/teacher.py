"""The digit teacher (``isac_arch.teachers: digits``): the path a person would drag the pen along to demonstrate a
digit (``isac teach 6``), from the shipped held-out digits."""

from __future__ import annotations

from typing import Any

from isac_arch.skills import TeachingPath
from isac_handwriting.teacher import CharacterTeacher

from .skill import NUMBER_WORDS

__all__ = ["DigitTeacher"]


class DigitTeacher(CharacterTeacher):
    """A person guiding the pen along a real handwritten digit (UNIPEN, the shipped held-out digits)."""

    name = "digits"
    skill = "writing"
    episode_kind = "demonstration"
    items = {str(i): f"a handwritten {w} (of the shipped held-out digits; --sample ID, --seed N, or a "
                     f"record of your own with --file)" for i, w in enumerate(NUMBER_WORDS)}
    description = "drags the pen along a real handwritten digit on the page"
    example = ("1", "write one")
    #: as ``isac bench writing`` judges a written digit against the teacher's (issue 13): at least 99 % medians
    measures = {"coverage": 0.99, "precision": 0.99}

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        if item not in self.items:
            raise ValueError(f"the digit teacher teaches one of {', '.join(self.items)}; got {item!r}")
        return super().path(physics, item, args)

    def measure(self, item: str, args: dict[str, Any], observations: dict[str, dict[str, Any]]) -> dict[str, float]:
        """Coverage and precision of the ink the page observer saw against the path taught for ``item``
        (:func:`~isac_skill_writing.bench.writing.ink_metrics`, the writing bench's measure: both aligned, so
        where either lies on the page does not count); 0 for both when there is no ink."""
        import numpy as np
        from isac_handwriting.strokes import character_from_record, teacher_path
        from isac_handwriting.teacher import pick_record

        from .bench.writing import ink_metrics

        ink = [np.asarray(s, float) for s in (observations.get("page") or {}).get("strokes") or [] if len(s) >= 2]
        if not ink:
            return {"coverage": 0.0, "precision": 0.0}
        rec = args.get("record") or pick_record(item, sample=args.get("sample"), seed=args.get("seed"))
        path = teacher_path(character_from_record(rec, "measure"), size_mm=float(args.get("size_mm", 40.0)),
                            lift_mm=float(args.get("lift_mm", 10.0)))
        m = ink_metrics(ink, [np.asarray(s, float)[:, :2] for s in path.strokes_mm()])
        return {"coverage": m["coverage"], "precision": m["precision"]}
