"""The agent contract, kept by the framework: declared writes only, no blocking, typed arguments and events."""

from __future__ import annotations

import json

import pytest

from isac_arch.blackboard import Blackboard, NotDeclared
from isac_arch.messages import Event, Setpoint


def test_writes_declarations_are_enforced_and_agents_cannot_block(group_factory):
    with group_factory(agents=["actuator", "routine"]) as g:
        bb = Blackboard.connect(g.cfg, source="narrow", role="client")
        try:
            bb.restrict(["event"])  # as the framework does with an agent's `writes`
            with pytest.raises(NotDeclared, match="not in its `writes`"):
                bb.publish(bb.key("cmd.actuator"), Setpoint(q=[0.0] * 6))
            with pytest.raises(NotDeclared):
                bb.request_async(bb.key("actuator.query"), "state")
            bb.publish(bb.key("event", name="x"), Event(name="x"))  # declared: goes out
            bb.restrict(["event"], events=["x"])  # as the framework does with an agent's `events`
            bb.publish(bb.key("event", name="x"), Event(name="x"))
            with pytest.raises(NotDeclared, match="event/y"):
                bb.publish(bb.key("event", name="y"), Event(name="y"))
            bb.forbid_blocking = True
            with pytest.raises(RuntimeError, match="agents never block"):
                bb.request(bb.key("event", name="x"), "ping")
        finally:
            bb.close()


def test_query_arguments_are_typed_and_strict(group_factory):
    with group_factory(agents=["actuator", "routine"]) as g:
        r = g.request("actuator.query", "teach", {"item": 6})  # a number where a name is expected
        assert not r.ok and "actuator.teach: bad arguments: item" in r.error
        r = g.request("actuator.query", "observe", {"observer": "page", "opp": "read"})  # a typo
        assert not r.ok and "opp" in r.error and "Extra inputs are not permitted" in r.error
        r = g.request("routine.query", "execute", {"q0": [True, 0, 0, 0, 0, 0]})  # no bool-to-number coercion
        assert not r.ok and "q0" in r.error
        assert g.request("actuator.query", "state").ok  # and the agents live on


def test_an_event_with_mistyped_data_is_refused_on_receipt(group_factory):
    with group_factory(agents=["routine"]) as g:
        errors = g.listen("error/routine")
        raw = {"kind": "event", "v": 1, "source": "x", "robot": g.cfg.robot, "t": 1.0, "seq": 0,
               "payload": {"name": "estop", "data": {"reason": 3}}}
        g.inject_raw("event/estop", json.dumps(raw).encode())
        m = g.wait_for(lambda m: m.payload.code == "bad_message", 10, inbox=errors)
        assert "the data of a 'estop' event" in m.payload.message and "reason" in m.payload.message
        with pytest.raises(ValueError, match="the data of a 'response' event"):
            Event(name="response", data={"text": "no ok field"})  # refused where it is made, too
