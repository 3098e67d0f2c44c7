"""The writing skill's outcome: an execution that did not write what was planned is a failure, and says why."""

import numpy as np

from isac_arch.skills import Execution, Goal, Plan
from isac_skill_writing.skill import WritingSkill


def _plan():
    t = np.arange(0, 2.0, 0.01)
    pen = (t >= 0.2) & (t < 0.8) | (t >= 1.2) & (t < 1.8)  # two strokes
    return Plan(t=t, q=np.zeros((len(t), 6)), tip=np.zeros((len(t), 3)), tool_contact=pen)


def _execution(starts, lengths, rms=0.3):
    strokes = [[[float(i), 0.0] for i in range(n)] for n in lengths]
    page = {"strokes": strokes, "starts": starts, "rate_hz": 100.0}
    return Execution(ok=True, reason="", report={"t_sim_from": 100.0, "tracking_rms_mm": rms},
                     observations={"page": page})


def _outcome(ex):
    skill = WritingSkill({"use_tesseract": False})
    return skill.outcome(Goal("write", "1", {}, "write one"), _plan(), ex)


def test_every_planned_stroke_inked_is_a_success():
    o = _outcome(_execution([100.2, 101.2], [60, 60]))
    assert o.ok and o.data["strokes_missing"] == 0 and o.data["lifts_inside_strokes"] == 0


def test_a_planned_stroke_with_no_ink_is_a_failure_that_says_so():
    o = _outcome(_execution([100.2], [60]))
    assert not o.ok and "1 of the 2 planned strokes left no ink" in o.reason


def test_an_execution_far_off_its_plan_is_a_failure():
    o = _outcome(_execution([100.2, 101.2], [60, 60], rms=12.0))
    assert not o.ok and "12.0 mm off" in o.reason


def test_ink_that_is_the_planned_path_passes_the_rehearsal_however_it_reads_and_ink_off_it_does_not():
    from isac_arch.skills import Rehearsal

    # a "5" whose taught shape is a plain stem (whatever reads it, it is not read as a 5)
    stem = [[[60.0, 130.0 + 0.5 * i] for i in range(81)]]
    t = np.arange(0, 1.0, 0.01)
    plan = Plan(t=t, q=np.zeros((len(t), 6)), tip=np.zeros((len(t), 3)), tool_contact=np.ones(len(t), bool),
                meta={"labels": ["5"], "digits": [{"label": "5", "x_range_mm": [60.0, 60.0], "strokes_mm": stem}]})
    skill = WritingSkill({"use_tesseract": False})

    def assess(ink):
        r = Rehearsal(t=np.zeros(0), q=np.zeros((0, 6)), tip=np.zeros((0, 3)), contact=np.zeros(0, bool),
                      problems=[], observations={"page": {"strokes": ink}})
        return skill.assess(Goal("write", "5", {}, "write five"), plan, r)

    v = assess(stem)
    assert v.data["read"][0]["read"] != "5"  # the premise: the reader does not take it for a 5
    assert v.ok and v.data["read"][0]["faithful_to_plan"], v.data
    shifted = [[[x + 3.0, y] for x, y in stem[0]]]  # the same shape, 3 mm off its plan: not what was planned
    v = assess(shifted)
    assert not v.ok and "a 5 that reads as" in v.reason and not v.data["read"][0]["faithful_to_plan"]
