"""Reading with memory (issue 28): the writing skill reads a person's demonstration with their own labelled models
of a real SQLite long-term memory file beside its general readers.

"The robot reads that person's next 6 the same wrong way": a writer of the shipped subset whose 6 the general
readers read as 2 teaches it; the person corrects it (``isac memory relabel``'s path on the file); the same 6
taught again, smaller and elsewhere on the page (another demonstration through the arm), is read 6 with the
memory, and still not 6 by the general readers alone. And where a person's model, as near as their own
demonstrations of one class lie, says another class than a confident reading, the robot asks. No timed
assertions.
"""

from __future__ import annotations

import numpy as np
import pytest

from isac_arch.memory.ltm import LtmStore
from isac_arch.skills import Episode, LtmMemoryView, MemoryView

PERSON = "ced/SHMH-105"
#: the writer's 6, which the general readers read as 2
ODD = "data/1a/ced/shmh-105_s_1u.dat#3"
#: a writer's 3 the general readers read sure (0.9999): the person says that shape is their 7
SURE_PERSON, SURE = "imp/machado", "data/1a/imp/imp0/imp73.dat#2"


@pytest.fixture(scope="module")
def setup():
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.teaching import reach_centre_mm
    from isac_skill_writing.skill import WritingSkill

    ph = BodyPhysics.of(None)
    skill = WritingSkill({"use_tesseract": False}, body=ph.spec)
    digits = {d.id: d for d in load_characters()}
    return ph, skill, digits, reach_centre_mm(ph.spec)


def _taught(ph, d, at, size_mm: float = 40.0) -> dict[str, np.ndarray]:
    """A demonstration of ``d`` through the arm: the arrays the encoder stores."""
    from isac_handwriting.strokes import teacher_path
    from isac_handwriting.teaching import teach

    ph.reset()
    ep = teach(ph, teacher_path(d, size_mm=size_mm, at=at), sample_hz=100.0)
    return {"theta": ep.theta(), "contact": np.asarray(ep.contact, bool), "force": np.asarray(ep.force, float)}


def _learn_and_store(skill, store: LtmStore, arrays: dict[str, np.ndarray], view) -> tuple[str, object]:
    """The episode and its model stored as the encoder and the executive store them; the skill given ``view``."""
    person = view.person
    episode = store.put("episodic", "demonstration", meta={"person": person}, arrays=arrays, status="unlabelled",
                        skill=skill.name)
    skill.use_memory(view)
    learned = skill.learn(Episode(id=episode, kind="demonstration", meta={"person": person}, arrays=arrays))
    model = store.put("procedural", "behaviour_model", meta={**learned.meta, "person": person},
                      arrays=dict(learned.arrays), label=learned.label,
                      status="labelled" if learned.label is not None else "unlabelled", skill=skill.name,
                      parent=episode)
    return model, learned


def _second_reading(skill, ph, d, at, store, view):
    """The same digit taught again, smaller and 8 mm to the right: read with ``view`` and with no memory."""
    arrays = _taught(ph, d, (at[0] + 8.0, at[1]), size_mm=34.0)
    ep = Episode(id="second", kind="demonstration", meta={"person": view.person}, arrays=arrays)
    skill.use_memory(view)
    with_memory = skill.learn(ep)
    skill.use_memory(None)
    alone = skill.learn(ep)
    return with_memory, alone


def test_a_relabelled_odd_digit_is_read_right_the_next_time(setup, tmp_path):
    ph, skill, digits, at = setup
    d = digits[ODD]
    assert d.writer == PERSON and d.label == "6"
    with LtmStore(tmp_path / "ltm.sqlite") as store:
        view = LtmMemoryView(store, PERSON, skill.name)
        assert isinstance(view, MemoryView)
        model, first = _learn_and_store(skill, store, _taught(ph, d, at), view)
        assert first.meta["recognised"]["best"] == "2"  # the general readers' mistake; no memory of the person yet
        assert first.meta["recognised"]["memory"]["models"] == 0
        # before the correction the robot's own label (or none) is all memory holds: it reads the 6 as before
        if first.label is not None:
            again, _ = _second_reading(skill, ph, d, at, store, view)
            assert again.label != "6"
        store.relabel(model, "6")  # the person's correction: `isac memory relabel MODEL 6`
        with_memory, alone = _second_reading(skill, ph, d, at, store, view)
    assert alone.meta["recognised"]["best"] != "6"  # the general readers still read it the wrong way
    assert with_memory.label == "6"
    mem = with_memory.meta["recognised"]["memory"]
    assert mem["models"] == 1 and mem["nearest"][0]["model"] == model and mem["nearest"][0]["label"] == "6"
    assert mem["general_best"] != "6" and not mem["disagree"]
    # each stored model is placed in the reader's space once, and kept by its id
    assert any(key[0] == model for key in skill.memory_reader.places_)


def test_the_robot_asks_when_the_persons_model_and_its_readers_disagree(setup, tmp_path):
    ph, skill, digits, at = setup
    d = digits[SURE]
    assert d.writer == SURE_PERSON and d.label == "3"
    with LtmStore(tmp_path / "ltm.sqlite") as store:
        view = LtmMemoryView(store, SURE_PERSON, skill.name)
        model, first = _learn_and_store(skill, store, _taught(ph, d, at), view)
        assert first.label == "3" and first.confidence > 0.9
        said = "7"
        store.relabel(model, said)
        with_memory, alone = _second_reading(skill, ph, d, at, store, view)
    assert alone.label == d.label  # the readers alone are sure of their reading
    mem = with_memory.meta["recognised"]["memory"]
    assert mem["disagree"] and mem["nearest"][0]["label"] == said
    # neither guessed: stored unlabelled, with a confidence below the one a label needs
    assert with_memory.label is None
    assert with_memory.confidence < skill.recogniser.threshold_
