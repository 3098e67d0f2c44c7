"""Ink export round-trips through load_characters; pictures are real pictures."""

import cv2
import pytest
import numpy as np

from isac_handwriting.strokes import load_characters, teacher_path
from isac_handwriting.ink import InkRecorder, render_page_png, to_jsonl_record, write_jsonl
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.render import render_png
from isac_handwriting.teaching import teach


def test_ink_round_trips_through_load_digits(tmp_path):
    digit = load_characters()[11]
    physics = BodyPhysics.of()
    path = teacher_path(digit, size_mm=30.0, at=(90.0, 150.0))
    ink = InkRecorder()
    teach(physics, path, ink=ink)
    strokes = ink.strokes
    assert len(strokes) >= 1 and sum(len(s) for s in strokes) > 50
    rec = to_jsonl_record(strokes, id="sim/test#0", label=digit.label, rate_hz=ink.rate_hz)
    out = write_jsonl([rec], tmp_path / "ink.jsonl.gz")
    (back,) = load_characters(out)
    assert back.label == digit.label and back.mm_per_unit == 1.0 and back.rate_hz == ink.rate_hz
    assert back.y_up
    assert len(back.strokes_mm()) == len(strokes)
    for a, b in zip(back.strokes_mm(), strokes):
        np.testing.assert_allclose(a, b, atol=1e-4)
    # the ink is where the teacher wrote
    down = path.xyz_page_mm[path.pen_down, :2]
    allink = np.concatenate(strokes)
    assert np.abs(allink.mean(0) - down.mean(0)).max() < 1.0
    # a digit re-read from ink gives the same teacher path shape (y up kept)
    p2 = teacher_path(back, size_mm=30.0, at=(90.0, 150.0))
    assert np.abs(p2.xyz_page_mm[p2.pen_down, :2].mean(0) - down.mean(0)).max() < 1.0
    InkRecorder().clear()
    ink.clear()
    assert ink.strokes == []


def test_page_png_shows_ink_on_white(tmp_path):
    strokes = [np.c_[np.linspace(20, 60, 50), 30 + 10 * np.sin(np.linspace(0, 6, 50))]]
    p = render_page_png(strokes, tmp_path / "page.png", region_mm=(0, 0, 80, 60), px_per_mm=4)
    img = cv2.imread(str(p))
    assert img.shape == (240, 320, 3)
    assert np.median(img) >= 240  # white page
    assert (img.min(axis=2) < 80).sum() > 200  # dark ink drawn
    # y up: the ink at page y ~30-40 mm lies in the image's lower-middle rows (240 - 4*y)
    rows = np.flatnonzero((img.min(axis=2) < 80).any(axis=1))
    assert 240 - 4 * 41 <= rows.min() and rows.max() <= 240 - 4 * 19


def test_render_writes_a_non_uniform_png(tmp_path):
    physics = BodyPhysics.of()
    p = render_png(physics, tmp_path / "arm.png", width=320, height=240)
    assert p.stat().st_size > 1000
    img = cv2.imread(str(p))
    assert img.shape == (240, 320, 3)
    assert img.std() > 10 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    top = render_png(physics, tmp_path / "top.png", camera="page", width=160, height=120)
    assert cv2.imread(str(top)).std() > 5


def test_ink_extended_at_once_is_the_ink_updated_step_by_step():
    from isac_arch.body import kinematics as kin
    from isac_arch.body.teaching import TeachingSession
    from isac_handwriting.strokes import load_characters, teacher_path
    from isac_handwriting.teaching import teaching_path

    inks = []
    for at_once in (False, True):
        physics = BodyPhysics.of()
        path = teaching_path(physics, teacher_path(load_characters()[30], size_mm=40.0, at=(100.0, 150.0)))
        session = TeachingSession(physics, path, model=kin.build_model(physics.spec))
        ink = InkRecorder()
        if at_once:
            session.advance(10**9, track=lambda t, c, xyz: ink.extend(t, c, xyz, rate_hz=1.0 / physics.timestep))
        else:
            session.advance(10**9, observe=ink.update)
        inks.append(ink)
    a, b = inks
    assert a.n_strokes == b.n_strokes >= 1 and a.rate_hz == b.rate_hz
    for sa, sb in zip(a.strokes, b.strokes):
        np.testing.assert_allclose(sb, sa, rtol=0.0, atol=1e-9)
    with pytest.raises(ValueError, match="update"):
        InkRecorder(rate_hz=500.0).extend([0.0], [True], [[0.0, 0.0]], rate_hz=1000.0)
