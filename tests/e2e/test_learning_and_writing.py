"""The paper's experiment through a running group: teach, learn and label, then command and write."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

from isac_arch.memory.client import LtmClient
from isac_handwriting.strokes import load_characters, teacher_path

pytestmark = pytest.mark.slow
FAST = {"agents.actuator.params.pacing": "fast"}


def _first(label: str):
    return next(d for d in load_characters() if d.label == label)


def _page(g) -> dict:
    r = g.request("actuator.query", "observe", {"observer": "page", "op": "read"})
    assert r.ok, r.error
    return r.data


def _teach(g, label: str) -> dict:
    d = _first(label)
    r = g.cli("teach", label, "--sample", d.id, "--json")
    return json.loads(r.stdout)


def test_teaching_stores_the_episode_and_a_labelled_behaviour_model(group_factory, tmp_path):
    with group_factory(overrides=FAST) as g:
        out = _teach(g, "3")
        ltm = LtmClient(g.bb)
        ep, ep_arrays = ltm.get(out["episode"])
        theta = ep_arrays["theta"]
        assert ep["memory"] == "episodic" and ep["kind"] == "demonstration"
        assert theta.ndim == 2 and theta.shape[1] == 7 and theta.shape[0] >= 50
        assert np.all(np.diff(theta[:, 6]) > 0) and abs(np.diff(theta[:, 6]).mean() - 0.01) < 1e-6  # 100 Hz
        assert ep_arrays["contact"].dtype == bool and ep_arrays["contact"].shape == (len(theta),)
        # learning was not told the label: the teacher's word is kept apart, the model found it
        assert out["result"] == "model_learned" and out["label"] == "3"
        m1, a1 = ltm.get(out["model"])
        m2, a2 = ltm.get(out["model"])
        assert m1["memory"] == "procedural" and m1["label"] == "3" and m1["parent"] == out["episode"]
        assert set(a1) == set(a2) and all(a1[k].tobytes() == a2[k].tobytes() for k in a1)
        from isac_skill_writing.skill import WritingSkill
        from isac_arch.skills import StoredModel

        mm = WritingSkill.motion_model(StoredModel(m1["id"], m1["label"], m1["meta"], a1))
        t = a1["t"]
        assert np.abs(mm.reconstruct(t) - theta[:, :6]).max() < 0.05  # the motion model reproduces the joints
        sem = ltm.list(memory="semantic", label="3")
        assert sem and sem[0]["meta"]["model"] == out["model"]
        # a picture of the knowledge model comes out with the export
        g.cli("memory", "export", out["model"], "--out", str(tmp_path / "m3"))
        pngs = list(tmp_path.glob("m3*knowledge*.png"))
        assert pngs and pngs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_page_export_reproduces_the_teachers_strokes(group_factory, tmp_path):
    from isac_handwriting.ink import nearest_mm, resample_strokes

    with group_factory(overrides=FAST) as g:
        d = _first("7")
        g.cli("teach", "7", "--sample", d.id)
        # the demonstration is drawn on the teaching sheet, not on the page's writing lines (issue 13)
        assert _page(g)["strokes"] == []
        f = tmp_path / "page.jsonl"
        g.cli("page", "export", str(f), "--sheet", "teaching")
        (rec,) = load_characters(f)
        ink = rec.strokes_mm()
        teacher = [s[:, :2] for s in teacher_path(d).strokes_mm()]
        A, B = resample_strokes(ink), resample_strokes(teacher)
        rms = float(np.sqrt(0.5 * (np.mean(nearest_mm(A, B) ** 2) + np.mean(nearest_mm(B, A) ** 2))))
        assert rms <= 0.5, f"ink vs teacher RMS {rms:.3f} mm"
        assert rec.rate_hz == 500.0  # the ink, sampled every control step


def test_write_ten_and_four_and_two_side_by_side_and_unknown_words_move_nothing(group_factory, tmp_path):
    from isac_skill_writing.skill import WritingSkill

    with group_factory(overrides=FAST) as g:
        for lab in "1042":
            out = _teach(g, lab)
            if out.get("label") != lab:  # the recogniser is measured elsewhere: here a person corrects it
                g.cli("memory", "relabel", out["model"], lab)
        g.cli("page", "clear")
        setpoints = g.listen("cmd/actuator")
        r = g.cli("say", "ISAC, write seven please", check=False)
        assert r.returncode == 1 and "no behaviour model for 'seven'" in r.stdout + r.stderr
        r = g.cli("say", "write fourty", check=False)
        # with the letters skill installed a word it cannot take is one it can spell: the missing letters are named
        assert r.returncode == 1 and ("don't know the word 'fourty'" in r.stdout + r.stderr
                                      or "no behaviour model for 'fourty'" in r.stdout + r.stderr)
        # a number of several digits: the number as said, named once, with each digit it lacks (1 and 0 taught)
        r = g.cli("say", "write one hundred and fifty five", check=False)
        out = r.stdout + r.stderr
        assert r.returncode == 1 and out.count("no behaviour model for") == 1, out
        assert "'one hundred and fifty five'" in out and "(label 5)" in out and "(label 1)" not in out, out
        time.sleep(0.3)
        assert setpoints.empty(), "an unknown word must not move the arm"
        assert _page(g)["strokes"] == []
        r = g.cli("say", "Write ten.", check=False)
        assert r.returncode == 0, r.stdout + r.stderr
        r = g.cli("say", "write four and two", check=False)
        assert r.returncode == 0, r.stdout + r.stderr
        f = tmp_path / "page.jsonl"
        g.cli("page", "export", str(f))
        (rec,) = load_characters(f)
        strokes = rec.strokes_mm()
        # four digits, left to right: group the strokes by the gaps along x; a speck (a stroke of one or
        # two ink samples, where the pen bounced) joins the digit it lies in
        big = [i for i, s in enumerate(strokes) if len(s) >= 3]
        xs = sorted((float(strokes[i][:, 0].min()), i) for i in big)
        groups: list[list[int]] = []
        for x, i in xs:
            s = strokes[i]
            if groups and s[:, 0].min() < max(strokes[j][:, 0].max() for j in groups[-1]) + 2.0:
                groups[-1].append(i)
            else:
                groups.append([i])
        for i, s in enumerate(strokes):
            if len(s) < 3:
                centre = [np.mean([strokes[j][:, 0].mean() for j in grp]) for grp in groups]
                groups[int(np.argmin([abs(float(s[:, 0].mean()) - c) for c in centre]))].append(i)
        skill = WritingSkill({"use_tesseract": False})
        read = "".join(skill.read_ink([strokes[i] for i in sorted(grp)])[0] or "?" for grp in groups)
        assert read == "1042", f"the page reads {read!r}"
        # one command is one word: its digits a digit's gap apart, the next command a word's gap away
        spans = [(min(float(strokes[i][:, 0].min()) for i in grp), max(float(strokes[i][:, 0].max()) for i in grp))
                 for grp in groups]
        gaps = [b[0] - a[1] for a, b in zip(spans, spans[1:])]
        assert gaps[1] >= 2 * max(gaps[0], gaps[2]), gaps
        assert g.request("actuator.query", "state").data["estopped"] is None
        # a command that does not fit the rest of the line goes to the start of the next one, whole: "10 42"
        # reach x = 165 mm of the line's 200, another "ten" would end near 235 mm
        n_before = len(_page(g)["strokes"])
        r = g.cli("say", "write ten", check=False)
        assert r.returncode == 0, r.stdout + r.stderr
        lines = g.request("actuator.query", "state").data["observers"]["page"]["lines_mm"]
        new = [np.asarray(s_, float) for s_ in _page(g)["strokes"][n_before:]]
        assert new and len(lines) >= 2
        mid = [float(np.median(s_[:, 1])) for s_ in new]
        assert all(lines[1][1] <= m <= lines[1][3] for m in mid), (mid, lines)  # both digits on line 2
        assert min(float(s_[:, 0].min()) for s_ in new) < spans[0][1], "the new line starts at its left margin"
        # the modifiers: the DMP's spatial and temporal scaling
        g.cli("page", "clear")
        r = g.cli("say", "write one 30 millimetres tall, slowly", "--json", check=False)
        assert r.returncode == 0, r.stdout + r.stderr
        page = _page(g)
        one = [np.asarray(s_, float) for s_ in page["strokes"]]
        pts = np.concatenate(one)
        assert abs(float(np.ptp(pts[:, 1])) - 30.0) < 2.0, np.ptp(pts[:, 1])
        times = page
        span = times["starts"][-1] + (len(one[-1]) - 1) / times["rate_hz"] - times["starts"][0]
        d1 = _first("1")
        demo = teacher_path(d1)
        demo_span = float(np.ptp(demo.t[demo.pen_down]))
        assert 1.7 < span / demo_span < 2.3, (span, demo_span)  # "slowly": half the speed
