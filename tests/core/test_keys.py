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


def test_a_key_is_taken_by_its_name_or_its_path_alike():
    # issue 27: `ps --wide` and `graph` named `sensor.force`, and `watch sensor.force` silently showed nothing
    assert K.normalise("sensor.force") == K.normalise("sensor/force") == "sensor/force"
    assert K.normalise("isac/r2/sensor.force") == "isac/r2/sensor/force"
    assert K.normalise("cmd.control/actuator") == "cmd/control/actuator"
    assert K.normalise("event") == "event/*" and K.normalise("cmd.control") == "cmd/control/*"
    # only the key's first chunk is a name: a later one may hold a dot of its own
    assert K.normalise("demand/sensor.joint_state/cli") == "demand/sensor.joint_state/cli"
    assert K.normalise("**") == "**" and K.normalise("percept/*") == "percept/*"
    # what ps and graph show is the wire's spelling, which every verb takes
    assert K.spelling("sensor.force") == "sensor/force" and K.spelling("error") == "error/*"


def test_an_unknown_key_is_said_with_the_close_ones():
    assert K.unknown_key("isac/r/sensor/force") is None and K.unknown_key("isac/r/**") is None
    assert K.unknown_key("isac/r/event/**") is None and K.unknown_key("isac/*/sensor/force") is None
    assert K.unknown_key("elsewhere/x") is None  # not the blackboard's: not ours to judge
    why = K.unknown_key("isac/r/sensor/forse")
    assert why.startswith("no key of the blackboard is 'sensor/forse': did you mean sensor/force"), why
    assert "no key of the blackboard is 'blah'" in K.unknown_key("isac/r/blah")
    long = K.unknown_key("isac/r/" + "k" * 1900)  # a long input is cut where it is said
    assert "k" * 121 not in long and "(1900 characters)" in long, long
