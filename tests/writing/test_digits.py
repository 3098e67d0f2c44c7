"""Digits: the shipped held-out subset and the teacher's path."""

import gzip
import json

import numpy as np
import pytest

from isac_handwriting.strokes import DEFAULT_SUBSET, is_held_out, load_characters, teacher_path
from isac_skill_writing.build.subset import build_subset


def test_shipped_subset_is_10_per_label_from_held_out_writers():
    digits = load_characters()
    assert len(digits) == 100
    labels = [d.label for d in digits]
    assert all(labels.count(str(k)) == 10 for k in range(10))
    assert all(is_held_out(d.writer) for d in digits)
    assert len({d.writer for d in digits}) >= 10
    assert len({d.id for d in digits}) == 100


def test_load_reads_plain_jsonl_too(tmp_path):
    with gzip.open(DEFAULT_SUBSET, "rt") as fh:
        lines = fh.readlines()[:3]
    p = tmp_path / "few.jsonl"
    p.write_text("".join(lines))
    digits = load_characters(p)
    assert [d.id for d in digits] == [json.loads(x)["id"] for x in lines]


def test_build_subset_is_seeded_and_held_out(tmp_path):
    src = tmp_path / "src.jsonl"
    recs = []
    for w in range(40):
        for k in range(10):
            recs.append({"id": f"w{w}#{k}", "source": "t", "writer": f"t/w{w}", "label": str(k), "quality": "OK",
                         "rate_hz": 100.0, "mm_per_unit": 0.1, "strokes": [[[0, 0], [1, 1]]]})
    src.write_text("".join(json.dumps(r) + "\n" for r in recs))
    a = build_subset(src, tmp_path / "a.jsonl.gz", per_label=2, seed=3)
    b = build_subset(src, tmp_path / "b.jsonl.gz", per_label=2, seed=3)
    assert [d.id for d in a] == [d.id for d in b]
    assert len(a) == 20 and all(is_held_out(d.writer) for d in a)


def test_teacher_path_scales_places_and_keeps_the_writers_timing():
    d = next(x for x in load_characters() if x.label == "4" and len(x.strokes) >= 2)
    path = teacher_path(d, size_mm=40.0, at=(100.0, 150.0), lift_mm=10.0)
    down = path.xyz_page_mm[path.pen_down]
    lo, hi = down[:, :2].min(0), down[:, :2].max(0)
    assert abs((hi[1] - lo[1]) - 40.0) < 0.5  # height 40 mm (resampling may cut a tip slightly)
    assert np.allclose((lo + hi) / 2, (100.0, 150.0), atol=0.5)
    assert np.all(down[:, 2] == 0.0)
    assert np.all(np.diff(path.t) > 0)
    # starts and ends lifted, pen up in between strokes reaches lift height
    assert path.xyz_page_mm[0, 2] == pytest.approx(10.0) and path.xyz_page_mm[-1, 2] == pytest.approx(10.0)
    assert int(path.stroke_id.max()) + 1 == len(d.strokes)
    # writer's own timing: each stroke lasts (n - 1) / rate_hz
    for k, s in enumerate(d.strokes):
        tk = path.t[path.stroke_id == k]
        assert tk[-1] - tk[0] == pytest.approx((len(s) - 1) / d.rate_hz, abs=1e-9)
    # aspect kept: width / height as in the data
    raw = np.concatenate(d.strokes_mm())
    assert (hi[0] - lo[0]) / (hi[1] - lo[1]) == pytest.approx(np.ptp(raw[:, 0]) / np.ptp(raw[:, 1]), rel=0.03)


def test_digits_are_upright():
    # UNIPEN's y points down (its README says up); people start digits at the top, so after
    # loading, nearly every digit's first point must lie in the upper half of its box
    starts_high = 0
    digits = load_characters()
    for d in digits:
        pts = np.concatenate(d.strokes_mm())
        starts_high += d.strokes_mm()[0][0, 1] > (pts[:, 1].min() + pts[:, 1].max()) / 2
    assert starts_high >= 0.9 * len(digits)
