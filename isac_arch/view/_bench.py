"""The view's cost to the group and its marks' lag: ``python -m isac_arch.view._bench [--rounds N] [--check]``.

One group (realtime pacing, the default config), taught the example item of the first installed teacher that has
one, given its example command ``rounds`` times with no view, then ``rounds`` times with a live view in this process
(:class:`~isac_arch.view.View` and :func:`~isac_arch.view.feed_live`, as ``isac view`` runs them). Figures per
condition: the command -> first setpoint latency and the tracking RMS the routine loop reports, the setpoints
the actuator found late (``stalls``); with the view, the marks' lag from their publication by the actuator
(``t_seen``) to their log into the view's stream. Then, with ``browser_s`` > 0, a new live view is opened in
headless Chromium at once, and the command is given again and again for ``browser_s`` seconds
(:func:`._browser.watch`): the frames a second it drew, the viewer's time cursor against the wall clock (it keeps
advancing: the view keeps taking data), and the marks' lag from the actuator's stamp to their pixels in the
browser (each command's first marks, to the first screencast frame that shows more of the marks' colour in the
surface's flat view). Prints JSON, then a table.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import numpy as np

__all__ = ["BENCHMARK", "bench_view", "rows"]

#: how much slower the first setpoint may come with the view open than without it (the goal: unchanged)
SLOWER_BY_AT_MOST = 1.25
#: the browser's goals: frames a second while the arm moves, the marks' lag to their pixels (p50, ms), and how
#: long the view must be seen taking data (s)
FPS_GOAL, MARKS_PIXELS_MS_GOAL, LIVE_S_GOAL = 10.0, 200.0, 30.0
#: marks after a pause this long (s) begin a command's marks: the lag to their pixels is measured from them
MARKS_ONSET_GAP_S = 1.0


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


@contextlib.contextmanager
def _live_view(g: Any) -> Iterator[Any]:
    """A live view of the group fed on a thread of this process (as ``isac view`` runs it, a client of its
    own), closed after."""
    from ..blackboard import Blackboard
    from ..body import load_body
    from ..credential import CLI_USER, as_user
    from . import View, feed_live

    bb = Blackboard.connect(as_user(g.cfg, CLI_USER), source="cli-view", role="client")
    view = View(load_body(g.cfg.body), robot=g.cfg.robot)
    stop = threading.Event()
    feeder = threading.Thread(target=feed_live, args=(view, bb, stop), daemon=True)
    feeder.start()
    time.sleep(1.0)  # the view's subscriptions reach the router
    try:
        yield view
    finally:
        stop.set()
        getattr(view, "wake", lambda: None)()
        feeder.join(timeout=10)
        view.close()
        bb.close()


def _browser_phase(g: Any, view: Any, command: str, seconds: float) -> dict[str, Any]:
    """Chromium on the live view for ``seconds`` while ``command`` is given again and again."""
    from ._browser import marks_latency, watch

    def commands(stop: threading.Event) -> None:
        while not stop.is_set():
            g.cli("say", command, timeout=300)

    n0 = len(view.feed.marks_logged)
    seen = watch(view.url, seconds=seconds, during=commands)
    last = seen.pop("last_frame", None)
    shots = os.environ.get("ISAC_VIEW_SHOTS")  # a directory: the last frame drawn is kept there
    if shots and last is not None:
        import cv2

        cv2.imwrite(str(Path(shots) / "view-live-bench.png"), last)
    stamps = [a for a, _ in view.feed.marks_logged[n0:]]
    onsets = [s for i, s in enumerate(stamps) if i == 0 or s - stamps[i - 1] >= MARKS_ONSET_GAP_S]
    lag = marks_latency(seen["frames"], onsets)
    cur = seen["cursor"]
    seen["marks_pixels_ms"] = ({"p50": 1e3 * float(np.median(lag)), "max": 1e3 * float(np.max(lag)), "n": len(lag),
                              "onsets": len(onsets)} if lag else {"n": 0, "onsets": len(onsets)})
    seen["cursor_behind_s"] = [round(w - c, 2) for w, c in cur]
    seen["cursor_advanced_s"] = float(cur[-1][1] - cur[0][1]) if len(cur) >= 2 else 0.0
    # kept taking data: every reading of the cursor later than the one before, the first and last >= 30 s apart
    seen["cursor_kept_advancing"] = (len(cur) >= 2 and cur[-1][0] - cur[0][0] >= LIVE_S_GOAL
                                     and all(b[1] > a[1] for a, b in zip(cur, cur[1:])))
    seen["viewer_latency"] = [[round(w, 3), lat] for w, lat in seen.get("viewer_latency", [])]
    seen["frames"] = len(seen["frames"])
    seen["cursor"] = [[round(w, 3), round(c, 3)] for w, c in cur]
    return seen


def bench_view(*, rounds: int = 2, teacher: str | None = None, browser_s: float = 60.0,
               late: bool = False) -> dict[str, Any]:
    from ..testing import running_group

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
        seen = None
        with _live_view(g) as view:
            on = [_round(g, command) for _ in range(rounds)]
            time.sleep(0.5)  # the last marks logged
            lag = np.array([b - a for a, b in view.feed.marks_logged if b >= a])
            if late and browser_s > 0:  # the browser opened on the rounds' view, after them: a late one
                load0 = os.getloadavg()[0]
                seen = _browser_phase(g, view, command, browser_s)
                seen["load_average"] = [load0, os.getloadavg()[0]]
            size, appended = view.stream.size, view.stream.appended
        if browser_s > 0 and not late:  # a view of its own, opened in the browser at once
            load0 = os.getloadavg()[0]
            with _live_view(g) as view:
                seen = _browser_phase(g, view, command, browser_s)
            seen["load_average"] = [load0, os.getloadavg()[0]]
    out = {"teacher": t["name"], "command": command, "rounds": rounds, "view_off": _summary(off), "view_on": _summary(on),
           "stream_bytes": size, "stream_bytes_appended": appended, "late_browser": late, "browser": seen}
    out["view_on"]["marks_lag_ms"] = ({"p50": 1e3 * float(np.median(lag)), "p95": 1e3 * float(np.percentile(lag, 95)),
                                       "n": int(len(lag))} if len(lag) else None)
    return out


def _first_last(readings: list | None) -> str:
    if not readings:
        return "none read"
    return f"{readings[0][1]:.1f} / {readings[-1][1]:.1f} s ({len(readings)} read)"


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
        Row("marks: actuator -> the view's stream p50 / p95", f"{lag.get('p50', float('nan')):.1f} / "
                                                             f"{lag.get('p95', float('nan')):.1f} ms"),
        Row("the gate's stream: kept / appended", f"{r['stream_bytes'] / 1e3:.0f} / "
                                                  f"{r.get('stream_bytes_appended', 0) / 1e3:.0f} kB"),
    ] + _browser_rows(r.get("browser"))


def _browser_rows(b: dict[str, Any] | None) -> list[Any]:
    from ..bench.table import Row, at_least, at_most

    if not b:
        return [Row("browser", "not run (--browser-seconds 0)")]
    mk = b.get("marks_pixels_ms") or {}
    load = "-".join(f"{v:.1f}" for v in b.get("load_average", []))
    behind = b.get("cursor_behind_s") or [float("nan")]
    return [
        Row("browser: frames a second, arm moving (screencast / rAF)",
            f"{b['screencast_fps']:.1f} / {b['raf_fps']:.1f}", f">= {FPS_GOAL:g} (load {load})",
            at_least(b["screencast_fps"], FPS_GOAL)),
        Row(f"browser: view's cursor over {b['seconds']:.0f} s", f"+{b['cursor_advanced_s']:.1f} s of data",
            f"kept advancing >= {LIVE_S_GOAL:g} s", bool(b["cursor_kept_advancing"] and b["seconds"] >= LIVE_S_GOAL)),
        Row(f"browser: cursor behind the wall clock, first / last ({len(b.get('cursor') or [])} read)",
            f"{behind[0]:.1f} / {behind[-1]:.1f} s"),
        Row("browser: latency the viewer says, first / last", _first_last(b.get("viewer_latency"))),
        Row(f"browser: marks -> pixels p50 ({mk.get('n', 0)} of {mk.get('onsets', 0)} onsets)",
            f"{mk.get('p50', float('nan')):.0f} ms", f"<= {MARKS_PIXELS_MS_GOAL:g} ms",
            at_most(mk.get("p50"), MARKS_PIXELS_MS_GOAL)),
    ]


def _run(**kw: Any) -> dict[str, Any]:
    return bench_view(**kw)


def _spec() -> Any:
    from ..bench.registry import Benchmark

    return Benchmark("view", "isac view: the group with a live view and without it, and the marks' lag to the view",
                     _run, rows, {"rounds": 4, "teacher": None, "browser_s": 60.0}, issue="#30")


#: ``isac bench view`` and ``isac bench all`` (entry point ``isac_arch.benchmark_specs: view``)
BENCHMARK = _spec()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isac_arch.view._bench", description=__doc__.split("\n")[0])
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--teacher", help="the teacher whose example task is given (default: the first that has one); "
                                      "the marks' lag needs one whose work leaves marks")
    ap.add_argument("--browser-seconds", type=float, default=60.0,
                    help="how long Chromium watches the live view (0: no browser)")
    ap.add_argument("--late", action="store_true", help="open the browser on the rounds' view, after them (a "
                    "browser that comes late: handed the static part and the last 20 s only)")
    ap.add_argument("--check", action="store_true", help="exit 1 if a goal is missed")
    a = ap.parse_args(argv)
    if a.rounds < 1:
        ap.error(f"--rounds must be >= 1, got {a.rounds}")
    if a.browser_seconds < 0:
        ap.error(f"--browser-seconds must be >= 0, got {a.browser_seconds:g}")
    r = bench_view(rounds=a.rounds, teacher=a.teacher, browser_s=a.browser_seconds, late=a.late)
    print(json.dumps(r, indent=2, default=str))
    table = rows(r)
    for row in table:
        mark = "" if row.met is None else ("  ok" if row.met else "  MISSED")
        print(f"{row.figure:<52} {row.value:>22}  {row.goal}{mark}")
    return 1 if a.check and any(row.met is False for row in table) else 0


if __name__ == "__main__":
    sys.exit(main())
