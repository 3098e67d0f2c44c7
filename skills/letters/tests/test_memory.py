"""Reading with memory (issue 28): the letters skill reads a person's letter with their own labelled models of a
real SQLite long-term memory file beside its letter reader, as the digits skill does (the library's
MemoryReader).

A held-out writer of the shipped letters whose Y the letter reader reads as r teaches it; the person corrects it
(``isac memory relabel``'s path on the file); the same Y taught again, smaller and elsewhere on the page (another
demonstration through the arm), is read Y with the memory, and still not Y by the reader alone. Where a person's
model, as near as their own demonstrations of one letter lie, names another letter than a sure reading, the
robot asks. No timed assertions.
"""

from __future__ import annotations

import numpy as np
import pytest

from isac_arch.memory.ltm import LtmStore
from isac_arch.skills import Episode, LtmMemoryView, MemoryView

#: a held-out writer's Y that the letter reader reads as r
ODD_PERSON, ODD = "imp/jennings", "data/1b/imp/imp0/imp130.dat#13"
#: a writer's B the reader reads sure: the person says that shape is their R
SURE_PERSON, SURE = "uqb/py_3828", "data/1b/uqb/py.dat#323"


@pytest.fixture(scope="module")
def setup():
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.teaching import reach_centre_mm

    from isac_skill_letters.skill import LettersSkill
    from isac_skill_letters.teacher import DEFAULT_LETTERS

    ph = BodyPhysics.of(None)
    letters = {d.id: d for d in load_characters(DEFAULT_LETTERS)}
    return ph, LettersSkill(body=ph.spec), letters, reach_centre_mm(ph.spec)


def _taught(ph, d, at, size_mm: float = 40.0) -> dict[str, np.ndarray]:
    """A demonstration of ``d`` as the letter teacher gives it through the arm: the arrays the encoder stores."""
    from isac_handwriting.strokes import character_from_record, teacher_path
    from isac_handwriting.teaching import teach

    from isac_skill_letters.teacher import paced

    ph.reset()
    letter = character_from_record(paced(d.to_record(), size_mm=size_mm), d.id)
    ep = teach(ph, teacher_path(letter, size_mm=size_mm, at=at), sample_hz=100.0)
    return {"theta": ep.theta(), "contact": np.asarray(ep.contact, bool), "force": np.asarray(ep.force, float)}


def _learn_and_store(skill, store: LtmStore, arrays: dict[str, np.ndarray], view) -> tuple[str, object]:
    """The episode and its model stored as the encoder and the executive store them; the skill given ``view``."""
    person = view.person
    episode = store.put("episodic", "letter_demonstration", meta={"person": person}, arrays=arrays,
                        status="unlabelled", skill=skill.name)
    skill.use_memory(view)
    learned = skill.learn(Episode(id=episode, kind="letter_demonstration", meta={"person": person}, arrays=arrays))
    model = store.put("procedural", "behaviour_model", meta={**learned.meta, "person": person},
                      arrays=dict(learned.arrays), label=learned.label,
                      status="labelled" if learned.label is not None else "unlabelled", skill=skill.name,
                      parent=episode)
    return model, learned


def _second_reading(skill, ph, d, at, view):
    """The same letter taught again, smaller and 8 mm to the right: read with ``view`` and with no memory."""
    arrays = _taught(ph, d, (at[0] + 8.0, at[1]), size_mm=34.0)
    ep = Episode(id="second", kind="letter_demonstration", meta={"person": view.person}, arrays=arrays)
    skill.use_memory(view)
    with_memory = skill.learn(ep)
    skill.use_memory(None)
    alone = skill.learn(ep)
    return with_memory, alone


def test_a_relabelled_odd_letter_is_read_right_the_next_time(setup, tmp_path):
    ph, skill, letters, at = setup
    d = letters[ODD]
    assert d.writer == ODD_PERSON and d.label == "Y"
    with LtmStore(tmp_path / "ltm.sqlite") as store:
        view = LtmMemoryView(store, ODD_PERSON, skill.name)
        assert isinstance(view, MemoryView)
        model, first = _learn_and_store(skill, store, _taught(ph, d, at), view)
        assert first.meta["recognised"]["best"] == "r"  # the reader's mistake; no memory of the person yet
        assert first.meta["recognised"]["memory"]["models"] == 0
        store.relabel(model, "Y")  # the person's correction: `isac memory relabel MODEL Y`
        with_memory, alone = _second_reading(skill, ph, d, at, view)
    assert alone.meta["recognised"]["best"] != "Y"  # the reader alone still reads it the wrong way
    assert with_memory.label == "Y"
    mem = with_memory.meta["recognised"]["memory"]
    assert mem["models"] == 1 and mem["nearest"][0]["model"] == model and mem["nearest"][0]["label"] == "Y"
    assert mem["general_best"] != "Y" and not mem["disagree"]
    # the vote is over the reader's 52 letters, in their order, and names the person's letter
    classes = [str(c) for c in skill.reader.classes_]
    assert len(mem["vote"]) == 52 and classes[int(np.argmax(mem["vote"]))] == "Y"
    # each stored model is placed in the reader's space once, and kept by its id
    assert any(key[0] == model for key in skill.memory_reader.places_)


def test_the_robot_asks_when_the_persons_model_and_its_reader_disagree(setup, tmp_path):
    ph, skill, letters, at = setup
    d = letters[SURE]
    assert d.writer == SURE_PERSON and d.label == "B"
    with LtmStore(tmp_path / "ltm.sqlite") as store:
        view = LtmMemoryView(store, SURE_PERSON, skill.name)
        model, first = _learn_and_store(skill, store, _taught(ph, d, at), view)
        assert first.label == "B" and first.confidence > 0.9
        store.relabel(model, "R")
        with_memory, alone = _second_reading(skill, ph, d, at, view)
    assert alone.label == "B"  # the reader alone is sure of its reading
    mem = with_memory.meta["recognised"]["memory"]
    assert mem["disagree"] and mem["nearest"][0]["label"] == "R"
    # neither guessed: stored unlabelled, with a confidence below the one a label needs
    assert with_memory.label is None and with_memory.evidence["memory_disagrees"]
    assert with_memory.confidence < skill._threshold()


def test_a_letter_learned_again_counts_once_in_the_case_context(setup):
    """The bench learns each demonstration twice (with memory, then without): the context of the letters
    taught before it must not count it twice."""
    ph, skill, letters, at = setup
    skill._recent_case.clear()
    arrays = _taught(ph, letters[SURE], at)
    ep = Episode(id="twice", kind="letter_demonstration", meta={}, arrays=arrays)
    skill.use_memory(None)
    skill.learn(ep)
    skill.learn(ep)
    assert list(skill._recent_case) == ["twice"]


def test_a_bad_memory_space_is_one_clear_error():
    from isac_arch.skills import SkillError

    from isac_skill_letters.skill import LettersSkill

    with pytest.raises(SkillError, match="memory_space: expected one of hidden, svm, features, got 'pixels'"):
        LettersSkill({"memory_space": "pixels"}).memory_reader


def test_the_memory_does_not_move_a_reading_to_another_letter_on_a_far_model_when_the_reader_s_is_new():
    """A first demonstration of a letter lies somewhat near the person's model of another: the memory moving the
    reading there is no evidence (the robot asks); a model as near as the person's letters lie, or a reading of a
    letter the person taught before, is."""
    from isac_skill_letters.skill import LettersSkill

    skill = LettersSkill()
    classes = [str(c) for c in skill.reader.classes_]

    def reading(best: str, p: float):
        q = np.full(len(classes), (1.0 - p) / (len(classes) - 1))
        q[classes.index(best)] = p
        return skill._reading(q)

    general, combined = reading("e", 0.7), reading("o", 0.9)  # the memory moved e to o
    vote = np.zeros(len(classes))
    vote[classes.index("o")] = 0.3  # the person's o, not as near as their own letters lie
    assert skill.label_of(combined)[0] == "o"
    assert skill.memory_disagreement(general, combined, vote, {"o"}) == pytest.approx(1.0)
    assert skill.memory_disagreement(general, combined, vote, {"o", "E"}) is None  # e taught before (as E)
    vote[classes.index("o")] = 0.8  # as near as the person's own letters lie: the memory is believed
    assert skill.memory_disagreement(general, combined, vote, {"o"}) is None
    vote[classes.index("o")] = 0.3
    skill.memory_new_letter_asks = False
    assert skill.memory_disagreement(general, combined, vote, {"o"}) is None


def test_the_threshold_rule_takes_the_lowest_threshold_meeting_the_goals_and_counts_the_questions(tmp_path, capsys):
    """``build.threshold``'s rule on sessions of real pen paths (the shipped letters' writers, one case a session):
    a higher threshold asks more; the chosen one is the lowest that meets every goal (else the highest). A cache
    without the build's features is one clear error."""
    from isac_handwriting.reading import reader_features
    from isac_handwriting.strokes import load_characters

    from isac_skill_letters.bench.sessions import GOALS
    from isac_skill_letters.build.threshold import choose, main
    from isac_skill_letters.skill import LettersSkill
    from isac_skill_letters.teacher import DEFAULT_LETTERS

    letters = load_characters(DEFAULT_LETTERS)
    sessions = {case: [{"writer": "shipped", "X": np.array([reader_features(d.strokes_mm()) for d in sel]),
                        "y": [d.label for d in sel]}]
                for case, sel in (("upper", [d for d in letters if d.label.isupper()][:60]),
                                  ("lower", [d for d in letters if d.label.islower()][:60]))}
    out = choose(sessions, LettersSkill(), grid=(0.3, 0.95))
    low, high = out["rows"]
    for case in ("upper", "lower"):
        assert high[f"{case}_questions_per_50"] >= low[f"{case}_questions_per_50"]
        assert high[f"{case}_questions_per_50"] > 0.0
        assert low[f"{case}_n"] == 60
    for r in out["rows"]:
        assert r["meets"] == all(r[k] >= v for case in sessions for k, (_, v) in GOALS[case].items())
    met = [r["threshold"] for r in out["rows"] if r["meets"]]
    assert out["threshold"] == (met[0] if met else 0.95) and out["met"] == bool(met)
    with pytest.raises(SystemExit) as exc:
        main(["--cache", str(tmp_path)])
    assert exc.value.code == 2 and "pen-features.npz not found" in capsys.readouterr().err
