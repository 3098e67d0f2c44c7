"""The alphabet as a person writes it on a line: which letters there are, where each sits, which cannot be told
apart by case.

Vertical metrics are in x-heights above the baseline (the height of a small ``x``), as type designers give them:
capitals reach :data:`CAP_HEIGHT`, the ascenders of ``b d f h k l`` :data:`ASCENDER` (``t`` a little less),
the descenders of ``g j p q y`` go :data:`DESCENDER` below the baseline, and the dots of ``i j`` stand over the
x-height. The numbers are those of ordinary book faces (x-height about two thirds of the cap height).
"""

from __future__ import annotations

import string

__all__ = ["UPPER", "LOWER", "LETTERS", "TWINS", "CASE_AMBIGUOUS", "CAP_HEIGHT", "ASCENDER", "DESCENDER", "extent",
           "fold", "in_case", "is_letter"]

UPPER = tuple(string.ascii_uppercase)
LOWER = tuple(string.ascii_lowercase)
#: the classes of the letter reader, in its order
LETTERS = UPPER + LOWER

#: letters whose small and capital forms are one shape, only the size differs, and the capital I and the small l
#: (one upright stroke each; among the digits' shapes 0/O and 1/l/I are the same): a reader of the shape alone
#: cannot tell their case, only the line they sit on, the letters around them or a person can
TWINS: dict[str, str] = {**{c: c.upper() for c in "cosvwxz"}, **{c.upper(): c for c in "cosvwxz"}, "I": "l", "l": "I"}
CASE_AMBIGUOUS = frozenset(TWINS)

CAP_HEIGHT = 1.45
ASCENDER = 1.5
DESCENDER = 0.5

_ASCENDERS = set("bdfhkl")
_DESCENDERS = set("gpqy")
_DOT = 1.3  # the top of the dot of i and j


def is_letter(ch: str) -> bool:
    """One ASCII letter, either case."""
    return len(ch) == 1 and ch in string.ascii_letters


def extent(ch: str) -> tuple[float, float]:
    """Bottom and top of the letter ``ch`` on the line, in x-heights above the baseline."""
    if not is_letter(ch):
        raise ValueError(f"expected one letter a-z or A-Z, got {ch!r}")
    if ch.isupper():
        return 0.0, CAP_HEIGHT
    if ch in _ASCENDERS:
        return 0.0, ASCENDER
    if ch == "t":
        return 0.0, 1.3
    if ch in _DESCENDERS:
        return -DESCENDER, 1.0
    if ch == "i":
        return 0.0, _DOT
    if ch == "j":
        return -DESCENDER, _DOT
    return 0.0, 1.0


def fold(label: str | None) -> str | None:
    """The case-insensitive class of a label (what a reader that ignores case would say)."""
    return None if label is None else label.lower()


def in_case(ch: str, upper: bool) -> str:
    """The letter of ``ch``'s shape in the case asked: ``c`` -> ``C``; the capital I's twin is the small l."""
    if ch in TWINS and ch.isupper() != upper:
        return TWINS[ch]
    return ch
