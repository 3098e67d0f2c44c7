"""The 3-D render shows the ink on the paper (issue 27): strokes in page mm drawn as MuJoCo scene geoms."""

from __future__ import annotations

import numpy as np

from isac_arch.body import load_body
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.render import render_frame


def test_ink_on_the_page_darkens_the_paper_under_it_and_nothing_else():
    spec = load_body()
    ph = BodyPhysics(spec)
    x0, y0, x1, y1 = spec.surface().reach_mm
    # a ladder of strokes across the writing band, and a dot (a one-point stroke)
    strokes = [np.c_[np.linspace(x0, x1, 300), np.full(300, y)] for y in np.linspace(y0, y1, 10)]
    strokes.append(np.array([[x0 + 5.0, y0 - 10.0]]))
    bare = render_frame(ph, camera="page", width=640, height=480)
    inked = render_frame(ph, camera="page", width=640, height=480, marks_mm=strokes)
    changed = np.abs(bare.astype(int) - inked.astype(int)).sum(2) > 60
    assert changed.sum() > 2000  # the strokes show
    # where they show it was paper (light) and is now ink (dark)
    before, after = np.median(bare[changed].mean(1)), np.median(inked[changed].mean(1))
    assert before > 200 and after < 110, (before, after)
    # no ink given: the render is the bare scene's
    assert np.array_equal(render_frame(ph, camera="page", width=640, height=480, marks_mm=[]), bare)
