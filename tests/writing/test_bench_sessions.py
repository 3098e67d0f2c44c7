"""``isac bench sessions`` (issue 28) on the shipped fixture: a session where the robot is wrong once (a record
the person labels otherwise than it reads), the correction is in the session's LTM file, and the figures are
what they claim (the counts add up). No timed assertions."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import pytest

from isac_arch.memory.ltm import LtmStore

FIXTURE = Path(__file__).parents[1] / "data" / "unipen-digits-fixture.jsonl.gz"
WRITER = "ibm/r04-04"
#: the writer's 3, taught again with the label 8: the robot reads a 3 (or asks), the person says 8
MISLABELLED = "session-test-3-said-8"


@pytest.fixture(scope="module")
def session_file(tmp_path_factory) -> Path:
    recs = [json.loads(x) for x in gzip.open(FIXTURE, "rt")]
    own = [r for r in recs if r["writer"] == WRITER]
    assert len(own) == 10
    three = next(r for r in own if r["label"] == "3")
    path = tmp_path_factory.mktemp("sessions") / "one-writer.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in [*own, {**three, "id": MISLABELLED, "label": "8"}]))
    return path


@pytest.fixture(scope="module")
def run(session_file, tmp_path_factory):
    from isac_skill_writing.bench.sessions import bench_sessions

    keep = tmp_path_factory.mktemp("ltm")
    cache = tmp_path_factory.mktemp("cache")
    return bench_sessions(session_file, cache_dir=cache, keep=keep, progress=False), cache


def test_a_wrong_label_is_corrected_in_the_sessions_ltm_as_memory_relabel_does(run):
    r, _ = run
    row = next(x for x in r["rows"] if x["id"] == MISLABELLED)
    assert row["correction"] and not row["right"] and row["read"] != "8"
    assert row["wrong"] == (row["read"] is not None) and row["question"] == (row["read"] is None)
    with LtmStore(r["ltm_files"][WRITER], readonly=True) as store:
        model = store.get(row["model"], arrays=False)
        assert model.label == "8" and model.status == "labelled" and model.meta["person"] == WRITER
        assert [h["label"] for h in model.meta["label_history"]] == [row["read"]]
        assert store.get(row["episode"], arrays=False).label == "8"  # the episode follows, as the executive does
        said = [e for e in store.list(memory="semantic", parent=row["model"]) if e.meta.get("source") == "person"]
        assert [e.label for e in said] == ["8"]
        # every demonstration of the session is this person's: an episode, a model each
        assert store.count(memory="episodic", person=WRITER) == store.count(memory="procedural", person=WRITER) == 11


def test_the_counts_add_up(run):
    r, _ = run
    rows = r["rows"]
    assert not r["errors"] and r["n"] == len(rows) == 11 and r["writers"] == 1
    assert r["right"] + r["wrong"] + r["questions"] == r["n"]
    assert r["corrections"] == r["wrong"] + r["questions"] == sum(x["correction"] for x in rows) >= 1
    assert r["accuracy"] == pytest.approx(r["right"] / (r["right"] + r["wrong"]))
    assert r["right_of_all"] == pytest.approx(r["right"] / r["n"])
    # LTM holds exactly the corrections the figures count
    ltm = r["per_writer"][WRITER]["ltm"]
    assert ltm["models"] == 11 and ltm["relabelled_by_person"] == ltm["person_labels"] == r["corrections"]
    # ten classes, each first once; the extra 8 is not a first demonstration
    assert r["n_first"] == 10 and sum(x["first_of_class"] for x in rows) == 10
    firsts = [x for x in rows if x["first_of_class"]]
    assert r["accuracy_first"] == pytest.approx(sum(x["right"] for x in firsts) /
                                                sum(not x["question"] for x in firsts))
    # after the first correction: the rows after it in the session, in order
    first_corr = min(x["index"] for x in rows if x["correction"])
    assert r["n_after_first_correction"] == sum(x["index"] > first_corr for x in rows)
    # 11 demonstrations: one after the first ten, its corrections counted per 50
    assert r["n_after_ten"] == 1
    assert r["corrections_per_50_after_ten"] == pytest.approx(50 * rows[10]["correction"])
    # the writing skill reads with memory (issue 28): learned again without it for the writer-independent
    # reading, which the session's first demonstration (nothing in memory yet) is read as
    assert r["recogniser"]["reads_memory"] is True
    assert rows[0]["writer_independent"] == rows[0]["read"]
    # the writer's 3 comes after the same shape the person said is 8 (the seeded order): the readers read 3,
    # the person's own model of that shape says 8, and the robot asks rather than guesses
    said, real = next(x for x in rows if x["id"] == MISLABELLED), next(x for x in rows if x["label"] == "3")
    assert said["index"] < real["index"] and real["writer_independent"] == "3"
    assert real["question"] and real["correction"]


def test_the_demonstrations_are_cached_and_taught_alike(run, session_file, tmp_path):
    from isac_skill_writing.bench.sessions import bench_sessions

    r, cache = run
    assert len(list(cache.glob("*.npz"))) == 11
    again = bench_sessions(session_file, cache_dir=cache, progress=False)
    assert [(x["id"], x["read"], x["correction"]) for x in again["rows"]] == \
        [(x["id"], x["read"], x["correction"]) for x in r["rows"]]
    assert len(list(cache.glob("*.npz"))) == 11  # nothing taught again


def test_a_skill_with_the_memory_hook_is_given_the_sessions_memory_then_none(session_file, tmp_path):
    from isac_skill_writing.bench.sessions import SessionMemory, bench_sessions
    from isac_skill_writing.skill import WritingSkill

    class Remembering(WritingSkill):
        def __init__(self) -> None:
            super().__init__({"use_tesseract": False})
            self.given: list[tuple[str | None, int]] = []

        def use_memory(self, memory: SessionMemory | None) -> None:
            # what the memory holds when it is given: the person's episodes so far (this one is stored first)
            self.given.append((None, 0) if memory is None else
                              (memory.person, memory.store.count(memory="episodic", person=memory.person)))

    skill = Remembering()
    r = bench_sessions(session_file, cache_dir=tmp_path, skill=skill, progress=False)
    assert r["recogniser"]["reads_memory"] is True and r["recogniser"]["use_tesseract"] is False
    # each demonstration: learned with the session's memory (1, 2, ... episodes), then without any
    assert skill.given == [x for i in range(1, 12) for x in ((WRITER, i), (None, 0))]


def test_the_plot_shows_corrections_by_position_with_labelled_axes(run):
    from isac_skill_writing.bench.sessions import by_position, plots

    r, _ = run
    p = by_position(r)
    assert p["n"][:2] == [10, 1] and sum(p["n"]) == r["n"]
    assert p["corrections_per_50"][1] == pytest.approx(50 * r["rows"][10]["correction"])
    ax = plots(r)["sessions_by_position"].axes[0]
    assert ax.get_xlabel() and ax.get_ylabel() and ax.get_legend() is not None
    assert [t.get_text() for t in ax.get_xticklabels()] == ["1-10", "11-20"]


def test_the_demo_s_session_so_far_counts_a_question_as_a_correction_not_an_error():
    """``isac demo --seed N`` prints the session's accuracy after each digit (``session_so_far``)."""
    from isac_skill_writing.demo import session_so_far

    rows = [{"taught": "0", "found": "0"}, {"taught": "1", "found": "7"}, {"taught": "2", "found": None},
            {"taught": "3", "found": "3"}]
    f = session_so_far(rows)
    assert (f["n"], f["right"], f["wrong"], f["asked"], f["corrections"]) == (4, 2, 1, 1, 2)
    assert f["accuracy"] == pytest.approx(2 / 3)
    assert session_so_far([{"taught": "5", "found": None}])["accuracy"] is None
