"""Issue 27: ``isac call ltm --list`` showed ``null`` for every operation: the memory agents check their
arguments against tables of their own (``arg_table``; not named ``op_*``, which would be an operation), not
typed models (``op_args``), and ``--list`` read only the latter. Every operation of every configured agent
that serves queries now shows its arguments."""

from __future__ import annotations

import json

import pytest

from isac_arch.agent import load_agent_class
from isac_arch.cli import common
from isac_arch.cli.main import app
from isac_arch.config import DEFAULT_CONFIG, load_config


def _list(capsys, agent: str) -> dict:
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    with pytest.raises(SystemExit) as ei:
        app(args=["call", agent, "--list", "--config", str(DEFAULT_CONFIG)])
    out = capsys.readouterr().out
    assert ei.value.code in (0, None), out
    return json.loads(out)


def test_call_list_shows_every_operations_arguments(capsys):
    cfg = load_config(DEFAULT_CONFIG, environ={})
    served = [n for n, a in cfg.agents.items() if load_agent_class(a.module).serves]
    assert {"ltm", "stm", "wms", "actuator", "routine", "goal", "executive", "rehearsal"} <= set(served), served
    for agent in [*served, "group"]:
        ops = _list(capsys, agent)["ops"]
        assert ops and all(isinstance(schema, dict) for schema in ops.values()), (agent, ops)
    ltm = _list(capsys, "ltm")["ops"]
    assert ltm["put"]["memory"]["required"] and ltm["put"]["memory"]["enum"] == ["procedural", "semantic",
                                                                                  "episodic"], ltm["put"]
    assert ltm["get"]["id"] == {"expected": "a non-empty str", "required": True}, ltm["get"]
    assert ltm["ping"] == {} and ltm["integrity"] == {}
    assert _list(capsys, "actuator")["ops"]["teach"]["item"]["required"] is True
