"""`isac demo`, as `make demo` runs it: the whole experiment in a subprocess, its exit status and what it leaves."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from isac_arch.bench.blackboard import free_port

pytestmark = pytest.mark.slow

FIGURES = ("fig13_knowledge_models", "fig14_motion_models", "fig15_behaviour_models", "fig17_page", "arm_at_paper",
           "demo_vs_written_6", "demo_vs_written_4", "demo_vs_written_2")


def test_demo_labels_all_ten_writes_the_commands_and_leaves_figures(tmp_path):
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa"), "OPENBLAS_NUM_THREADS": "1"}
    isac = Path(sys.executable).with_name("isac")
    r = subprocess.run([str(isac), "demo", "--strict", "--data-dir", str(tmp_path / "isac-data"),
                        "--port", str(free_port())], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, (r.stdout[-3000:], r.stderr[-3000:])
    out = json.loads((tmp_path / "isac-data" / "demo.json").read_text())
    # every digit taught without its label, and found
    assert [t["taught"] for t in out["taught"]] == list("0123456789")
    assert [t["found"] for t in out["taught"]] == list("0123456789"), out["taught"]
    assert all(t["learning_ms"] > 0 and t["n_samples"] > 50 for t in out["taught"])
    # Tesseract alone was read on every model (a digit or None for no reading, never left out)
    assert all("tesseract" in t for t in out["taught"])
    assert [c["command"] for c in out["commands"]] == ["Write six", "Write ten", "Write four and two"]
    assert all(c["ok"] for c in out["commands"]), out["commands"]
    for name in FIGURES:
        p = Path(out["figures"][name])
        assert p.parent == tmp_path / "isac-data" / "figures" and p.stat().st_size > 10_000, name
    assert "10/10 digits labelled correctly, 3/3 commands written" in r.stdout
    # the page holds what the arm wrote, exported as a digit record (6, 1, 0, 4, 2: at least 5 strokes)
    page = [json.loads(line) for line in (tmp_path / "isac-data" / "page.jsonl").read_text().splitlines()]
    assert len(page) == 1 and len(page[0]["strokes"]) >= 5
