"""Recognition of the knowledge model: invariance, stroke order, Tesseract batching, errors."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from isac_skill_writing.recognition import (
    DEFAULT_TEMPLATES, Recogniser, TemplateRecogniser, TesseractRecogniser, starts_at_edge)
from isac_handwriting.reading import apply_d4, distort, render_knowledge
from isac_handwriting.strokes import is_held_out, load_characters, stratified

from digit_data import FIXTURE as DATA  # the shipped fixture: these tests check properties of given digits


@pytest.fixture(scope="module")
def held_out():
    return [d for d in load_characters(DATA, held_out=True)
            if sum(len(s) for s in d.strokes_mm()) >= 5]


@pytest.fixture(scope="module")
def templates():
    return TemplateRecogniser.load(DEFAULT_TEMPLATES)


def _model(d, seed=0, k=0, strength=1.0):
    Y, pen, _ = distort(d, np.random.default_rng(seed), d4=k, strength=strength)
    return Y, pen


def test_render_is_ink_only_black_on_white(held_out):
    d = next(d for d in held_out if d.label == "1" and len(d.strokes_mm()) == 1)
    Y, pen = _model(d)
    img = render_knowledge(Y, pen, size=64, dilate=0)
    assert img.dtype == np.uint8 and img.shape == (64, 64)
    assert img[0, 0] == 255 and img.min() == 0
    # a "1" is thin: little ink; dilation adds ink
    thin = (img < 128).mean()
    fat = (render_knowledge(Y, pen, size=64, dilate=2) < 128).mean()
    assert 0.01 < thin < 0.15 and fat > thin * 1.3
    # pen-up samples are left out: moving them far away changes nothing
    Y2 = Y.copy()
    Y2[~pen] += 1e3
    assert np.array_equal(render_knowledge(Y2, pen), render_knowledge(Y, pen))


def test_same_digit_same_label_in_all_8_orientations(held_out, templates):
    sample = stratified(held_out, 20, seed=3)
    for d in sample:
        Y, pen = _model(d, k=0)
        labels = set()
        for k in range(8):
            ev = templates.recognise(apply_d4(Y, k) * 3.0 + 7.0, pen)
            labels.add(ev.label)
        assert len(labels) == 1, (d.id, labels)


def test_6_vs_9_under_half_turn_by_stroke_order(held_out, templates):
    for lab in "69":
        digits = stratified([d for d in held_out if d.label == lab], 15, seed=1)
        right = 0
        for d in digits:
            Y, pen = _model(d, k=0)
            # the half turn (D4[2]) makes the picture of a 6 that of a 9 and vice versa
            Yr = apply_d4(Y, 2)
            ev = templates.recognise(Yr, pen)
            right += ev.label == lab
            # Tesseract's 6/9 rule is also decided by where the writing starts
            from isac_handwriting.reading import ink_strokes
            assert starts_at_edge(ink_strokes(Yr, pen)) == starts_at_edge(ink_strokes(Y, pen))
        assert right >= len(digits) - 1, (lab, right, len(digits))  # at most one miss


def test_starts_at_edge_rule_on_real_6s_and_9s(held_out):
    ds = [d for d in held_out if d.label in "69"]
    ok = np.mean([starts_at_edge(d.strokes_mm()) == (d.label == "6") for d in ds])
    assert ok > 0.95


def test_tesseract_batch_returns_8_readings_for_8_pictures(held_out):
    d = next(d for d in held_out if d.label == "3")
    Y, pen = _model(d, k=0, strength=0.0)
    tess = TesseractRecogniser()
    pics = tess.pictures(Y, pen)
    assert len(pics) == 8 and all(p.shape == (40, 40) for p in pics)
    texts = tess.read_pictures(pics)
    assert len(texts) == 8
    r = tess.recognise(Y, pen)
    assert len(r.readings) == 8 and len(r.raw) == 8
    assert 0.0 <= r.confidence <= 1.0 and r.votes.sum() <= 8
    # many models in one call: 8 readings each, and the upright pictures (orientation 0) of
    # clean held-out digits are read right about a third of the time (measured 7/20 with
    # this seed, 36 % on 200 validation digits); chance is 2/20; the floor 4/20 is well above
    # chance and leaves room for another Tesseract build's numerics
    sample = stratified(held_out, 20, seed=2)
    many = tess.recognise_many([_model(x, k=0, strength=0.0) for x in sample])
    assert [len(m.readings) for m in many] == [8] * 20
    upright = sum(m.readings[0] == x.label for m, x in zip(many, sample))
    assert upright >= 4, upright


def test_template_writers_disjoint_from_held_out(templates):
    writers = templates.template_writers
    assert len(writers) > 90
    assert not any(is_held_out(w) for w in writers)


@pytest.mark.parametrize("Y,pen,msg", [
    (np.array([[0.0, np.nan]] * 20), np.ones(20, bool), "NaN"),
    (np.zeros((20, 2)), np.zeros(20, bool), "at least 5"),
    (np.random.default_rng(0).normal(size=(20, 2)), np.r_[np.ones(3), np.zeros(17)].astype(bool),
     "at least 5"),
    (np.zeros((0, 2)), np.zeros(0, bool), "at least 5"),
    (np.zeros((20, 3)), np.ones(20, bool), "shape"),
    (np.zeros((20, 2)), np.ones(19, bool), "pen_down"),
    (np.zeros((20, 2)), np.ones(20, bool), "no extent"),
])
def test_bad_input_raises_clear_value_error(templates, Y, pen, msg):
    with pytest.raises(ValueError, match=msg):
        templates.recognise(Y, pen)
    with pytest.raises(ValueError, match=msg):
        render_knowledge(Y, pen)


def test_combined_recognition_fields(held_out):
    rec = Recogniser(tess_gate=1.01)  # always consult Tesseract
    d = next(d for d in held_out if d.label == "7")
    r = rec.recognise(*_model(d, k=0))
    assert r.best in "0123456789" and 0.0 <= r.confidence <= 1.0
    assert abs(r.proba.sum() - 1) < 1e-9 and r.proba.shape == (10,)
    assert len(r.template.orientation_label) == 8 and len(r.tesseract.readings) == 8
    assert r.tesseract_consulted
    assert (r.label is None) == (r.confidence < rec.threshold_)
    # the digit reader's own reading is there beside the others'
    assert r.reader_label in list("0123456789") and r.reader_proba.shape == (10,)
    assert abs(r.reader_proba.sum() - 1) < 1e-6


def test_tesseract_is_consulted_only_below_the_gate(held_out):
    sample = stratified(held_out, 10, seed=4)
    never = Recogniser(tess_gate=0.0)
    gated = Recogniser()  # the gate fitted on writer-disjoint folds of demonstrations through the arm
    assert 0.0 <= gated.tess_gate_ <= 1.0
    for d in sample:
        Y, pen = _model(d, k=0)
        r = never.recognise(Y, pen)
        assert not r.tesseract_consulted and r.tesseract is None and r.tesseract_label is None
        assert not r.tesseract_decisive
        # without Tesseract the combined probability is the reader's, the templates' and the picture network's alone
        assert r.confidence == pytest.approx(never.confidence_without_tesseract(r.template, r.reader_proba,
                                                                                r.cnn_proba))
        g = gated.recognise(Y, pen)
        assert g.tesseract_consulted == (gated.confidence_without_tesseract(g.template, g.reader_proba, g.cnn_proba)
                                         < gated.tess_gate_)
        assert (g.tesseract is not None) == g.tesseract_consulted
        assert not g.tesseract_decisive or g.tesseract_consulted


def test_without_the_reader_the_templates_and_tesseract_combine_as_before(held_out):
    # reader=None is the recogniser before the reader: the template probability, Tesseract as a channel
    rec = Recogniser(reader=None, tess_gate=0.0)
    d = next(d for d in held_out if d.label == "4")
    r = rec.recognise(*_model(d, k=0))
    assert r.reader_label is None and r.reader_proba is None
    np.testing.assert_allclose(r.proba, r.template.proba, atol=1e-9)


def test_orientation_prior_never_rules_an_orientation_out(templates):
    bad = TemplateRecogniser.load(DEFAULT_TEMPLATES, orientation_prior=np.r_[1.0, np.zeros(7)])
    Y = np.c_[np.linspace(0, 1, 30), np.sin(np.linspace(0, 3, 30))]
    with pytest.raises(ValueError, match="orientation_prior"):
        bad.recognise(Y, np.ones(30, bool))


def test_arm_prior_favours_upright_but_still_reads_other_orientations(held_out):
    # the shipped prior (measured through the arm) is peaked at the upright orientation; a model
    # in another orientation must still be readable: on clean upright-vs-rotated held-out digits
    # the prior gives upright models at least the uniform prior's accuracy, and rotated ones
    # most of it (they need a clearer match to overcome the prior)
    from isac_handwriting.reading import load_calibration
    cal = load_calibration()
    pi = cal["orientation_prior"]
    assert pi.shape == (8,) and pi.min() > 0 and abs(pi.sum() - 1) < 1e-9 and pi.argmax() == 0
    flat = TemplateRecogniser.load(DEFAULT_TEMPLATES, temperature=float(cal["temperature"]), mlp_weight=0.0)
    arm = TemplateRecogniser.load(DEFAULT_TEMPLATES, orientation_prior=pi,
                                  temperature=float(cal["temperature"]), mlp_weight=0.0)
    sample = stratified(held_out, 40, seed=5)
    up_flat = up_arm = rot_arm = 0
    for i, d in enumerate(sample):
        Y, pen = _model(d, seed=i, k=0, strength=0.5)
        up_flat += flat.recognise(Y, pen).label == d.label
        up_arm += arm.recognise(Y, pen).label == d.label
        rot_arm += arm.recognise(apply_d4(Y, 1 + i % 7), pen).label == d.label
    assert up_arm >= up_flat, (up_arm, up_flat)
    assert rot_arm >= 0.6 * len(sample), rot_arm


def test_a_known_orientation_is_read_in_that_orientation_only(held_out, templates):
    # with the half turn named, a half-turned 6 reads as it does with the orientation unknown;
    # named upright (as ink on the page is), it reads as its best upright match, whatever that is
    sixes = [d for d in stratified(held_out, 60, seed=2) if d.label == "6"][:4]
    assert sixes
    for d in sixes:
        Y, pen = _model(d, k=2)  # D4[2]: a half turn, its own inverse
        free = templates.recognise(Y, pen)
        named = templates.recognise(Y, pen, orientation=2)
        assert named.orientation == 2 and named.label == free.label
        assert named.orientation_proba[2] == pytest.approx(1.0)
        upright = templates.recognise(Y, pen, orientation=0)
        assert upright.orientation == 0
        # read in that orientation only: the same reading as the upright copy named half-turned
        back = templates.recognise(apply_d4(Y, 2), pen, orientation=2)
        assert back.label == upright.label and np.allclose(back.proba, upright.proba)
        # and, the MLP expert (orientation-invariant) set aside, it is the nearest upright template's class
        # (with the expert on it may differ: one fixture 6 half-turned is nearest a 7 upright, read 9)
        alone = copy.copy(templates)
        alone.mlp_weight = 0.0
        assert alone.recognise(Y, pen, orientation=0).label == str(int(np.argmin(free.orientation_distances[0])))
    with pytest.raises(ValueError, match="orientation"):
        templates.recognise(Y, pen, orientation=8)
