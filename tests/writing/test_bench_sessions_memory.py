"""Reading with a large memory in the sessions engine (``run_sessions(memory_models=N)``, ``--memory-models N``,
issue 28) on the shipped fixture: 30 of the sessions' own models stored as one person's in a real SQLite LTM file,
10 more demonstrations labelled with them through the skill's memory hook. No timed assertions: the figure is
reported, finite, and the models were all in the file."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from isac_arch.memory.ltm import LtmStore

FIXTURE = Path(__file__).parents[1] / "data" / "unipen-digits-fixture.jsonl.gz"
N, READINGS = 30, 10


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from isac_handwriting.bench.sessions import run_sessions
    from isac_handwriting.strokes import load_characters

    from isac_skill_writing.skill import WritingSkill

    skill = WritingSkill({"use_tesseract": False})
    rec = skill.recogniser
    keep = tmp_path_factory.mktemp("ltm")
    return run_sessions(load_characters(FIXTURE), skill, fitted=rec.training_writers, threshold=rec.threshold_,
                        goals={}, data_name="fixture", teacher="digits", cache_dir=tmp_path_factory.mktemp("cache"),
                        keep=keep, memory_models=N, memory_readings=READINGS, progress=False)


def test_the_labelling_with_n_models_in_memory_is_reported_and_the_models_were_in_the_file(run):
    from isac_handwriting.bench.sessions import MEMORY_PERSON, rows

    m = run["memory"]
    assert run["memory_models"] == N and m["models"] == m["models_in_file"] == N and m["readings"] == READINGS
    for key in ("labelling_ms_p50_listed_before", "labelling_ms_p50_view_lists_itself", "first_reading_ms"):
        assert math.isfinite(m[key]) and m[key] > 0
    assert run["labelling_ms_p50_with_memory"] == m["labelling_ms_p50_listed_before"]
    assert all(len(v) == READINGS for v in m["labelling_ms"].values())
    # fewer than 1,000 models: the figure is reported, not judged
    assert "labelling_ms_p50_with_memory" not in run["judged"]
    assert any(r[0].startswith(f"labelling p50 with {N} models in memory") for r in rows(run))
    # the models in the file: the sessions' first N, one person's, labelled as the sessions left them
    ok = [r for r in run["rows"] if "error" not in r]
    with LtmStore(m["ltm_file"], readonly=True) as store:
        got = store.list(memory="procedural", kind="behaviour_model", person=MEMORY_PERSON, status="labelled")
        assert sorted(e.label for e in got) == sorted(r["label"] for r in ok[:N])
        assert store.count(memory="procedural") == N  # the readings' models are not stored: the memory stays at N


def test_too_few_demonstrations_for_the_memory_is_a_clear_error():
    from isac_handwriting.bench.sessions import run_sessions
    from isac_handwriting.strokes import load_characters

    with pytest.raises(ValueError, match="take more writers"):
        run_sessions(load_characters(FIXTURE), object(), fitted=set(), threshold=0.5, goals={}, data_name="fixture",
                     teacher="digits", memory_models=1000, progress=False)
