"""Benchmark: what the group costs while it waits (``isac bench footprint``, issue #26).

A real group of every configured agent (its own data directory and free port, as ``isac up`` runs it) is
started from a fresh data directory (*cold*: the kernel's file cache dropped first when this process may,
and said whether it was), then ``warm`` more times in the same directory; the time to ready is from the start
command (``python -m isac_arch.cli.main up``) to the supervisor's ``ps`` answering every agent alive (and
each agent's, to the first ``ps`` that said it alive). The last warm group is left ``settle_s`` to come to
rest, then measured for ``idle_s``:

- CPU: each process's user + system time from ``/proc/<pid>/stat`` over the window, as a share of one core;
- memory: each process's PSS from ``/proc/<pid>/smaps_rollup`` (shared memory divided among the processes
  that map them, so the sum is what the group costs the machine);
- what each process carries: the heavy native libraries mapped in it (``/proc/<pid>/maps``: MuJoCo,
  Pinocchio, scikit-learn, SciPy, OpenCV).

Processes are the supervisor (with the router inside), each agent process (found by pid in the group's
``ps``: agents that share a process by configuration share a row), and their children (the speech agent's
decoder, a multiprocessing helper), each on a row of its own.

After the window, the rehearsal agent (which makes its private simulation at its first rehearsal) is asked
three rehearsals of a 0.5 s hold: what the first costs beside the next, and its PSS before and after.

Then, with ``taught`` > 0, the group works as a person would have it work: ``taught`` items taught through
the arm (the items of the first installed teacher that gives an example task, in turn: the teacher's hand
moves the simulated arm, the encoder cuts the demonstration, the executive learns and labels a model, LTM
stores it) and the teacher's example command given and carried out; then it is left ``settle_s`` and measured
at rest again, every process as above (the goal: at most :data:`PSS_TAUGHT_GOAL_MB` after
:data:`TAUGHT_FOR_GOAL` models).

Before the group starts, each agent's module is imported in a fresh interpreter (``python -X importtime``):
its import time, and which heavy modules (those above and pytesseract) the import alone loads, which is
what the supervisor pays for checking the agents' classes.
"""

from __future__ import annotations

import json
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from .table import Row, at_most

__all__ = ["HEAVY", "bench_footprint", "cpu_seconds", "pss_mb", "heavy_mapped", "descendants", "module_import",
           "drop_file_cache", "rows", "plots", "IDLE_CPU_GOAL_PCT", "PSS_GOAL_MB", "READY_GOAL_S"]

#: modules an agent should carry only if it uses them (issue #26)
HEAVY = ("mujoco", "pinocchio", "sklearn", "scipy", "cv2", "pytesseract")
#: how a heavy module shows in a live process: a path fragment of the native libraries it maps
#: (pytesseract is pure Python and maps none: only the import check sees it)
HEAVY_LIBS = {
    "mujoco": ("/mujoco/", "libmujoco"),
    "pinocchio": ("/pinocchio/", "libpinocchio"),
    "sklearn": ("/sklearn/", "scikit_learn.libs"),
    "scipy": ("/scipy/", "scipy.libs"),
    "cv2": ("/cv2/", "opencv_python"),
    # MuJoCo's OpenGL for offscreen pictures (OSMesa and its LLVM: 64 MB), loaded at MuJoCo's import unless
    # MUJOCO_GL says disable: only a process with an agent that renders should map it
    "opengl": ("libOSMesa", "libLLVM", "libEGL", "libGLX"),
}

IDLE_CPU_GOAL_PCT = 5.0   # the group at rest, all processes: % of one core
PSS_GOAL_MB = 400.0       # the group at rest, all processes
PSS_TAUGHT_GOAL_MB = 500.0  # the same, after 100 models taught and a command written
TAUGHT_FOR_GOAL = 100
READY_GOAL_S = 5.0        # start command to every agent alive, p50 of the warm starts

_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


# -- what /proc says of one process --------------------------------------------------------------------------
def _stat_fields(pid: int) -> list[str]:
    """The fields of ``/proc/<pid>/stat`` after the command name (which may hold spaces and parentheses)."""
    raw = Path(f"/proc/{pid}/stat").read_text()
    return raw[raw.rindex(")") + 2:].split()


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds the process has used (all its threads; not its children)."""
    f = _stat_fields(pid)  # f[0] is field 3 (state): utime, stime are fields 14, 15
    return (int(f[11]) + int(f[12])) / _CLK_TCK


def parent_pid(pid: int) -> int:
    return int(_stat_fields(pid)[1])


def pss_mb(pid: int) -> float:
    """The process's proportional set size (``/proc/<pid>/smaps_rollup``), in MB (2^20 bytes)."""
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
        if line.startswith("Pss:"):
            return int(line.split()[1]) / 1024.0
    raise OSError(f"no Pss line in /proc/{pid}/smaps_rollup")


def heavy_mapped(pid: int) -> list[str]:
    """The heavy modules (:data:`HEAVY_LIBS`) whose native libraries the process maps."""
    try:
        paths = {line.split(None, 5)[5] for line in Path(f"/proc/{pid}/maps").read_text().splitlines()
                 if len(line.split(None, 5)) == 6}
    except OSError:
        return []
    return sorted(m for m, frags in HEAVY_LIBS.items() if any(f in p for p in paths for f in frags))


def descendants(pid: int) -> list[int]:
    """Every live process below ``pid`` (children, their children...), from ``/proc``."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                kids.setdefault(parent_pid(int(d)), []).append(int(d))
            except (OSError, ValueError, IndexError):
                continue  # gone meanwhile
    out, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return sorted(out)


def _comm(pid: int) -> str:
    """What a child process is: multiprocessing's helpers by their role, else the kernel's command name."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        comm = Path(f"/proc/{pid}/comm").read_text().strip()
    except OSError:
        return "?"
    if "resource_tracker" in cmdline:
        return "resource tracker"
    if "fork-server" in cmdline or "multiprocessing.forkserver" in cmdline:
        return "fork server"
    if "multiprocessing.spawn" in cmdline or "spawn_main" in cmdline:
        return "spawned process"
    return comm


def drop_file_cache() -> str | None:
    """Drop the kernel's clean file cache (``/proc/sys/vm/drop_caches``); None if done, else why not."""
    try:
        os.sync()
        Path("/proc/sys/vm/drop_caches").write_text("1\n")
        return None
    except OSError as exc:
        return f"not permitted ({exc.strerror or exc})"


# -- an agent's module, imported alone -----------------------------------------------------------------------
_IMPORTTIME = re.compile(r"^import time:\s+(\d+) \|\s+(\d+) \| ( *)(\S+)")


def module_import(module: str, python: str = sys.executable) -> dict[str, Any]:
    """Import ``module`` (``pkg.mod`` or ``pkg.mod:Class``) in a fresh interpreter with ``-X importtime``.

    Returns ``import_s`` (the import's wall time, in the child), ``importtime_s`` (the sum of what
    ``-X importtime`` counts for it), ``heavy`` (the :data:`HEAVY` modules in ``sys.modules`` after it) and
    ``largest`` (the five packages, other than the module's own, whose import cost it most: ``[name, seconds]``,
    as ``-X importtime`` counts them where the package is first entered).
    """
    mod = module.split(":")[0]
    code = ("import importlib, json, sys, time\n"
            "sys.stderr.write('@@import\\n'); sys.stderr.flush()\n"
            f"t = time.perf_counter(); importlib.import_module({mod!r}); dt = time.perf_counter() - t\n"
            f"print(json.dumps({{'s': dt, 'heavy': sorted(m for m in {HEAVY!r} if m in sys.modules)}}))\n")
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    r = subprocess.run([python, "-X", "importtime", "-c", code], capture_output=True, text=True, timeout=120,
                       env=env)
    if r.returncode != 0:
        tail = r.stderr.strip().splitlines()[-1:] or ["?"]
        return {"error": f"import {mod} failed: {tail[0]}"}
    out = json.loads(r.stdout.strip().splitlines()[-1])
    lines = [m for m in map(_IMPORTTIME.match, r.stderr.split("@@import\n", 1)[-1].splitlines()) if m]
    own = mod.split(".")[0]
    total_us, by_package = 0, {}
    stack: list[tuple[int, str]] = []  # the lines come children first: walked backwards, a line's parent is above
    for m in reversed(lines):
        cum, depth, name = int(m.group(2)), len(m.group(3)) // 2, m.group(4)
        while stack and stack[-1][0] >= depth:
            stack.pop()
        parent = stack[-1][1] if stack else None
        stack.append((depth, name))
        if depth == 0:
            total_us += cum
        top = name.split(".")[0]
        if top != own and (parent is None or parent.split(".")[0] != top):  # where a package is entered
            by_package[top] = by_package.get(top, 0) + cum
    largest = sorted(by_package.items(), key=lambda kv: -kv[1])[:5]
    return {"import_s": float(out["s"]), "importtime_s": total_us / 1e6, "heavy": out["heavy"],
            "largest": [[n, us / 1e6] for n, us in largest]}


# -- the group ---------------------------------------------------------------------------------------------
def _port_open(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


class _Group:
    """One ``isac up`` (foreground, its own session) of a written config, and a client to ask its ``ps``."""

    def __init__(self, cfg_path: Path, log_path: Path, env: dict[str, str]):
        from ..config import load_config

        self.cfg = load_config(cfg_path, environ=env)
        self.port = int(self.cfg.zenoh.listen[0].rsplit(":", 1)[1])
        self.cfg_path, self.log_path, self.env = cfg_path, log_path, env
        self.proc: subprocess.Popen | None = None
        self.bb: Any = None

    def start(self, timeout: float) -> float:
        """Start it; the seconds from the start command to every agent alive (each agent's in :attr:`alive_at`)."""
        from ..blackboard import Blackboard
        from ..credential import GROUP_USER, as_user

        logf = open(self.log_path, "ab")
        t0 = time.perf_counter()
        self.proc = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "up", "--config", str(self.cfg_path)],
                                     stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, env=self.env)
        logf.close()
        #: agent -> seconds from the start command to the first ps that said it alive
        self.alive_at: dict[str, float] = {}
        deadline = t0 + timeout
        while time.perf_counter() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"isac up exited {self.proc.returncode}: "
                                   f"{self.log_path.read_text(errors='replace')[-2000:]}")
            if self.bb is None:
                if not _port_open(self.port):
                    time.sleep(0.02)
                    continue
                try:  # the credential is written before the router opens
                    self.bb = Blackboard.connect(as_user(self.cfg, GROUP_USER), source="footprint", role="client")
                except Exception:
                    time.sleep(0.05)
                    continue
            try:
                ps = self.ps(timeout=1.0)
                now = time.perf_counter() - t0
                for a in ps["agents"]:
                    if a["alive"]:
                        self.alive_at.setdefault(a["name"], now)
                if ps["agents"] and all(a["alive"] for a in ps["agents"]):
                    return now
            except Exception:
                pass
            time.sleep(0.05)
        raise TimeoutError(f"the group was not ready within {timeout:g} s (log: {self.log_path})")

    def ps(self, timeout: float = 3.0) -> dict[str, Any]:
        r = self.bb.request(self.bb.key("group.query"), "ps", timeout=timeout)  # its own router: one supervisor
        if not r.ok or not r.data:
            raise RuntimeError(f"the supervisor did not answer ps: {r.error}")
        return r.data

    def disconnect(self) -> None:
        if self.bb is not None:
            self.bb.close()
            self.bb = None

    def stop(self, timeout: float = 60.0) -> None:
        self.disconnect()
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)  # it leads its own session: its agents too
                self.proc.wait(10)
        self.proc = None


def _processes(ps: dict[str, Any], supervisor_pid: int) -> list[dict[str, Any]]:
    """The group's processes: the supervisor, each agent process (agents sharing one share it), their children."""
    by_pid: dict[int, list[str]] = {}
    for a in ps["agents"]:
        if a.get("pid"):
            by_pid.setdefault(int(a["pid"]), []).append(a["name"])
    procs = [{"pid": supervisor_pid, "name": "supervisor", "agents": [], "kind": "supervisor"}]
    procs += [{"pid": pid, "name": "+".join(names), "agents": names, "kind": "agents", "parent": _parent(pid)}
              for pid, names in sorted(by_pid.items(), key=lambda kv: kv[1][0])]
    known = {p["pid"] for p in procs}
    # an agent process's own children first (the speech decoder): the supervisor's others (the fork server, which
    # is the agent processes' parent) are found after them
    for p in procs[1:] + procs[:1]:
        for c in descendants(p["pid"]):
            if c not in known and parent_pid(c) == p["pid"]:
                known.add(c)
                procs.append({"pid": c, "name": f"{p['name']} › {_comm(c)}", "agents": [], "kind": "child",
                              "parent": p["pid"]})
                for g in descendants(c):  # grandchildren: under their child's row
                    if g not in known:
                        known.add(g)
                        procs.append({"pid": g, "name": f"{p['name']} › {_comm(c)} › {_comm(g)}", "agents": [],
                                      "kind": "child", "parent": c})
    return procs


def _parent(pid: int) -> int | None:
    try:
        return parent_pid(pid)
    except OSError:
        return None


def _measure_idle(procs: list[dict[str, Any]], idle_s: float) -> None:
    """Fill each process's ``cpu_pct`` (of one core, over ``idle_s``), ``pss_mb`` (at the end) and ``heavy``."""
    c0 = {}
    for p in procs:
        try:
            c0[p["pid"]] = cpu_seconds(p["pid"])
        except OSError:
            p["error"] = "gone before the window"
    t0 = time.perf_counter()
    time.sleep(idle_s)
    dt = time.perf_counter() - t0
    for p in procs:
        if p["pid"] not in c0:
            continue
        try:
            p["cpu_pct"] = 100.0 * (cpu_seconds(p["pid"]) - c0[p["pid"]]) / dt
            p["pss_mb"] = pss_mb(p["pid"])
            p["heavy"] = heavy_mapped(p["pid"])
        except OSError:
            p["error"] = "exited during the window"


def _first_rehearsals(group: _Group, ps: dict[str, Any], n: int = 3) -> dict[str, Any]:
    """What the rehearsal agent's first rehearsals cost (it makes its simulation at the first): ``n``
    rehearsals of a 0.5 s hold at the arm's pose, the wall seconds of each request, and the agent's PSS after."""
    from ..blackboard import Blackboard
    from ..credential import GROUP_USER, as_user

    group.bb = Blackboard.connect(as_user(group.cfg, GROUP_USER), source="footprint", role="client")
    try:
        st = group.bb.request(group.bb.key("actuator.query"), "state", timeout=10.0)
        if not st.ok:
            return {"error": f"actuator state: {st.error}"}
        q0, tip = np.asarray(st.data["q"], float), np.asarray(st.data["tip"], float)
        t = np.arange(0.0, 0.5, 0.002)
        arrays = {"t": t, "q": np.repeat(q0[None], len(t), 0), "tip": np.repeat(tip[None], len(t), 0)}
        pid = next((a["pid"] for a in ps["agents"] if a["name"] == "rehearsal"), None)
        pss0 = pss_mb(pid) if pid else float("nan")
        times = []
        for _ in range(n):
            t0 = time.perf_counter()
            r = group.bb.request(group.bb.key("rehearsal.query"), "rehearse", {"q0": q0.tolist(), "observers": []},
                                 arrays=arrays, timeout=120.0)
            times.append(time.perf_counter() - t0)
            if not r.ok:
                return {"error": f"rehearse: {r.error}", "request_s": times}
        return {"request_s": times, "pss_mb_before": pss0, "pss_mb_after": pss_mb(pid) if pid else float("nan"),
                "heavy_after": heavy_mapped(pid) if pid else []}
    finally:
        group.disconnect()


def _example_teacher(bb: Any) -> tuple[str, list[str], str]:
    """The first installed teacher (by name) that gives an example task: its name, its items, the command."""
    teachers = {t["name"]: t for t in bb.request(bb.key("actuator.query"), "teachers", timeout=30.0).data["teachers"]}
    for name in sorted(teachers):
        ex = teachers[name].get("example")
        if ex and ex[0] in teachers[name]["items"]:
            return name, sorted(teachers[name]["items"]), str(ex[1])
    raise ValueError("--taught needs a skill whose teacher gives an example task (the writing or the gesture skill)")


def _after_work(group: _Group, taught: int, *, progress: Any = None) -> dict[str, Any]:
    """Teach ``taught`` items through the arm and give one command, as a person would (see the module's doc)."""
    from ..blackboard import Blackboard
    from ..cli.arm import teach
    from ..credential import GROUP_USER, as_user
    from ..messages import TextCommand

    group.bb = Blackboard.connect(as_user(group.cfg, GROUP_USER), source="footprint", role="client")
    out: dict[str, Any] = {"taught": 0, "learned": 0, "errors": []}
    t0 = time.perf_counter()
    try:
        teacher, items, command = _example_teacher(group.bb)
        out.update(teacher=teacher, command_text=command)
        for k in range(taught):
            try:
                r = teach(group.bb, items[k % len(items)], teacher=teacher, timeout=180.0)
                out["taught"] += 1
                out["learned"] += bool(r.get("model"))
            except RuntimeError as exc:
                out["errors"].append(str(exc)[:200])
            if progress is not None and (k + 1) % 10 == 0:
                progress(f"footprint: {k + 1} of {taught} taught ({time.perf_counter() - t0:.0f} s)")
        out["teach_s"] = time.perf_counter() - t0
        ev: queue.Queue = queue.Queue()
        group.bb.subscribe(group.bb.pattern("event"), ev)
        time.sleep(0.2)  # the subscription reaches the router before the command it waits for the answer of
        group.bb.publish(group.bb.key("percept.text"), TextCommand(text=command, request_id="footprint-w"))
        deadline = time.monotonic() + 300.0
        while time.monotonic() < deadline:
            try:
                m = ev.get(timeout=0.5)
            except queue.Empty:
                continue
            p = m.payload
            if getattr(p, "request_id", None) == "footprint-w" and getattr(p, "name", None) == "response":
                out["command"] = {"ok": bool(p.data.get("ok")), "text": str(p.data.get("text"))[:200]}
                break
        else:
            out["command"] = {"ok": False, "text": "no answer within 300 s"}
        out["ps"] = group.ps()
    finally:
        group.disconnect()
    return out


def bench_footprint(*, idle_s: float = 30.0, settle_s: float = 5.0, warm: int = 5, timeout: float = 120.0,
                    imports: bool = True, agents: list[str] | None = None, taught: int = 0,
                    overrides: dict[str, Any] | None = None, progress: Any = None) -> dict[str, Any]:
    """Start a real group (cold, then ``warm`` times), measure its rest for ``idle_s``; see the module's doc.
    ``overrides``: dotted config keys of the measured group (another layout of processes, say)."""
    from ..bench.blackboard import free_port
    from ..config import DEFAULT_CONFIG
    from ..testing import write_config

    if not idle_s > 0 or warm < 1:
        raise ValueError(f"idle_s must be > 0 and warm >= 1; got {idle_s}, {warm}")
    default_agents = tomllib.loads(DEFAULT_CONFIG.read_text())["agents"]
    agents = list(default_agents) if agents is None else agents
    result: dict[str, Any] = {"idle_s": idle_s, "settle_s": settle_s, "warm_starts": warm,
                              "cores": os.cpu_count(), "load_average_before": list(os.getloadavg()),
                              "overrides": dict(overrides or {})}
    if imports:
        result["imports"] = {a: {"module": default_agents[a]["module"], **module_import(default_agents[a]["module"])}
                             for a in agents}
    clean = {k: v for k, v in os.environ.items() if not k.startswith("ISAC__")}
    with tempfile.TemporaryDirectory(prefix="isac-footprint-") as d:
        root = Path(d)
        data = root / "isac-data"
        env = {**clean, "ISAC_RUN_DIR": str(root / "run")}
        cfg_path = write_config(root / "isac.toml", data_dir=data, port=free_port(), agents=agents,
                                overrides={"robot": "footprint", **(overrides or {})})
        group = _Group(cfg_path, root / "group.log", env)
        why_not = drop_file_cache()
        result["cold_cache_dropped"] = why_not is None
        if why_not:
            result["cold_cache_note"] = why_not
        try:
            result["ready_cold_s"] = group.start(timeout)
            result["ready_cold_by_agent_s"] = dict(group.alive_at)
            group.stop()
            warm_s, by_agent = [], []
            for i in range(warm):
                warm_s.append(group.start(timeout))
                by_agent.append(dict(group.alive_at))
                if i < warm - 1:
                    group.stop()
            result["ready_warm_s"] = warm_s
            result["ready_warm_p50_s"] = float(np.percentile(warm_s, 50))
            result["ready_warm_by_agent_p50_s"] = {a: float(np.percentile([b[a] for b in by_agent if a in b], 50))
                                                   for a in by_agent[-1]}
            ps = group.ps()
            group.disconnect()  # no client of the bench's on the router while it rests
            assert group.proc is not None
            procs = _processes(ps, int(ps.get("supervisor_pid") or group.proc.pid))
            time.sleep(settle_s)
            result["load_average_idle_start"] = list(os.getloadavg())
            _measure_idle(procs, idle_s)
            result["load_average_idle_end"] = list(os.getloadavg())
            if "rehearsal" in agents and "actuator" in agents:
                result["rehearsal"] = _first_rehearsals(group, ps)
            if taught > 0:
                work = _after_work(group, taught, progress=progress)
                ps = work.pop("ps")
                work["processes"] = _processes(ps, int(ps.get("supervisor_pid") or group.proc.pid))
                time.sleep(settle_s)
                _measure_idle(work["processes"], idle_s)
                result["after_work"] = {**work, **_totals(work["processes"])}
        finally:
            group.stop()
    result.update(_totals(procs))
    return result


def _totals(procs: list[dict[str, Any]]) -> dict[str, Any]:
    """The processes measured at rest and their sums: CPU, PSS, and those that exited meanwhile."""
    measured = [p for p in procs if "cpu_pct" in p]
    return {"processes": procs, "total_cpu_pct": float(sum(p["cpu_pct"] for p in measured)),
            "total_pss_mb": float(sum(p["pss_mb"] for p in measured)),
            "processes_lost": [p["name"] for p in procs if "error" in p]}


def _heavy_text(h: list[str]) -> str:
    return ", ".join(h) if h else "none"


def rows(r: dict[str, Any]) -> list[Row]:
    out = [
        Row("group at rest: CPU, all processes", f"{r['total_cpu_pct']:.1f} % of one core "
            f"(over {r['idle_s']:g} s, {len(r['processes'])} processes)", f"≤ {IDLE_CPU_GOAL_PCT:g} %",
            at_most(r["total_cpu_pct"], IDLE_CPU_GOAL_PCT) and not r["processes_lost"]),
        Row("group at rest: PSS, all processes", f"{r['total_pss_mb']:.0f} MB", f"≤ {PSS_GOAL_MB:g} MB",
            at_most(r["total_pss_mb"], PSS_GOAL_MB) and not r["processes_lost"]),
        Row(f"ready, warm: p50 of {len(r['ready_warm_s'])} starts (min / max)",
            f"{r['ready_warm_p50_s']:.2f} s ({min(r['ready_warm_s']):.2f} / {max(r['ready_warm_s']):.2f})",
            f"≤ {READY_GOAL_S:g} s", at_most(r["ready_warm_p50_s"], READY_GOAL_S)),
        Row("ready, cold (fresh data dir" + (", file cache dropped)" if r["cold_cache_dropped"]
                                             else f"; file cache not dropped: {r.get('cold_cache_note', '')})"),
            f"{r['ready_cold_s']:.2f} s"),
    ]
    by = r.get("ready_warm_by_agent_p50_s") or {}
    if by:
        last = sorted(by.items(), key=lambda kv: -kv[1])[:3]
        out.append(Row("ready, warm: the last agents alive (p50)", ", ".join(f"{a} {s:.2f} s" for a, s in last)))
    if r["processes_lost"]:
        out.append(Row("processes that exited during the measure", ", ".join(r["processes_lost"]), "none", False))
    w = r.get("after_work")
    if w:
        cmd = w.get("command") or {}
        goal = w["learned"] >= TAUGHT_FOR_GOAL
        out.append(Row(f"at rest after {w['learned']} models taught through the arm ({w['taught']} teachings, "
                       f"{w.get('teach_s', float('nan')):.0f} s) and '{w.get('command_text', '?')}' "
                       f"({'done' if cmd.get('ok') else 'NOT done: ' + str(cmd.get('text'))}): PSS, CPU",
                       f"{w['total_pss_mb']:.0f} MB, {w['total_cpu_pct']:.1f} % of one core",
                       *((f"≤ {PSS_TAUGHT_GOAL_MB:g} MB", at_most(w["total_pss_mb"], PSS_TAUGHT_GOAL_MB)
                          and bool(cmd.get("ok")) and not w["processes_lost"]) if goal else ())))
        heavy = sorted((p for p in w["processes"] if "pss_mb" in p), key=lambda p: -p["pss_mb"])[:4]
        out.append(Row("  the largest then", ", ".join(f"{p['name']} {p['pss_mb']:.0f} MB" for p in heavy)))
    out.append(Row("each process at rest", "CPU (% of a core) · PSS · heavy libraries mapped"))
    # a process forked from the fork server maps the server's libraries (shared): what it loaded is the rest
    server = {p["pid"]: set(p.get("heavy", [])) for p in r["processes"] if p["name"].endswith("fork server")}
    for p in r["processes"]:
        if "cpu_pct" not in p:
            continue
        shared = server.get(p.get("parent"))
        loaded = (f"loaded: {_heavy_text(sorted(set(p['heavy']) - shared))} (and the fork server's, shared)"
                  if shared is not None else f"loaded: {_heavy_text(p['heavy'])}")
        out.append(Row(f"  {p['name']} (pid {p['pid']})", f"{p['cpu_pct']:.1f} % · {p['pss_mb']:.0f} MB · {loaded}"))
    reh = r.get("rehearsal") or {}
    if "error" in reh:
        out.append(Row("rehearsal: first rehearsals", reh["error"]))
    elif reh:
        ts = reh["request_s"]
        out.append(Row("rehearsal: first rehearse request / the next (0.5 s hold, after the rest)",
                       f"{ts[0]:.2f} s / {float(np.median(ts[1:])) if len(ts) > 1 else float('nan'):.2f} s"))
        out.append(Row("rehearsal: PSS at rest / after its first rehearsal",
                       f"{reh['pss_mb_before']:.0f} MB / {reh['pss_mb_after']:.0f} MB "
                       f"(loaded: {_heavy_text(reh['heavy_after'])})"))
    if r.get("imports"):
        out.append(Row("each agent's module imported alone (a fresh interpreter)", "wall time · heavy modules loaded"))
    for name, m in (r.get("imports") or {}).items():
        if "error" in m:
            out.append(Row(f"  import {name}", m["error"]))
            continue
        out.append(Row(f"  import {name} ({m['module'].split(':')[0]})",
                       f"{1e3 * m['import_s']:.0f} ms (-X importtime {1e3 * m['importtime_s']:.0f} ms) · "
                       f"heavy: {_heavy_text(m['heavy'])}"))
    return out


def plots(r: dict[str, Any]) -> dict[str, Any]:
    """CPU and PSS of each process at rest, as horizontal bars."""
    import matplotlib.pyplot as plt

    ps = [p for p in r["processes"] if "cpu_pct" in p]
    names = [p["name"] for p in ps]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 0.35 * len(ps) + 1.6), sharey=True)
    y = np.arange(len(ps))
    a.barh(y, [p["cpu_pct"] for p in ps], color="tab:red")
    a.set_yticks(y, names)
    a.set_ylabel("process (router, agents)")
    a.invert_yaxis()
    a.set_xlabel("% of one core")
    a.set_title(f"CPU at rest: {r['total_cpu_pct']:.1f} % in all (goal ≤ {IDLE_CPU_GOAL_PCT:g})")
    b.barh(y, [p["pss_mb"] for p in ps], color="tab:blue")
    b.set_xlabel("PSS, MB")
    b.set_title(f"PSS: {r['total_pss_mb']:.0f} MB in all (goal ≤ {PSS_GOAL_MB:g})")
    return {"footprint": fig}
