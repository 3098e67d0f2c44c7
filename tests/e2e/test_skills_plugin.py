"""Skills plug in through entry points only; the core stands without them."""

import json
import os
import queue
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
import pytest

from isac_arch.testing import patience, write_config

ROOT = Path(__file__).resolve().parents[2]
#: the skills, and the handwriting library the digits and letters skills build on (it registers the page observer)
SKILL_DISTRIBUTIONS = ("isac_skill_writing", "isac_skill_letters", "isac_handwriting", "isac_skill_pose",
                       "isac_skill_gesture")


def test_isac_skills_lists_writing_and_the_test_skill():
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "skills", "--json"], capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    skills = {s["name"]: s for s in json.loads(r.stdout)}
    assert {"writing", "pose"} <= set(skills)
    assert "six" in skills["writing"]["lexicon"]["object"]["6"]
    assert skills["pose"]["lexicon"]["action"]["reach"] == ["reach", "go"]


def _python_without(d: Path, left_out: tuple[str, ...]) -> Path:
    """A virtual environment with this one's packages but the distributions ``left_out``.

    Its site folder links every distribution of the test environment except those (their code, their
    metadata and entry points, their editable-install hooks), so ``importlib.metadata`` finds none of them
    and importing one fails, as on a machine where they were never installed.
    """
    site = d / "site"
    site.mkdir()
    for p in Path(sysconfig.get_paths()["purelib"]).iterdir():
        if not any(s in p.name.replace("-", "_").lower() for s in left_out):
            (site / p.name).symlink_to(p)
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(d / "venv")], check=True, timeout=120)
    py = d / "venv" / "bin" / "python"
    purelib = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    (Path(purelib) / "_core_only.pth").write_text(f"import site; site.addsitedir({str(site)!r})\n")
    return py


@pytest.fixture(scope="module")
def core_only_python(tmp_path_factory) -> Path:
    """The core alone: no skill installed."""
    return _python_without(tmp_path_factory.mktemp("core-only"), SKILL_DISTRIBUTIONS)


@pytest.fixture(scope="module")
def core_and_gesture_python(tmp_path_factory) -> Path:
    """The core and the gesture skill, without the writing skill (nor the letters, nor the library they share)."""
    return _python_without(tmp_path_factory.mktemp("core-gesture"), ("isac_skill_writing", "isac_skill_letters",
                                                                      "isac_handwriting", "isac_skill_pose"))


@pytest.fixture(scope="module")
def core_gesture_and_arm7_python(tmp_path_factory) -> Path:
    """The core, the gesture skill and the second body, arm7: no ISAC arm, no writing (nor the letters, nor the
    handwriting library they build on), no pose skill."""
    return _python_without(tmp_path_factory.mktemp("core-gesture-arm7"),
                           ("isac_sim", "isac_skill_writing", "isac_skill_letters", "isac_handwriting",
                            "isac_skill_pose"))


def _runner(py: Path, cwd: Path):
    env = {**{k: v for k, v in os.environ.items() if k != "PYTHONPATH"}, "COLUMNS": "1000"}  # rich: no wrapping

    def run(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
        return subprocess.run([str(py), *args], capture_output=True, text=True, timeout=timeout, cwd=cwd, env=env)

    return run


def test_the_core_imports_and_runs_with_no_skill_installed(core_only_python, tmp_path):
    run = _runner(core_only_python, tmp_path)

    # every module of the core and the ISAC arm's declaration import, and none of them pulls a skill in
    r = run("-c", "import importlib, json, pkgutil, sys, isac_arch, isac_sim\n"
                  "mods = ['isac_sim'] + [m.name for m in pkgutil.walk_packages(isac_arch.__path__, 'isac_arch.')]\n"
                  "for m in mods: importlib.import_module(m)\n"
                  "print(json.dumps({'modules': mods, 'loaded': sorted(sys.modules)}))")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert "isac_arch.agents.executive" in out["modules"] and "isac_arch.body.physics" in out["modules"]
    assert not [m for m in out["loaded"] if m.startswith(SKILL_DISTRIBUTIONS)]
    r = run("-c", "import isac_skill_writing")
    assert r.returncode == 1 and "ModuleNotFoundError" in r.stderr  # the environment really lacks it

    cli = ("-m", "isac_arch.cli.main")
    r = run(*cli, "skills", "--json")
    assert r.returncode == 0 and json.loads(r.stdout) == [], (r.stdout, r.stderr)
    cfg = str(write_config(tmp_path / "c.toml", data_dir=tmp_path / "data"))
    r = run(*cli, "up", "--detach", "--config", cfg)
    assert r.returncode == 0, r.stdout + r.stderr
    try:
        st = json.loads(run(*cli, "ps", "--json", "--config", cfg).stdout)
        names = {a["name"] for a in st["agents"] if a["alive"]}
        assert {"ltm", "stm", "wms", "actuator", "routine", "encoder", "goal", "executive", "rehearsal"} <= names
        assert json.loads(run(*cli, "memory", "ls", "--json", "--config", cfg).stdout)["entries"] == []
        r = run(*cli, "say", "write six", "--config", cfg, "--timeout", "60")
        assert r.returncode == 1 and "no skill is installed" in r.stdout, r.stdout + r.stderr
    finally:
        r = run(*cli, "down", "--config", cfg)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_gesture_skill_is_taught_and_executed_without_the_writing_skill(core_and_gesture_python, tmp_path):
    # the core and a second skill alone: taught through the arm, learned, stored, recalled, executed
    run = _runner(core_and_gesture_python, tmp_path)
    r = run("-c", "import isac_skill_writing")
    assert r.returncode == 1 and "ModuleNotFoundError" in r.stderr
    cli = ("-m", "isac_arch.cli.main")
    cfg = str(write_config(tmp_path / "c.toml", data_dir=tmp_path / "data",
                           overrides={"agents.actuator.params.pacing": "fast"}))
    r = run(*cli, "up", "--detach", "--config", cfg)
    assert r.returncode == 0, r.stdout + r.stderr
    try:
        r = run(*cli, "teach", "--list", "--json", "--config", cfg)
        assert [t["name"] for t in json.loads(r.stdout)] == ["gestures"], r.stdout
        r = run(*cli, "teach", "6", "--config", cfg)  # a digit: nobody here teaches it
        assert r.returncode == 1 and "no installed teacher teaches '6'" in r.stderr, r.stdout + r.stderr
        r = run(*cli, "teach", "wave", "--json", "--config", cfg, timeout=300)
        out = json.loads(r.stdout)
        assert r.returncode == 0 and out["label"] == "wave", r.stdout + r.stderr
        r = run(*cli, "say", "wave hello", "--config", cfg, "--timeout", "120", timeout=300)
        assert r.returncode == 0 and "done: wave hello" in r.stdout, r.stdout + r.stderr
        ls = json.loads(run(*cli, "memory", "ls", "--json", "--config", cfg).stdout)["entries"]
        kinds = sorted((e["kind"], e.get("status")) for e in ls)
        assert ("execution", "succeeded") in kinds and ("gesture_demonstration", "labelled") in kinds, kinds
    finally:
        r = run(*cli, "down", "--config", cfg)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_gesture_skill_drives_the_second_body_without_the_isac_arm(core_gesture_and_arm7_python, tmp_path):
    # the core, a skill and a body that are not the ISAC arm's: taught through arm7, recalled, executed
    from isac_arch.blackboard import Blackboard
    from isac_arch.config import load_config

    run = _runner(core_gesture_and_arm7_python, tmp_path)
    for module in ("isac_sim", "isac_skill_writing"):
        r = run("-c", f"import {module}")
        assert r.returncode == 1 and "ModuleNotFoundError" in r.stderr, module  # the environment really lacks it
    cli = ("-m", "isac_arch.cli.main")
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data",
                       overrides={"body": "arm7", "agents.actuator.params.pacing": "fast"})
    r = run(*cli, "up", "--detach", "--config", str(cfg))
    assert r.returncode == 0, r.stdout + r.stderr
    try:
        r = run(*cli, "teach", "wave", "--json", "--config", str(cfg), timeout=300)
        assert r.returncode == 0 and json.loads(r.stdout)["label"] == "wave", r.stdout + r.stderr
        # this process joins the group to watch the arm's joints (all seven: a frame of six would be refused)
        bb = Blackboard.connect(load_config(cfg), source="test", role="client")
        try:
            q0 = np.asarray(bb.request(bb.key("actuator.query"), "state", timeout=10 * patience()).data["q"])
            seen: "queue.Queue" = queue.Queue()
            bb.subscribe(bb.key("sensor.joint_state"), seen)
            r = run(*cli, "say", "wave hello", "--json", "--config", str(cfg), "--timeout", "120", timeout=300)
            assert r.returncode == 0, r.stdout + r.stderr
            data = json.loads(r.stdout)["payload"]["data"]
            qs = [np.asarray(seen.get_nowait().payload.q) for _ in range(seen.qsize())]
        finally:
            bb.close()
        assert q0.shape == (7,) and qs and max(np.abs(q - q0).max() for q in qs) > 0.05  # the arm moved
        # along the gesture: within the gesture skill's limit of its hand's path (max_tracking_mm)
        assert data["ok"] and data["results"][0]["tracking_rms_mm"] <= 5.0, data
    finally:
        r = run(*cli, "down", "--config", str(cfg))
    assert r.returncode == 0, r.stdout + r.stderr
