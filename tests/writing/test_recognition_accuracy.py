"""Accuracy on a fixed seeded sample of held-out writers (templates only, no Tesseract: fast).

Floor: on 500 held-out digits (seed 0) the template recogniser measured {measured}; the
floor is set 3 points below the measured value on this 200-digit sample, about two standard
errors of a 200-sample accuracy near 0.95 (sqrt(.05 * .95 / 200) = 1.5 %), so the test
catches a real regression without flaking on changes in numerics.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from isac_skill_writing.recognition import (
    DEFAULT_TEMPLATES, TemplateRecogniser, distort, is_held_out, load_digits, stratified_sample)

from tests_data import HELD_OUT_DATA as DATA  # the shared UNIPEN file, or the shipped held-out subset
FLOOR = 0.92


def test_template_accuracy_on_held_out_writers_above_floor():
    rec = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    digits = [d for d in load_digits(DATA, held_out=True) if sum(map(len, d.strokes)) >= 5]
    sample = stratified_sample(digits, 200, seed=0)
    assert all(is_held_out(d.writer) for d in sample)
    assert not ({d.writer for d in sample} & rec.template_writers)
    rng = np.random.default_rng(0)
    right = 0
    for d in sample:
        Y, pen, _ = distort(d, rng)
        right += rec.recognise(Y, pen).label == d.label
    acc = right / len(sample)
    assert acc >= FLOOR, acc


def test_knowledge_models_through_the_arm_come_out_upright_and_are_read():
    # real teaching through the simulated arm (MuJoCo), held-out writers of the shipped subset:
    # with the arm calibration's joint-space reference the knowledge model is upright (the
    # orientation the templates match best is the identity) and the arm prior reads it
    from isac_sim.digits import load_digits as sim_digits, teacher_path
    from isac_sim.physics import HOME_Q, ArmPhysics
    from isac_sim.teaching import teach

    from isac_skill_writing.models import KnowledgeModel
    from isac_skill_writing.recognition import Recogniser
    from isac_skill_writing.skill import _embed_full

    rec = Recogniser(use_tesseract=False)
    cal = rec.calibration_
    sample = sim_digits()[::5]  # 20 digits, 2 of each label
    assert all(is_held_out(d.writer) for d in sample)
    ph = ArmPhysics()
    upright = right = 0
    for d in sample:
        ph.reset(HOME_Q)
        ep = teach(ph, teacher_path(d))
        q, c = ep.theta()[:, :6], ep.contact
        km = KnowledgeModel.learn(q, pen_down=c, reference=cal["reference"], align=str(cal["align"]))
        Y = _embed_full(km.embedding01_, c)
        r = rec.recognise(Y, c)
        D = r.template.orientation_distances
        upright += int(np.argmin(D[:, int(d.label)])) == 0
        right += r.best == d.label
    assert upright >= 17, upright
    assert right >= 18, right
