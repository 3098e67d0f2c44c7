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


# -- phrase readers and cue words (issue 27): a skill reads an object of several words, the core knows none ------
def read_pairs(words):
    """A test skill's phrase reader: "pair of X" is one object "X X"; "pair of nothing" is refused."""
    if len(words) >= 3 and words[:2] == ["pair", "of"]:
        if words[2] == "nothing":
            raise ValueError("a pair of nothing cannot be written: say e.g. 'stack pair of socks'")
        return f"{words[2]} {words[2]}", 3
    return None


def read_badly(words):
    return ("x", 0) if words[0] == "bad" else None


class Stacking(Skill):
    """Shares "stack" with Boxes; reads "pair of X" as one object; its filler "pairs" is a cue word."""
    name = "stacking"
    lexicon = {"action": {"stack": ["stack"]}, "object": {"one": ["one"]},
               "phrase": {"pair": [f"{__name__}:read_pairs", f"{__name__}:read_badly"]},
               "filler": {"the": ["the"], "pairs": ["pairs"]}}


class Boxes(Skill):
    name = "boxes"
    lexicon = {"action": {"stack": ["stack"]}, "filler": {"the": ["the"], "box": ["box"]},
               "free": {"thing": [r"[a-z]+"]}}


PHRASES = merged_lexicon({}, {"stacking": Stacking, "boxes": Boxes})


def stacked(text):
    return [(g.skill, g.object, g.words) for g in parse_command(text, PHRASES)]


def test_a_phrase_reader_reads_one_object_of_several_words_and_may_refuse_one():
    assert [m for m in PHRASES[""] if m["category"] == "phrase"] == [
        {"category": "phrase", "entry": "pair", "reader": f"{__name__}:read_pairs", "skill": "stacking"},
        {"category": "phrase", "entry": "pair", "reader": f"{__name__}:read_badly", "skill": "stacking"}]
    assert stacked("stack pair of socks and one") == [("stacking", "socks socks", "stack pair of socks"),
                                                       ("stacking", "one", "stack one")]
    assert stacked("stack socks") == [("boxes", "socks", "stack socks")]  # no phrase starts here: the free slot
    with pytest.raises(CommandError) as ei:
        parse_command("stack pair of nothing", PHRASES)
    assert ei.value.code == "refused" and str(ei.value) == ("a pair of nothing cannot be written: say e.g. 'stack "
                                                            "pair of socks'") and ei.value.word == "pair"
    with pytest.raises(TypeError, match="returned \\('x', 0\\)"):  # a reader that takes no token is a bug
        parse_command("stack bad", PHRASES)


def test_a_filler_only_one_of_the_action_s_skills_has_gives_it_the_next_object():
    assert stacked("stack the box one") == [("boxes", "one", "stack one")]  # not stacking's object "one"
    assert stacked("stack the one") == [("stacking", "one", "stack one")]  # "the" is both skills': no cue
    # after the cue the phrase is not read: "pair" is the boxes' free word
    assert stacked("stack box pair of socks")[0] == ("boxes", "pair", "stack pair")
    with pytest.raises(CommandError, match="I cannot stack the pairs 'socks' .*after 'pairs' comes what the "
                                           "stacking skill takes, e.g. 'stack the pairs one'"):
        parse_command("stack the pairs socks", PHRASES)


def test_a_reader_that_does_not_load_is_left_out_and_said(caplog):
    class Broken(Skill):
        name = "broken"
        lexicon = {"action": {"stack": ["stack"]}, "phrase": {"x": [f"{__name__}:no_such", "nocolon"]}}

    lex = merged_lexicon({}, {"broken": Broken})
    assert lex.get("", []) == []
    assert f"its phrase reader '{__name__}:no_such' cannot be loaded" in caplog.text
    assert "its phrase reader 'nocolon' cannot be loaded" in caplog.text


def test_an_unknown_word_names_every_action_and_a_long_one_is_cut():
    with pytest.raises(CommandError) as ei:
        parse_command("write " + "x" * 1900, LEX)
    msg = str(ei.value)
    assert len(msg) < 400 and "xxxx... (1900 characters)" in msg and "(1906 characters)" in msg, msg
    with pytest.raises(CommandError) as ei:
        parse_command("write blah", merged_lexicon({}, {f"s{k}": type(f"S{k}", (Skill,), {
            "name": f"s{k}", "lexicon": {"action": {f"act{k}": [f"act{k}"]}}}) for k in range(12)} | {
            "writing": Writing}))
    assert all(f"'act{k}'" in str(ei.value) for k in range(12)) and "'write'" in str(ei.value), str(ei.value)


# -- numbers as people say them, with the installed skills (the writing skill's reader, the letters' free word) --
from isac_arch.skills import discover_skills  # noqa: E402

INSTALLED = merged_lexicon(load_config(environ={}).lexicon, discover_skills())


@pytest.mark.parametrize("text, expected", [
    ("write 12", [("writing", "12", "write 12")]),
    ("write twelve", [("writing", "12", "write twelve")]),
    ("write the number twelve", [("writing", "12", "write twelve")]),
    ("write one hundred and five", [("writing", "105", "write one hundred and five")]),
    ("write the word twelve", [("letters", "twelve", "write twelve")]),
    ("write 2026", [("writing", "2026", "write 2026")]),
    ("write two thousand and twenty six", [("writing", "2026", "write two thousand and twenty six")]),
    ("write twenty-six", [("writing", "26", "write twenty six")]),
    ("write a hundred", [("writing", "100", "write a hundred")]),
    ("write 1,000", [("writing", "1000", "write 1,000")]),
    ("write the digit 7", [("writing", "7", "write 7")]),
    # kept: two numbers are two, digits or words; a conjunction between them; single words and letters
    ("write 1 2 3", [("writing", "1", "write 1"), ("writing", "2", "write 2"), ("writing", "3", "write 3")]),
    ("write one two", [("writing", "1", "write one"), ("writing", "2", "write two")]),
    ("write four and two", [("writing", "4", "write four"), ("writing", "2", "write two")]),
    ("write one hundred and two hundred", [("writing", "100", "write one hundred"),
                                           ("writing", "200", "write two hundred")]),
    ("write six", [("writing", "6", "write six")]),
    ("write cat", [("letters", "cat", "write cat")]),
    ("write the word six", [("letters", "six", "write six")]),
    ("write the letter A", [("letters", "A", "write A")]),
])
def test_numbers_are_one_object_of_the_writing_skill_and_the_word_cue_spells(text, expected):
    assert [(g.skill, g.object, g.words) for g in parse_command(text, INSTALLED)] == expected


def test_sizes_and_speeds_still_apply_to_a_number():
    got = [(g.skill, g.object, g.modifiers) for g in parse_command("write twelve 3 cm tall slowly, write 12 20 mm "
                                                                   "tall", INSTALLED)]
    assert got == [("writing", "12", {"size_mm": 30.0, "speed": 0.5}), ("writing", "12", {"size_mm": 20.0})]


@pytest.mark.parametrize("text, fragment", [
    ("write -3", "I cannot write the signed number -3: I write whole numbers from 0 up, in digits or in words"),
    ("write minus three", "I cannot write the signed number minus three: I write whole numbers"),
    ("write 2.5", "I cannot write the decimal number 2.5: I write whole numbers from 0 up"),
    ("write two point five", "I cannot write the decimal number two point five: I write whole numbers"),
    ("write " + "9" * 30, "I cannot write a number of 30 digits: at most 24"),
])
def test_negative_decimal_and_endless_numbers_are_refused_in_one_line(text, fragment):
    with pytest.raises(CommandError) as ei:
        parse_command(text, INSTALLED)
    msg = str(ei.value)
    assert ei.value.code == "bad_number" and fragment in msg and "\n" not in msg and "'write 12'" in msg, msg
