"""Brain and arm on two network hosts (issue 29): two network namespaces joined by a veth pair
(isac_arch/testing_hosts.py), the shipped example docs/examples/multi-host.toml on both, the arm host joining over
TLS. What crosses the link is encrypted, the control loop stays on the arm host, a link cut mid-stroke is a fault
answered on the brain side, and the hosts rejoin without a restart. Everything through the CLI, as a user would."""

from __future__ import annotations

import json
import random
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from isac_arch.messages import JointState, Setpoint, encode_payload
from isac_arch.testing import patience
from isac_arch.testing_hosts import BRAIN_ADDR, TestHosts, hosts_unavailable

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "docs" / "examples" / "multi-host.toml"
PORT = 7974
WHY = hosts_unavailable()
if WHY is None and shutil.which("tcpdump") is None:
    WHY = "tcpdump is not installed (scripts/system-deps.sh installs it)"


def _isac(hosts: TestHosts, host: str, *args: str, check: bool = True, timeout: float = 180.0):
    return hosts.run(host, [sys.executable, "-m", "isac_arch.cli.main", *args, "--config", "multi-host.toml"], check=check,
                     timeout=timeout * patience())


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    if WHY:
        pytest.skip(WHY)
    root = tmp_path_factory.mktemp("hosts")
    with TestHosts(root) as h:
        for name in ("brain", "arm"):
            shutil.copy(EXAMPLE, h[name].folder / "multi-host.toml")
        try:
            # as docs/multi-host.md says: the brain host, its login carried to the arm host, the arm host joining
            _isac(h, "brain", "up", "--detach", "--host", "local", "--port", str(PORT))
            _isac(h, "brain", "export", str(root / "arm.login"))
            _isac(h, "arm", "import", str(root / "arm.login"))
            _isac(h, "arm", "up", "--detach", "--host", "arm", "--connect", f"tls/{BRAIN_ADDR}:{PORT}")
            yield h
        finally:
            _isac(h, "arm", "down", check=False)
            _isac(h, "brain", "down", "--port", str(PORT), check=False)


def _link_bytes(h: TestHosts) -> int:
    b = h["brain"]
    out = subprocess.run(["ip", "-n", b.netns, "-s", "-j", "link", "show", "dev", b.veth], capture_output=True,
                         text=True, check=True).stdout
    st = json.loads(out)[0]["stats64"]
    return int(st["rx"]["bytes"]) + int(st["tx"]["bytes"])


def _say(h: TestHosts, text: str) -> dict:
    """The response's data (``ok``, ``text``, ``results``); `isac say` exits 1 when it is not ok."""
    r = _isac(h, "brain", "say", text, "--json", "--port", str(PORT), check=False)
    return json.loads(r.stdout)["payload"]["data"]


def test_teaching_and_writing_across_the_link_encrypted_and_the_control_loop_local(hosts, tmp_path):
    h = hosts
    ps = json.loads(_isac(h, "brain", "ps", "--json", "--port", str(PORT)).stdout)
    assert len(ps["supervisors"]) == 2 and all(a["alive"] for a in ps["agents"]), ps
    assert sorted(a["name"] for a in ps["agents"] if a["host"] == "arm") == ["actuator", "encoder", "routine"]
    # the control loop's threads asked the OS for the example's priority, and got it (root here)
    for agent in ("actuator", "routine"):
        assert f"{agent}: its loop runs at SCHED_FIFO 10" in (h["arm"].data_dir / "logs" / f"{agent}.log").read_text()
    pcap = tmp_path / "link.pcap"
    with h.capture(pcap):
        taught = json.loads(_isac(h, "brain", "teach", "6", "--json", "--port", str(PORT)).stdout)
        assert taught["result"] == "model_learned" and taught["label"] == "6", taught
        # the execution's start and end, as the arm host's own router sees them
        first, done = (_watch(h, "arm", key) for key in ("cmd/actuator", "event/execution_done"))
        say = _say_later(h, "write six")
        first.communicate(timeout=120 * patience())
        start = _link_bytes(h)
        done.communicate(timeout=120 * patience())
        end = _link_bytes(h)
        said = _answer(say)
    assert said["ok"], said
    # the link carried the work (TLS records) but none of it in the clear: no key, no message, no field name
    wire = pcap.read_bytes()
    assert len(wire) > 20_000
    for clear in (b"isac/isac", b"joint_state", b"sensor/", b"cmd/actuator", b'"kind"', b'"source"', b"write six",
                  b"actuator", b"encoder", b"setpoint", b"isac-group", b"isac-agent"):
        assert clear not in wire, clear
    # the 500 Hz loop stayed on the arm host: while the arm wrote, the link carried less than half of what the
    # routine loop's setpoints and the actuator's joint states alone would have been (one of each per 2 ms, counted
    # without any framing). Measured: about 54 kB/s (the encoder's percepts to the brain's short-term memory, 100 Hz
    # of joint states and of forces, with TCP and TLS framing and their acknowledgements) against 179 kB/s
    step = len(encode_payload(Setpoint(q=[0.1] * 6, qd=[0.0] * 6), source="routine", robot="isac", seq=1)) + len(
        encode_payload(JointState(q=[0.1] * 6, qd=[0.0] * 6, t_sim=1.0), source="actuator", robot="isac", seq=1))
    written_s = sum(float(r["duration_s"]) for r in said["results"] if r.get("duration_s"))
    assert written_s > 0.5, said
    assert end - start < 0.5 * written_s * 500 * step, (end - start, written_s, step)


def _watch(h: TestHosts, host: str, key: str) -> subprocess.Popen:
    return h.popen(host, [sys.executable, "-m", "isac_arch.cli.main", "watch", key, "--count", "1", "--config",
                          "multi-host.toml"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _say_later(h: TestHosts, text: str) -> subprocess.Popen:
    return h.popen("brain", [sys.executable, "-m", "isac_arch.cli.main", "say", text, "--json", "--port", str(PORT),
                             "--config", "multi-host.toml"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _answer(say: subprocess.Popen) -> dict:
    out, err = say.communicate(timeout=180 * patience())
    assert out.strip(), err
    return json.loads(out)["payload"]["data"]


def test_a_link_cut_mid_stroke_is_a_fault_and_the_hosts_rejoin(hosts):
    h = hosts
    n_before = _ltm_count(h)
    # the arm host sees the first setpoint of the stroke on its own router; the cut comes a random moment later
    watch = _watch(h, "arm", "cmd/actuator")
    say = _say_later(h, "write six")
    watch.communicate(timeout=120 * patience())
    time.sleep(random.Random(29).uniform(0.2, 1.0))
    h.cut()
    cut_at = time.monotonic()
    r = _answer(say)
    answered_s = time.monotonic() - cut_at
    assert not r["ok"], r
    assert re.search(r"routine|actuator", r["text"]), r
    assert answered_s < 5.0 * patience(), answered_s  # a guard, not the measure: isac bench hosts measures it
    # the arm host, alone: it finishes the plan it holds, then moves no more
    q0 = _q(h)
    time.sleep(2.0)
    q1 = _q(h)
    h.restore()
    assert max(abs(a - b) for a, b in zip(q0, q1)) <= 1e-3
    # the hosts rejoin without a restart; nothing acknowledged is lost from long-term memory; the next command works
    deadline = time.monotonic() + 60 * patience()
    while time.monotonic() < deadline:
        ps = json.loads(_isac(h, "brain", "ps", "--json", "--port", str(PORT)).stdout)
        if len(ps["supervisors"]) == 2 and all(a["alive"] for a in ps["agents"]):
            break
        time.sleep(0.5)
    else:
        raise AssertionError(f"the hosts did not rejoin: {ps}")
    assert all(a["restarts"] == 0 for a in ps["agents"]), ps
    assert _ltm_count(h) >= n_before
    assert _say(h, "write six")["ok"]


def _q(h: TestHosts) -> list[float]:
    r = _isac(h, "arm", "call", "actuator", "state")
    return json.loads(r.stdout)["data"]["q"]


def _ltm_count(h: TestHosts) -> int:
    r = _isac(h, "brain", "call", "ltm", "count", "--port", str(PORT))
    return int(json.loads(r.stdout)["data"]["count"])


def test_the_observers_login_reads_but_moves_nothing_and_deletes_nothing(hosts, tmp_path):
    # an observer on the arm host, with its own folder and the observer's login only, joining the brain's router
    h = hosts
    obs = h["arm"].folder / "observer"
    obs.mkdir()
    shutil.copy(EXAMPLE, obs / "multi-host.toml")
    _isac(h, "brain", "export", str(tmp_path / "observer.login"), "--login", "observer")
    env = {"ISAC__PATHS__DATA_DIR": str(obs / "isac-data"), "ISAC__ZENOH__MODE": "connect",
           "ISAC__ZENOH__CONNECT": json.dumps([f"tls/{BRAIN_ADDR}:{PORT}"])}
    cli = [sys.executable, "-m", "isac_arch.cli.main"]
    h.run("arm", [*cli, "import", str(tmp_path / "observer.login"), "--config", str(obs / "multi-host.toml")],
          env=env)
    entries = json.loads(_isac(h, "brain", "call", "ltm", "list", "{}", "--port", str(PORT)).stdout)["data"]
    victim = entries[-1]["id"]
    n_before, q_before = len(entries), _q(h)
    # it reads: the arm's joint states, across the link
    r = h.run("arm", [*cli, "watch", "sensor/joint_state", "--count", "2", "--json", "--config",
                      str(obs / "multi-host.toml")], env=env, timeout=60 * patience())
    assert [json.loads(ln)["kind"] for ln in r.stdout.splitlines()] == ["joint_state"] * 2, r.stdout
    # every verb that would act, at once (each waits for an answer that never comes: the router drops the message)
    acts = {
        "say": ["say", "write six", "--timeout", "5"],
        "teach": ["teach", "6"],
        "reset": ["reset"],
        "restart": ["restart", "executive"],
        "stop": ["call", "group", "stop", "--timeout", "5"],
        "inject": ["inject", "percept/text", '{"kind": "text_command", "text": "write six"}'],
        "relabel": ["memory", "relabel", victim, "7"],
        "rm": ["memory", "rm", victim, "--yes"],
        "ltm-delete": ["call", "ltm", "delete", json.dumps({"id": victim}), "--timeout", "5"],
    }
    procs = {name: h.popen("arm", [*cli, *argv, "--config", str(obs / "multi-host.toml")], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name, argv in acts.items()}
    results = {name: (p.communicate(timeout=120 * patience()), p.returncode) for name, p in procs.items()}
    for name, ((out, err), code) in results.items():
        if name == "inject":  # a publication is not answered: the router drops it, the CLI cannot know
            continue
        assert code != 0 and "Traceback" not in err, (name, out, err)
    # nothing moved, nothing was deleted or relabelled, nobody was restarted or stopped, no command was taken
    assert max(abs(a - b) for a, b in zip(q_before, _q(h))) <= 1e-6
    after = json.loads(_isac(h, "brain", "call", "ltm", "list", "{}", "--port", str(PORT)).stdout)["data"]
    assert len(after) == n_before and [e for e in after if e["id"] == victim] == [entries[-1]]
    ps = json.loads(_isac(h, "brain", "ps", "--json", "--port", str(PORT)).stdout)
    assert len(ps["supervisors"]) == 2 and all(a["alive"] and a["restarts"] == 0 for a in ps["agents"]), ps
