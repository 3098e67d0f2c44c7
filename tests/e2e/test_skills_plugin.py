"""Skills plug in through entry points only; the core knows nothing of writing."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_isac_skills_lists_writing_and_the_test_skill():
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "skills", "--json"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    skills = {s["name"]: s for s in json.loads(r.stdout)["skills"]} if r.stdout.strip().startswith("{") \
        else {s["name"]: s for s in json.loads(r.stdout)}
    assert {"writing", "pose"} <= set(skills)
    assert "six" in skills["writing"]["lexicon"]["object"]["6"]
    assert skills["pose"]["lexicon"]["action"]["reach"] == ["reach", "go"]


def test_core_never_imports_a_skill():
    r = subprocess.run(["grep", "-rE", r"skills\.writing|isac_skill_writing|isac_skill_pose", "isac_arch/"],
                       cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 1 and r.stdout == "", r.stdout
