"""Accuracy on a fixed seeded sample of held-out writers (templates only, no Tesseract: fast).

The floor depends on the sample, both measured with the shipped templates (seed 0, distorted as a
teaching through the arm distorts):

- the large shared sample, when present: 200 digits stratified from its 1,754 held-out digits read right
  92.5 % (all 1,754: 94.8 %); floor 90 %, 2.5 points below, about 1.5 standard errors of a 200-sample
  accuracy near 0.93 (sqrt(.07 * .93 / 200) = 1.8 %);
- the shipped fixture (50 digits, 5 writers): 90 % (45 of 50); floor 86 % (43 of 50), about 1.2
  standard errors (4.2 %) below.

The test is seeded, so it cannot flake: it fails when a change costs the recogniser about two digits of
the fixture or five of the large sample, a real regression.
"""

from __future__ import annotations

import numpy as np

from isac_skill_writing.recognition import DEFAULT_TEMPLATES, TemplateRecogniser
from isac_handwriting.reading import distort
from isac_handwriting.strokes import is_held_out, load_characters, stratified

from digit_data import FIXTURE, STATISTICS as DATA  # the large shared sample when present, else the fixture

FLOOR = 0.86 if DATA == FIXTURE else 0.90


def test_template_accuracy_on_held_out_writers_above_floor():
    rec = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    digits = [d for d in load_characters(DATA, held_out=True) if sum(map(len, d.strokes)) >= 5]
    sample = stratified(digits, 200, seed=0)
    assert all(is_held_out(d.writer) for d in sample)
    assert not ({d.writer for d in sample} & rec.template_writers)
    rng = np.random.default_rng(0)
    right = 0
    for d in sample:
        Y, pen, _ = distort(d, rng)
        right += rec.recognise(Y, pen).label == d.label
    acc = right / len(sample)
    assert acc >= FLOOR, acc


def _through_the_arm(digits):
    """(digit, Y, pen) of each digit taught through the simulated arm (MuJoCo), as the skill learns it."""
    from isac_handwriting.strokes import teacher_path
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.teaching import teach

    from isac_handwriting.models import KnowledgeModel, body_reference
    from isac_handwriting.skill import embed_full

    ph = BodyPhysics.of()
    reference = body_reference(ph.spec)
    out = []
    for d in digits:
        ph.reset()
        ep = teach(ph, teacher_path(d))
        q, c = ep.theta()[:, :-1], ep.contact
        km = KnowledgeModel.learn(q, pen_down=c, reference=reference, align="linear")
        out.append((d, embed_full(km.embedding01_, c), c))
    return out


def test_knowledge_models_through_the_arm_come_out_upright_and_are_read():
    # held-out writers of the shipped subset: with the body's joint-space reference (its kinematics) the knowledge
    # model is upright (the orientation the templates match best is the identity), and the combined recogniser
    # and the digit reader alone read it (measured 20 and 20 of 20)
    from isac_handwriting.strokes import load_characters as sim_digits
    from isac_skill_writing.recognition import Recogniser

    rec = Recogniser(use_tesseract=False)
    sample = sim_digits()[::5]  # 20 digits, 2 of each label
    assert all(is_held_out(d.writer) for d in sample)
    assert not ({d.writer for d in sample} & rec.training_writers)
    upright = right = reader = 0
    for d, Y, c in _through_the_arm(sample):
        r = rec.recognise(Y, c)
        D = r.template.orientation_distances
        upright += int(np.argmin(D[:, int(d.label)])) == 0
        right += r.best == d.label
        reader += r.reader_label == d.label
    assert upright >= 17, upright
    assert right >= 19, right
    assert reader >= 18, reader


def test_the_default_sample_of_each_digit_is_labelled_right():
    # regression (issue 14): `isac teach 6` without --sample, as the README's first steps say, was labelled "2";
    # the default is now the most typical clean demonstration of each digit, and each of the ten must be labelled
    # (not just guessed) right, as the README shows
    from isac_handwriting.strokes import character_from_record
    from isac_handwriting.teacher import pick_record
    from isac_skill_writing.recognition import Recogniser

    rec = Recogniser()
    digits = [character_from_record(pick_record(lab)) for lab in "0123456789"]
    found = {d.label: rec.recognise(Y, c).label for d, Y, c in _through_the_arm(digits)}
    assert found == {lab: lab for lab in "0123456789"}, found
