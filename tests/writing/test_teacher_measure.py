"""The digit teacher's measures of a command against what it taught (isac_arch.skills.Teacher.measure), which
`isac bench hosts` judges across two hosts (issue 29): the writing bench's coverage and precision."""

import numpy as np

from isac_handwriting.strokes import character_from_record, teacher_path
from isac_handwriting.teacher import pick_record
from isac_skill_writing.teacher import DigitTeacher


def _taught_strokes(item: str, at: tuple[float, float]) -> list[list[list[float]]]:
    path = teacher_path(character_from_record(pick_record(item), "test"), at=at)
    return [np.asarray(s, float)[:, :2].tolist() for s in path.strokes_mm()]


def test_the_taught_path_written_anywhere_on_the_page_measures_whole():
    t = DigitTeacher()
    assert t.measures == {"coverage": 0.99, "precision": 0.99}
    m = t.measure("4", {}, {"page": {"strokes": _taught_strokes("4", at=(60.0, 80.0))}})
    assert m == {"coverage": 1.0, "precision": 1.0}


def test_a_missing_stroke_costs_coverage_and_no_ink_measures_nothing_written():
    t = DigitTeacher()
    strokes = _taught_strokes("4", at=(60.0, 80.0))
    assert len(strokes) >= 2  # the shipped typical 4 has its two strokes
    m = t.measure("4", {}, {"page": {"strokes": strokes[:1]}})
    assert m["coverage"] < 0.9  # (its precision depends on how the rest aligns: the writing bench's fit)
    assert t.measure("4", {}, {}) == {"coverage": 0.0, "precision": 0.0}
    assert t.measure("4", {}, {"page": {"strokes": []}}) == {"coverage": 0.0, "precision": 0.0}
