"""``isac bench hosts``: brain and arm on two network hosts (issue 29), as docs/multi-host.md's example runs.

Two network namespaces joined by a veth pair (:mod:`isac_arch.testing_hosts`), the brain host's group and the
arm host's, the arm joining over TLS; first directly, then through a TCP proxy on the brain host that delays
every byte by ``delay_ms`` each way (this machine's kernel has no netem qdisc). At each: the first installed
teacher's example item is taught, and its example command given ``writes`` times. Then, at the last
delay, the link is cut ``cuts`` times at a random moment after the first setpoint of the command (``ip link
set down``, both ends), and restored once the answer came and the arm was watched.

Figures: command -> first setpoint (the command's percept to the arm's first setpoint, both stamped by the wall
clock their hosts share), the arm host's control rate while it carries out a command (simulated time over wall
time, times the control rate), and per cut: the time to the answer on the brain host, the time to hold (the
arm finishes the plan it holds: from the cut to its end), the largest motion once it holds (1 s watched), the time
to rejoin once the link is back (every agent of both hosts alive to the brain host's ``isac ps``), and the
long-term memory's entries lost (counted before and after). Last, the router's host goes away (its group
stopped) and comes back: the arm host's group rejoins by itself, and the next command is done. Everything
through the CLI, as a user would.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import random
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..skills import discover_teachers
from ..testing_hosts import BRAIN_ADDR, TestHosts, hosts_unavailable

__all__ = ["bench_hosts", "rows", "EXAMPLE"]

EXAMPLE = Path(__file__).resolve().parents[2] / "docs" / "examples" / "multi-host.toml"
CLI = [sys.executable, "-m", "isac_arch.cli.main"]
#: the goals of issue 29
GOALS = {"rate": 0.99, "motion_rad": 1e-3, "answer_s": 5.0, "rejoin_s": 10.0}


def _cli(h: TestHosts, host: str, *args: str, check: bool = True, timeout: float = 300.0) -> Any:
    return h.run(host, [*CLI, *args, "--config", "multi-host.toml"], check=check, timeout=timeout)


def _later(h: TestHosts, host: str, *args: str) -> subprocess.Popen:
    return h.popen(host, [*CLI, *args, "--config", "multi-host.toml"], stdout=subprocess.PIPE,
                   stderr=subprocess.PIPE, text=True)


def _first_t(p: subprocess.Popen, timeout: float = 120.0) -> float | None:
    """The wall-clock stamp (envelope ``t``) of the one message an ``isac watch --count 1 --json`` printed."""
    try:
        out, _ = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        return None
    for ln in out.splitlines():
        try:
            return float(json.loads(ln)["t"])
        except (ValueError, KeyError, TypeError):
            continue
    return None


def _answer(p: subprocess.Popen, timeout: float = 180.0) -> dict[str, Any]:
    try:
        out, err = p.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        p.communicate()
        return {"ok": False, "text": f"no answer within {timeout:g} s"}
    try:
        return dict(json.loads(out)["payload"]["data"])
    except (ValueError, KeyError, TypeError):
        return {"ok": False, "text": (err.strip().splitlines() or ["no answer"])[-1]}


def _arm_state(h: TestHosts) -> dict[str, Any] | None:
    r = _cli(h, "arm", "call", "actuator", "state", check=False)
    try:
        return dict(json.loads(r.stdout)["data"])
    except (ValueError, KeyError, TypeError):
        return None  # the arm host's group does not answer: said as such in the cut's figures


def _q(h: TestHosts) -> list[float] | None:
    st = _arm_state(h)
    return None if st is None else list(st["q"])


def _all_alive(h: TestHosts, port: int) -> bool:
    r = _cli(h, "brain", "ps", "--json", "--port", str(port), check=False, timeout=60)
    try:
        ps = json.loads(r.stdout)
    except ValueError:
        return False
    return len(ps["supervisors"]) == 2 and all(a["alive"] for a in ps["agents"])


def _ltm_count(h: TestHosts, port: int) -> int:
    return int(json.loads(_cli(h, "brain", "call", "ltm", "count", "--port", str(port)).stdout)["data"]["count"])


def _example(h: TestHosts, port: int) -> tuple[str, str, str]:
    """The first installed teacher (by name) that gives an example task: its name, an item it teaches, the
    command."""
    r = _cli(h, "brain", "call", "actuator", "teachers", "--port", str(port))
    teachers = {t["name"]: t for t in json.loads(r.stdout)["data"]["teachers"]}
    for name in sorted(teachers):
        ex = teachers[name].get("example")
        if ex and ex[0] in teachers[name]["items"]:
            return name, str(ex[0]), str(ex[1])
    raise RuntimeError("the hosts bench needs a skill whose teacher gives an example task (`isac skills`)")


def _measured(h: TestHosts, teacher: Any, item: str, runs: list[dict[str, Any]],
              observers: list[str]) -> dict[str, float]:
    """The teacher's own measures (:meth:`~isac_arch.skills.Teacher.measure`) of the command's executions: every
    observer read on the arm host over each execution's window of simulation time, as the executive reads them."""
    out: dict[str, list[float]] = {}
    for run in runs:
        seen = {}
        for name in observers:
            args = {"observer": name, "op": "read", "args": {"t_from": run["t_sim_from"], "t_to": run["t_sim_to"]}}
            r = _cli(h, "arm", "call", "actuator", "observe", json.dumps(args), check=False)
            try:
                seen[name] = dict(json.loads(r.stdout)["data"])
            except (ValueError, KeyError, TypeError):
                continue  # not read: the teacher measures what it has
        for k, v in teacher.measure(item, {}, seen).items():
            out.setdefault(k, []).append(float(v))
    return {k: float(np.mean(v)) for k, v in out.items()}  # one execution per command here: its figures


def _command(h: TestHosts, port: int, command: str, teacher: Any = None, item: str = "") -> dict[str, Any]:
    """Give ``command`` on the brain host; its answer, command -> first setpoint, the control rate, and the
    measures of ``teacher`` (the one that taught ``item``), if it has any."""
    said_at = _later(h, "brain", "watch", "percept/text", "--count", "1", "--json", "--port", str(port))
    first = _later(h, "arm", "watch", "cmd/actuator", "--count", "1", "--json")
    done = _later(h, "arm", "watch", "event/execution_done", "--count", "1", "--json")
    st0 = _arm_state(h)  # also the watchers' time to declare their subscriptions (a CLI's start), not a measure
    say = _later(h, "brain", "say", command, "--json", "--timeout", "120", "--port", str(port))
    ans = _answer(say)
    t_cmd, t_first, t_done = _first_t(said_at, 10), _first_t(first, 10), _first_t(done, 10)
    out: dict[str, Any] = {"ok": bool(ans.get("ok")), "text": ans.get("text", "")}
    st1 = _arm_state(h)
    if st0 and st1:  # what the arm's clock gave up (too far behind to catch up) and caught up, during the command
        out["arm_dropped_s"] = float(st1.get("dropped_s", 0.0)) - float(st0.get("dropped_s", 0.0))
        out["arm_caught_up_steps"] = int(st1["caught_up"]) - int(st0["caught_up"])
    runs = [r for r in ans.get("results", []) if r.get("t_sim_to") is not None]
    if t_cmd is not None and t_first is not None:
        out["first_setpoint_ms"] = 1000.0 * (t_first - t_cmd)
    if runs and t_first is not None and t_done is not None and t_done > t_first:
        sim = sum(float(r["t_sim_to"]) - float(r["t_sim_from"]) for r in runs)
        out["rate_share"] = sim / (t_done - t_first)
        out["wall_s"] = t_done - t_first
        out["sim_s"] = sim
        out["tracking_rms_mm"] = runs[0].get("tracking_rms_mm")
    if teacher is not None and teacher.measures and runs and st1 and out["ok"]:
        out["measures"] = _measured(h, teacher, item, runs, sorted(st1.get("observers") or {}))
    return out


def _cut(h: TestHosts, port: int, command: str, rng: random.Random, stroke_s: float) -> dict[str, Any]:
    n0 = _ltm_count(h, port)
    first = _later(h, "arm", "watch", "cmd/actuator", "--count", "1", "--json")
    done = _later(h, "arm", "watch", "event/execution_done", "--count", "1", "--json")
    time.sleep(1.0)
    say = _later(h, "brain", "say", command, "--json", "--timeout", "120", "--port", str(port))
    t_first = _first_t(first)
    time.sleep(rng.uniform(0.0, 0.5 * stroke_s))  # the watcher's word of the first setpoint comes late already
    h.cut()
    t_cut = time.time()
    ans = _answer(say)
    t_answer = time.time()
    t_done = _first_t(done, 60)
    q0 = _q(h)
    time.sleep(1.0)
    q1 = _q(h)
    h.restore()
    t_back = time.monotonic()
    rejoin_s = None
    while time.monotonic() - t_back < 120.0:
        if _all_alive(h, port):
            rejoin_s = time.monotonic() - t_back
            break
        time.sleep(0.2)
    n1 = _ltm_count(h, port) if rejoin_s is not None else 0
    return {"answered_ok": bool(ans.get("ok")), "answer": str(ans.get("text", ""))[:300],
            "answer_s": t_answer - t_cut, "moving_at_cut": t_first is not None and (t_done is None or t_done > t_cut),
            "hold_s": None if t_done is None else max(0.0, t_done - t_cut),
            "unasked_motion_rad": float(np.max(np.abs(np.subtract(q1, q0)))) if q0 and q1 else float("inf"),
            "arm_answered": bool(q0 and q1), "rejoin_s": rejoin_s,
            "ltm_before": n0, "ltm_lost": max(0, n0 - n1)}


def _router_restart(h: TestHosts, port: int, command: str) -> dict[str, Any]:
    """The router's host goes away (its group stopped) and comes back: the arm host's group rejoins by itself."""
    n0 = _ltm_count(h, port)
    _cli(h, "brain", "down", "--port", str(port))
    t0 = time.monotonic()
    _cli(h, "brain", "up", "--detach", "--host", "local", "--port", str(port))
    up_s = time.monotonic() - t0
    rejoin_s = None
    while time.monotonic() - t0 < 180.0:
        if _all_alive(h, port):
            rejoin_s = time.monotonic() - t0 - up_s
            break
        time.sleep(0.2)
    ps = json.loads(_cli(h, "brain", "ps", "--json", "--port", str(port)).stdout)
    restarts = sum(a["restarts"] for a in ps["agents"] if a["host"] == "arm")
    return {"brain_up_s": up_s, "rejoin_s": rejoin_s, "arm_restarts": restarts,
            "ltm_lost": max(0, n0 - _ltm_count(h, port)), "next": _command(h, port, command)}


def bench_hosts(*, delays: tuple[float, ...] = (0.0, 20.0), writes: int = 3, cuts: int = 10, restarts: int = 3,
                seed: int = 29, port: int = 7975, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    say = progress or (lambda s: None)
    why = hosts_unavailable()
    if why:
        return {"skipped": why}
    root = Path(tempfile.mkdtemp(prefix="isac-bench-hosts-"))
    rng = random.Random(seed)
    kept = False
    out: dict[str, Any] = {"delays_ms": list(delays), "writes": writes, "cuts": cuts, "restarts": restarts,
                           "seed": seed, "runs": {}}
    try:
        with TestHosts(root) as h:
            for name in ("brain", "arm"):
                shutil.copy(EXAMPLE, h[name].folder / "multi-host.toml")
            _cli(h, "brain", "up", "--detach", "--host", "local", "--port", str(port))
            _cli(h, "brain", "export", str(root / "arm.login"))
            _cli(h, "arm", "import", str(root / "arm.login"))
            item, command, teacher = "", "", None
            try:
                for i, d in enumerate(delays):
                    ep = f"tls/{BRAIN_ADDR}:{port}"
                    proxy = None
                    if d > 0:
                        proxy = h.popen("brain", [sys.executable, "-m", "isac_arch.bench.hosts", "proxy", BRAIN_ADDR,
                                                  str(port + 1), "127.0.0.1", str(port), repr(d)])
                        ep = f"tls/{BRAIN_ADDR}:{port + 1}"
                    t0 = time.monotonic()
                    _cli(h, "arm", "up", "--detach", "--host", "arm", "--connect", ep)
                    run: dict[str, Any] = {"arm_up_s": time.monotonic() - t0, "commands": []}
                    if not item:
                        name, item, command = _example(h, port)
                        found = discover_teachers().get(name)  # its measures, here (a skill's own code)
                        teacher = found() if found is not None else None
                        if teacher is None:
                            out["measures_unavailable"] = name
                    # taught at every delay: the demonstration crosses the link to the brain's memory and learning
                    taught = json.loads(_cli(h, "brain", "teach", item, "--json", "--port", str(port)).stdout)
                    run["taught"] = {"item": item, "result": taught.get("result"), "label": taught.get("label")}
                    say(f"hosts: {d:g} ms each way: {writes} x {command!r}")
                    run["commands"] = [_command(h, port, command, teacher, item) for _ in range(writes)]
                    if i == len(delays) - 1 and (cuts or restarts):
                        walls = [c["wall_s"] for c in run["commands"] if c.get("wall_s")]
                        stroke_s = float(np.median(walls)) if walls else 2.0
                        run["cuts"] = []
                        for k in range(cuts):
                            say(f"hosts: link cut {k + 1}/{cuts} at {d:g} ms")
                            run["cuts"].append(_cut(h, port, command, rng, stroke_s))
                        if cuts:
                            run["after_cuts"] = _command(h, port, command)
                        run["router_restarts"] = []
                        for k in range(restarts):
                            say(f"hosts: the router's host stopped and started again {k + 1}/{restarts}")
                            run["router_restarts"].append(_router_restart(h, port, command))
                    out["runs"][f"{d:g}"] = run
                    _cli(h, "arm", "down", check=False)
                    if proxy is not None:
                        proxy.terminate()
                        proxy.wait(10)
            except Exception:
                kept = True  # the hosts' folders and logs stay for a look
                say(f"hosts: failed; the hosts' folders and logs are kept in {root}")
                raise
            finally:
                _cli(h, "arm", "down", check=False)
                _cli(h, "brain", "down", "--port", str(port), check=False)
    finally:
        if not kept:
            shutil.rmtree(root, ignore_errors=True)
    out["command"] = command
    out["measures_goals"] = dict(teacher.measures) if teacher is not None else {}
    import os

    out["load_average"] = list(os.getloadavg())  # the machine's load when it ended: the figures are under it
    return out


def _pct(xs: list[float], q: float) -> float:
    return float(np.percentile(xs, q)) if xs else float("nan")


def rows(r: dict[str, Any]) -> list[Any]:
    from .table import Row, at_least, at_most

    if "skipped" in r:
        return [Row("skipped", r["skipped"])]
    out = []
    for d, run in r["runs"].items():
        cmds = run["commands"]
        ok = sum(c["ok"] for c in cmds)
        first = [c["first_setpoint_ms"] for c in cmds if c.get("first_setpoint_ms") is not None]
        rate = [c["rate_share"] for c in cmds if c.get("rate_share") is not None]
        t = run.get("taught") or {}
        out += [
            Row(f"{d} ms each way: taught {t.get('item')!r}", f"{t.get('result')} ({t.get('label')})",
                "model_learned", t.get("result") == "model_learned"),
            Row(f"{d} ms each way: commands done", f"{ok}/{len(cmds)}", f"{len(cmds)}/{len(cmds)}", ok == len(cmds)),
            Row(f"{d} ms: command -> first setpoint p50", f"{_pct(first, 50):.0f} ms"),
            Row(f"{d} ms: control rate on the arm host (min of the commands)",
                f"{min(rate):.1%} of {500:g} Hz" if rate else "-", "≥ 99 %", at_least(min(rate) if rate else None,
                                                                                GOALS["rate"])),
        ]
        goals = r.get("measures_goals") or {}
        if r.get("measures_unavailable"):
            out.append(Row(f"{d} ms: the teacher's measures", f"not measured: teacher {r['measures_unavailable']!r} "
                           "is not installed where the bench runs", "measured", False))
        for k, least in goals.items():
            vs = [c["measures"][k] for c in cmds if k in (c.get("measures") or {})]
            med = float(np.median(vs)) if vs else None
            out.append(Row(f"{d} ms: {k} median of the commands (the teacher's measure)",
                           f"{med:.1%} ({len(vs)} measured, min {min(vs):.1%})" if vs else "-",
                           f"≥ {100 * least:g} %", at_least(med, least)))
        cuts = run.get("cuts") or []
        if cuts:
            n = len(cuts)
            # a cut while the arm moved is answered ok:false; one that came after the command was done, as it was
            answered = [c for c in cuts if c["answer_s"] <= GOALS["answer_s"] and
                        (not c["answered_ok"] if c["moving_at_cut"] else True)]
            motion = max(c["unasked_motion_rad"] for c in cuts)
            rejoined = [c for c in cuts if c["rejoin_s"] is not None and c["rejoin_s"] <= GOALS["rejoin_s"]]
            lost = sum(c["ltm_lost"] for c in cuts)
            holds = [c["hold_s"] for c in cuts if c["hold_s"] is not None]
            out += [
                Row(f"{d} ms: link cuts while moving", f"{sum(c['moving_at_cut'] for c in cuts)}/{n}"),
                Row("cuts answered within 5 s (ok:false while moving)", f"{len(answered)}/{n} (p50 "
                    f"{_pct([c['answer_s'] for c in cuts], 50):.1f} s, max {max(c['answer_s'] for c in cuts):.1f} s)",
                    f"{n}/{n}", len(answered) == n),
                Row("time to hold (the plan held finished), p50 / max",
                    f"{_pct(holds, 50):.2f} / {max(holds):.2f} s" if holds else "-"),
                Row("largest unasked motion once held", f"{motion * 1000:.3f} mrad", "≤ 1 mrad",
                    at_most(motion, GOALS["motion_rad"])),
                Row("rejoined within 10 s of the link's return", f"{len(rejoined)}/{n} (max "
                    f"{max((c['rejoin_s'] or float('inf')) for c in cuts):.1f} s)", f"{n}/{n}", len(rejoined) == n),
                Row("acknowledged LTM entries lost", str(lost), "0", lost == 0),
            ]
        rrs = run.get("router_restarts") or ([run["router_restart"]] if run.get("router_restart") else [])
        if rrs:
            good = [rr for rr in rrs if rr["rejoin_s"] is not None and rr["arm_restarts"] == 0 and rr["ltm_lost"] == 0
                    and bool(rr["next"]["ok"])]
            back = [rr["rejoin_s"] for rr in rrs if rr["rejoin_s"] is not None]
            out.append(Row("the router's host stopped and started again: the arm host rejoined (its supervisor seen "
                           "again), no restart, no LTM entry lost, the next command done",
                           f"{len(good)}/{len(rrs)} (rejoined {max(back):.1f} s at most after the group was up, "
                           f"which took {max(rr['brain_up_s'] for rr in rrs):.1f} s at most)" if back else
                           f"{len(good)}/{len(rrs)}", f"{len(rrs)}/{len(rrs)}", len(good) == len(rrs)))
        if run.get("after_cuts") is not None:
            out.append(Row("the command after the last cut", "done" if run["after_cuts"]["ok"] else
                           f"failed: {run['after_cuts']['text']}", "done", bool(run["after_cuts"]["ok"])))
    return out


# -- the delaying proxy (run on the brain host: python -m isac_arch.bench.hosts proxy ...) ---------------------
async def _pipe(reader: asyncio.StreamReader, sink: Any, delay_s: float) -> None:
    # every chunk leaves delay_s after it came, in order: a link with that much more latency, its bandwidth kept
    q: asyncio.Queue = asyncio.Queue()

    async def later() -> None:
        while True:
            t, data = await q.get()
            if data is None:
                break
            wait = t + delay_s - time.monotonic()
            if wait > 0:
                await asyncio.sleep(wait)
            sink.write(data)
            await sink.drain()
        sink.close()

    task = asyncio.create_task(later())
    try:
        while data := await reader.read(65536):
            q.put_nowait((time.monotonic(), data))
    except (ConnectionError, OSError):
        pass
    q.put_nowait((time.monotonic(), None))
    try:
        await task
    except (ConnectionError, OSError):
        pass


async def _proxy(listen: str, lport: int, target: str, tport: int, delay_ms: float) -> None:
    async def on(reader: asyncio.StreamReader, sink: Any) -> None:
        try:
            r2, w2 = await asyncio.open_connection(target, tport)
        except OSError:
            sink.close()
            return
        await asyncio.gather(_pipe(reader, w2, delay_ms / 1000.0), _pipe(r2, sink, delay_ms / 1000.0))

    server = await asyncio.start_server(on, listen, lport)
    async with server:
        await server.serve_forever()


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m isac_arch.bench.hosts")
    sub = p.add_subparsers(dest="what", required=True)
    px = sub.add_parser("proxy", help="a TCP proxy that delays every byte, each way")
    px.add_argument("listen")
    px.add_argument("listen_port", type=int)
    px.add_argument("target")
    px.add_argument("target_port", type=int)
    px.add_argument("delay_ms", type=float)
    a = p.parse_args(argv)
    try:
        asyncio.run(_proxy(a.listen, a.listen_port, a.target, a.target_port, a.delay_ms))
    except KeyboardInterrupt:
        pass


if __name__ == "__main__":
    main()
