"""Every agent process is forked from one fork server (issue 26).

By default the server has imported the framework only, and each process maps only what its agents loaded
(tests/core/test_lean_imports.py checks that). With ``supervisor.fork_server_preload = "shared"`` it has also
imported what the agents declare as ``shared_imports`` (the arm, the routine loop, the rehearsal and the executive:
NumPy, SciPy's interpolation, Pinocchio, MuJoCo), whose memory every process then shares; at rest no process maps a
heavy library the server has not (scikit-learn, OpenCV, OpenGL come with work, in the process that does it).
``supervisor.fork_server = false``: every process a fresh interpreter. Real groups; the process tree and the maps
read from ``/proc``.
"""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import pytest

from isac_arch.bench.footprint import heavy_mapped, parent_pid
from isac_arch.testing import patience, running_group

pytestmark = pytest.mark.slow


def _cmdline(pid: int) -> str:
    return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")


def _pids(g) -> dict[str, int]:
    return {a["process"]: a["pid"] for a in g.ps()["agents"] if a.get("pid")}


def _restarted(g, process: str, old: int) -> int:
    deadline = time.monotonic() + 60 * patience()
    while time.monotonic() < deadline:
        ps = g.ps()
        pid = _pids(g).get(process)
        if pid and pid != old and all(a["alive"] for a in ps["agents"]):
            return pid
        time.sleep(0.2)
    raise AssertionError(f"{process} was not restarted: {g.ps()}")


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="the maps are read from /proc")
def test_with_shared_imports_every_process_shares_the_servers_libraries_and_loads_none_of_its_own(tmp_path):
    with running_group(tmp_path, overrides={"supervisor.fork_server_preload": "shared"}) as g:
        sup = g.ps()["supervisor_pid"]
        pids = _pids(g)
        server = parent_pid(pids["actuator"])
        assert server != sup and parent_pid(server) == sup
        assert "fork-server" in _cmdline(server) or "forkserver" in _cmdline(server), _cmdline(server)
        for process in ("actuator", "motion", "deliberation", "mind"):
            assert parent_pid(pids[process]) == server, process
        assert {"mujoco", "pinocchio", "scipy"} <= set(heavy_mapped(server)), heavy_mapped(server)
        assert not {"sklearn", "cv2", "opengl"} & set(heavy_mapped(server)), heavy_mapped(server)
        # at rest a forked process maps what the server imported, and nothing of its own (no learning stack)
        for process in ("actuator", "motion", "deliberation", "mind"):
            assert set(heavy_mapped(pids[process])) <= set(heavy_mapped(server)), process
        # a forked process that dies is forked again, from the same server, and works
        os.kill(pids["actuator"], signal.SIGKILL)
        new = _restarted(g, "actuator", pids["actuator"])
        assert parent_pid(new) == server
        assert g.request("actuator.query", "ping").ok


def test_without_the_fork_server_every_process_is_the_supervisors_child(tmp_path):
    with running_group(tmp_path, overrides={"supervisor.fork_server": False}) as g:
        sup = g.ps()["supervisor_pid"]
        pids = _pids(g)
        assert {parent_pid(p) for p in pids.values()} == {sup}, pids
        assert not any("forkserver" in _cmdline(p) for p in pids.values())
