"""Every bad input of issue 15 is answered with one line, exit status 2 and no traceback, before anything
reaches a group; no group, or a port already taken, is said at once with what to do (and nothing is left
running). The verbs run in this process (a command line is a list of words): no interpreter start per case,
and none of these cases needs a running group. The same refusals against a running group, and the label
check on a model the arm learned, are in tests/e2e/test_operating.py."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from isac_arch import credential
from isac_arch.cli import common
from isac_arch.cli.main import app
from isac_arch.config import load_config
from isac_arch.memory.ltm import LtmStore
from isac_arch.testing import write_config


def isac(capsys, *args: str) -> tuple[int, str, str]:
    """Run ``isac ARGS`` here: its exit status, stdout and stderr."""
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    with pytest.raises(SystemExit) as ei:
        app(args=list(args))
    out, err = capsys.readouterr()
    code = ei.value.code
    return (0 if code is None else code), out, err


def one_line(capsys, *args: str, code: int = 2) -> str:
    status, out, err = isac(capsys, *args)
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("via ")]  # memory's note of its way in
    assert status == code and len(lines) == 1 and lines[0].startswith("error: "), (args, status, out, err)
    assert "Traceback" not in out + err and ".rs:" not in err, err
    return lines[0]


@pytest.fixture
def cfg_path(tmp_path: Path) -> Path:
    """A group's config, its credential written, nothing listening on its port."""
    p = write_config(tmp_path / "isac.toml", data_dir=tmp_path / "data")
    credential.prepare(load_config(p), router=True)
    return p


def test_bad_arguments_are_one_line_and_exit_2(capsys, cfg_path, tmp_path, monkeypatch):
    c = ["--config", str(cfg_path)]
    cases = {
        ("teach", "6", "--at", "abc"): "--at wants X,Y in mm",
        ("teach", "6", "--at", "1,inf"): "--at wants X,Y in mm",
        ("say", ""): "say what?",
        ("say", "   "): "say what?",
        ("watch", "bad key//"): "'bad key//' is not a key expression",
        ("topics", "a*b"): "'a*b' is not a key expression",
        # issue 27: a key that names none is said with the close ones, never a watch that shows nothing
        ("watch", "sensor/forse"): "no key of the blackboard is 'sensor/forse': did you mean sensor/force",
        ("topics", "sensor.forse"): "no key of the blackboard is 'sensor.forse': did you mean sensor/force",
        ("record", str(tmp_path / "x.mcap"), "percept/txt"): "did you mean percept/text",
        ("inject", "sensor.forcee", '{"kind": "force", "force": [0, 0, 0], "torque": [0, 0, 0], "contact": false, '
         '"contact_force": 0, "t_sim": 0}'): "no key of the blackboard is 'sensor.forcee'",
        ("page", "save", "/nonexistent/dir/p.png"): "the folder /nonexistent/dir does not exist",
        ("render", "/nonexistent/dir/a.png"): "the folder /nonexistent/dir does not exist",
        ("graph", "--out", "/nonexistent/dir/g.png"): "the folder /nonexistent/dir does not exist",
        ("record", str(tmp_path / "x.bag")): "give it the .mcap suffix",
        ("replay", str(tmp_path / "none.mcap")): "no recording at",
        ("memory", "rm", "ep-000001"): "with no terminal to ask on, say --yes",
        ("call", "ltm", "nope"): "ltm has no operation 'nope'",
        ("call", "wms", "put", "{"): "ARGS-JSON is not JSON",
        ("call", "actuator", "teach", '{"item": 6}'): "actuator.teach: bad arguments: item",
        ("call", "nobody", "ping"): "no agent 'nobody'",
        ("logs", "nobody"): "no agent 'nobody'",
        ("--port", "abc", "ps"): "--port wants the group's TCP port",
        ("ps", "--robot", "a b"): "--robot a b: invalid configuration",
    }
    for args, what in cases.items():
        assert what in one_line(capsys, *args, *c), args
    # a bad value is blamed on where it came from: the environment here, not the file
    monkeypatch.setenv("ISAC__SUPERVISOR__BACKOFF_MAX_S", "-1")
    status, _, err = isac(capsys, "ps", *c)
    assert status == 2 and err.startswith("error: environment ISAC__SUPERVISOR__BACKOFF_MAX_S: invalid"), err


def test_a_label_outside_the_skills_lexicon_is_refused(capsys, cfg_path):
    cfg = load_config(cfg_path)
    Path(cfg.paths.data_dir).mkdir(parents=True, exist_ok=True)
    with LtmStore(cfg.paths.ltm) as store:  # no group runs: the CLI corrects the file itself
        model = store.put("procedural", "behaviour_model", skill="writing", label="5", status="labelled")
    line = one_line(capsys, "memory", "relabel", model, "banana", "--config", str(cfg_path))
    assert "'banana' is not something skill 'writing' knows: its labels are 0, 1, 2" in line, line
    # a word of the lexicon is taken for its entry
    status, out, _ = isac(capsys, "memory", "relabel", model, "six", "--config", str(cfg_path))
    assert status == 0 and "'5' -> '6'" in out, out


def test_no_group_is_said_at_once_with_what_to_do(capsys, cfg_path):
    line = one_line(capsys, "ps", "--config", str(cfg_path), code=1)
    assert "nothing listens there; start one with `isac up --detach`" in line, line


def test_a_taken_port_is_said_with_its_holder_and_nothing_starts(capsys, cfg_path, tmp_path):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        line = one_line(capsys, "up", "--detach", "--config", str(cfg_path), "--port", str(port))
    assert f"cannot listen on tcp/127.0.0.1:{port} (zenoh.listen, from --port {port})" in line, line
    assert f"pid {os.getpid()}" in line, line
    assert not (tmp_path / "data" / "group-isac.json").exists() and not (tmp_path / "data" / "logs").exists()


def test_shell_completion_and_version():
    env = {**os.environ, "_ISAC_COMPLETE": "complete_bash", "COMP_WORDS": "isac lo", "COMP_CWORD": "1"}
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main"], env=env, capture_output=True, text=True,
                       timeout=120)
    assert "logs" in r.stdout.split(), (r.stdout, r.stderr)


def test_version(capsys):
    status, out, _ = isac(capsys, "--version")
    assert status == 0 and out.startswith("isac-arch ")
