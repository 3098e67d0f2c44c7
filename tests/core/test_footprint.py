"""The footprint benchmark's measures (``isac bench footprint``): its /proc readers on real processes, the
import check in a fresh interpreter, the grouping of agents by process, and the goals its rows judge."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from isac_arch.bench import footprint as fp
from isac_arch.bench.registry import core_benchmarks, missed

BUSY = "import sys; sum(i * i for i in range(3_000_000)); print('ready', flush=True); sys.stdin.read()"


@pytest.fixture
def child():
    """A Python process that has burnt some CPU and waits on its stdin."""
    p = subprocess.Popen([sys.executable, "-c", BUSY], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ready"
    yield p
    p.stdin.close()
    p.wait(10)


def test_cpu_and_pss_are_read_from_a_real_process(child):
    cpu = fp.cpu_seconds(child.pid)
    assert cpu > 0.0  # it computed before it said ready
    assert fp.cpu_seconds(child.pid) >= cpu  # CPU time only grows
    pss = fp.pss_mb(child.pid)
    rss_kb = next(int(ln.split()[1]) for ln in open(f"/proc/{child.pid}/status") if ln.startswith("VmRSS:"))
    assert 1.0 < pss <= rss_kb / 1024.0 + 1e-9  # an interpreter is more than a MB; PSS never exceeds RSS
    assert fp.parent_pid(child.pid) == os.getpid()
    assert child.pid in fp.descendants(os.getpid())
    assert fp.heavy_mapped(child.pid) == []


def test_a_heavy_library_is_seen_in_the_maps_of_the_process_that_loads_it():
    p = subprocess.Popen([sys.executable, "-c", "import mujoco, sys; print('ready', flush=True); sys.stdin.read()"],
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        assert "mujoco" in fp.heavy_mapped(p.pid)
    finally:
        p.stdin.close()
        p.wait(10)


def test_a_modules_import_is_timed_and_its_heavy_modules_named():
    light = fp.module_import("wave")  # not imported at start-up, nor by the check itself
    assert light["heavy"] == [] and light["import_s"] > 0 and light["importtime_s"] > 0
    heavy = fp.module_import("isac_arch.body.physics:BodyPhysics")
    assert "mujoco" in heavy["heavy"]
    assert "mujoco" in [name for name, _ in heavy["largest"]]
    assert "error" in fp.module_import("isac_arch.no_such_module")


def test_agents_sharing_a_process_share_a_row_and_children_get_their_own(child):
    me = os.getpid()
    ps = {"agents": [{"name": "wms", "pid": me}, {"name": "ltm", "pid": me}, {"name": "goal", "pid": None}]}
    procs = fp._processes(ps, supervisor_pid=me)
    agents_rows = [p for p in procs if p["kind"] == "agents"]
    assert [(p["pid"], p["agents"]) for p in agents_rows] == [(me, ["wms", "ltm"])]
    assert agents_rows[0]["name"] == "wms+ltm"
    kids = [p for p in procs if p["kind"] == "child"]
    assert child.pid in {p["pid"] for p in kids}  # the fixture's process, under the supervisor's row
    assert len({p["pid"] for p in procs} - {me}) == len(kids)  # every process once


def _result(cpu: float, pss: float, warm: list[float], lost: list[str] | None = None) -> dict:
    procs = [{"pid": 1, "name": "supervisor", "agents": [], "kind": "supervisor", "cpu_pct": cpu, "pss_mb": pss,
              "heavy": []}]
    return {"idle_s": 30.0, "processes": procs, "total_cpu_pct": cpu, "total_pss_mb": pss, "ready_warm_s": warm,
            "ready_warm_p50_s": sorted(warm)[len(warm) // 2], "ready_cold_s": 9.0, "cold_cache_dropped": False,
            "cold_cache_note": "not permitted", "processes_lost": lost or [],
            "imports": {"ltm": {"module": "m:C", "import_s": 0.3, "importtime_s": 0.28, "heavy": ["scipy"],
                                "largest": []}}}


def test_the_rows_judge_the_three_goals():
    ok = fp.rows(_result(4.9, 399.0, [4.0, 4.5, 6.0]))
    assert missed(ok) == []
    assert sum(r.met is not None for r in ok) == 3
    bad = fp.rows(_result(5.1, 401.0, [5.5, 6.0, 4.0]))
    assert [r.figure for r in missed(bad)] == [r.figure for r in ok if r.met is not None]
    lost = fp.rows(_result(1.0, 100.0, [1.0], lost=["goal"]))  # a process gone during the window: not at rest
    assert {r.figure for r in missed(lost)} >= {"group at rest: CPU, all processes",
                                                "processes that exited during the measure"}
    assert any("heavy: scipy" in r.value for r in ok)  # the import check is printed


def test_it_is_a_core_benchmark_with_a_picture():
    b = next(b for b in core_benchmarks() if b.name == "footprint")
    assert b.defaults["idle_s"] == 30.0 and b.plots is not None
    pytest.importorskip("matplotlib")
    figs = b.plots(_result(3.0, 300.0, [2.0]))
    assert set(figs) == {"footprint"}
