"""The launcher, supervisor and bad-input handling, against a real group: router, spawned agents."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import psutil_free  # noqa: F401  (local helper below, no psutil dependency)
import pytest


pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def group(tmp_path_factory):
    """One whole group for this module's tests: none of them leaves it changed but for one restarted agent
    (a group starts in ~10 s on CI: one per test was a minute of the suite)."""
    from isac_arch.testing import running_group

    with running_group(tmp_path_factory.mktemp("group"), agents="all") as g:  # the speech agent too
        yield g


def _alive_pids(status):
    return {a["name"]: a["pid"] for a in status["agents"]}


def test_every_agent_alive_and_kill_9_restarts_it(group):
    st = group.ps()
    assert all(a["alive"] for a in st["agents"])
    assert sorted(a["name"] for a in st["agents"]) == sorted(group.cfg.enabled_agents())
    victim = group.agent("wms")
    os.kill(victim["pid"], signal.SIGKILL)
    group.wait_until(lambda: (a := group.agent("wms"))["alive"] and a["restarts"] == victim["restarts"] + 1
                     and a["pid"] != victim["pid"], 5.0, "wms alive again, one restart more")
    # its process, and every agent sharing it, is back (the next tests find the group whole)
    group.wait_until(lambda: all(a["alive"] for a in group.ps()["agents"]), 30.0, "every agent alive again")
    assert group.request("wms.query", "ping").data["pid"] == group.agent("wms")["pid"]


def test_malformed_messages_become_error_events_and_nobody_dies(group):
    before = _alive_pids(group.ps())
    errors = group.listen("error/**")
    group.inject_raw("percept/text", b"{not json")
    group.inject_raw("percept/joint_state", json.dumps({
        "kind": "joint_state", "v": 1, "source": "x", "robot": group.cfg.robot, "t": 1.0, "seq": 0,
        "payload": {"q": [1.0, 2.0, 3.0], "t_sim": 0.0}}).encode())
    got = set()
    deadline = time.time() + 10
    while time.time() < deadline and not {"not JSON", "the group's body has 6 joints"} <= got:
        m = group.wait_for(lambda m: m.env.kind == "error", 10, inbox=errors)
        assert m.payload.code == "bad_message"
        got |= {s for s in ("not JSON", "the group's body has 6 joints") if s in m.payload.message}
    assert got == {"not JSON", "the group's body has 6 joints"}
    time.sleep(0.5)
    after = group.ps()
    assert all(a["alive"] for a in after["agents"]) and _alive_pids(after) == before


def test_every_agent_answers_on_its_keys(group):
    for a in group.ps()["agents"]:
        for k in a["serves"]:
            r = group.request(k, "ping")
            assert r.ok and r.data["agent"] == a["name"]
        r = group.request(a["serves"][0], "no_such_op") if a["serves"] else None
        if r is not None:
            assert not r.ok and "no_such_op" in r.error


def test_say_prints_the_response(group):
    # the goal agent's answer, not the CLI's echo of the text: exit 1 (not understood) and the agent's words
    r = group.cli("say", "greetings there", "--timeout", "60", check=False)
    assert r.returncode == 1, (r.returncode, r.stdout, r.stderr)
    assert "I don't know the word 'greetings'" in r.stdout and "no response" not in r.stdout + r.stderr, r.stdout
    r = group.cli("say", "greetings there", "--timeout", "60", "--json", check=False)
    env = json.loads(r.stdout)
    assert r.returncode == 1 and env["kind"] == "event" and env["source"] == "goal"
    assert env["payload"]["name"] == "response" and env["payload"]["request_id"]
    assert env["payload"]["data"]["ok"] is False and env["payload"]["data"]["word"] == "greetings"
    assert env["payload"]["data"]["command"] == "greetings there"


def test_inject_validates_first(group):
    r = group.cli("inject", "percept/joint_state", '{"kind": "joint_state", "q": [1, 2], "t_sim": 0}', check=False)
    assert r.returncode == 2 and "refused" in r.stderr and "q" in r.stderr
    q = group.listen("percept/text")
    group.cli("inject", "percept/text", '{"kind": "text_command", "text": "hi"}')
    m = group.wait_for(lambda m: True, 5, inbox=q)
    assert m.payload.text == "hi"


def test_detach_ps_down_leaves_nothing(tmp_path):
    from isac_arch.testing import write_config

    # the agents holding the most (MuJoCo and its renderer, the SQLite file) and a light one
    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=["ltm", "actuator", "wms"])
    env = {**os.environ}
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "up", "--detach", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=180, env=env)
    assert r.returncode == 0, r.stderr
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "ps", "--json", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=30)
    st = json.loads(r.stdout)
    assert len(st["supervisors"]) == 1 and st["duplicated"] == []
    pids = [st["supervisors"][0]["supervisor_pid"]] + [a["pid"] for a in st["agents"]]
    assert all(a["alive"] for a in st["agents"])
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", "down", "--config", str(cfg)],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    time.sleep(0.5)
    assert [p for p in pids if psutil_free.exists(p)] == []


def test_ps_merges_the_supervisors_of_two_hosts(tmp_path):
    # two `isac up` on one machine, as on two hosts: the router's (--host local) and one that connects to it
    # (--host arm) with its own data directory; `isac ps` shows both, `up --detach` waits for its own
    from isac_arch.bench.blackboard import free_port
    from isac_arch.testing import write_config

    port = free_port()
    hosts = {"agents.ltm.host": "local", "agents.wms.host": "arm", "agents.stm.host": "any"}
    cfg_a = write_config(tmp_path / "a.toml", data_dir=tmp_path / "a", port=port, agents=["ltm", "wms", "stm"],
                         overrides=hosts)
    cfg_b = write_config(tmp_path / "b.toml", data_dir=tmp_path / "b", port=port, agents=["ltm", "wms", "stm"],
                         overrides=hosts)
    cli = [sys.executable, "-m", "isac_arch.cli.main"]
    try:
        r = subprocess.run(cli + ["up", "--detach", "--config", str(cfg_a), "--host", "local"],
                           capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        # the second host needs the group's credential: copied, as docs/multi-host.md says (copy2 keeps 0600)
        (tmp_path / "b").mkdir()
        shutil.copy2(tmp_path / "a" / "credential.json", tmp_path / "b" / "credential.json")
        r = subprocess.run(cli + ["up", "--detach", "--config", str(cfg_b), "--host", "arm",
                                  "--connect", f"tcp/127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stderr
        pid_b = json.loads((tmp_path / "b" / "group-isac.json").read_text())["pid"]
        assert f":{pid_b} (--host arm)" in r.stdout.replace("\n", "")  # it printed its own table
        st = json.loads(subprocess.run(cli + ["ps", "--json", "--config", str(cfg_a)], capture_output=True,
                                       text=True, timeout=30).stdout)
        assert [s["host"] for s in st["supervisors"]] == ["local", "arm"]  # the router's first
        assert st["supervisors"][1]["supervisor_pid"] == pid_b and st["supervisors"][0]["router"]
        by = sorted((a["name"], a["supervisor_pid"] == pid_b) for a in st["agents"])
        assert by == [("ltm", False), ("stm", False), ("stm", True), ("wms", True)]
        assert st["duplicated"] == ["stm"] and all(a["alive"] for a in st["agents"])
    finally:
        for cfg in (cfg_b, cfg_a):
            subprocess.run(cli + ["down", "--config", str(cfg)], capture_output=True, text=True, timeout=60)


def test_a_joint_vector_of_another_length_than_the_bodys_is_refused_by_the_agent_that_takes_it(group):
    # the count is checked where the message or the arguments are decoded, in the agent's own process: a rehearsal
    # asked from five joint angles of the six-joint arm is refused, naming both counts, and the arm is not moved
    t = np.linspace(0.0, 1.0, 11)
    r = group.request("rehearsal.query", "rehearse", {"q0": [0.0] * 5},
                      arrays={"t": t, "q": np.zeros((11, 5)), "tip": np.full((11, 3), np.nan)})
    assert not r.ok and "5 joint values, the group's body has 6 joints" in r.error, r.error
    q0 = np.asarray(group.request("actuator.query", "state").data["q"])
    errors = group.listen("error/**")
    group.inject_raw("cmd/actuator", json.dumps({
        "kind": "setpoint", "v": 1, "source": "x", "robot": group.cfg.robot, "t": 1.0, "seq": 0,
        "payload": {"q": [0.5] * 5}}).encode())
    m = group.wait_for(lambda m: m.env.kind == "error" and "the group's body has 6 joints" in m.payload.message, 20,
                       inbox=errors)
    assert m.payload.code == "bad_message" and m.env.source == "actuator"
    assert np.allclose(group.request("actuator.query", "state").data["q"], q0, atol=1e-6)  # the arm did not move
