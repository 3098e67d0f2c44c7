"""The letter teacher: a person guiding the pen along a real handwritten letter (``isac teach A``, ``isac teach g``).

The letters are UNIPEN's (categories 1b and 1c), of writers the letter reader was never trained on: the shipped
subset :data:`DEFAULT_LETTERS` (``python -m isac_skill_letters.data_subset`` rebuilds it). Like the digit
teacher it drags the pen along the writer's own path, at the writer's own pace, the letter 40 mm tall on the
teaching sheet; what it meant is kept with the episode for evaluation (``teacher_*``), never given to the skill.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from isac_arch.skills import Teacher, TeachingPath

from .alphabet import LETTERS

__all__ = ["DEFAULT_LETTERS", "LetterTeacher"]

#: letters of held-out writers (sha1(writer) % 5 == 0), a few of each, upper and lower case
DEFAULT_LETTERS = Path(__file__).resolve().parent / "data" / "letters-subset.jsonl.gz"


class LetterTeacher(Teacher):
    """Drags the pen along a handwritten letter (of the shipped held-out letters, or ``record`` of your own)."""

    name = "letters"
    skill = "letters"
    episode_kind = "letter_demonstration"
    items = {ch: f"a handwritten {'capital' if ch.isupper() else 'small'} {ch} (shipped held-out letters; --seed N, "
                 "--sample ID, or --file)" for ch in LETTERS}
    description = "drags the pen along a real handwritten letter (UNIPEN 1b/1c) on the teaching sheet"

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        from isac_skill_writing.digits import digit_from_record, teacher_path
        from isac_skill_writing.page import pick_digit
        from isac_skill_writing.teaching import check_reachable

        if item not in self.items:
            raise ValueError(f"the letter teacher teaches one letter a-z or A-Z; got {item!r}")
        try:
            rec = args.get("record") or pick_digit(item, sample=args.get("sample"), seed=args.get("seed"),
                                                   file=self.config.get("letters", DEFAULT_LETTERS))
        except KeyError as exc:
            raise ValueError(str(exc.args[0])) from None
        letter = digit_from_record(rec, "teach request")
        size = float(args.get("size_mm", 40.0))
        at = args.get("at")
        path = teacher_path(letter, size_mm=size, **({"at": tuple(at)} if at else {}),
                            lift_mm=float(args.get("lift_mm", 10.0)))
        tp = check_reachable(physics, path)
        tp.meta = {"label": item, "letter": letter.id, "writer": letter.writer, "size_mm": size}
        return tp
