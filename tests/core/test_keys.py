from pathlib import Path

from isac_arch import keys as K
from isac_arch.agent import load_agent_class
from isac_arch.config import DEFAULT_CONFIG, load_config

DOC = Path(__file__).resolve().parents[2] / "docs" / "blackboard.md"


def test_docs_blackboard_matches_the_code():
    assert DOC.read_text() == K.render_markdown(), "docs/blackboard.md drifted: run `isac docs blackboard`"


def test_keys_are_namespaced_by_robot():
    assert K.key("isac", "percept.joint_state") == "isac/isac/percept/joint_state"
    assert K.key("r2", "error", agent="ltm") == "isac/r2/error/ltm"
    assert K.pattern("r2", "event") == "isac/r2/event/*"


def test_every_declared_key_of_every_agent_exists():
    cfg = load_config(DEFAULT_CONFIG, environ={})
    names = {k.name for k in K.KEYS}
    for a in cfg.agents.values():
        cls = load_agent_class(a.module)
        for k in (*cls.reads, *cls.writes, *cls.serves):
            assert k in names, f"{a.module} declares unknown key {k!r}"


def test_docs_agent_table_matches_the_declarations():
    from isac_arch.agent import render_agents_markdown
    from isac_arch.cli.docs import _with_agent_table

    arch = DOC.with_name("architecture.md").read_text()
    assert _with_agent_table(arch, render_agents_markdown(load_config(DEFAULT_CONFIG, environ={}))) == arch, \
        "the agent table of docs/architecture.md drifted: run `isac docs agents`"
