"""Faults and hostile input (issue 18): commands with signs or no size, inject on wildcards or with the wrong
kind, stale pidfiles, restarts over a window, `isac restart`. Real groups, real processes; nothing is timed:
every wait is for a condition, with a generous guard."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from isac_arch.supervisor import _proc_start_time
from isac_arch.testing import patience, write_config


def _isac(*args: str, cfg: Path, env: dict | None = None, timeout: float = 180.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *args, "--config", str(cfg)],
                          capture_output=True, text=True, timeout=timeout * patience(),
                          env={**os.environ, "COLUMNS": "400", **(env or {})})


@pytest.mark.parametrize("key, message, fragment", [
    ("percept/**", '{"kind": "text_command", "text": "hi"}', "is a key expression with wildcards"),
    ("percept/*", '{"kind": "text_command", "text": "hi"}', "is a key expression with wildcards"),
    ("event/$*", '{"kind": "event", "name": "x"}', "is a key expression with wildcards"),
    ("**", '{"kind": "event", "name": "x"}', "is a key expression with wildcards"),
    ("percept/force", '{"kind": "text_command", "text": "hi"}',
     "a message of kind 'text_command' does not belong on isac/isac/percept/force (percept.force): it carries force"),
    ("cmd/actuator", '{"kind": "control", "command": "stop"}', "it carries setpoint"),
    ("percept/nothing", '{"kind": "text_command", "text": "hi"}',
     "no key of the blackboard is 'percept/nothing': did you mean percept/text"),
    ("percept/joint_state", '{"kind": "joint_state", "q": [true, 0, 0, 0, 0, 0], "t_sim": 0}',
     "q.0: Input should be a valid number (got True)"),
])
def test_inject_refuses_wildcards_and_kinds_that_do_not_belong(tmp_path, key, message, fragment):
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path, agents=["ltm"])
    r = _isac("inject", key, message, cfg=cfg)  # refused before any connection: no group is needed
    assert r.returncode == 2, (r.stdout, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: refused: ") and fragment in lines[0], lines


def test_the_goal_agent_refuses_signed_numbers_and_sizes_of_zero(group_factory):
    with group_factory(agents=["goal"]) as g:
        for text, fragment in (("write -1", "signed number -1"),
                               ("write one 0 mm tall", "a size must be a plain number above 0, not 0 mm")):
            r = g.request("goal.query", "parse", {"text": text})
            assert r.ok and r.data["ok"] is False and r.data["code"] == "bad_number" and fragment in r.data["error"], r
        r = g.cli("say", "write -1", "--timeout", "60", check=False)
        assert r.returncode == 1 and "signed number -1" in r.stdout, (r.stdout, r.stderr)
        assert g.request("goal.query", "parse", {"text": "write one 30 mm tall"}).data["ok"] is not False


# -- the pidfile -------------------------------------------------------------------------------------------------
@pytest.fixture
def stranger():
    """A live process that is not a supervisor: what a stale pidfile's pid may have become."""
    p = subprocess.Popen(["sleep", "600"], env={**os.environ, "ISAC_GROUP_TOKEN": "someone-else"})
    yield p
    p.kill()
    p.wait()


@pytest.mark.parametrize("pidfile, why", [
    (lambda p: {"pid": p.pid, "start_time": _proc_start_time(p.pid) + 1, "token": "t"}, "is now another process"),
    (lambda p: {"pid": p.pid, "start_time": _proc_start_time(p.pid), "token": "mine"}, "belongs to another group"),
    (lambda p: {"pid": p.pid}, "written without a start time"),
    (lambda p: "{not json", "unreadable"),
])
def test_isac_down_never_signals_the_process_of_a_stale_pidfile(tmp_path, stranger, pidfile, why):
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path, agents=["ltm"])
    pf = tmp_path / "group-isac.json"
    content = pidfile(stranger)
    pf.write_text(content if isinstance(content, str) else json.dumps(content))
    r = _isac("down", cfg=cfg)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1 and f"stale pidfile {pf}" in lines[0] and why in lines[0], lines
    assert not pf.exists()
    assert stranger.poll() is None  # alive: never signalled


def test_isac_up_clears_a_stale_pidfile_and_down_trusts_its_own(tmp_path, stranger):
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["ltm"])
    pf = tmp_path / "data" / "group-isac.json"
    pf.parent.mkdir()
    pf.write_text(json.dumps({"pid": stranger.pid, "start_time": _proc_start_time(stranger.pid) - 1}))
    r = _isac("up", "--detach", cfg=cfg)
    assert r.returncode == 0, r.stderr
    assert "stale pidfile" in r.stderr and "is now another process" in r.stderr and stranger.poll() is None
    info = json.loads(pf.read_text())
    assert info["start_time"] == _proc_start_time(info["pid"]) and len(info["token"]) >= 16
    r = _isac("down", cfg=cfg)
    assert r.returncode == 0 and "stopped" in r.stdout, r.stderr
    assert _proc_start_time(info["pid"]) is None and not pf.exists() and stranger.poll() is None


# -- restarts over a window, and `isac restart` ------------------------------------------------------------------
WINDOW_S = 3.0
RESTARTS = {
    "supervisor.backoff_initial_s": 0.05, "supervisor.backoff_max_s": 0.1,
    # ltm: 2 restarts in 3 s, killed more often than that over a longer time; wms: 2 in 10 minutes, killed fast
    "agents.ltm.max_restarts": 2, "agents.ltm.restart_window_s": WINDOW_S,
    "agents.wms.max_restarts": 2, "agents.wms.restart_window_s": 600.0,
    # a process each: the budgets are a process's (a shared one follows its most eager agent's)
    "agents.ltm.process": "ltm", "agents.wms.process": "wms",
}


def _kill_and_wait_restarted(g, name: str) -> dict:
    a = g.agent(name)
    os.kill(a["pid"], signal.SIGKILL)  # a process of this test's group, by its pid
    g.wait_until(lambda: g.agent(name)["restarts"] > a["restarts"] and g.agent(name)["alive"], 60,
                 f"{name} restarted after kill -9")
    return g.agent(name)


def test_restarts_count_only_within_their_window_and_isac_restart_revives(group_factory):
    with group_factory(agents=["ltm", "wms"], overrides=RESTARTS) as g:
        assert g.agent("ltm")["restart_window_s"] == WINDOW_S
        # four kills, each after the last restart left the window: more than max_restarts, never failed
        for _ in range(4):
            time.sleep(WINDOW_S + 0.5)  # a condition, not a measure: the previous restart is outside the window
            assert _kill_and_wait_restarted(g, "ltm")["state"] == "alive"
        assert g.agent("ltm")["restarts"] == 4
        # wms: killed three times within its window: two restarts, then failed
        _kill_and_wait_restarted(g, "wms")
        _kill_and_wait_restarted(g, "wms")
        os.kill(g.agent("wms")["pid"], signal.SIGKILL)
        g.wait_until(lambda: g.agent("wms")["state"] == "failed", 60, "wms failed after its restarts")
        # `isac restart` revives it, and restarts a live agent too (a new process)
        r = g.cli("restart", "wms")
        assert "restarted wms" in r.stdout
        g.wait_until(lambda: g.agent("wms")["alive"], 60, "wms revived")
        assert g.request("wms.query", "items").ok
        old = g.agent("ltm")["pid"]
        g.cli("restart", "ltm")
        g.wait_until(lambda: g.agent("ltm")["alive"] and g.agent("ltm")["pid"] != old, 60, "ltm restarted")
        r = g.cli("restart", "ltmm", check=False)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 1 and lines == ["error: no agent 'ltmm' in this group: its agents are ltm, wms"], lines
        r = g.request("group.query", "restart", {"agent": 3})
        assert not r.ok and "agent" in r.error and "valid string" in r.error
        r = g.request("group.query", "restart", {"agent": "ltm", "now": True})
        assert not r.ok and "now" in r.error
