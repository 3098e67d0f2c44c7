"""The recogniser's grammar, generated from the merged lexicon (the core's and every installed skill's).

What can be heard is what the goal agent can parse (eq. 27: Action + Object), so a new skill's words are
heard with no extra step: ``[subject] [polite] clause (conj clause)*``, a clause being one skill's action
and its objects (``write four and two``) with an optional size (``thirty millimetres tall``) and speed
(``slowly``, ``twice as fast``), and the answers to a question (``yes``, ``no``). A word the pronouncing
dictionary does not have, and no pronunciation is configured for, cannot be heard: it is left out and named.

A skill's phrase reader (the lexicon's ``"phrase"`` category: a function, which no grammar can be read out of)
is heard where it reads whole numbers said in words: the grammar asks it to read :data:`NUMBER_PROBES`
("twelve", "one hundred and five", "two thousand and twenty six"), and a skill whose reader reads each to its
numerals gets :func:`number_rules` (every whole number below a million, in words) as an object: "write
twelve", "write one hundred and five" (alone in its clause: "write twelve and write five"). A skill's own cue
words before an object are heard too (the writing skill's "number": "write the number twelve").

The recogniser says numbers in words; :func:`to_command_text` writes a size's number in numerals, as the
parser takes it ("thirty millimetres" -> "30 millimetres").
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Any, Callable

__all__ = ["YES", "NO", "SpeechGrammar", "build_grammar", "to_command_text", "to_spoken", "answer_of",
           "goals_meaning", "NUMBER_VALUES", "NUMBER_PROBES", "number_rules", "reads_numbers"]

#: the answers to "Did you say ...?", by voice or text
YES = ("yes", "yeah", "yep", "correct", "right", "yes please")
NO = ("no", "nope", "wrong", "cancel", "no thanks")

_ONES = {"one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7, "eight": 8, "nine": 9}
_TEENS = {"ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13, "fourteen": 14, "fifteen": 15, "sixteen": 16,
          "seventeen": 17, "eighteen": 18, "nineteen": 19}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70, "eighty": 80,
         "ninety": 90}
NUMBER_VALUES = {**_ONES, **_TEENS, **_TENS}
#: the units and the speeds the parser understands (isac_arch.language), as spoken
UNITS = ("millimetres", "millimeters", "centimetres", "centimeters")
_TALL = ("tall", "high")
SPEEDS = ("slowly", "quickly", "twice as fast", "half speed")


#: what a phrase reader must read (to these digits) for its skill to hear numbers said in words
NUMBER_PROBES = {"twelve": "12", "forty five": "45", "one hundred and five": "105",
                 "two thousand and twenty six": "2026"}
#: the words of a number said in words (below a million) beside NUMBER_VALUES'
_NUMBER_WORDS = ("hundred", "thousand", "a")

_ALPHABET = tuple("abcdefghijklmnopqrstuvwxyz")
_ARTICLES = ("the", "a", "an")


def _cats() -> dict[str, list[str]]:
    return {"action": [], "object": [], "filler": [], "modifier": [], "spelled": [], "numbers": []}


def _spells(pattern: str) -> bool:
    """Whether a free slot's pattern takes words of the alphabet (then the grammar hears them spelled)."""
    try:
        return bool(re.fullmatch(pattern, "a")) and bool(re.fullmatch(pattern, "cat"))
    except re.error:
        return False


def answer_of(text: str) -> bool | None:
    """True for a yes, False for a no, None for anything else (case and punctuation do not matter)."""
    t = " ".join(re.findall(r"[a-z]+", text.lower()))
    if t in YES:
        return True
    if t in NO:
        return False
    return None


def goals_meaning(lexicon: dict[str, list[dict[str, Any]]]) -> Callable[[str], Any]:
    """``text -> what it would make the robot do`` (its parsed goals, a yes or a no, or None when it does not
    parse): two hypotheses with the same meaning are the same command, however they are worded.

    Here, not in the speech agent's module: the decoder's process gets it by name (multiprocessing's spawn
    pickles it so), and imports only this module and the parser for it, not the agent framework."""
    from ..language import CommandError, parse_command

    def meaning(text: str) -> Any:
        try:
            return tuple((g.skill, g.action, g.object, tuple(sorted(g.modifiers.items())))
                         for g in parse_command(text, lexicon))
        except CommandError:
            a = answer_of(text)
            return None if a is None else ("answer", a)

    return meaning


def reads_numbers(reader: Callable[[list[str]], Any]) -> bool:
    """Whether a phrase reader reads whole numbers said in words (each of :data:`NUMBER_PROBES` to its numerals,
    taking all its words): then its skill hears :func:`number_rules`."""
    for said, numerals in NUMBER_PROBES.items():
        toks = said.split()
        try:
            got = reader(toks)
        except Exception:  # a reader that refuses a probe reads no numbers
            return False
        if not (isinstance(got, tuple) and len(got) == 2 and str(got[0]) == numerals and got[1] == len(toks)):
            return False
    return True


def number_rules() -> list[str]:
    """JSGF rules of a whole number said in words, 1 to 999 999 (``<spoken_number>``): "twelve", "forty five",
    "a hundred", "one hundred and five", "two thousand and twenty six", "twelve thousand three hundred".

    Written so that each part is spelled out once: the decoder's search grows with every copy of a word in the
    grammar (a first form, with the hundreds and the tens each twice and the whole rule also after "and", made a
    decode 60 % dearer)."""
    hundreds = "(a | <n_ones>) hundred"
    return [f"<n_ones> = {' | '.join(_ONES)};",
            f"<n_below_100> = <n_ones> | {' | '.join(_TEENS)} | ({' | '.join(_TENS)}) [<n_ones>];",
            f"<n_below_1000> = [{hundreds} [and]] <n_below_100> | {hundreds};",
            "<spoken_number> = <n_below_1000> [thousand [[and] <n_below_1000>]];"]


def _rule(name: str) -> str:
    return "<" + re.sub(r"[^A-Za-z0-9_]", "_", name) + ">"


@dataclass
class SpeechGrammar:
    jsgf: str
    #: every word the grammar uses
    words: set[str] = field(default_factory=set)
    #: lexicon words that cannot be heard (no pronunciation), with the skill (or "core") they belong to
    unheard: dict[str, str] = field(default_factory=dict)
    skills: list[str] = field(default_factory=list)


def build_grammar(lexicon: dict[str, list[dict[str, Any]]], can_say: Callable[[str], bool]) -> SpeechGrammar:
    """The JSGF grammar of every command ``lexicon`` (word -> meanings, as
    :func:`isac_arch.skills.merged_lexicon` builds it) can parse.

    ``can_say(word)`` tells whether the recogniser has a pronunciation for a word; the others are left out
    (``unheard``)."""
    words: set[str] = set()
    unheard: dict[str, str] = {}

    def ok(w: str, owner: str) -> bool:
        if not re.fullmatch(r"[a-z]+(?:'[a-z]+)?", w):  # "10", "3.5": written forms, said as words
            return False
        if can_say(w):
            words.add(w)
            return True
        unheard[w] = owner
        return False

    def alts(ws: list[str] | tuple[str, ...]) -> str:
        return " | ".join(sorted(set(ws)))

    by_skill: dict[str, dict[str, list[str]]] = {}
    core: dict[str, list[str]] = {"subject": [], "filler": []}
    for w, meanings in sorted(lexicon.items()):
        for m in meanings:
            cat, skill = m.get("category"), m.get("skill")
            if skill is None:
                if cat in core and ok(w, "core"):
                    core[cat].append(w)
            elif cat == "free":
                # a free word of the alphabet (a skill's "write cat"): heard spelled, character by character
                if _spells(m.get("pattern", "")):
                    by_skill.setdefault(skill, _cats())["spelled"].append(w)
            elif cat == "phrase" and _reads_numbers(m.get("reader", "")):
                by_skill.setdefault(skill, _cats())["numbers"].append(m["reader"])
            elif cat in ("action", "object", "filler", "modifier") and ok(w, skill):
                by_skill.setdefault(skill, _cats())[cat].append(w)
    for w in (*YES, *NO, *UNITS, *_TALL, *SPEEDS, *NUMBER_VALUES, "and", "then", "as", "at"):
        for part in w.split():
            ok(part, "core")
    numbers = any(c["numbers"] for c in by_skill.values()) and all(ok(w, "core") for w in _NUMBER_WORDS)
    clauses = []
    lines = ["#JSGF V1.0;", "grammar isac;"]
    skills = []
    alphabet = [c for c in _ALPHABET if ok(c, "core")]
    for skill, cats in sorted(by_skill.items()):
        spelled = bool(cats["spelled"]) and bool(alphabet) and \
            bool([w for w in cats["filler"] if w not in _ARTICLES] or cats["modifier"])
        said = numbers and bool(cats["numbers"])  # whole numbers said in words, read by its phrase reader
        if not cats["action"] or not (cats["object"] or spelled or said):
            continue
        skills.append(skill)
        r = _rule(skill)
        lines.append(f"{r[:-1]}_action> = {alts(cats['action'])};")
        if cats["object"] or said:
            # the skill's own cue words before an object ("write the number twelve", "the digit four"); an
            # article only before one of them (a weak "the" is no cue)
            cues = [w for w in cats["filler"] if w not in _ARTICLES]
            art = [w for w in cats["filler"] if w in _ARTICLES]
            cue = f"[{f'[{alts(art)}] ' if art else ''}{r[:-1]}_object_cue>] " if cues and not spelled else ""
            # a number said in words is its clause's only object ("write twelve and write five"): after an "and"
            # it would be the whole number rule again, for every utterance's search
            objects = [f"{r[:-1]}_object> (and {cue}{r[:-1]}_object>)*"] if cats["object"] else []
            lines += ([f"{r[:-1]}_object_cue> = {alts(cues)};"] if cue else []) + \
                     ([f"{r[:-1]}_object> = {alts(cats['object'])};"] if cats["object"] else []) + \
                     [f"{r} = {r[:-1]}_action> {cue}({' | '.join(objects + (['<spoken_number>'] if said else []))})"
                      " [<modifiers>];"]
            clauses.append(r)
        if spelled:
            # a word said character by character, after a word of the skill that says one comes ("the word c a t",
            # "capital b"): without that cue, "write eight" could be heard as "write h"
            # an article is no cue (a weak "the" took "nine" for "the i a"): "[the] word c a t", "[the] capital a"
            cues = [w for w in cats["filler"] if w not in _ARTICLES]
            art = [w for w in cats["filler"] if w in _ARTICLES]
            pre = f"[{alts(art)}] " if art else ""
            f, mo = f"{r[:-1]}_cue>", f"{r[:-1]}_modifier>"
            cue = [f"{pre}{f}" + (f" [{mo}]" if cats["modifier"] else "")] if cues else []
            cue += [f"{pre}{mo} [{f}]" if cues else f"{pre}{mo}"] if cats["modifier"] else []
            lines += ([f"{f} = {alts(cues)};"] if cues else []) + \
                     ([f"{mo} = {alts(cats['modifier'])};"] if cats["modifier"] else []) + \
                     [f"{r[:-1]}_spelled> = {r[:-1]}_action> ({' | '.join(cue)}) <character>+ [<modifiers>];"]
            clauses.append(f"{r[:-1]}_spelled>")
    if any(c.endswith("_spelled>") for c in clauses):
        lines.append(f"<character> = {alts(alphabet)};")
    if any(by_skill[s]["numbers"] for s in skills) and numbers:
        lines += number_rules()
    fillers = [w for w in core["filler"] if w not in ("and", "then")]  # those are the conjunctions here
    answer = alts([a for a in (*YES, *NO) if all(p in words for p in a.split())])
    if not clauses:  # no skill: only the answers can be heard
        lines.append(f"public <utterance> = {answer};")
        return SpeechGrammar("\n".join(lines) + "\n", words, unheard, skills)
    polite = f"[{alts(fillers)}]" if fillers else ""
    subject = f"[{alts(core['subject'])}]" if core["subject"] else ""
    lines += [
        # sizes as people say them: 1-10, 15, and the tens with an optional five (every other number is
        # typed): "thirty eight" and "thirteen" were what a misheard "thirty" became
        f"<number> = {alts(list(_ONES))} | ten | fifteen | ({alts(list(_TENS))}) [five];",
        f"<size> = [at] <number> ({alts(list(UNITS))}) [{alts(list(_TALL))}];",
        f"<speed> = {alts(list(SPEEDS))};",
        "<modifiers> = <size> [<speed>] | <speed> [<size>];",
        f"<clause> = {' | '.join(clauses)};",
        f"<command> = {subject} {polite} <clause> ((and | then | and then) {polite} <clause>)* {polite};",
        f"public <utterance> = {answer} | <command>;",
    ]
    return SpeechGrammar("\n".join(lines) + "\n", words, unheard, skills)


def _reads_numbers(ref: str) -> bool:
    """Whether the phrase reader ``ref`` (``"module:function"``) reads numbers said in words."""
    from ..skills import phrase_reader

    try:
        return reads_numbers(phrase_reader(ref))
    except (ImportError, AttributeError, ValueError):  # merged_lexicon has logged it and left it out
        return False


def to_command_text(words: str) -> str:
    """The recogniser's words as the parser takes them: a spoken size's number in numerals, a word spelled
    character by character as the word ("the word c a t" -> "the word cat")."""
    toks: list[str] = []
    run = 0  # single characters in a row: a spelled word (no other word of the grammar is one character)
    for t in words.split():
        if len(t) == 1 and t.isalpha():
            if run:
                toks[-1] += t
            else:
                toks.append(t)
            run += 1
            continue
        run = 0
        toks.append(t)
    out: list[str] = []
    i = 0
    while i < len(toks):
        j, value = i, 0
        if toks[j] in _TENS:
            value, j = _TENS[toks[j]], j + 1
            if j < len(toks) and toks[j] in _ONES:
                value, j = value + _ONES[toks[j]], j + 1
        elif toks[j] in _ONES or toks[j] in _TEENS:
            value, j = NUMBER_VALUES[toks[j]], j + 1
        if value and j < len(toks) and toks[j] in UNITS:
            out.append(str(value))
            i = j
            continue
        out.append(toks[i])
        i += 1
    return " ".join(out)


def to_spoken(text: str) -> str:
    """A command's text as the recogniser says it: a number in numerals as words ("30" -> "thirty", "25" ->
    "twenty five"); the inverse of :func:`to_command_text` for the sizes the grammar has."""
    words = {v: k for k, v in NUMBER_VALUES.items()}
    out = []
    for t in text.split():
        if t.isdigit() and 0 < int(t) < 100:
            n = int(t)
            out += [words[n]] if n in words else [words[n // 10 * 10], words[n % 10]]
        else:
            out.append(t)
    return " ".join(out)
