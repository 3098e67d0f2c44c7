"""Issue 27: the logs tell the story of a command. Each agent logs its work tagged ``[req ID]``
(``Agent.log_work``); ``isac logs --req ID`` prints those lines of every agent, merged in time order (the group
test in tests/e2e/test_operating.py shows them written by a running group). Here, on log files as the group
writes them: no group needed."""

from __future__ import annotations

from pathlib import Path

import pytest

from isac_arch.cli import common
from isac_arch.cli.main import app
from isac_arch.logs import for_request
from isac_arch.testing import write_config


def _isac(capsys, *args: str) -> tuple[int, str, str]:
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    with pytest.raises(SystemExit) as ei:
        app(args=list(args))
    out, err = capsys.readouterr()
    return (0 if ei.value.code is None else ei.value.code), out, err


@pytest.fixture
def cfg_path(tmp_path: Path) -> Path:
    p = write_config(tmp_path / "isac.toml", data_dir=tmp_path / "data")
    logs = tmp_path / "data" / "logs"
    logs.mkdir(parents=True)
    (logs / "executive.log").write_text(
        "2026-01-01 10:00:00,100 INFO [executive] isac.executive: [req abc123] command 'write one' taken\n"
        "2026-01-01 10:00:00,500 INFO [executive] isac.executive: [req zzz999] command 'wave' taken\n"
        "2026-01-01 10:00:03,000 INFO [executive] isac.executive: [req abc123] answered ok after 2.90 s\n")
    (logs / "routine.log").write_text(
        "2026-01-01 10:00:01,000 INFO [routine] isac.routine: [req abc123] execution abc123:0 started\n"
        "2026-01-01 10:00:02,000 INFO [routine] isac.routine: [req abc123] execution abc123:0 ended ok\n"
        "2026-01-01 10:00:02,500 WARNING [routine] isac.routine: something else\n")
    return p


def test_logs_req_prints_one_commands_work_across_agents(capsys, cfg_path):
    status, out, _ = _isac(capsys, "logs", "--req", "abc123", "--config", str(cfg_path))
    lines = out.splitlines()
    assert status == 0 and len(lines) == 4, out
    assert all("[req abc123]" in ln for ln in lines)
    assert [ln.split("] ", 1)[0].rsplit("[", 1)[1] for ln in lines] == ["executive", "routine", "routine",
                                                                       "executive"]  # in time order
    # the latest command: the one whose work was logged last
    status, out, _ = _isac(capsys, "logs", "--req", "last", "--config", str(cfg_path))
    assert status == 0 and "answered ok" in out and "zzz999" not in out, out


def test_logs_req_refuses_in_one_line(capsys, cfg_path):
    status, _, err = _isac(capsys, "logs", "--req", "nope", "--config", str(cfg_path))
    assert status == 1 and "no line of the group says [req nope]" in err, err
    status, _, err = _isac(capsys, "logs", "--req", "a b", "--config", str(cfg_path))
    assert status == 2 and "--req wants a command's id" in err, err


def test_a_followed_request_keeps_its_continuation_lines():
    lines = ["2026-01-01 10:00:00,100 ERROR [routine] isac.routine: [req r1] failed", "Traceback (most recent",
             "2026-01-01 10:00:00,200 INFO [routine] isac.routine: [req r2] other", "  continuation of r2"]
    assert list(for_request(iter(lines), "r1")) == lines[:2]
