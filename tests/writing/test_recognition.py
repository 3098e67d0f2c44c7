"""Recognition of the knowledge model: invariance, stroke order, Tesseract batching, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from isac_skill_writing.recognition import (
    D4, DEFAULT_TEMPLATES, Recogniser, TemplateRecogniser, TesseractRecogniser, apply_d4,
    distort, is_held_out, load_digits, render_knowledge, starts_at_edge, stratified_sample)

DATA = Path("/work/shared/data/unipen-1a-dev.jsonl.gz")
pytestmark = pytest.mark.skipif(not DATA.exists(), reason="shared UNIPEN data not present")


@pytest.fixture(scope="module")
def held_out():
    return [d for d in load_digits(DATA, held_out=True)
            if sum(len(s) for s in d.strokes) >= 5]


@pytest.fixture(scope="module")
def templates():
    return TemplateRecogniser.load(DEFAULT_TEMPLATES)


def _model(d, seed=0, k=0, strength=1.0):
    Y, pen, _ = distort(d, np.random.default_rng(seed), d4=k, strength=strength)
    return Y, pen


def test_render_is_ink_only_black_on_white(held_out):
    d = next(d for d in held_out if d.label == "1" and len(d.strokes) == 1)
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
    sample = stratified_sample(held_out, 20, seed=3)
    for d in sample:
        Y, pen = _model(d, k=0)
        labels = set()
        for k in range(8):
            ev = templates.recognise(apply_d4(Y, k) * 3.0 + 7.0, pen)
            labels.add(ev.label)
        assert len(labels) == 1, (d.id, labels)


def test_6_vs_9_under_half_turn_by_stroke_order(held_out, templates):
    for lab in "69":
        digits = stratified_sample([d for d in held_out if d.label == lab], 15, seed=1)
        right = 0
        for d in digits:
            Y, pen = _model(d, k=0)
            # the half turn (D4[2]) makes the picture of a 6 that of a 9 and vice versa
            Yr = apply_d4(Y, 2)
            ev = templates.recognise(Yr, pen)
            right += ev.label == lab
            # Tesseract's 6/9 rule is also decided by where the writing starts
            from isac_skill_writing.recognition import ink_strokes
            assert starts_at_edge(ink_strokes(Yr, pen)) == starts_at_edge(ink_strokes(Y, pen))
        assert right >= 14, (lab, right)


def test_starts_at_edge_rule_on_real_6s_and_9s(held_out):
    ds = [d for d in held_out if d.label in "69"]
    ok = np.mean([starts_at_edge(d.strokes) == (d.label == "6") for d in ds])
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
    sample = stratified_sample(held_out, 20, seed=2)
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
    rec = Recogniser()
    d = next(d for d in held_out if d.label == "7")
    r = rec.recognise(*_model(d, k=5))
    assert r.best in "0123456789" and 0.0 <= r.confidence <= 1.0
    assert abs(r.proba.sum() - 1) < 1e-9 and r.proba.shape == (10,)
    assert len(r.template.orientation_label) == 8 and len(r.tesseract.readings) == 8
    assert (r.label is None) == (r.confidence < rec.threshold_)
