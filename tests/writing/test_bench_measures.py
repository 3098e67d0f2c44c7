"""The writing benchmark's measures of the page, both ways (issue 13): missing ink must cost something."""

import numpy as np
import pytest

from isac_skill_writing.bench.writing import ink_metrics, stroke_lifts


def _line(x0, y0, x1, y1, n=200):
    return np.c_[np.linspace(x0, x1, n), np.linspace(y0, y1, n)]


def test_ink_on_the_path_covers_it_and_lies_on_it():
    teacher = [_line(0, 0, 0, 40), _line(-10, 20, 10, 20)]
    m = ink_metrics([s.copy() for s in teacher], teacher)
    assert m["coverage"] == pytest.approx(1.0) and m["precision"] == pytest.approx(1.0)
    assert m["hausdorff_mm"] < 1e-6 and m["rms_mm"] < 1e-6


def test_a_missing_stroke_costs_coverage_but_not_precision():
    # the bar of a 4 never inked: what there is lies on the path, but a reader misses a third of it
    stem, bar = _line(0, 0, 0, 40), _line(-20, 20, 0, 20)
    m = ink_metrics([stem], [stem, bar])
    assert m["coverage"] < 0.75
    assert m["precision"] > 0.99
    assert m["hausdorff_mm"] > 19.0  # the far end of the missing bar


def test_stray_ink_costs_precision():
    teacher = [_line(0, 0, 0, 40)]
    ink = [_line(0, 0, 0, 40), _line(0.0, 10, 0.0, 10.5) + [5.0, 0]]  # a dot 5 mm off the stroke
    m = ink_metrics(ink, teacher)
    assert m["precision"] < 1.0 and m["coverage"] > 0.5


def test_lifts_inside_a_planned_stroke_and_strokes_with_no_ink_are_counted():
    t = np.arange(0, 3.0, 0.01)
    pen = (t >= 0.5) & (t < 1.5) | (t >= 2.0) & (t < 2.5)  # two planned strokes
    # the first written as two pieces (a lift at 1.0 s), the second not at all
    starts, lengths = [10.5, 11.05], [50, 40]
    r = stroke_lifts(starts, lengths, 100.0, t, pen, t0=10.0)
    assert r == {"lifts_inside": 1, "missing": 1, "planned": 2}
    whole = stroke_lifts([10.5, 12.0], [100, 50], 100.0, t, pen, t0=10.0)
    assert whole == {"lifts_inside": 0, "missing": 0, "planned": 2}


def test_a_picture_of_ink_is_cut_scaled_and_centred_from_the_page_png():
    from isac_handwriting.reading.picture import SIDE, picture_of

    stem = _line(100, 100, 100, 140)
    pic = picture_of([stem])
    assert pic.shape == (SIDE, SIDE) and pic.max() > 0.5
    rows = np.flatnonzero(pic.max(1) > 0.3)
    assert 16 <= len(rows) <= 24  # the 40 mm stem fills the 20 px box
    cy = (np.arange(SIDE) @ pic.sum(1)) / pic.sum()
    assert abs(cy - (SIDE / 2 - 0.5)) < 1.0
    assert picture_of([]).max() == 0.0


def test_the_picture_reader_learns_pictures_and_says_when_it_has_no_data(tmp_path):
    from digit_data import FIXTURE
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.reading.picture import PictureReader, picture_of, train_picture_reader

    ds = load_characters(FIXTURE)
    X = np.array([picture_of([s * (40 / max(np.ptp(np.concatenate(d.strokes_mm()), axis=0).max(), 1.0))
                              for s in d.strokes_mm()]) for d in ds])
    y = np.array([d.label for d in ds])
    reader = PictureReader().fit(X, y)
    assert np.mean(reader.predict(X) == y) > 0.9  # it can learn them (its accuracy is the benchmark's business)
    with pytest.raises(FileNotFoundError, match="shared digits"):
        train_picture_reader(tmp_path / "none.jsonl.gz")
