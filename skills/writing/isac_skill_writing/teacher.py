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

    def path(self, physics: Any, item: str, args: dict[str, Any]) -> TeachingPath:
        if item not in self.items:
            raise ValueError(f"the digit teacher teaches one of {', '.join(self.items)}; got {item!r}")
        return super().path(physics, item, args)
