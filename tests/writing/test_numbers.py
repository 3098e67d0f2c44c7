"""The writing skill's number reader (issue 27): a whole number in digits or in words is one object, its digits.

What the command parser makes of whole sentences with the installed skills is tested in tests/core/test_language.py
and skills/letters/tests/test_commands.py; here the reader alone, on the token lists the parser gives it."""

from __future__ import annotations

import pytest
from isac_skill_writing.skill import MAX_DIGITS, WritingSkill, read_number

from isac_arch.language import CommandError, tokenize
from isac_arch.skills import Goal


@pytest.mark.parametrize("said, digits, taken", [
    ("12", "12", 1), ("2026", "2026", 1), ("007", "007", 1), ("1,000,000 and 3", "1000000", 5),
    ("zero", "0", 1), ("twelve", "12", 1), ("twenty six", "26", 2), ("ninety-nine", "99", 2),
    ("a hundred", "100", 2), ("hundred and five", "105", 3), ("one hundred and five", "105", 4),
    ("one hundred five", "105", 3), ("eleven hundred", "1100", 2),
    ("two thousand and twenty six", "2026", 5), ("one thousand two hundred and five", "1205", 6),
    ("one hundred and five thousand", "105000", 5), ("a million and one", "1000001", 4),
    ("nine hundred ninety nine thousand nine hundred and ninety nine", "999999", 10),
    # where one number ends and the next begins: only the words of one number make one
    ("one two three", "1", 1), ("four and two", "4", 1), ("twenty, six", "20", 1), ("1 2", "1", 1),
    ("one hundred and two hundred", "100", 2), ("two thousand five thousand", "2000", 2),
    ("two thousand and five hundred", "2000", 2), ("twenty twenty six", "20", 1),
    ("six 30 mm tall", "6", 1), ("zero 0.5 mm", "0", 1),
])
def test_a_number_is_read_as_its_digits_and_the_tokens_it_took(said, digits, taken):
    assert read_number(tokenize(said)) == (digits, taken)


@pytest.mark.parametrize("said", ["cat", "a", "a cat", "and two", "minus", "point five", ","])
def test_no_number_starts_here(said):
    assert read_number(tokenize(said)) is None


@pytest.mark.parametrize("said, fragment", [
    ("-3", "the signed number -3"), ("+3", "the signed number +3"), ("minus three", "the signed number minus three"),
    ("negative 4", "the signed number negative 4"), ("2.5", "the decimal number 2.5"),
    ("two point five", "the decimal number two point five"), ("9" * (MAX_DIGITS + 1), f"at most {MAX_DIGITS}"),
    ("a billion billion", None),
])
def test_signed_decimal_and_endless_numbers_are_refused_saying_what_is_written(said, fragment):
    if fragment is None:  # "a billion billion" is a billion, then a billion: two numbers, each fine
        assert read_number(tokenize(said)) == ("1000000000", 2)
        return
    with pytest.raises(CommandError) as ei:
        read_number(tokenize(said))
    assert ei.value.code == "bad_number" and fragment in str(ei.value)
    assert "I write whole numbers from 0 up, in digits or in words" in str(ei.value)


def test_the_digits_of_a_number_are_written_side_by_side():
    sk = WritingSkill({"use_tesseract": False})
    assert sk.expand(Goal("write", "105")) == ["1", "0", "5"]
    assert sk.expand(Goal("write", "7")) == ["7"]
    assert "isac_skill_writing.skill:read_number" in WritingSkill.lexicon["phrase"]["number"]
