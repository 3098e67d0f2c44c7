"""``isac bench sessions --data FILE`` on a file of letters (issue 28): the letters skill's sessions, run by the
library's engine, with the letters' per-case figures and goals; reached from the digits' command by the file's
labels. One writer of the shipped held-out letters, seven of them and one the person labels otherwise than it
is (a correction is certain). No timed assertions."""

from __future__ import annotations

import gzip
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from isac_arch.memory.ltm import LtmStore

WRITER = "uqb/py_3828"
#: the writer's B taught again with the label R: the robot reads B (or asks), the person says R
MISLABELLED = "session-test-B-said-R"


@pytest.fixture(scope="module")
def session_file(tmp_path_factory) -> Path:
    from isac_skill_letters.teacher import DEFAULT_LETTERS

    recs = [json.loads(x) for x in gzip.open(DEFAULT_LETTERS, "rt")]
    own = sorted((r for r in recs if r["writer"] == WRITER), key=lambda r: r["label"])[:7]
    b = next(r for r in own if r["label"] == "B")
    path = tmp_path_factory.mktemp("sessions") / "capitals.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in [*own, {**b, "id": MISLABELLED, "label": "R"}]))
    return path


@pytest.fixture(scope="module")
def run(session_file, tmp_path_factory):
    from isac_skill_letters.bench.sessions import bench_sessions

    return bench_sessions(session_file, cache_dir=tmp_path_factory.mktemp("cache"),
                          keep=tmp_path_factory.mktemp("ltm"), progress=False)


def test_a_letters_session_reads_memory_and_its_corrections_are_in_ltm(run):
    r = run
    rows = r["rows"]
    assert not r["errors"] and r["writers"] == 1 and r["n"] == len(rows) == 8
    assert r["recogniser"]["reads_memory"] is True and r["recogniser"]["skill"].startswith("letters ")
    assert r["right"] + r["wrong"] + r["questions"] == r["n"]
    row = next(x for x in rows if x["id"] == MISLABELLED)
    assert row["correction"] and row["read"] != "R"
    with LtmStore(r["ltm_files"][WRITER], readonly=True) as store:
        model = store.get(row["model"], arrays=False)
        assert model.label == "R" and model.meta["person"] == WRITER and model.kind == "behaviour_model"
        episode = store.get(row["episode"], arrays=False)
        assert episode.kind == "letter_demonstration" and episode.label == "R"
        assert episode.meta["teacher"] == "letters"
    ltm = r["per_writer"][WRITER]["ltm"]
    assert ltm["models"] == 8 and ltm["relabelled_by_person"] == ltm["person_labels"] == r["corrections"]
    # the first demonstration of the session is read as the letter reader alone reads it (nothing in memory yet)
    assert rows[0]["writer_independent"] == rows[0]["read"]


def test_a_file_of_capitals_is_judged_by_the_capitals_goals(run):
    r = run
    given = [x for x in r["rows"] if not x["question"]]
    assert r["upper_n"] == 8 and "lower_n" not in r
    assert r["upper_accuracy"] == pytest.approx(sum(x["right"] for x in given) / len(given))
    assert r["upper_accuracy_either_case"] >= r["upper_accuracy"]
    assert set(r["judged"]) == {"upper_accuracy", "labelling_ms_p50"}
    assert r["judged"]["upper_accuracy"]["goal"] == ">= 0.97"
    assert r["judged"]["upper_accuracy"]["met"] == (r["upper_accuracy"] >= 0.97)


def test_isac_bench_sessions_on_a_file_of_letters_runs_the_letters_sessions(session_file, run, tmp_path):
    """The digits' verb hands a file of letters to the letters skill's bench (the cache of the run above: nothing
    is taught again), and its JSON is the same sessions'."""
    env = {**os.environ, "MUJOCO_GL": "osmesa", "OPENBLAS_NUM_THREADS": "1"}
    isac = Path(sys.executable).with_name("isac")
    p = subprocess.run([str(isac), "bench", "sessions", "--data", str(session_file), "--cache",
                        str(Path(run["cache_dir"])), "--json"], capture_output=True, text=True, env=env, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "running `isac bench letters-sessions`" in p.stderr
    got = json.loads(p.stdout)
    assert [(x["id"], x["read"]) for x in got["rows"]] == [(x["id"], x["read"]) for x in run["rows"]]
    assert {g["figure"].strip() for g in got["goals"]} >= {"capitals: right among the labels given", "labelling p50"}


def test_a_writer_of_both_cases_teaches_the_capitals_then_the_small_letters():
    """As a teacher teaches them (the skill's case context is the letters just taught); each case keeps the
    session's random order."""
    from types import SimpleNamespace

    from isac_skill_letters.bench.sessions import one_case_after_the_other

    shuffled = [SimpleNamespace(label=c) for c in "bAcBaC"]
    assert "".join(d.label for d in one_case_after_the_other(shuffled)) == "ABCbca"
