"""The core's vocabulary knows nothing of writing (issue 25).

No identifier and no string (docstrings and f-strings included) of a module under ``isac_arch/`` names a pen,
paper, page, ink, digit, writer or letter, as a word or as part of an identifier (``pen_down``, ``writer_cpu_s``):
those are the writing skill's words, and a body's, never the core's. Every ``.py`` is tokenized (:mod:`tokenize`,
nothing is imported); its NAME and STRING tokens are split into words at every non-letter (``_`` included) and
at camelCase boundaries (``penDown`` -> ``pen``, ``Down``; ``PDFWriter`` -> ``PDF``, ``Writer``), a string's
escapes (``\\n``) being non-letters; a word is compared lower-cased. Comments are not read.

:data:`ALLOWED` lists the few generic uses, per file and word, each with why.
"""

from __future__ import annotations

import re
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "isac_arch"

#: the words of writing, singular and plural
WORDS = frozenset({"pen", "pens", "paper", "papers", "page", "pages", "ink", "inks", "digit", "digits",
                   "writer", "writers", "letter", "letters"})

#: (file under the repository, word, why it is not writing's)
ALLOWED: tuple[tuple[str, str, str], ...] = (
    ("isac_arch/record.py", "writer",
     "the mcap library's names: its module mcap.writer and its class Writer, which the recorder writes with"),
    ("isac_arch/view/_browser.py", "page",
     "a web page: Playwright's Page object and the Chrome DevTools Protocol's Page domain (Page.startScreencast)"),
)

_KINDS = {tokenize.NAME, tokenize.STRING} | ({tokenize.FSTRING_MIDDLE} if hasattr(tokenize, "FSTRING_MIDDLE") else set())
#: an acronym (a run of capitals not followed by a small letter), or a word of small letters with its capital
_WORD = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+")
_ESCAPE = re.compile(r"\\.")


def words_of(text: str) -> list[str]:
    """The words of an identifier or a string: split at non-letters and at camelCase boundaries."""
    return _WORD.findall(text)


def hits(path: Path) -> list[tuple[int, str]]:
    """(line, word) for every word of :data:`WORDS` in the NAME and STRING tokens of ``path``."""
    out = []
    with path.open("rb") as fh:
        for tok in tokenize.tokenize(fh.readline):
            if tok.type not in _KINDS:
                continue
            text = tok.string if tok.type == tokenize.NAME else _ESCAPE.sub(" ", tok.string)
            for i, line in enumerate(text.split("\n")):
                out += [(tok.start[0] + i, w) for w in words_of(line) if w.lower() in WORDS]
    return out


def test_words_are_split_at_underscores_non_letters_and_camel_case():
    assert words_of("writer_cpu_s") == ["writer", "cpu", "s"]
    assert words_of("penDown") == ["pen", "Down"]
    assert words_of("PDFWriter") == ["PDF", "Writer"]
    assert words_of("MIN_INK_POINTS") == ["MIN", "INK", "POINTS"]
    assert words_of("the page's 2nd line") == ["the", "page", "s", "nd", "line"]
    # a word that only contains one is not one
    assert not {w.lower() for w in words_of("tidigits/dhd.2934z.raw penalty inkling")} & WORDS


def test_hits_are_found_in_names_strings_and_f_strings_not_in_comments(tmp_path: Path):
    f = tmp_path / "m.py"
    f.write_text('pen_tip = 1  # the paper\ns = "a letter\\ninks"\nt = f"{pen_tip} pages"\n"""a\nDigit"""\n')
    assert hits(f) == [(1, "pen"), (2, "letter"), (2, "inks"), (3, "pen"), (3, "pages"), (5, "Digit")]


def test_the_allowlist_is_short_honest_and_used():
    assert len(ALLOWED) <= 5, "the allowlist is for a few generic uses, not for what the core should not say"
    for file, word, reason in ALLOWED:
        assert word in WORDS and len(reason.split()) >= 5, (file, word, reason)
        assert (ROOT / file).is_file(), f"{file} is allowed {word!r} but does not exist: remove the entry"
        assert word in {w.lower() for _, w in hits(ROOT / file)}, \
            f"{file} no longer says {word!r}: remove its entry from ALLOWED"


def test_the_core_names_no_pen_paper_page_ink_digit_writer_or_letter():
    allowed = {(file, word) for file, word, _ in ALLOWED}
    found = []
    for path in sorted(CORE.rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        found += [f"{rel}:{line}:{w}" for line, w in hits(path) if (rel, w.lower()) not in allowed]
    assert not found, ("the core speaks of writing (the skill's or a body's words; say it generically, or add a "
                       "generic use to ALLOWED with why):\n" + "\n".join(found))
