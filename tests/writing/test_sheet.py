"""The sheet (issue 27): lines from its top to its bottom, all in the arm's reach; a command that does not fit is
planned on a new sheet (the full one saved before the arm moves), never refused for want of room; the digits of
one number spaced so that no two touch; ``isac page`` says how much is used."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from isac_arch.body import kinematics as kin
from isac_arch.skills import Episode, Goal, ObserverContext, SkillError, StoredModel
from isac_handwriting.page import (LINE_MM, PageObserver, fresh_sheet, page_summary, used_region_mm,
                                   writing_lines_mm)


@pytest.fixture(scope="module", params=["isac", "arm7"])
def body(request):
    from isac_arch.body import load_body

    return load_body(request.param)


def test_the_lines_fill_the_sheet_top_to_bottom_and_the_arm_reaches_every_corner_of_them(body):
    surface = body.surface()
    W, H = surface.size_mm
    lines = writing_lines_mm(surface)
    assert len(lines) >= 4
    tops = [y1 for _, _, _, y1 in lines]
    assert tops == sorted(tops, reverse=True)  # top to bottom
    assert lines[0][3] == pytest.approx(H - 10.0) and lines[-1][1] == pytest.approx(10.0)  # margins aside, all of it
    for (x0, y0, x1, y1), below in zip(lines, lines[1:] + (None,)):
        assert 0 < x0 < x1 < W and y1 - y0 >= LINE_MM
        if below is not None:
            assert below[3] == pytest.approx(y0)  # no room left between lines
    # every corner of every line, and 10 mm past its end (the skill's overrun), with the pen on the paper and
    # 10 mm above it: the tool's position is reached within the joint limits (the tracker's task is the position)
    m = kin.build_model(body)
    d = m.createData()
    oMs = kin.surface_placement(body)
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    for x0, y0, x1, y1 in lines:
        for x, y in ((x0, y0), (x0, y1), (x1 + 10.0, y0), (x1 + 10.0, y1)):
            for z in (0.0, 10.0):
                q = kin.inverse_kinematics(m, d, oMs.act(np.array([x, y, z]) / 1000.0), np.asarray(body.home),
                                           tol=1e-8, max_iter=300)
                assert np.all(np.minimum(q - lo, hi - q) > 0.05), (body.name, x, y, z)


def test_the_observer_says_the_lines_and_the_summary_says_what_is_used():
    from isac_sim import BODY

    lines = [list(v) for v in writing_lines_mm(BODY.surface())]
    page = {"lines_mm": lines, "lines_ink_x_max_mm": [190.0, 120.0, 99.0, None, None], "sheet": 2}
    assert page_summary(page) == "sheet 2, lines 1-3 of 5 used, line 3 up to 84 mm of 180"
    assert page_summary(fresh_sheet(page)) == "sheet 3, empty: 5 lines of 180 mm"
    assert page_summary({**page, "lines_ink_x_max_mm": [30.0] + [None] * 4}) == \
        "sheet 2, line 1 of 5 used, line 1 up to 15 mm of 180"
    # a picture of the page shows the lines used, the sheet's whole width
    assert used_region_mm({**page, "size_mm": [210.0, 297.0]}) == (0.0, lines[2][1], 210.0, 297.0)
    assert used_region_mm({**fresh_sheet(page), "size_mm": [210.0, 297.0]}) == (0.0, 0.0, 210.0, 297.0)
    # a smaller line in the observer's config: more lines on the same sheet
    assert len(writing_lines_mm(BODY.surface(), line_mm=30.0)) == 9
    with pytest.raises(ValueError, match="holds no line"):
        writing_lines_mm(BODY.surface(), line_mm=400.0)


def _inked(obs: PageObserver, xs: list[float], y: float) -> None:
    """Strokes on the page, one short horizontal one at each x (mm), as the pen leaves them."""
    for x in xs:
        pts = np.c_[np.linspace(x, x + 5.0, 20), np.full(20, y)]
        obs.ink.extend(np.arange(22) / 500.0, np.r_[np.ones(20, bool), np.zeros(2, bool)], np.r_[pts, pts[-2:]], rate_hz=500.0)


def test_a_new_sheet_saves_the_full_one_clears_it_and_never_overwrites(tmp_path):
    obs = PageObserver()
    _inked(obs, [20.0, 60.0], 250.0)
    ctx = ObserverContext(tmp_path)
    r = obs.op_new_sheet({"name": "pages/sheet-0001.png"}, ctx)
    assert r["saved_strokes"] == 2 and r["sheet"] == 2 and obs.ink.n_strokes == 0
    first = tmp_path / "pages" / "sheet-0001.png"
    assert r["path"] == str(first) and first.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _inked(obs, [30.0], 200.0)
    again = obs.op_new_sheet({"name": "pages/sheet-0001.png"}, ctx)  # a group started again in the same folder
    assert again["path"] != r["path"] and again["sheet"] == 3
    assert first.stat().st_size == len(first.read_bytes()) and len(list((tmp_path / "pages").glob("*.png"))) == 2
    assert "new_sheet" in PageObserver.ops()


def test_a_blank_sheet_is_kept_not_saved(tmp_path):
    """isac page new on a sheet with nothing on it: no PNG of 0 strokes, no new sheet."""
    obs = PageObserver()
    r = obs.op_new_sheet({}, ObserverContext(tmp_path))
    assert r == {"path": None, "saved_strokes": 0, "sheet": 1}
    assert not list(tmp_path.rglob("*.png"))


# ----------------------------------------------------------------------------- planning, with a taught digit
@pytest.fixture(scope="module")
def taught():
    """The writing skill and a model of a 4 and of a 1, taught through the ISAC arm (real teaching, learning)."""
    from isac_arch.body.physics import BodyPhysics
    from isac_handwriting.strokes import character_from_record, teacher_path
    from isac_handwriting.teacher import pick_record
    from isac_handwriting.teaching import teach
    from isac_skill_writing.skill import WritingSkill

    skill = WritingSkill({"use_tesseract": False})
    ph = BodyPhysics.of()
    models = {}
    for lab in "41":
        d = character_from_record(pick_record(lab), "test")
        ph.reset()
        ep = teach(ph, teacher_path(d))
        learned = skill.learn(Episode(id=d.id, kind="demonstration", meta={},
                                      arrays={"theta": ep.theta(), "contact": ep.contact, "force": ep.force}))
        models[lab] = StoredModel(id=f"m{lab}", label=lab, meta=learned.meta, arrays=learned.arrays)
    ph.reset()
    return skill, ph, models


def _context(ph, page):
    return {"q": ph.qpos.tolist(), "tip": ph.tool_position().tolist(), "observers": {"page": page}}


def test_a_command_that_does_not_fit_is_planned_on_a_new_sheet_not_refused(taught):
    skill, ph, models = taught
    page = PageObserver().status(ph)
    lines = page["lines_mm"]
    goal = Goal(action="write", object="4", words="write four")
    # room left on line 3: written there, no new sheet
    part = {**page, "lines_ink_x_max_mm": [190.0, 190.0, 60.0, None, None]}
    p = skill.plan(goal, [models["4"]], _context(ph, part))
    assert p.meta["line"] == 3 and not p.before and not p.note
    # every line written to its end: the top line of a new sheet, the full one saved before the arm moves
    full = {**page, "lines_ink_x_max_mm": [190.0] * len(lines), "sheet": 3}
    p = skill.plan(goal, [models["4"]], _context(ph, full))
    assert [(a.observer, a.op) for a in p.before] == [("page", "new_sheet")]
    name = p.before[0].args["name"]
    assert name.startswith("pages/sheet-0003") and name.endswith(".png")
    assert "new sheet" in p.note and name in p.note and p.meta["line"] == 1 and p.meta["new_sheet"]
    ink = np.asarray(p.tip)[np.asarray(p.tool_contact, bool)]
    o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
    y = ((ink - o) @ R * 1000.0)[:, 1]
    x0, y0, x1, y1 = lines[0]
    assert y0 <= y.min() and y.max() <= y1  # on the sheet's top line
    # a number wider than a whole line is refused, in one clear sentence, even on an empty page
    wide = ["4"] * 9
    with pytest.raises(SkillError, match="wider than a whole line"):
        skill.plan_labels(Goal(action="write", object="4" * 9, words="write 444444444"), wide,
                          [models["4"]] * 9, _context(ph, page))


def test_the_digits_of_a_number_are_a_fifth_of_their_height_apart(taught):
    skill, ph, models = taught
    page = PageObserver().status(ph)
    p = skill.plan_labels(Goal(action="write", object="14", words="write 14"), ["1", "4"],
                          [models["1"], models["4"]], _context(ph, page))
    a, b = p.meta["digits"]
    gap = b["x_range_mm"][0] - a["x_range_mm"][1]
    assert gap == pytest.approx(0.2 * max(a["height_mm"], b["height_mm"]), abs=0.05) and gap > 7.5


# ------------------------------------------------------------------------------------------- through a group
@pytest.mark.slow
def test_through_a_group_a_command_that_does_not_fit_goes_on_a_new_sheet_and_the_full_one_is_saved(group_factory):
    """One group, one taught digit, two commands: a sheet of one short line (x 120-165 mm, the observer's config)
    holds one 4; the second is written on a new sheet, the first saved, and the answer says so."""
    import json
    from pathlib import Path

    from isac_handwriting.teacher import pick_record

    page_cfg = {"line_mm": 270.0, "margins_mm": [120.0, 10.0, 45.0, 10.0]}
    with group_factory(overrides={"agents.actuator.params.pacing": "fast",
                                  "agents.actuator.params.observers.page": page_cfg}) as g:
        out = json.loads(g.cli("teach", "4", "--sample", pick_record("4")["id"], "--json").stdout)
        if out.get("label") != "4":  # the recogniser is measured elsewhere: here a person corrects it
            g.cli("memory", "relabel", out["model"], "4")
        answers = []
        for _ in range(2):
            r = g.cli("say", "write four", "--json", check=False)
            assert r.returncode == 0, r.stdout + r.stderr
            answers.append(json.loads(r.stdout)["payload"]["data"])
        first = g.request("actuator.query", "observe", {"observer": "page", "op": "read"}).data
        assert "new sheet" not in answers[0]["text"]
        assert "on a new sheet (sheet 2)" in answers[1]["text"], answers[1]["text"]
        before = answers[1]["results"][0]["before"]["page.new_sheet"]
        saved = Path(before["path"])
        assert saved.is_file() and saved.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and before["saved_strokes"] > 0
        assert saved.parent == Path(g.cfg.paths.data_dir).resolve() / "pages" and saved.name in answers[1]["text"]
        page = g.request("actuator.query", "state").data["observers"]["page"]
        assert page["sheet"] == 2 and page["n_strokes"] == len(first["strokes"]) <= before["saved_strokes"] + 2
        assert g.cli("page").stdout.strip().startswith("sheet 2, line 1 of 1 used, line 1 up to")
