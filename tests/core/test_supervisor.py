"""The supervisor: agents sharing a process, start-up by progress, a lean and event-driven supervisor.

Real groups (router, spawned processes, MuJoCo in the actuator's); no timed assertions.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

HERE = Path(__file__).parent
CLI = [sys.executable, "-m", "isac_arch.cli.main"]
#: what the supervisor must not carry (its agents do): shared objects and packages, as /proc/<pid>/maps names them
HEAVY = ("libmujoco", "/mujoco/", "pinocchio", "/scipy/", "/sklearn/", "/cv2/", "opencv")
SHARED = {"agents.ltm.process": "mem", "agents.wms.process": "mem", "agents.routine.process": "mem"}


def _heavy(pid: int) -> set[str]:
    maps = Path(f"/proc/{pid}/maps").read_text()
    return {h for h in HEAVY if h in maps}


def _ctxt_switches(pid: int) -> int:
    # the main thread's voluntary context switches: each sleep it wakes from is one
    for line in Path(f"/proc/{pid}/task/{pid}/status").read_text().splitlines():
        if line.startswith("voluntary_ctxt_switches:"):
            return int(line.split()[1])
    raise AssertionError("no voluntary_ctxt_switches")


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    from isac_arch.testing import running_group

    with running_group(tmp_path_factory.mktemp("shared"), agents=["ltm", "wms", "actuator", "routine"],
                       overrides=SHARED) as g:
        yield g


def test_agents_of_one_process_name_share_it_each_with_its_own_session_token_and_log(shared):
    st = shared.ps()
    by = {a["name"]: a for a in st["agents"]}
    assert all(a["alive"] and a["phase"] == "ready" for a in by.values())
    assert {by[n]["process"] for n in ("ltm", "wms", "routine")} == {"mem"} and by["actuator"]["process"] == "actuator"
    assert by["ltm"]["pid"] == by["wms"]["pid"] == by["routine"]["pid"] != by["actuator"]["pid"]
    assert [p["agents"] for p in st["processes"]] == [["ltm", "wms", "routine"], ["actuator"]]
    # each answers on its own keys, from the one process
    for n in ("ltm", "wms", "routine"):
        r = shared.request(f"{n}.query", "ping")
        assert r.ok and r.data["agent"] == n and r.data["pid"] == by[n]["pid"]
    # its own liveliness token each
    assert {"ltm", "wms", "routine", "actuator"} <= shared.bb.alive()
    # its own log file each, with its own records only
    logs = Path(shared.cfg.paths.data_dir) / "logs"
    for n in ("ltm", "wms", "routine"):
        text = (logs / f"{n}.log").read_text()
        assert f"[{n}] isac.agent: {n} up (pid {by[n]['pid']})" in text
        others = {"ltm", "wms", "routine"} - {n}
        assert not any(f"[{o}]" in text for o in others), (n, text[-2000:])


def test_the_supervisor_carries_no_agent_module_and_sleeps_until_something_happens(shared):
    sup = shared.ps()["supervisor_pid"]
    assert _heavy(sup) == set(), _heavy(sup)
    # the check itself sees them where they are: the actuator's process has MuJoCo (its physics; the routine
    # loop and the teachers load Pinocchio at their first use, not at rest)
    by = {a["name"]: a for a in shared.ps()["agents"]}
    assert "libmujoco" in _heavy(by["actuator"]["pid"])
    # nothing asked of it and no agent changing: its main thread does not wake (a 50 ms poller woke 40 times)
    before = _ctxt_switches(sup)
    time.sleep(2.0)
    assert _ctxt_switches(sup) - before <= 2


def test_a_shared_process_is_restarted_whole_and_each_of_its_agents_said_exited(shared):
    exited = shared.listen("event/agent_exited")
    old = shared.agent("wms")
    os.kill(old["pid"], signal.SIGKILL)  # the shared process of this test's group, by its pid
    said = set()
    while said != {"ltm", "wms", "routine"}:
        m = shared.wait_for(lambda m: m.payload.name == "agent_exited", 20, inbox=exited)
        said.add(m.payload.data["agent"])
        assert m.payload.data["process"] == "mem" and m.payload.data["exit_code"] == -signal.SIGKILL
    shared.wait_until(lambda: all(a["alive"] for a in shared.ps()["agents"]), 60, "the shared process back")
    new = {a["name"]: a for a in shared.ps()["agents"]}
    assert new["ltm"]["pid"] == new["wms"]["pid"] == new["routine"]["pid"] != old["pid"]
    assert new["wms"]["restarts"] == old["restarts"] + 1 and new["actuator"]["restarts"] == 0
    # `isac restart AGENT` restarts its process, with the agents it shares
    r = shared.cli("restart", "ltm")
    assert "restarted ltm" in r.stdout and "its process mem was restarted with wms, routine" in r.stdout, r.stdout
    shared.wait_until(lambda: all(a["alive"] for a in shared.ps()["agents"])
                      and shared.agent("wms")["pid"] != new["wms"]["pid"], 60, "restarted as asked")


def _up(tmp_path: Path, agents: dict, *extra: str, core: tuple[str, ...] = ("wms",)) -> subprocess.CompletedProcess:
    from isac_arch.testing import write_config

    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "data", agents=list(core),
                       overrides={f"agents.{n}": a for n, a in agents.items()})
    env = {**os.environ, "COLUMNS": "400", "PYTHONPATH": os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run(CLI + ["up", "--detach", "--config", str(cfg), *extra], capture_output=True, text=True,
                          env=env, timeout=600, cwd=tmp_path)


def test_up_detach_fails_at_an_agent_that_crashed_while_starting_naming_it_and_its_phase(tmp_path):
    r = _up(tmp_path, {"boom": {"module": "faulty_agent:CrashAgent"}})
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert lines[0].startswith("error: boom did not start: exited with 1 in phase connected: RuntimeError: boom in "
                               "setup (in phase connected): stopped the group"), lines
    assert not (tmp_path / "data" / "group-isac.json").exists()  # stopped: nothing left behind
    assert "boom ended by an exception" in (tmp_path / "data" / "logs" / "boom.log").read_text()


def test_up_detach_fails_at_an_agent_that_made_no_progress_for_the_stated_time(tmp_path):
    # --timeout is the start-up stall time (supervisor.start_stall_s) for this start: a setup that never ends.
    # (A guard, not a measure: long enough for the phases before the setup on a loaded machine)
    from isac_arch.testing import patience

    stall = 5 * patience()
    r = _up(tmp_path, {"slow": {"module": "faulty_agent:StallAgent", "restart": "never"}}, "--timeout", f"{stall:g}",
            core=())
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 1 and len(lines) == 1, r.stderr
    assert lines[0].startswith(f"error: slow did not start: no progress for {stall:g} s in phase connected; give it "
                               "longer with --timeout N: stopped the group"), lines
    assert not (tmp_path / "data" / "group-isac.json").exists()


def test_every_agent_is_checked_before_any_process_and_the_check_loads_nothing_here(tmp_path):
    # in a fresh interpreter: the group's constructor checks every class (a bad parameter is refused) and
    # imports none of the agents' modules (nor MuJoCo, Pinocchio, SciPy) into the supervisor's process
    from isac_arch.testing import write_config

    cfg = write_config(tmp_path / "c.toml", data_dir=tmp_path / "d", agents=["ltm", "actuator", "routine", "rehearsal"])
    code = f"""
import sys
from isac_arch.config import ConfigError, load_config
from isac_arch.supervisor import Group
g = Group(load_config({str(cfg)!r}, environ={{}}))
assert sorted(g.agents) == ['actuator', 'ltm', 'rehearsal', 'routine'] and g.agents['actuator'].keys['serves']
heavy = sorted(m for m in sys.modules if m.split('.')[0] in ('mujoco', 'pinocchio', 'scipy', 'sklearn', 'cv2')
               or (m.startswith('isac_arch.agents.') and not m.startswith('isac_arch.agents._'))
               or m.startswith('isac_arch.loops.'))  # (agents._args is the framework's: argument errors)
print('HEAVY', heavy)
sys.path.insert(0, {str(HERE)!r})
try:  # a skill's agent, whose parameter model only its class declares: checked in the child, refused here
    Group(load_config({str(cfg)!r}, environ={{'ISAC__AGENTS__GAIN__MODULE': 'params_agent:GainAgent',
                                             'ISAC__AGENTS__GAIN__PARAMS__GAIN': '11.0'}}))
except ConfigError as exc:
    print('REFUSED', exc)
"""
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "HEAVY []" in r.stdout, r.stdout
    assert "REFUSED agents.gain.params.gain: Input should be less than or equal to 10" in r.stdout, r.stdout
