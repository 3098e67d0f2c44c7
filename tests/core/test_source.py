"""An envelope's ``source`` is bound to its login: no login can claim to be the encoder or the actuator.

Real group (actuator, encoder, STM), real router, bare zenoh-python sessions presenting each login. The
router's access control keeps the operator's login off the keys agents own and the observer's off every key;
on the keys the operator may publish (percepts), a receiving agent drops an envelope that claims one of the
group's agents unless the group's seal is on it and the key is one that agent declares. A forgery's silence is
checked after the same session's legitimate message, sent after it on the same key, is seen to be taken (order
is kept per key): nothing here measures time.
"""

from __future__ import annotations

import json
import subprocess
import sys
import uuid

import numpy as np
import pytest
import zenoh

from isac_arch import credential as C
from isac_arch.blackboard import Incoming, SourceCheck, zenoh_config
from isac_arch.messages import (Control, ErrorEvent, Event, ForceState, JointState, Setpoint, TextCommand, decode,
                                encode_payload)
from isac_arch.testing import patience, running_group, write_config


@pytest.fixture(scope="module")
def src_group(tmp_path_factory):
    with running_group(tmp_path_factory.mktemp("source"), agents=["actuator", "encoder", "stm"]) as g:
        yield g


def _login(cfg, user: str) -> zenoh.Session:
    """A bare session towards the group's router presenting ``user`` of the group's credential."""
    zc = cfg.zenoh.model_copy(update={"auth": cfg.zenoh.auth.model_copy(update={"mode": "off"})})
    settings = C.zenoh_settings(C.as_user(cfg, user), role="client")
    return zenoh.open(zenoh_config(zc, role="client", connect=[cfg.zenoh.listen[0]], settings=settings))


def _frame(cfg, payload, source: str) -> bytes:
    return encode_payload(payload, source=source, robot=cfg.robot, seq=0)


def _over_limit() -> ForceState:
    return ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True, contact_force=40.0, t_sim=0.0)


def _q(g) -> np.ndarray:
    return np.asarray(g.request("actuator.query", "state").data["q"])


def _registered(queue_, rid: str) -> list:
    return [m for m in list(queue_.queue) if getattr(m.payload, "request_id", None) == rid]


def _stop_and_reset(g, estops, who: str) -> None:
    """The first stop since the last reset is the one ``who``'s percept caused; then the arm is reset."""
    m = g.wait_for(lambda m: m.payload.name == "estop", 20, inbox=estops)
    assert m.payload.data["source"] == f"percept from {who}", m.payload.data
    g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
    g.wait_until(lambda: g.request("actuator.query", "state").data["estopped"] is None, 10, "the reset")


def test_the_operator_and_the_observer_cannot_speak_for_the_encoder_or_the_actuator(src_group):
    g, cfg = src_group, src_group.cfg
    registered = g.listen("stm/registered")
    estops = g.listen("event/estop")
    joints = g.listen("percept/joint_state")
    q0 = _q(g)
    forged = []
    for user in (C.CLI_USER, C.OBSERVER_USER):
        s = _login(cfg, user)
        try:
            for claim in ("encoder", "actuator", "supervisor"):  # a command no agent said
                rid = uuid.uuid4().hex[:12]
                forged.append(rid)
                s.put(g.key("percept.text"), _frame(cfg, TextCommand(text="write six", request_id=rid), claim))
            # a force over the limit that would stop the arm if the actuator took it as from anyone but the encoder
            s.put(g.key("percept.force"), _frame(cfg, _over_limit(), "actuator"))
            # the encoder's name on a key the encoder publishes: the STM would store it as the arm's own sense
            s.put(g.key("percept.force"), _frame(cfg, _over_limit(), "encoder"))
            # the encoder's own keys and the arm's: the router refuses them to these logins
            s.put(g.key("percept.joint_state"), _frame(cfg, JointState(q=[0.777] * 6, t_sim=0.0), "encoder"))
            s.put(g.key("sensor.joint_state"), _frame(cfg, JointState(q=[0.777] * 6, t_sim=0.0), "actuator"))
            s.put(g.key("cmd.actuator"), _frame(cfg, Setpoint(q=(q0 + 0.05).tolist()), "routine"))
            if user == C.CLI_USER:
                # the operator's own injections, after the forgeries on the same keys, are taken
                rid = uuid.uuid4().hex[:12]
                s.put(g.key("percept.text"), _frame(cfg, TextCommand(text="write six", request_id=rid), "cli"))
                g.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid, 20, inbox=registered)
                s.put(g.key("percept.force"), _frame(cfg, _over_limit(), "cli"))
                _stop_and_reset(g, estops, "cli")
        finally:
            s.close()
    # the harness (the group's own login) after the observer's: its text is taken, so the observer's came first
    rid = uuid.uuid4().hex[:12]
    g.inject("percept/text", TextCommand(text="write six", request_id=rid))
    g.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid, 20, inbox=registered)
    g.inject("percept/force", _over_limit())
    _stop_and_reset(g, estops, "test")
    for rid in forged:
        assert _registered(registered, rid) == [], rid  # nothing stored
    assert list(estops.queue) == []  # no stop but the two legitimate ones
    assert not [m for m in list(joints.queue) if m.payload.q[0] == 0.777]  # no joint state of theirs went out
    assert np.abs(_q(g) - q0).max() < 1e-3  # nothing moved
    log = g.log_path.read_text()
    assert f"on {g.key('percept.force')} claiming source 'encoder': it is not sealed by the group" in log
    assert f"on {g.key('percept.text')} claiming source 'encoder': encoder does not publish" in log


def test_an_agents_own_login_cannot_claim_another_agents_source(src_group):
    # the encoder's login, with the group's seal as the encoder's process holds it: it may publish force
    # percepts, but not as the actuator (whose declaration has none), and nothing at all on the STM's keys
    g, cfg = src_group, src_group.cfg
    seal = C.Seal(C.load_credential(cfg).seal_key(), cfg.robot)
    estops = g.listen("event/estop")
    registered = g.listen("stm/registered")
    errors = g.listen("error/actuator")
    exits = g.listen("event/agent_exited")
    finished = g.listen("event/teach_finished")
    s = _login(cfg, C.agent_user("encoder"))
    try:
        # another agent's error key: the router refuses it (each agent has its own error/<name> only), and the
        # supervisor's own event, which would tell every agent that the STM's process ended
        s.put(g.key("error", agent="actuator"), _frame(cfg, ErrorEvent(code="forged", message="x"), "actuator"))
        s.put(g.key("event", name="agent_exited"), _frame(cfg, Event(name="agent_exited", data={
            "agent": "stm", "forged": True}), "supervisor"))
        # an event the encoder does not declare (it says episode_stored only): the actuator's teach_finished,
        # under either name; the router refuses both
        for claim in ("actuator", "encoder"):
            s.put(g.key("event", name="teach_finished"), _frame(cfg, Event(name="teach_finished", data={
                "id": "forged", "ok": True}), claim))
        key = g.key("percept.force")
        frame = _frame(cfg, _over_limit(), "actuator")
        s.put(key, frame, attachment=seal.tag(key, frame))
        key = g.key("stm.registered")
        frame = _frame(cfg, TextCommand(text="write six"), "stm")
        s.put(key, frame, attachment=seal.tag(key, frame))
        # its own name on its own key is taken (a force percept the encoder says, which the actuator leaves to
        # its own sensors), and one of no agent's name too: that one stops the arm
        key = g.key("percept.force")
        frame = _frame(cfg, _over_limit(), "wrist")
        s.put(key, frame, attachment=seal.tag(key, frame))
        _stop_and_reset(g, estops, "wrist")
    finally:
        s.close()
    assert not [m for m in list(registered.queue) if m.env.source == "stm" and m.env.kind == "text_command"]
    assert not [m for m in list(errors.queue) if getattr(m.payload, "code", "") == "forged"]
    assert not [m for m in list(exits.queue) if m.payload.data.get("forged")]
    assert not [m for m in list(finished.queue) if m.payload.data.get("id") == "forged"]
    assert "claiming source 'actuator': actuator does not publish" in g.log_path.read_text()


def test_the_operator_cannot_send_a_sealed_percept_of_the_encoder_again(src_group):
    # it reads every key: it can capture the encoder's sealed force percept and publish it again, verbatim
    g, cfg = src_group, src_group.cfg
    s = _login(cfg, C.CLI_USER)
    try:
        caught: list[tuple[bytes, bytes]] = []

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.attachment is not None and not caught:
                caught.append((sample.payload.to_bytes(), sample.attachment.to_bytes()))

        sub = s.declare_subscriber(g.key("percept.force"), on_sample)
        g.wait_until(lambda: bool(caught), 20, "a sealed force percept of the encoder's")
        sub.undeclare()
        frame, seal = caught[0]
        assert decode(frame)[0].source == "encoder"
        s.put(g.key("percept.force"), frame, attachment=seal)
        # then its own, on the same key: once taken (it stops the arm), the copy before it was dropped
        s.put(g.key("percept.force"), _frame(cfg, _over_limit(), "cli"))
        _stop_and_reset(g, g.listen("event/estop"), "cli")
    finally:
        s.close()
    assert "claiming source 'encoder': it is sealed but not newer than the last one taken" in g.log_path.read_text()


def test_the_cli_refuses_what_its_login_may_not_publish_in_one_line(src_group):
    g = src_group
    r = g.cli("inject", "percept/joint_state", '{"kind": "joint_state", "q": [0, 0, 0, 0, 0, 0], "t_sim": 0}',
              check=False)
    assert r.returncode == 2 and "not a key the operator's login publishes" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
    env = decode(_frame(g.cfg, TextCommand(text="hi"), "encoder"))[0].model_dump_json()
    r = g.cli("inject", "percept/text", env, check=False)
    assert r.returncode == 2 and "claims source 'encoder'" in r.stderr and "Traceback" not in r.stderr, r.stderr
    # its own: taken by the STM
    registered = g.listen("stm/registered")
    rid = uuid.uuid4().hex[:12]
    g.cli("inject", "percept/text", json.dumps({"kind": "text_command", "text": "hi", "request_id": rid}))
    m = g.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid, 20, inbox=registered)
    assert m.payload.data["payload"]["source"] == "cli"


def test_the_check_takes_the_group_sealed_on_their_keys_and_any_name_of_no_agent():
    seal = C.Seal(b"k" * 32, "r")
    check = SourceCheck("r", seal, {"encoder": ["isac/r/percept/force", "isac/r/event/*"], "far": None,
                                    "supervisor": ["isac/r/event/agent_exited"]})

    def takes(key: str, source: str, sealed: bool = True, other_key: str | None = None) -> bool:
        raw = encode_payload(ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=False, t_sim=0.0), source=source,
                             robot="r", seq=0)
        env, p = decode(raw)
        tag = seal.tag(other_key or key, raw) if sealed else None
        return check.takes(Incoming(key, env, p), raw, tag)

    assert takes("isac/r/percept/force", "encoder")
    assert takes("isac/r/error/encoder", "encoder")  # its own error key
    assert takes("isac/r/event/agent_exited", "supervisor")
    assert not takes("isac/r/event/x", "supervisor")  # the supervisor says one event
    assert takes("isac/r/sensor/force", "far")  # an agent whose class is not known here: any key
    assert takes("isac/r/percept/force", "cli", sealed=False)  # no agent's name: as the router let it through
    # a key the operator's login may not publish needs no seal: the router admits the group's own logins only
    assert takes("isac/r/event/x", "encoder", sealed=False) and not seal.covers("isac/r/event/x")
    assert not takes("isac/r/percept/force", "encoder", sealed=False)
    assert not takes("isac/r/percept/force", "encoder", other_key="isac/r/percept/text")  # sealed for another key
    assert not takes("isac/r/error/far", "encoder")
    assert not takes("isac/r/percept/force", "supervisor")
    assert check.refused == {"encoder": 3, "supervisor": 2}
    # a sealed frame sent again (the operator's login may publish on the key, and reads it) is not newer
    raw = encode_payload(ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=False, t_sim=0.0), source="encoder",
                         robot="r", seq=7)
    key = "isac/r/percept/force"
    assert check.takes(Incoming(key, *decode(raw)), raw, seal.tag(key, raw))
    assert not check.takes(Incoming(key, *decode(raw)), raw, seal.tag(key, raw))


def test_inject_with_the_observers_login_is_refused_in_one_line(tmp_path):
    # a host that holds the observer's login only (what `isac import` writes from `isac export --login observer`)
    login = tmp_path / "observer.json"
    login.write_text(json.dumps({"version": 1, "kind": "login", "login": "observer", "user": C.OBSERVER_USER,
                                 "password": "x"}))
    login.chmod(0o600)
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["stm"],
                       overrides={"zenoh.auth.credential_file": str(login)})
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "inject", "percept/text",
                        '{"kind": "text_command", "text": "hi"}', "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60 * patience())
    assert r.returncode == 2 and "the observer's login, which publishes nothing" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
