"""The letters skill (issue 17): its parts on real letters taught through the simulated arm, and one running group
that is taught, labels, writes a word, finds a letter's twin when the word needs it, refuses a word whose
letters it has not learned, and writes a number with the digits' skill, not as a word (issue 27)."""

from __future__ import annotations

import numpy as np
import pytest

from isac_arch.config import load_config
from isac_arch.language import parse_command
from isac_arch.skills import Episode, Goal, StoredModel, discover_skills, merged_lexicon
from isac_skill_letters.alphabet import ASCENDER, CAP_HEIGHT, DESCENDER, extent, in_case
from isac_skill_letters.reader import LetterReader
from isac_skill_letters.skill import LettersSkill
from isac_skill_letters.teacher import DEFAULT_LETTERS, LetterTeacher


def test_the_installed_lexicon_sends_words_to_letters_and_numbers_to_writing():
    lex = merged_lexicon(load_config(environ={}).lexicon, discover_skills())
    got = [(g.skill, g.object, g.modifiers) for g in parse_command("write six and cat, write the word ISAC 20 mm "
                                                                    "tall, write capital b", lex)]
    assert got == [("writing", "6", {}), ("letters", "cat", {}), ("letters", "ISAC", {"size_mm": 20.0}),
                   ("letters", "b", {"case": "upper"})]
    sk = LettersSkill()
    assert sk.expand(Goal("write", "b", {"case": "upper"})) == ["B"]
    assert sk.expand(Goal("write", "ISAC")) == list("ISAC")
    assert sk.stand_ins("c") == ["C"] and sk.stand_ins("I") == ["l"] and sk.stand_ins("a") == []


def test_letters_sit_on_the_line_as_a_person_writes_them():
    assert extent("x") == (0.0, 1.0) and extent("b") == (0.0, ASCENDER) and extent("g") == (-DESCENDER, 1.0)
    assert extent("A") == (0.0, CAP_HEIGHT) and extent("i")[1] > 1.0
    assert in_case("c", True) == "C" and in_case("l", True) == "I" and in_case("I", False) == "l"
    with pytest.raises(ValueError, match="one letter"):
        extent("4")


def test_the_shipped_reader_reads_the_shipped_letters_pen_paths():
    """Held-out writers' own pen paths (the reader saw none of these writers): read case-insensitively."""
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.reading import reader_features

    reader = LetterReader.load()
    letters = load_characters(DEFAULT_LETTERS)
    assert not ({d.writer for d in letters} & reader.training_writers)
    got = reader.predict(np.array([reader_features(d.strokes_mm()) for d in letters]))
    either = np.mean([g.lower() == d.label.lower() for g, d in zip(got, letters)])
    assert either >= 0.85, either
    assert reader.predict_proba(reader_features(letters[0].strokes_mm())[None]).sum() == pytest.approx(1.0)


def test_the_reader_s_svm_reads_as_scikit_learn_s_and_survives_its_file(tmp_path):
    """The numpy forward pass of the SVM member is scikit-learn's SVC (its one-against-one decisions, its
    votes), its pairs' probabilities are Platt's sigmoids fitted here, coupled as libsvm couples them."""
    from isac_skill_letters.reader import _platt
    from sklearn.decomposition import PCA
    from sklearn.svm import SVC

    rng = np.random.default_rng(0)
    X = np.concatenate([rng.normal(c, 1.0, (40, 6)) for c in range(4)])
    y = np.repeat(list("abcd"), 40)
    reader = LetterReader(hidden=8, n_members=1, max_iter=5, svm_dims=4, svm_weight=1.0).fit(X, y)
    Z = PCA(4, random_state=0).fit_transform((X - X.mean(0)) / (X.std(0) + 1e-6))
    svc = SVC(C=10.0, gamma=1.0 / Z.var(0).sum(), decision_function_shape="ovo").fit(Z, y)
    m = reader.svms_[0]
    assert np.abs(m["sv"] - svc.support_vectors_).max() < 1e-9
    P = reader.member_proba(X)[1]
    assert P.sum(1) == pytest.approx(np.ones(len(X)))
    assert (reader.classes_[P.argmax(1)] == svc.predict(Z)).mean() > 0.95
    # every pair's sigmoid falls with its decision (a surer decision for the pair's first class, a likelier class)
    assert (m["probA"] < 0).all()
    # Platt's fit finds the sigmoid that made the targets
    d = rng.normal(0, 2, 4000)
    A, B = _platt(d, rng.random(4000) < 1 / (1 + np.exp(-1.5 * d + 0.4)))
    assert A == pytest.approx(-1.5, abs=0.15) and B == pytest.approx(0.4, abs=0.15)
    back = LetterReader.load(reader.save(tmp_path / "r.npz"))
    assert np.abs(back.predict_proba(X) - reader.predict_proba(X)).max() < 0.01
    assert (back.predict(X) == reader.predict(X)).mean() > 0.99


@pytest.fixture(scope="module")
def taught():
    """'t' and 'o' taught through the arm (the teacher's typical examples), learned by the skill."""
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.body.teaching import teach

    ph = BodyPhysics.of()
    skill = LettersSkill()
    out = {}
    for ch in "to":
        ph.reset()
        ep = teach(ph, LetterTeacher().path(ph, ch, {}))
        L = skill.learn(Episode(ch, "letter_demonstration", {}, {"theta": ep.theta(), "contact": ep.contact,
                                                                 "force": ep.force}))
        out[ch] = L
    return ph, skill, out


@pytest.mark.slow
def test_a_taught_letter_is_labelled_by_the_robot_and_a_word_is_laid_out_on_the_baseline(taught):
    from isac_handwriting.page import PageObserver

    ph, skill, learned = taught
    assert learned["t"].label == "t" and learned["t"].meta["case_settled"]
    # the o's case is no shape's: the t just taught (small, certain) settles it
    assert learned["o"].label == "o" and learned["o"].meta["case_from"] == "context"
    ph.reset()
    context = {"q": ph.qpos.tolist(), "tip": ph.tool_position().tolist(), "observers": {"page": PageObserver().status(ph)},
               "command": {"index": 0, "goals": 1, "text": "write toot"}}
    models = [StoredModel(ch, learned[ch].label, learned[ch].meta, learned[ch].arrays) for ch in "toot"]
    plan = skill.plan(Goal("write", "toot", {"size_mm": 18.0}, "write toot"), models, context)
    xh, base = plan.meta["x_height_mm"], plan.meta["baseline_mm"]
    assert xh == pytest.approx(18.0 / CAP_HEIGHT)
    boxes = [d["box_mm"] for d in plan.meta["letters"]]
    assert [b[1] for b in boxes] == pytest.approx([base] * 4)  # every letter on the baseline
    assert boxes[1][3] - base == pytest.approx(xh) and boxes[0][3] - base > xh  # o at the x-height, t above it
    lefts, rights = [b[0] for b in boxes], [b[2] for b in boxes]
    assert all(r < l_next for r, l_next in zip(rights, lefts[1:]))  # left to right, apart
    assert np.all(np.diff(plan.t) > 0) and len(plan.q) == len(plan.t) == len(plan.tip)
    # the ink the plan puts down, read back by the skill, is the word
    ink = [plan.tip[a:b] for a, b in _runs(plan.tool_contact)]
    o, R = np.asarray(context["observers"]["page"]["origin"]), np.asarray(context["observers"]["page"]["rotation"])
    strokes = [((s - o) @ R * 1000.0)[:, :2] for s in ink]
    read = skill.read_back(plan, strokes)
    assert [r["letter"] for r in read] == list("toot") and all(r["ok"] for r in read), read


def _runs(mask):
    e = np.diff(np.r_[0, np.asarray(mask, np.int8), 0])
    return list(zip(np.flatnonzero(e == 1), np.flatnonzero(e == -1)))


@pytest.mark.slow
def test_through_a_group_taught_written_a_twin_stands_in_and_a_missing_letter_is_named(tmp_path):
    from isac_arch.cli.arm import teach
    from isac_arch.messages import TextCommand
    from isac_arch.testing import running_group

    agents = ["ltm", "stm", "wms", "actuator", "routine", "encoder", "goal", "executive", "rehearsal"]
    with running_group(tmp_path, agents=agents, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        out = {ch: teach(g.bb, ch, {}, teacher="letters") for ch in "to"}
        assert out["t"]["label"] == "t" and out["o"]["label"] in ("o", "O")
        if out["o"]["label"] == "o":  # a person says it is a capital: the word "to" must still be written
            g.cli("memory", "relabel", out["o"]["model"], "O")
        g.listen("event/response")
        g.inject("percept/text", TextCommand(text="write to", request_id="w1"))
        resp = g.wait_event("response", timeout=240, predicate=lambda m: m.payload.request_id == "w1")
        assert resp.payload.data["ok"], resp.payload.data["text"]
        res = resp.payload.data["results"][0]
        assert res["models"] == [out["t"]["model"], out["o"]["model"]]  # the O stood in for the o
        assert [r["letter"] for r in res["outcome"]["read_back"]] == ["t", "o"]
        g.inject("percept/text", TextCommand(text="write cat", request_id="w2"))
        resp = g.wait_event("response", timeout=60, predicate=lambda m: m.payload.request_id == "w2")
        text = resp.payload.data["text"]
        assert not resp.payload.data["ok"] and "(label c)" in text and "(label a)" in text and "label t" not in text
        # a number is the digits' (issue 27): "write 12" is one goal of the writing skill, a 1 and a 2 side by side,
        # not a word the letters skill spells ("I don't know the word '12'" before)
        digits = {lab: teach(g.bb, lab, {}, teacher="digits") for lab in "12"}
        for lab, d in digits.items():
            if d.get("label") != lab:  # the recogniser is measured elsewhere: here a person corrects it
                g.cli("memory", "relabel", d["model"], lab)
        g.inject("percept/text", TextCommand(text="write 12", request_id="w3"))
        resp = g.wait_event("response", timeout=240, predicate=lambda m: m.payload.request_id == "w3")
        assert resp.payload.data["ok"], resp.payload.data["text"]
        (res,) = resp.payload.data["results"]
        assert res["words"] == "write 12", res  # one goal: the number, not the words of a word
        assert res["models"] == [digits["1"]["model"], digits["2"]["model"]]
        assert [r["commanded"] for r in res["rehearsal"]["read"]] == ["1", "2"]
