"""``--body NAME``, a global option as ``--robot`` is: on every verb, anywhere on the line, and it beats the
environment (``ISAC__BODY``), which beats the file. The real CLI is run for what it says; the parsing that fills
``OPTIONS`` and the config it then loads are checked in this process. None of these needs a running group."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import typer

from isac_arch.cli import common
from isac_arch.cli.main import app, take_global_options
from isac_arch.testing import write_config

BODY_HELP = ("The body (arm) the group drives, an isac_arch.bodies entry point, for every verb (beats ISAC__BODY "
             "and the config file)")


def isac(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    """The real ``isac ARGS``, in its own interpreter, with a wide terminal (help lines are not wrapped)."""
    env = {**os.environ, "COLUMNS": "250", **(env or {})}
    return subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *args], env=env, capture_output=True,
                          text=True, timeout=120)


@pytest.fixture
def cfg_path(tmp_path: Path) -> Path:
    """A config whose file names a body of its own (valid as a name; nothing is started)."""
    return write_config(tmp_path / "isac.toml", data_dir=tmp_path / "data", overrides={"body": "filebody"})


@pytest.fixture
def options():
    """:data:`common.OPTIONS` empty before and after: the parsing fills the one object main and common share."""
    def clear() -> None:
        common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None

    clear()
    yield common.OPTIONS
    clear()


def test_body_is_a_global_option_in_the_help():
    r = isac("--help")
    assert r.returncode == 0 and "--body" in r.stdout, r.stdout
    assert " ".join(BODY_HELP.split()) in " ".join(r.stdout.replace("│", " ").split()), r.stdout


@pytest.mark.parametrize("where", ["before", "after"])
def test_the_flag_reaches_the_config_and_beats_the_environment(cfg_path, where):
    # a name the config refuses is blamed on where it came from: the flag, though ISAC__BODY says another
    flag = ["--body", "a b"]
    args = [*flag, "ps", "--config", str(cfg_path)] if where == "before" else ["ps", "--config", str(cfg_path), *flag]
    r = isac(*args, env={"ISAC__BODY": "envbody"})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stdout, r.stderr)
    assert lines[0].startswith("error: --body a b: invalid configuration: body:"), lines[0]
    assert "Traceback" not in r.stderr


def test_the_environment_is_blamed_when_no_flag_is_given(cfg_path):
    r = isac("ps", "--config", str(cfg_path), env={"ISAC__BODY": "a b"})
    assert r.returncode == 2 and r.stderr.startswith("error: environment ISAC__BODY: invalid"), r.stderr


def test_body_without_a_value_is_one_line_and_exit_2(cfg_path):
    r = isac("ps", "--config", str(cfg_path), "--body")
    assert r.returncode == 2 and r.stderr.strip() == "error: --body wants a value", r.stderr


def test_flag_beats_environment_beats_file(cfg_path, options, monkeypatch):
    root = typer.main.get_command(app)
    monkeypatch.delenv("ISAC__BODY", raising=False)
    assert common.get_config(cfg_path, locate=False).body == "filebody"

    monkeypatch.setenv("ISAC__BODY", "envbody")
    assert common.get_config(cfg_path, locate=False).body == "envbody"

    for argv in (["--body", "isac", "ps"], ["ps", "--body", "isac"], ["ps", "--body=isac", "--json"]):
        options.body = None
        rest = take_global_options(argv, root)
        assert options.body == "isac" and "--body" not in " ".join(rest), (argv, rest)
        assert common.get_config(cfg_path, locate=False).body == "isac", argv


def test_isac_bodies_lists_the_installed_bodies_and_marks_the_chosen_one():
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "--body", "arm7", "bodies", "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    bodies = {b["name"]: b for b in json.loads(r.stdout)}
    assert {"isac", "arm7"} <= set(bodies)
    assert bodies["arm7"]["selected"] and not bodies["isac"]["selected"]
    assert bodies["isac"]["n_joints"] == 6 and bodies["arm7"]["n_joints"] == 7
    assert len(bodies["arm7"]["joints"]) == 7 and bodies["arm7"]["surfaces"][0]["size_mm"] == [210.0, 297.0]
