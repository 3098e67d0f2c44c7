"""Operating the group as ROS 2 and dora users do (issue 15), on real groups: the multi-host example of
docs/multi-host.md as written (a brain host and an arm host, on loopback), a teaching session recorded to MCAP
across them, and that recording replayed into a fresh group without an arm, which learns the same model; a
command's story in the logs of both hosts, under its id (issue 27)."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from isac_arch.bench.blackboard import free_port
from isac_arch.blackboard import Blackboard
from isac_arch.config import load_config
from isac_arch.credential import GROUP_USER, as_user
from isac_arch.testing import patience, running_group

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
EXAMPLE = REPO / "docs" / "examples" / "multi-host.toml"


def _isac(*args: str, cwd: Path, env: dict[str, str], timeout: float = 180.0, check: bool = True,
          ) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *args], cwd=cwd, env=env, capture_output=True,
                       text=True, timeout=timeout * patience(), stdin=subprocess.DEVNULL)
    if check and r.returncode != 0:
        raise AssertionError(f"isac {' '.join(args)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
    return r


def _arrays(reply) -> dict[str, np.ndarray]:
    assert reply.ok, reply.error
    return {k: v.to_numpy() for k, v in reply.arrays.items()}


def _one_error_line(r: subprocess.CompletedProcess) -> str:
    lines = [ln for ln in r.stderr.strip().splitlines() if not ln.startswith("via ")]  # memory's way in
    assert r.returncode == 2 and len(lines) == 1 and lines[0].startswith("error: "), (r.returncode, r.stderr)
    assert "Traceback" not in r.stderr + r.stdout
    return lines[0]


def _down_leftovers(root: Path) -> None:
    # a failed or timed-out test must not leave a group running: SIGTERM the supervisors started in its folders
    # (found by their working directory: a group still starting has written no pidfile yet); each stops its
    # agents in order
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            title = (proc / "cmdline").read_bytes().split(b"\0")[0]
            cwd = Path(os.readlink(proc / "cwd").removesuffix(" (deleted)"))
        except OSError:
            continue
        if title.endswith(b":supervisor") and cwd.is_relative_to(root):
            try:
                os.kill(int(proc.name), signal.SIGTERM)
            except OSError:
                pass


def test_two_hosts_record_a_teaching_and_replay_it_into_a_fresh_group(tmp_path):
    brain, arm, elsewhere = tmp_path / "brain", tmp_path / "arm", tmp_path / "elsewhere"
    for d in (brain, arm, elsewhere):
        d.mkdir()
    shutil.copy(EXAMPLE, brain / "isac.toml")
    shutil.copy(EXAMPLE, arm / "isac.toml")
    port = free_port()
    # the registry of running groups in the test's own folder: another group on this machine is not ours
    env = {**os.environ, "ISAC_RUN_DIR": str(tmp_path / "run"), "COLUMNS": "200"}
    rec = tmp_path / "teaching.mcap"
    try:
        # the brain host, as the doc says (with the test's port: the example's 7447 may be taken here)
        wait = ["--timeout", str(60 * patience())]  # a guard: a loaded machine starts agents slowly
        r = _isac("up", "--detach", "--config", "isac.toml", "--host", "local", "--port", str(port), *wait,
                  cwd=brain, env=env)
        for name in ("ltm", "stm", "wms", "goal", "executive", "rehearsal"):
            assert f" {name} " in r.stdout, r.stdout
        assert " actuator " not in r.stdout, r.stdout
        # the arm host: the group's login (credential, TLS certificate) carried over first, then it joins the
        # brain's router over TLS (the example listens on tls/)
        _isac("export", str(tmp_path / "arm.login"), "--config", "isac.toml", cwd=brain, env=env)
        _isac("import", str(tmp_path / "arm.login"), "--config", "isac.toml", cwd=arm, env=env)
        _isac("up", "--detach", "--config", "isac.toml", "--host", "arm", "--connect", f"tls/127.0.0.1:{port}",
              *wait, cwd=arm, env=env)
        ps = json.loads(_isac("ps", "--json", "--port", str(port), cwd=brain, env=env).stdout)
        assert len(ps["supervisors"]) == 2 and not ps["duplicated"], ps
        assert sorted(a["name"] for a in ps["agents"] if a["alive"]) == sorted(
            ["ltm", "stm", "wms", "goal", "speech", "executive", "rehearsal", "actuator", "routine", "encoder"]), ps

        # the live keys (the arm's streams from the arm host), a query op by name, the graph, JSON Lines
        topics = json.loads(_isac("topics", "-d", "1", "--json", "--port", str(port), cwd=brain, env=env).stdout)
        streams = {t["key"]: t for t in topics["keys"]}
        assert streams["sensor/joint_state"]["publishers"] == ["actuator"], streams
        assert streams["sensor/joint_state"]["rate_hz"] > 0 and streams["percept/joint_state"]["rate_hz"] > 0
        parsed = json.loads(_isac("call", "goal", "parse", '{"text": "wave hello"}', "--port", str(port), cwd=brain,
                                  env=env).stdout)
        assert parsed["data"]["goals"][0]["object"] == "wave", parsed
        dot = _isac("graph", "--dot", "--port", str(port), cwd=brain, env=env).stdout
        assert all(f'"{a}" [shape=box' in dot for a in ("ltm", "executive", "actuator", "encoder")), dot
        text = _isac("graph", "--port", str(port), cwd=brain, env=env).stdout  # the running group's, both hosts
        assert "reactive loop" in text and "-> cmd/actuator           -> actuator" in text, text
        # a key by the name `ps --wide` and `graph` once showed (issue 27): the same key as sensor/force
        # on the arm host the CLI talks through the host's own router (the supervisor registered its socket)
        lines = _isac("watch", "sensor.force", "--count", "3", "--json", cwd=arm,
                      env=env).stdout.splitlines()
        assert len(lines) == 3 and all(json.loads(ln)["kind"] == "force" for ln in lines), lines
        # the brain's port is remembered for its folder: a plain verb there finds the group (issue 27)
        assert " executive " in _isac("ps", cwd=brain, env=env).stdout

        # record everything while a wave is taught through the arm of the other host (the gesture skill: its
        # model is learned from the joint angles alone, whatever the writing skill's recogniser reads)
        recorder = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "record", str(rec), "--port",
                                     str(port)], cwd=brain, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    text=True, stdin=subprocess.DEVNULL)
        assert recorder.stderr.readline().startswith("recording isac/isac/**"), "the recorder did not start"
        taught = json.loads(_isac("teach", "wave", "--json", "--port", str(port), cwd=brain, env=env).stdout)
        recorder.send_signal(signal.SIGINT)
        out, _ = recorder.communicate(timeout=60 * patience())
        assert recorder.returncode == 0 and "lost 0" in out, out
        assert taught["result"] == "model_learned" and taught["label"] == "wave", taught
        model_a = taught["model"]

        # the learned model's label is checked against the skill's lexicon (the entry is left as it was)
        line = _one_error_line(_isac("memory", "relabel", model_a, "banana", "--port", str(port), cwd=brain,
                                     env=env, check=False))
        assert "'banana' is not something skill 'gesture' knows: its labels are wave, circle" in line, line
        cfg = load_config(brain / "isac.toml", port=port)
        cfg = cfg.model_copy(update={"paths": cfg.paths.model_copy(update={"data_dir": str(brain / "isac-data")})})
        with Blackboard.connect(as_user(cfg, GROUP_USER), source="test", role="client") as bb:
            model_arrays_a, episode_arrays_a = (_arrays(bb.request(bb.key("ltm.query"), "get", {"id": i}, timeout=30))
                                                for i in (model_a, taught["episode"]))

        # issue 27: the logs tell the story of one command, across agents and hosts, under its id
        _isac("teach", "1", "--json", "--port", str(port), cwd=brain, env=env)
        said = json.loads(_isac("say", "write one", "--json", "--port", str(port), cwd=brain, env=env).stdout)
        rid = said["payload"]["request_id"]
        assert said["payload"]["data"].get("ok", True), said
        on_arm = _isac("logs", "--req", rid, cwd=arm, env=env).stdout.splitlines()
        assert on_arm and all(f"[req {rid}]" in ln for ln in on_arm), on_arm
        assert any("[routine]" in ln and "started" in ln for ln in on_arm), on_arm
        assert any("[routine]" in ln and "ended ok" in ln and "tracking RMS" in ln for ln in on_arm), on_arm
        assert any("[actuator]" in ln and "reference of execution" in ln for ln in on_arm), on_arm
        assert _isac("logs", "--req", "last", cwd=arm, env=env).stdout.splitlines() == on_arm
        # an unknown word of 1,900 characters is refused, and cut wherever it is logged
        r = _isac("say", "write " + "x" * 1900, "--port", str(port), cwd=brain, env=env, check=False)
        assert r.returncode == 1 and "x" * 200 not in r.stdout, r.stdout[:500]
        for log in [*(brain / "isac-data" / "logs").glob("*.log"), *(arm / "isac-data" / "logs").glob("*.log")]:
            assert "x" * 200 not in log.read_text(errors="replace"), log

        # each agent's own log, on its host; the merged view of the brain's
        assert "[encoder]" in _isac("logs", "encoder", cwd=arm, env=env).stdout
        merged = _isac("logs", "--all", cwd=brain, env=env).stdout
        assert "[supervisor]" in merged and "[executive]" in merged, merged[-2000:]

        # down: the arm host's from its folder; the brain's from any folder (found through the registry)
        _isac("down", cwd=arm, env=env)
        assert "stopped" in _isac("down", "--port", str(port), cwd=elsewhere, env=env).stdout
    finally:
        _down_leftovers(tmp_path)

    info = json.loads(_isac("replay", str(rec), "--info", "--json", cwd=tmp_path, env=env).stdout)
    chans = {c["key"]: c for c in info["channels"]}
    assert chans["isac/isac/sensor/joint_state"]["schema"] == "isac.joint_state", chans

    # a fresh group without the arm: the replay plays the arm's part (its samples and teaching events), and
    # the fresh encoder, LTM and executive store and learn the same demonstration again
    with running_group(tmp_path / "fresh", agents=["ltm", "encoder", "executive"]) as g:
        learned = g.listen("event/model_learned")
        r = g.cli("replay", str(rec), "--json")
        st = json.loads(r.stdout)
        assert st["skipped_live"].get("encoder") and st["skipped_live"].get("executive"), st
        ev = g.wait_for(lambda m: True, 120, inbox=learned)
        assert ev.payload.data["label"] == "wave", ev.payload.data
        model_b = ev.payload.data["model"]
        model_arrays_b, episode_arrays_b = (_arrays(g.request("ltm.query", "get", {"id": i}, timeout=30))
                                            for i in (model_b, ev.payload.data["episode"]))
    # the same samples were recorded: the demonstration is the same one, and so is what was learned from it
    for a, b in ((episode_arrays_a, episode_arrays_b), (model_arrays_a, model_arrays_b)):
        assert sorted(a) == sorted(b) and a, (sorted(a), sorted(b))
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
