"""Command analysis (eq. 27): lexicon, Action + Object, several actions, modifiers, clear refusals."""

import pytest

from isac_arch.config import load_config
from isac_arch.language import CommandError, parse_command
from isac_arch.skills import Skill, merged_lexicon


class Writing(Skill):
    name = "writing"
    lexicon = {"action": {"write": ["write", "draw"]},
               "object": {**{str(i): [w, str(i)] for i, w in enumerate(
                   "zero one two three four five six seven eight nine".split())}, "10": ["ten", "10"]}}


class Counting(Skill):
    name = "counting"
    lexicon = {"action": {"count": ["count"]}, "object": {"6": ["six"]}}


LEX = merged_lexicon(load_config(environ={}).lexicon, {"writing": Writing, "counting": Counting})


def goals(text):
    return [(g.skill, g.action, g.object, g.modifiers) for g in parse_command(text, LEX)]


@pytest.mark.parametrize("text, expected", [
    ("Write six", [("writing", "write", "6", {})]),
    ("write 6", [("writing", "write", "6", {})]),
    ("ISAC, please write ten.", [("writing", "write", "10", {})]),
    ("Write four, write two", [("writing", "write", "4", {}), ("writing", "write", "2", {})]),
    ("write four and two", [("writing", "write", "4", {}), ("writing", "write", "2", {})]),
    ("WRITE SIX 30 MILLIMETRES TALL", [("writing", "write", "6", {"size_mm": 30.0})]),
    ("write six 3 cm tall and seven", [("writing", "write", "6", {"size_mm": 30.0}), ("writing", "write", "7", {})]),
    ("write six slowly", [("writing", "write", "6", {"speed": 0.5})]),
    ("write four and two twice as fast", [("writing", "write", "4", {"speed": 2.0}),
                                          ("writing", "write", "2", {"speed": 2.0})]),
    ("count six, write six", [("counting", "count", "6", {}), ("writing", "write", "6", {})]),
])
def test_commands_parse(text, expected):
    assert goals(text) == expected


@pytest.mark.parametrize("text, code, fragment", [
    ("write blah", "unknown_word", "I don't know the word 'blah'"),
    ("six", "grammar", "not what to do with it"),
    ("write", "grammar", "'write' what?"),
    ("write six and", "grammar", None),
    ("", "empty", "I heard nothing"),
    ("count four", "grammar", "I cannot count 'four'"),
    ("30 mm write six", "grammar", "needs something to do"),
])
def test_bad_commands_are_refused_with_the_reason(text, code, fragment):
    if text == "write six and":  # a dangling conjunction is harmless: the goals before it stand
        assert goals(text) == [("writing", "write", "6", {})]
        return
    with pytest.raises(CommandError) as ei:
        parse_command(text, LEX)
    assert ei.value.code == code
    if fragment:
        assert fragment in str(ei.value)


@pytest.mark.parametrize("text, fragment", [
    ("write -1", "I cannot take the signed number -1"),
    ("write +1", "I cannot take the signed number +1"),
    ("write −1", "I cannot take the signed number -1"),  # a typographic minus
    ("write one -5 mm tall", "a size must be a plain number above 0, not -5 mm"),
    ("write one 0 mm tall", "a size must be a plain number above 0, not 0 mm"),
    ("write one 0.0 cm tall", "a size must be a plain number above 0, not 0.0 cm"),
    ("write one +3 cm", "a size must be a plain number above 0, not +3 cm"),
])
def test_signed_numbers_and_sizes_of_zero_are_refused(text, fragment):
    with pytest.raises(CommandError) as ei:
        parse_command(text, LEX)
    assert ei.value.code == "bad_number" and fragment in str(ei.value)


def test_zero_is_still_a_digit_and_small_sizes_stand():
    assert goals("write 0") == [("writing", "write", "0", {})]
    assert goals("write zero 0.5 mm tall") == [("writing", "write", "0", {"size_mm": 0.5})]


class Letters(Skill):
    """A skill that shares the action word "write" and takes any word as its object (issue 17's letters)."""
    name = "letters"
    lexicon = {"action": {"write": ["write"]}, "filler": {"the": ["the", "word", "letter"]},
               "modifier": {"case=upper": ["capital"], "case=lower": ["small"]}, "free": {"word": [r"[A-Za-z]+"]}}


FREE = merged_lexicon(load_config(environ={}).lexicon, {"writing": Writing, "counting": Counting, "letters": Letters})


@pytest.mark.parametrize("text, expected", [
    ("write six", [("writing", "write", "6", {})]),  # a known object keeps its skill
    ("write cat", [("letters", "write", "cat", {})]),
    ("write ISAC", [("letters", "write", "ISAC", {})]),  # a subject word right after the action, case kept
    ("ISAC, write the word robot", [("letters", "write", "robot", {})]),
    ("write the letter A", [("letters", "write", "A", {})]),
    ("write capital a and small b", [("letters", "write", "a", {"case": "upper"}),
                                     ("letters", "write", "b", {"case": "lower"})]),
    ("write cat 20 mm tall slowly, write two", [("letters", "write", "cat", {"size_mm": 20.0, "speed": 0.5}),
                                                ("writing", "write", "2", {})]),
    # a filler or a conjunction is the word when nothing after it could be (regression: "write and" was refused)
    ("write and", [("letters", "write", "and", {})]),
    ("write Letters and words", [("letters", "write", "Letters", {}), ("letters", "write", "words", {})]),
    ("write cat and dog", [("letters", "write", "cat", {}), ("letters", "write", "dog", {})]),
])
def test_a_free_word_slot_and_a_shared_action(text, expected):
    assert [(g.skill, g.action, g.object, g.modifiers) for g in parse_command(text, FREE)] == expected
    assert FREE[""] == [{"category": "free", "entry": "word", "pattern": "[A-Za-z]+", "skill": "letters"}]


def test_without_a_free_slot_an_unknown_word_is_still_refused():
    with pytest.raises(CommandError, match="I don't know the word 'cat'"):
        parse_command("write cat", LEX)
    with pytest.raises(CommandError, match="I don't know the word 'cat'"):
        parse_command("count cat", FREE)  # counting has no free slot, letters' slot is not counting's
