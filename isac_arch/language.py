"""Command analysis (the article's eq. 27 and Figure 3): a lexicon and the grammar Action + Object.

Several actions may follow in a row ("write four, write two"); an action carries over a conjunction
("write four and two"). An optional subject and politeness ("ISAC, please ...") are accepted; case and
punctuation do not matter. Generic modifiers are understood for any skill: a size ("30 millimetres tall",
"3 cm") and a speed ("slowly", "quickly", "twice as fast"). They apply to every object of their action.

A skill's lexicon (:func:`isac_arch.skills.merged_lexicon`) may add, besides its words: modifier words for the
object after them, a free-word slot (a word it has no entry for, as typed), and phrase readers, functions that
read one object of several words ("one hundred and five"); and a filler word that only one of an action's
skills declares ("the *word* twelve", "the *number* twelve") gives the object after it to that skill. The
parser knows none of these words itself.
"""

from __future__ import annotations

import re
from dataclasses import asdict, dataclass, field
from typing import Any

from .skills import Goal, phrase_reader

__all__ = ["FREE_KEY", "CommandError", "ParsedGoal", "parse_command", "tokenize"]

_UNITS_MM = {"mm": 1.0, "millimetre": 1.0, "millimetres": 1.0, "millimeter": 1.0, "millimeters": 1.0,
             "cm": 10.0, "centimetre": 10.0, "centimetres": 10.0, "centimeter": 10.0, "centimeters": 10.0}
_SIZE_WORDS = {"tall", "high", "big", "large", "in", "size", "of", "height", "at"}
_SPEEDS = {"slowly": 0.5, "slow": 0.5, "slower": 0.5, "quickly": 1.5, "fast": 1.5, "faster": 1.5,
           "quick": 1.5, "normally": 1.0}
#: where a lexicon built by :func:`isac_arch.skills.merged_lexicon` keeps the skills' free-word slots (never a word)
FREE_KEY = ""
_CONJ = {"and", "then", "also", "after", "that", ","}
#: the longest word and command an error message repeats (a pasted page would otherwise be said back whole)
_SHOWN_WORD, _SHOWN_TEXT = 40, 120


class CommandError(ValueError):
    """The command could not be understood; the message says which word and what to do."""

    def __init__(self, message: str, *, word: str | None = None, code: str = "unknown_word"):
        super().__init__(message)
        self.word = word
        self.code = code


@dataclass
class ParsedGoal:
    skill: str
    action: str
    object: str
    modifiers: dict[str, Any] = field(default_factory=dict)
    words: str = ""

    def goal(self) -> Goal:
        return Goal(action=self.action, object=self.object, modifiers=dict(self.modifiers), words=self.words)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?")


def tokenize(text: str) -> list[str]:
    """Lower-case words and numbers; commas kept as separators, other punctuation dropped.

    A number keeps its sign: dropped, "write -1" would be heard as "write 1" (the parser refuses it)."""
    return [t.lower() for t in _typed_tokens(text)]


def _typed_tokens(text: str) -> list[str]:
    """The tokens of :func:`tokenize` as they were typed (a free-word slot keeps their case: "write ISAC")."""
    text = text.replace("’", "'").replace("−", "-").replace("–", "-")
    return re.findall(r"[-+]?\d+(?:\.\d+)?|[A-Za-z]+(?:'[A-Za-z]+)?|,", text)


def parse_command(text: str, lexicon: dict[str, list[dict[str, Any]]]) -> list[ParsedGoal]:
    """Parse ``text`` into goals.

    Parameters
    ----------
    text : str
        E.g. ``"ISAC, please write four and two, 30 mm tall"``.
    lexicon : dict
        word -> list of meanings ``{"category": "action"|"object"|"subject"|"filler", "entry": canonical,
        "skill": name or None}``, as :func:`isac_arch.skills.merged_lexicon` builds it.

    A phrase reader (a ``"phrase"`` of a skill's lexicon) is tried at each word after the skill's action, before
    the word's own meanings: ``reader(words) -> (object, n) | None``, given the command's lower-cased tokens from
    that word to the end (commas as ``","``); it returns the object and how many tokens it took (at least one),
    or None when no phrase of it starts there. It raises :class:`ValueError` with a one-line message for the
    person to refuse one ("-3": what it takes instead), a :class:`CommandError` to name the error's code too.
    Sizes and speeds are read before it.
    """
    typed = _typed_tokens(text)
    toks = [t.lower() for t in typed]
    if not any(t != "," for t in toks):
        raise CommandError(f"I heard nothing to do: say e.g. {_example(lexicon)}", code="empty")
    goals: list[ParsedGoal] = []
    clause: list[ParsedGoal] = []  # goals of the current action, which modifiers apply to
    action: tuple[str, str, str] | None = None  # (skill, action, word)
    # an action word several skills share ("write": two handwriting skills): each (skill, entry), the object decides
    actions: list[tuple[str, str]] = []
    free = {m["skill"]: re.compile(m["pattern"]) for m in lexicon.get(FREE_KEY, []) if m.get("category") == "free"}
    phrases: dict[str, list[Any]] = {}
    for m in lexicon.get(FREE_KEY, []):
        if m.get("category") == "phrase":
            phrases.setdefault(m["skill"], []).append(phrase_reader(m["reader"]))
    #: (skill, word): a filler of one of the action's skills only ("word", "number") gives it the next object
    cue: tuple[str, str] | None = None
    ahead: dict[str, Any] = {}  # a skill's modifier words ("capital"), for the object that follows them
    i = 0
    speed_factor = None
    while i < len(toks):
        w = toks[i]
        meanings = lexicon.get(w, [])
        cats = {m["category"] for m in meanings}
        # sizes: "30 mm", "30 millimetres tall", "3.5 cm"
        if _NUMBER.fullmatch(w) and i + 1 < len(toks) and toks[i + 1] in _UNITS_MM:
            size = float(w) * _UNITS_MM[toks[i + 1]]
            if not clause:
                raise CommandError(f"a size ({w} {toks[i + 1]}) needs something to do before it",
                                   word=w, code="grammar")
            if w[0] in "+-" or not size > 0:  # a zero size would otherwise mean "no size given": full size
                raise CommandError(f"a size must be a plain number above 0, not {w} {toks[i + 1]}: say e.g. "
                                   f"'30 mm tall'", word=w, code="bad_number")
            for g in clause:
                g.modifiers["size_mm"] = size
            i += 2
            continue
        if w in ("twice", "double") and i + 2 < len(toks) and toks[i + 1] == "as" and toks[i + 2] in ("fast", "quickly"):
            speed_factor, skip = 2.0, 3
        elif w == "half" and i + 2 < len(toks) and toks[i + 1] == "speed":
            speed_factor, skip = 0.5, 2
        elif w in _SPEEDS and not cats:
            speed_factor, skip = _SPEEDS[w], 1
        else:
            speed_factor, skip = None, 0
        if speed_factor is not None:
            if not clause:
                raise CommandError(f"'{w}' needs something to do before it", word=w, code="grammar")
            for g in clause:
                g.modifiers["speed"] = speed_factor
            i += skip
            continue
        if w in _SIZE_WORDS and not cats:
            i += 1
            continue
        acts = [m for m in meanings if m["category"] == "action"]
        # the skills that may take an object here: the action's, or the one a cue word named
        takers = {sk: a for sk, a in actions if cue is None or sk == cue[0]}
        if action is not None and not acts:
            got = _phrase(toks[i:], takers, phrases, w)
            if got is not None:
                sk, obj, n = got
                g = ParsedGoal(skill=sk, action=takers[sk], object=obj, modifiers=dict(ahead.pop(sk, {})),
                               words=f"{action[2]} {_joined(typed[i:i + n])}")
                ahead.clear()
                cue = None
                goals.append(g)
                clause.append(g)
                i += n
                continue
        if w[0] in "+-" and _NUMBER.fullmatch(w):
            raise CommandError(f"I cannot take the signed number {w} (in {_shown(text)}): numbers are said "
                               f"without a sign, e.g. '{w[1:]}'", word=w, code="bad_number")
        objs = [m for m in meanings if m["category"] == "object"]
        # a free-word slot ("write cat", "write ISAC"): a word the action's skills have no entry for, as typed;
        # right after the action a subject word is the object too ("write ISAC")
        theirs = {m["category"] for m in meanings if m["skill"] in takers}
        # a filler, a conjunction or the subject is the object itself as the clause's first object when nothing
        # after it could be one ("write and", "write the word robot") or, the subject, right away ("write ISAC")
        nxt = toks[i + 1] if i + 1 < len(toks) else ","
        sized = bool(_NUMBER.fullmatch(nxt)) and i + 2 < len(toks) and toks[i + 2] in _UNITS_MM  # "... 30 mm"
        last = nxt == "," or nxt in _CONJ or nxt in _SPEEDS or nxt in _SIZE_WORDS or sized
        plain = not theirs and not ({"filler", "subject"} & cats) and w not in _CONJ
        special = not (theirs - {"filler"}) and not plain
        slot = None
        if action is not None and not acts and (plain or (special and not clause and (last or "subject" in cats))):
            slot = next((sk for sk in takers if sk in free and free[sk].fullmatch(typed[i])), None)
        if slot is not None:
            g = ParsedGoal(skill=slot, action=takers[slot], object=typed[i],
                           modifiers=dict(ahead.pop(slot, {})), words=f"{action[2]} {typed[i]}")
            ahead.clear()
            cue = None
            goals.append(g)
            clause.append(g)
            i += 1
            continue
        if w == "," or (w in _CONJ and not cats) or "filler" in cats or "subject" in cats:
            owners = {m["skill"] for m in meanings if m["category"] == "filler" and m["skill"] in dict(actions)}
            if len(actions) > 1 and len(owners) == 1:  # "the word ...": one of the action's skills says so
                cue = (owners.pop(), w)
            i += 1
            continue
        mods = [m for m in meanings if m["category"] == "modifier" and m["skill"] in dict(actions)]
        if mods and not acts and not objs:
            key, _, value = mods[0]["entry"].partition("=")
            ahead.setdefault(mods[0]["skill"], {})[key] = value
            i += 1
            continue
        if acts:
            m = acts[0]
            action = (m["skill"], m["entry"], w)
            actions = [(a["skill"], a["entry"]) for a in acts]
            clause = []
            ahead.clear()
            cue = None
            i += 1
            continue
        if cue is not None:  # "the number cat": the skill the cue named has no such object
            eg = _example_object(lexicon, cue[0])
            raise CommandError(f"I cannot {action[2]} the {cue[1]} '{_cut(w)}' (in {_shown(text)}): after "
                               f"'{cue[1]}' comes what the {cue[0]} skill takes"
                               + (f", e.g. '{action[2]} the {cue[1]} {eg}'" if eg else ""), word=w, code="grammar")
        if objs:
            if action is None:
                skill = objs[0]["skill"]
                verbs = sorted(v for v, ms in lexicon.items()
                               if any(m["category"] == "action" and m["skill"] == skill for m in ms))
                hint = f": say e.g. '{verbs[0]} {w}'" if verbs else ""
                raise CommandError(f"I know '{w}' but not what to do with it{hint}", word=w, code="grammar")
            skills = takers
            mine = sorted((m for m in objs if m["skill"] in skills), key=lambda m: list(skills).index(m["skill"]))
            if not mine:
                raise CommandError(f"I cannot {action[2]} '{w}': '{action[2]}' takes other objects",
                                   word=w, code="grammar")
            sk = mine[0]["skill"]
            g = ParsedGoal(skill=sk, action=skills[sk], object=mine[0]["entry"], modifiers=dict(ahead.pop(sk, {})),
                           words=f"{action[2]} {w}")
            ahead.clear()
            goals.append(g)
            clause.append(g)
            i += 1
            continue
        raise CommandError(f"I don't know the word '{_cut(w)}' (in {_shown(text)}): I understand "
                           f"{_known(lexicon)}", word=w)
    if action is not None and not clause and not goals:
        raise CommandError(f"'{action[2]}' what? Say e.g. '{action[2]} six'", word=action[2], code="grammar")
    if action is not None and not clause:
        raise CommandError(f"'{action[2]}' at the end needs an object", word=action[2], code="grammar")
    if not goals:
        raise CommandError(f"I found nothing to do in {_shown(text)}: say e.g. {_example(lexicon)}",
                           code="grammar")
    return goals


def _example(lexicon: dict[str, list[dict[str, Any]]]) -> str:
    """A command the installed skills understand, for error messages: an action word and one of its objects."""
    for w, ms in sorted(lexicon.items()):
        for m in ms:
            if m["category"] == "action":
                objs = sorted(o for o, os_ in lexicon.items()
                              if any(x["category"] == "object" and x["skill"] == m["skill"] for x in os_))
                if objs:
                    return f"'{w} {objs[0]}'"
    return "an action and its object (no skill is installed: `isac skills` lists them)"


def _known(lexicon: dict[str, list[dict[str, Any]]]) -> str:
    acts = sorted({w for w, ms in lexicon.items() if any(m["category"] == "action" for m in ms)})
    if not acts:
        return "no words at all: no skill is installed (`isac skills` lists them)"
    return "actions " + ", ".join(f"'{a}'" for a in acts) + " and their objects"


def _joined(tokens: list[str]) -> str:
    """Tokens as they were said: "one hundred and five", "1,000" (a comma keeps to its neighbours)."""
    return re.sub(r" ?, ?", ",", " ".join(tokens))


def _cut(word: str, most: int = _SHOWN_WORD) -> str:
    """``word`` as an error message repeats it: cut to ``most`` characters, saying how long it was."""
    return word if len(word) <= most else f"{word[:most]}... ({len(word)} characters)"


def _shown(text: str, most: int = _SHOWN_TEXT) -> str:
    """``text`` quoted as an error message repeats it: cut to ``most`` characters, saying how long it was."""
    return repr(text) if len(text) <= most else f"{text[:most]!r}... ({len(text)} characters)"


def _example_object(lexicon: dict[str, list[dict[str, Any]]], skill: str) -> str:
    """One object word of ``skill`` (the first in order), for an example; "" when it has none."""
    objs = sorted(w for w, ms in lexicon.items() if any(m["category"] == "object" and m["skill"] == skill for m in ms))
    return objs[0] if objs else ""


def _phrase(toks: list[str], takers: dict[str, str], phrases: dict[str, list[Any]],
            word: str) -> tuple[str, str, int] | None:
    """The first phrase a reader of one of ``takers`` reads at the start of ``toks``: (skill, object, tokens taken).

    A reader's :class:`ValueError` is the command's refusal (its message for the person, one line)."""
    for sk in takers:
        for read in phrases.get(sk, ()):
            try:
                got = read(list(toks))
            except CommandError as exc:
                exc.word = exc.word or word
                raise
            except ValueError as exc:
                raise CommandError(str(exc), word=word, code="refused") from None
            if got is not None:
                obj, n = got
                if not (isinstance(n, int) and 1 <= n <= len(toks)) or not str(obj):
                    raise TypeError(f"the phrase reader of skill {sk!r} returned {got!r}: (object, tokens taken "
                                    f"from 1 to {len(toks)}) or None")
                return sk, str(obj), n
    return None
