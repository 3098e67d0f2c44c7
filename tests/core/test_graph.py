"""Issue 27: ``isac graph`` was a 10 x 22 bipartite hairball, and docs/img/graph.png lacked the speech agent.
The graph is drawn agent -> key -> agent, the agents grouped by loop; docs/img/graph.png is drawn here, by
Graphviz's ``dot``, from the default config, and every configured agent is checked to be in the picture (the
node names of the same layout)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from isac_arch.cli import common
from isac_arch.cli.graph import LOOPS, draw, graph_of, render_dot, render_text
from isac_arch.cli.main import app
from isac_arch.config import DEFAULT_CONFIG, load_config

PICTURE = Path(__file__).resolve().parents[2] / "docs" / "img" / "graph.png"


def _config_graph():
    from isac_arch.agent import declared_keys, load_agent_class

    cfg = load_config(DEFAULT_CONFIG, environ={})
    agents = [{"name": n, "alive": None, **declared_keys(load_agent_class(a.module))}
              for n, a in cfg.enabled_agents().items()]
    return cfg, graph_of(cfg, agents)


def test_every_agent_is_in_its_loop_and_the_keys_between_them():
    cfg, g = _config_graph()
    assert list(g.loops) == list(LOOPS), g.loops  # the core's agents all have their loop: no "other"
    assert sorted(a for names in g.loops.values() for a in names) == sorted(cfg.enabled_agents())
    assert g.loop_of("actuator") == "reactive" and g.loop_of("routine") == "routine"
    assert g.loop_of("speech") == "deliberative" and g.loop_of("ltm") == "memory"
    # agent -> key -> agent: the routine loop's setpoints reach the actuator, the encoder's percepts the STM
    assert g.publishers["cmd.actuator"] == ["routine"] and g.readers["cmd.actuator"] == ["actuator"]
    assert "stm" in g.readers["percept.joint_state"] and g.servers["ltm.query"] == ["ltm"]
    # what every agent has alike, and what no agent reads, is left out
    assert not {"cmd.control", "error", "ltm.changed"} & set(g.keys), g.keys
    text = render_text(g)
    assert "-> cmd/actuator           -> actuator" in text and "reactive loop" in text, text
    assert all(f"  {a}\n" in text for a in cfg.enabled_agents()), text
    dot = render_dot(g)
    assert all(f"subgraph cluster_{loop}" in dot for loop in LOOPS) and '"routine" -> "key:cmd.actuator";' in dot


def test_docs_picture_is_drawn_with_every_agent():
    if shutil.which("dot") is None:
        pytest.skip("Graphviz's dot is not installed (Debian: apt-get install graphviz)")
    cfg, g = _config_graph()
    drawn = draw(render_dot(g), PICTURE)  # regenerated: the docs show what the code declares
    missing = sorted(set(cfg.enabled_agents()) - set(drawn))
    assert not missing, f"{PICTURE} lacks {missing}"
    assert PICTURE.stat().st_size > 20_000


def test_a_picture_without_graphviz_is_refused_in_one_line(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))  # no dot on it
    common.OPTIONS.config = common.OPTIONS.port = common.OPTIONS.robot = common.OPTIONS.body = None
    with pytest.raises(SystemExit) as ei:
        app(args=["graph", "--out", str(tmp_path / "g.png"), "--config", str(DEFAULT_CONFIG)])
    err = capsys.readouterr().err
    assert ei.value.code == 2 and "needs Graphviz's dot" in err and len(err.strip().splitlines()) == 1, err
