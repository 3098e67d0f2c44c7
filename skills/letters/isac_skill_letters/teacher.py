"""The letter teacher: a person guiding the pen along a real handwritten letter (``isac teach A``, ``isac teach g``).

The letters are UNIPEN's (categories 1b and 1c), of writers the letter reader was never trained on: the shipped
subset :data:`DEFAULT_LETTERS` (``python -m isac_skill_letters.build.subset`` rebuilds it). Like the digit
teacher it drags the pen along the writer's own path, at the writer's own pace, the letter 40 mm tall on the
teaching sheet; what it meant is kept with the episode for evaluation (``teacher_*``), never given to the skill.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from isac_arch.skills import TeachingPath
from isac_handwriting.teacher import CharacterTeacher, pick_record

from .alphabet import LETTERS

__all__ = ["DEFAULT_LETTERS", "MAX_PEN_MM_S", "LetterTeacher", "paced"]

#: letters of held-out writers (sha1(writer) % 5 == 0), a few of each, upper and lower case
DEFAULT_LETTERS = Path(__file__).resolve().parent / "data" / "letters-subset.jsonl.gz"


#: the fastest a teacher guides the pen (the 95th percentile of its speed along the strokes), mm/s
MAX_PEN_MM_S = 250.0


def paced(record: dict[str, Any], *, size_mm: float = 40.0, max_mm_s: float = MAX_PEN_MM_S) -> dict[str, Any]:
    """The letter as a teacher guides the arm through it: at ``size_mm`` no faster than ``max_mm_s``.

    The writers' timing is kept when it is slower. Many wrote their letters 2-5 mm tall in a fraction of a second:
    made 40 mm tall at the same pace the pen swept the paper at over a metre a second, and the compliant arm hit
    it (contact forces of 50 to 6,000 N stopped the arm). Slowing the tablet's clock (its ``rate_hz``) slows
    every stroke alike, so the shape and the rhythm of the writing stay the writer's.
    """
    from isac_handwriting.strokes import character_from_record

    letter = character_from_record(record, "record")
    strokes = [s for s in letter.strokes_mm() if len(s)]
    pts = np.concatenate(strokes)
    h, w = np.ptp(pts[:, 1]), np.ptp(pts[:, 0])
    scale = size_mm / max(h, w / 1.5, 1e-9)  # as teacher_path sizes it
    steps = np.concatenate([np.linalg.norm(np.diff(s, axis=0), axis=1) for s in strokes if len(s) > 1] or [[0.0]])
    speed = float(np.percentile(steps, 95)) * scale * letter.rate_hz
    if speed <= max_mm_s:
        return record
    return {**record, "rate_hz": letter.rate_hz * max_mm_s / speed}


class LetterTeacher(CharacterTeacher):
    """Drags the pen along a handwritten letter (of the shipped held-out letters, or ``record`` of your own): the
    digit teacher's way of teaching, with letters."""

    name = "letters"
    skill = "letters"
    episode_kind = "letter_demonstration"
    items = {ch: f"a handwritten {'capital' if ch.isupper() else 'small'} {ch} (shipped held-out letters; --seed N, "
                 "--sample ID, or --file)" for ch in LETTERS}
    description = "drags the pen along a real handwritten letter (UNIPEN 1b/1c) on the teaching sheet"

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        if item not in self.items:
            raise ValueError(f"the letter teacher teaches one letter a-z or A-Z; got {item!r}")
        rec = args.get("record")
        if not rec:  # the teacher's own example: of the letters, not the digits
            try:
                rec = pick_record(item, sample=args.get("sample"), seed=args.get("seed"),
                                 file=self.config.get("letters", DEFAULT_LETTERS))
            except KeyError as exc:
                raise ValueError(str(exc.args[0])) from None
        size = float(args.get("size_mm", 40.0))
        rec = paced(rec, size_mm=size, max_mm_s=float(self.config.get("max_pen_mm_s", MAX_PEN_MM_S)))
        return super().path(physics, item, {**args, "record": rec})
