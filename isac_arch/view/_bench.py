"""The view's cost to the group and its marks' lag: ``python -m isac_arch.view._bench [--rounds N] [--check]``.

One group (realtime pacing, the default config), taught the example item of the first installed teacher that has
one, given its example command ``rounds`` times with no view, then ``rounds`` times with a live view in this process
(:class:`~isac_arch.view.View` and :func:`~isac_arch.view.feed_live`, as ``isac view`` runs them). Figures per
condition: the command -> first setpoint latency and the tracking RMS the routine loop reports, the setpoints
the actuator found late (``stalls``); with the view, the marks' lag from their publication by the actuator
(``t_seen``) to their log into the view's stream. Not measured: the marks' pixels in the browser (a browser
with a software renderer on a loaded machine is minutes behind; docs/view.md). Prints JSON, then a table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BENCHMARK", "bench_view", "rows"]

#: how much slower the first setpoint may come with the view open than without it (the goal: unchanged)
SLOWER_BY_AT_MOST = 1.25


def _round(g: Any, command: str) -> dict[str, Any]:
    before = g.request("actuator.query", "state").data
    r = g.cli("say", command, "--json", timeout=300)
    res = json.loads(r.stdout)["payload"]["data"]
    after = g.request("actuator.query", "state").data
    first = res["results"][0] if res.get("results") else {}
    return {"ok": bool(res.get("ok")), "first_setpoint_latency_s": first.get("first_setpoint_latency_s"),
            "tracking_rms_mm": first.get("tracking_rms_mm"), "stalls": after["stalls"] - before["stalls"]}


def _summary(rounds: list[dict[str, Any]]) -> dict[str, Any]:
    lat = [r["first_setpoint_latency_s"] for r in rounds if r["first_setpoint_latency_s"] is not None]
    trk = [r["tracking_rms_mm"] for r in rounds if r["tracking_rms_mm"] is not None]
    return {"rounds": rounds, "ok": all(r["ok"] for r in rounds),
            "first_setpoint_p50_ms": 1e3 * float(np.median(lat)) if lat else float("nan"),
            "tracking_rms_mm_p50": float(np.median(trk)) if trk else float("nan"),
            "stalls": int(sum(r["stalls"] for r in rounds))}


def bench_view(*, rounds: int = 2, teacher: str | None = None) -> dict[str, Any]:
    from ..blackboard import Blackboard
    from ..body import load_body
    from ..credential import CLI_USER, as_user
    from ..testing import running_group
    from . import View, feed_live

    with tempfile.TemporaryDirectory() as d, running_group(Path(d)) as g:
        teachers = g.request("actuator.query", "teachers").data["teachers"]
        if not teachers:
            return {"skipped": "no teacher is installed (no skill ships one)"}
        t = next((t for t in teachers if t.get("example") and teacher in (None, t["name"])), None)
        if t is None:
            return {"skipped": f"no installed teacher{f' named {teacher!r}' if teacher else ''} gives an example "
                               f"task (teachers: {[t['name'] for t in teachers]})"}
        item, command = t["example"]
        g.cli("teach", item, timeout=300)
        off = [_round(g, command) for _ in range(rounds)]
        bb = Blackboard.connect(as_user(g.cfg, CLI_USER), source="cli-view", role="client")
        view = View(load_body(g.cfg.body), robot=g.cfg.robot)
        stop = threading.Event()
        feeder = threading.Thread(target=feed_live, args=(view, bb, stop), daemon=True)
        feeder.start()
        time.sleep(1.0)  # the view's subscriptions reach the router
        try:
            on = [_round(g, command) for _ in range(rounds)]
            time.sleep(0.5)  # the last marks logged
        finally:
            stop.set()
            getattr(view, "wake", lambda: None)()
            feeder.join(timeout=10)
            lag = np.array([b - a for a, b in view.feed.marks_logged if b >= a])
            view.close()
            bb.close()
    out = {"teacher": t["name"], "command": command, "rounds": rounds, "view_off": _summary(off), "view_on": _summary(on),
           "stream_bytes": view.stream.size}
    out["view_on"]["marks_lag_ms"] = ({"p50": 1e3 * float(np.median(lag)), "p95": 1e3 * float(np.percentile(lag, 95)),
                                       "n": int(len(lag))} if len(lag) else None)
    return out


def rows(r: dict[str, Any]) -> list[Any]:
    from ..bench.table import Row, at_most

    if "skipped" in r:
        return [Row("skipped", r["skipped"])]
    off, on = r["view_off"], r["view_on"]
    lag = on.get("marks_lag_ms") or {}
    bound = SLOWER_BY_AT_MOST * off["first_setpoint_p50_ms"]
    return [
        Row("view off: command -> first setpoint p50", f"{off['first_setpoint_p50_ms']:.1f} ms"),
        Row("view on: command -> first setpoint p50", f"{on['first_setpoint_p50_ms']:.1f} ms",
            f"<= {SLOWER_BY_AT_MOST:g} x off", at_most(on["first_setpoint_p50_ms"], bound)),
        Row("view off / on: tracking RMS p50", f"{off['tracking_rms_mm_p50']:.3f} / {on['tracking_rms_mm_p50']:.3f} mm"),
        Row("view off / on: setpoints late (actuator stalls)", f"{off['stalls']} / {on['stalls']}"),
        Row("marks: actuator -> the view's stream p50", f"{lag.get('p50', float('nan')):.1f} ms", "<= 200 ms "
            "(to the browser's pixels: not measured)", at_most(lag.get("p50"), 200.0)),
        Row("marks: actuator -> the view's stream p95", f"{lag.get('p95', float('nan')):.1f} ms"),
    ]


def _run(**kw: Any) -> dict[str, Any]:
    return bench_view(**kw)


def _spec() -> Any:
    from ..bench.registry import Benchmark

    return Benchmark("view", "isac view: the group with a live view and without it, and the marks' lag to the view",
                     _run, rows, {"rounds": 4, "teacher": None}, issue="#30")


#: ``isac bench view`` and ``isac bench all`` (entry point ``isac_arch.benchmark_specs: view``)
BENCHMARK = _spec()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isac_arch.view._bench", description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--teacher", help="the teacher whose example task is given (default: the first that has one); "
                                      "the marks' lag needs one whose work leaves marks")
    ap.add_argument("--check", action="store_true", help="exit 1 if a goal is missed")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {a.rounds}")
    r = bench_view(rounds=a.rounds, teacher=a.teacher)
    print(json.dumps(r, indent=2, default=str))
    table = rows(r)
    for row in table:
        mark = "" if row.met is None else ("  ok" if row.met else "  MISSED")
        print(f"{row.figure:<52} {row.value:>22}  {row.goal}{mark}")
    return 1 if a.check and any(row.met is False for row in table) else 0


if __name__ == "__main__":
    sys.exit(main())
