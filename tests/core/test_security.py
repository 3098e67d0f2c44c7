"""No one gets in by default: the group credential, the router's access control, paths confined to the data dir.

Real group, real router, raw zenoh-python clients. An intruder's silence is checked after a window in which
the same action by an allowed client (the harness, or the CLI) is seen to work: nothing here measures time.
"""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import time
import uuid

import numpy as np
import pytest
import zenoh

from isac_arch import credential as C
from isac_arch.blackboard import zenoh_config
from isac_arch.config import load_config
from isac_arch.messages import JointState, Request, Setpoint, TextCommand, encode_payload
from isac_arch.testing import patience, running_group, write_config


def _endpoint(cfg) -> str:
    return cfg.zenoh.listen[0]


def _raw(cfg, user: str | None) -> zenoh.Session | None:
    """A bare zenoh-python session towards the group's router: with ``user`` of the credential, or none.

    Without a credential it is a peer (a client would fail to open at once): it opens, tries the router,
    and is left alone with itself. None when Zenoh refuses to open it at all (also "nothing gets in").
    """
    zc = cfg.zenoh.model_copy(update={"auth": cfg.zenoh.auth.model_copy(update={"mode": "off"})})
    if user is None:
        c = zenoh_config(zc, role="client", connect=[_endpoint(cfg)])
        c.insert_json5("mode", json.dumps("peer"))
        c.insert_json5("connect/timeout_ms", json.dumps(0))
        try:
            return zenoh.open(c)
        except zenoh.ZError:
            return None
    settings = C.zenoh_settings(C.as_user(cfg, user), role="client")
    return zenoh.open(zenoh_config(zc, role="client", connect=[_endpoint(cfg)], settings=settings))


def _env(cfg, payload) -> bytes:
    return encode_payload(payload, source="intruder", robot=cfg.robot, seq=0)


def _q(g) -> np.ndarray:
    return np.asarray(g.request("actuator.query", "state").data["q"])


def _drive(put, cfg, target: np.ndarray) -> None:
    for _ in range(50):
        put(f"isac/{cfg.robot}/cmd/actuator", _env(cfg, Setpoint(q=target.tolist())))
        time.sleep(0.01)


@pytest.fixture(scope="module")
def sec_group(tmp_path_factory):
    with running_group(tmp_path_factory.mktemp("security"), agents=["ltm", "actuator", "goal"]) as g:
        yield g


def test_the_credential_is_private_and_kept(sec_group):
    cfg = sec_group.cfg
    path = C.credential_path(cfg)
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    users = path.with_name(f"zenoh-users-{cfg.robot}.txt")
    assert stat.S_IMODE(users.stat().st_mode) == 0o600
    before = path.read_text()
    C.prepare(cfg, router=True)  # a second `isac up` in the same data dir keeps the group's secrets
    assert path.read_text() == before
    assert C.load_credential(cfg).password(C.CLI_USER) != C.load_credential(cfg).password(C.GROUP_USER)


def test_a_client_without_the_credential_reads_changes_and_asks_nothing(sec_group):
    g, cfg = sec_group, sec_group.cfg
    raw = _raw(cfg, None)
    if raw is None:
        return  # refused at open: it has no session to do anything with
    try:
        seen: list[str] = []
        sub = raw.declare_subscriber("isac/**", lambda s: seen.append(str(s.key_expr)))
        # activity it would see: the actuator's sensor streams, which the harness does receive
        g.wait("sensor/joint_state", timeout=10)
        # no setpoint of its moves the arm...
        q0 = _q(g)
        target = q0.copy()
        target[3] += 0.05
        _drive(raw.put, cfg, target)
        # ...no command of its reaches the goal agent, while the same command from the harness does
        events = g.listen("event/**")
        rid_raw, rid_ok = uuid.uuid4().hex[:12], uuid.uuid4().hex[:12]
        raw.put(f"isac/{cfg.robot}/percept/text", _env(cfg, TextCommand(text="flibber", request_id=rid_raw)))
        g.inject("percept/text", TextCommand(text="flibber", request_id=rid_ok))
        g.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid_ok, 20, inbox=events)
        time.sleep(0.5)
        assert not [m for m in list(events.queue) if getattr(m.payload, "request_id", None) == rid_raw]
        assert np.abs(_q(g)[3] - q0[3]) < 0.01
        # ...and no queryable answers it
        req = _env(cfg, Request(op="ping"))
        for key in ("ltm/query", "actuator/query", "group/query"):
            assert [r for r in raw.get(f"isac/{cfg.robot}/{key}", payload=req, timeout=2.0) if r.ok] == []
        sub.undeclare()
        own = {f"isac/{cfg.robot}/cmd/actuator", f"isac/{cfg.robot}/percept/text"}  # a session hears itself
        assert set(seen) <= own and seen.count(f"isac/{cfg.robot}/percept/text") == 1
        # the same setpoints from an allowed client do move it: the silence above was the router's
        _drive(g.bb.session.put, cfg, target)
        g.wait_until(lambda: abs(_q(g)[3] - target[3]) < 5e-3, 10, "the elbow reaching the harness's setpoint")
    finally:
        raw.close()


def test_the_cli_credential_works_for_the_cli_verbs(sec_group):
    g = sec_group
    ps = json.loads(g.cli("ps", "--json").stdout)
    assert {a["name"] for a in ps["agents"]} == {"ltm", "actuator", "goal"}
    r = g.cli("say", "flibber", "--timeout", "30", check=False)
    assert r.returncode == 1 and "flibber" in r.stdout, r.stdout + r.stderr  # the goal agent's own answer
    r = g.cli("memory", "ls")
    assert r.returncode == 0, r.stderr


def test_the_cli_credential_cannot_act_as_an_agent(sec_group):
    g, cfg = sec_group, sec_group.cfg
    raw = _raw(cfg, C.CLI_USER)
    try:
        # it reads what the CLI reads
        seen: list[str] = []
        sub = raw.declare_subscriber(f"isac/{cfg.robot}/sensor/**", lambda s: seen.append(str(s.key_expr)))
        g.wait_until(lambda: len(seen) > 0, 10, "the CLI user receiving sensor samples")
        sub.undeclare()
        # it publishes percepts (what `isac say` and `isac inject` do), not setpoints nor sensor samples
        q0 = _q(g)
        target = q0.copy()
        target[3] += 0.05
        _drive(raw.put, cfg, target)
        sensors = g.listen("sensor/joint_state")
        texts = g.listen("percept/text")
        raw.put(f"isac/{cfg.robot}/sensor/joint_state", _env(cfg, JointState(q=[0.1] * 6, t_sim=0.0)))
        rid = uuid.uuid4().hex[:12]
        raw.put(f"isac/{cfg.robot}/percept/text", _env(cfg, TextCommand(text="flibber", request_id=rid)))
        g.wait_for(lambda m: getattr(m.payload, "request_id", None) == rid, 20, inbox=texts)
        time.sleep(0.5)
        assert not [m for m in list(sensors.queue) if getattr(getattr(m, "env", None), "source", "") == "intruder"]
        assert np.abs(_q(g)[3] - q0[3]) < 0.01
        # it serves no queryable that requests would reach (rehearsal is not running: the key is free)
        qs = raw.declare_queryable(f"isac/{cfg.robot}/rehearsal/query", lambda q: q.reply(q.key_expr, b"forged"))
        time.sleep(0.3)
        assert g.bb.request_all(g.key("rehearsal.query"), "ping", timeout=2.0) == []
        qs.undeclare()
        # and holds no liveliness token: it cannot pose as an agent
        tok = raw.liveliness().declare_token(f"isac/{cfg.robot}/alive/rehearsal")
        time.sleep(0.3)
        assert "rehearsal" not in g.bb.alive(timeout=2.0)
        tok.undeclare()
    finally:
        raw.close()


def test_an_agents_own_user_is_held_to_its_declarations(sec_group):
    # the goal agent writes events and errors: the router refuses it a setpoint, whatever its code does
    g, cfg = sec_group, sec_group.cfg
    goal_cfg = C.for_agent(cfg, "goal")
    raw = zenoh.open(zenoh_config(goal_cfg.zenoh.model_copy(update={"auth": goal_cfg.zenoh.auth.model_copy(
        update={"mode": "off"})}), role="client", connect=[_endpoint(cfg)],
        settings=C.zenoh_settings(goal_cfg, role="client")))
    try:
        errors = g.listen("error/goal")
        q0 = _q(g)
        target = q0.copy()
        target[3] += 0.05
        _drive(raw.put, cfg, target)
        raw.put(f"isac/{cfg.robot}/error/goal", b"{not an envelope")  # allowed: its own error key
        errors.get(timeout=10 * patience())  # what it may publish passes (a bad message, as it was sent)
        time.sleep(0.3)
        assert np.abs(_q(g)[3] - q0[3]) < 0.01
    finally:
        raw.close()


def test_observer_files_stay_in_the_data_dir(sec_group):
    g = sec_group
    observers = g.request("actuator.query", "state").data["observers"]
    if "page" not in observers:
        pytest.skip("the writing skill's page observer is not installed")
    data_dir = g.cfg.data_path().resolve()
    for name in ("../escaped.png", "/tmp/escaped.png", "sub/../../escaped.png", "credential.json",
                 f"zenoh-users-{g.cfg.robot}.txt"):
        r = g.request("actuator.query", "observe", {"observer": "page", "op": "save", "args": {"name": name}})
        assert not r.ok, name
        assert "data directory" in r.error or "credential" in r.error, r.error
    assert not (data_dir.parent / "escaped.png").exists()
    r = g.request("actuator.query", "observe", {"observer": "page", "op": "save", "args": {"name": "ok/p.png"}})
    assert r.ok and (data_dir / "ok" / "p.png").exists(), r.error


def test_no_credential_is_one_line(tmp_path):
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["ltm"])
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "ps", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60 * patience())
    assert r.returncode == 1 and "no group credential" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_auth_off_beyond_loopback_is_refused_unless_meant(tmp_path):
    cfg_path = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["ltm"],
                            overrides={"zenoh.auth.mode": "off", "zenoh.listen": ["tcp/0.0.0.0:7999"]})
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "up", "--config", str(cfg_path)],
                       capture_output=True, text=True, timeout=60 * patience())
    assert r.returncode == 2 and "allow_insecure" in r.stderr and "Traceback" not in r.stderr, r.stderr
    cfg = load_config(cfg_path)
    with pytest.raises(C.CredentialError):
        C.check_exposure(cfg)
    C.check_exposure(load_config(cfg_path, environ={**os.environ, "ISAC__ZENOH__ALLOW_INSECURE": "true"}))
    for ep in ("tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/localhost:7447", "unixsock-stream/tmp/s"):
        C.check_exposure(cfg.model_copy(update={"zenoh": cfg.zenoh.model_copy(update={"listen": [ep]})}))


def test_old_enabled_key_keeps_meaning(tmp_path):
    from isac_arch.config import ZenohConfig

    assert ZenohConfig(auth={"enabled": True, "user": "u", "password": "p"}).auth.mode == "usrpwd"
    assert ZenohConfig(auth={"enabled": False}).auth.mode == "group"  # the old default: not a wish for no auth
    assert ZenohConfig().auth.mode == "group"
