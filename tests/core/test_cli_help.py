"""Issue 27: ``isac --help`` listed its verbs in no order and showed "(issue 17)"; ``isac teach --list`` was 70
lines repeating one hint. The verbs run in this process (no group needed: the teachers are the installed
skills' own)."""

from __future__ import annotations

import re

import pytest

from isac_arch.cli import common
from isac_arch.cli.arm import teacher_lines
from isac_arch.cli.main import CORE_VERBS, GROUPS, app


def _help(capsys, monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", "100")
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    with pytest.raises(SystemExit) as ei:
        app(args=["--help"])
    assert ei.value.code in (0, None)
    return capsys.readouterr().out


def test_help_is_short_and_grouped(capsys, monkeypatch):
    out = _help(capsys, monkeypatch)
    assert not re.search(r"\(issues? \d", out), out  # the tracker's numbers mean nothing to a user
    panels = re.findall(r"╭─ (.+?) ─", out)
    assert panels == ["Options", "Run the group", "Teach and command", "Memory", "Inspect", "Benchmarks"], panels
    # each verb in its panel, one line each (a skill's verb may take two)
    blocks = dict(zip(panels, re.split(r"╭─ .+? ─+╮", out)[1:]))
    for verb, (_, _, panel, _) in CORE_VERBS.items():
        assert re.search(rf"│ {verb} ", blocks[panel]), (verb, panel)
    for name, (panel, _) in GROUPS.items():
        assert re.search(rf"│ {name} ", blocks[panel]), (name, panel)
    # one line each: no verb's help runs on to a second line
    rows = [ln for p, block in blocks.items() if p != "Options" for ln in block.splitlines() if ln.startswith("│")]
    assert all(re.match(r"│ [a-z][a-z-]* +\S", ln) for ln in rows), [ln for ln in rows if ln.startswith("│   ")]


def test_teach_list_says_each_hint_once():
    from isac_arch.skills import discover_teachers

    teachers = [cls({}).describe() for cls in discover_teachers().values()]
    if not teachers:
        pytest.skip("no skill with a teacher is installed")
    lines = teacher_lines(teachers)
    n_items = sum(len(t["items"]) for t in teachers)
    assert len(lines) <= 4 * len(teachers), "\n".join(lines)
    for t in teachers:  # every item is named, and what all of a teacher's items say alike is said once
        assert all(re.search(rf"(^|\s){re.escape(k)}(\s|$)", "\n".join(lines)) for k in t["items"]), t["name"]
    hints = [ln for ln in lines if ln.strip().startswith("(")]
    assert len(hints) == len(set(hints)), lines
    assert n_items > len(lines), (n_items, lines)
