"""Every benchmark of the project, for ``isac bench all``: the core's and those skills register.

A benchmark is a :class:`Benchmark`: a name, a title, ``run(**defaults) -> dict`` (JSON-able),
``rows(result) -> [Row, ...]`` for the human table and, optionally, ``plots(result) -> {name: matplotlib
Figure}`` (the report writes ``<name>.png``). Skills register theirs under the entry-point group
``isac_arch.benchmark_specs`` (a :class:`Benchmark` object or a list of them).

A row that states a goal also judges it (:attr:`Row.met`), from the same numbers it prints: the rows are
the one place a goal is written down, and ``isac bench ... --check`` exits 1 on any row whose goal is missed.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Callable

import numpy as np

from .table import Row, at_least, at_most, missed  # defined there, below the benchmarks that use them

__all__ = ["Benchmark", "Row", "at_least", "at_most", "missed", "core_benchmarks", "all_benchmarks", "for_labels"]

log = logging.getLogger("isac.bench")


@dataclass
class Benchmark:
    name: str
    title: str
    run: Callable[..., dict[str, Any]]
    rows: Callable[[dict[str, Any]], list[Row]]
    defaults: dict[str, Any] = field(default_factory=dict)
    issue: str = ""
    #: the result's pictures, ``{file stem: matplotlib Figure}``; called only when matplotlib imports
    plots: Callable[[dict[str, Any]], dict[str, Any]] | None = None
    #: the benchmark command it stands for on other data: ``isac bench <serves> --data FILE`` runs the
    #: benchmark whose :attr:`labels` hold every label of FILE (a skill's bench on its own characters)
    serves: str = ""
    #: the labels of the data it measures on (for :func:`for_labels`)
    labels: frozenset[str] = frozenset()


def for_labels(serves: str, labels: set[str], benchmarks: list[Benchmark] | None = None) -> Benchmark | None:
    """The benchmark that serves ``serves`` on data labelled ``labels``: of those whose labels hold them all,
    the one that knows the fewest (the most specific); None if none does."""
    fits = [b for b in (all_benchmarks() if benchmarks is None else benchmarks)
            if b.serves == serves and b.labels and set(labels) <= b.labels]
    return min(fits, key=lambda b: len(b.labels)) if fits else None


def _blackboard_rows(r: dict[str, Any]) -> list[Row]:
    rows = []
    for mode in ("raw", "layer"):
        m = r[mode]
        layer = mode == "layer"
        rows += [
            Row(f"{mode}: round trip p50", f"{m['rtt_p50_ms']:.3f} ms"),
            Row(f"{mode}: round trip p99", f"{m['rtt_p99_ms']:.3f} ms", *(("< 2 ms", m["rtt_p99_ms"] < 2.0)
                                                                           if layer else ())),
            Row(f"{mode}: throughput", f"{m['throughput_msg_s']:,.0f} msg/s",
                *(("≥ 20,000", at_least(m["throughput_msg_s"], 20_000)) if layer else ())),
        ]
    rows.append(Row("p50 overhead ratio (layer / raw)", f"{r['p50_overhead_ratio']:.2f}", "≤ 1.5",
                    at_most(r["p50_overhead_ratio"], 1.5)))
    # issue 12: typed payloads must not cost
    rows.append(Row("p50 overhead ratio, typed payloads (issue 12)", f"{r['p50_overhead_ratio']:.2f}", "≤ 1.2",
                    at_most(r["p50_overhead_ratio"], 1.2)))
    share = r["layer"]["throughput_msg_s"] / r["raw"]["throughput_msg_s"]
    rows.append(Row("layer throughput / raw (issue 12)", f"{share:.1%}", "≥ 25 %", at_least(share, 0.25)))
    return rows


def _reactive_rows(r: dict[str, Any]) -> list[Row]:
    modes = r.get("modes") or {"idle": r}
    rows = []
    for mode, m in modes.items():
        if "skipped" in m:
            rows.append(Row(f"{mode}: skipped", m["skipped"]))
            continue
        L, S = m["latency_ms"], m["latency_control_steps"]
        rows += [
            Row(f"{mode}: percept → stop, p50", f"{L['p50']:.3f} ms ({S['p50']:.2f} steps)"),
            Row(f"{mode}: percept → stop, p99 ({m['rounds']} rounds)", f"{L['p99']:.3f} ms ({S['p99']:.2f} steps)",
                "≤ 1 step, ≤ 5 ms", at_most(S["p99"], 1.0) and at_most(L["p99"], 5.0)),
            Row(f"{mode}: percept → stop, max", f"{L['max']:.3f} ms ({S['max']:.2f} steps)"),
            Row(f"{mode}: control steps from the percept's arrival to the stop, max", f"{m['steps_since_percept_max']}",
                "≤ 1", at_most(m["steps_since_percept_max"], 1)),
        ]
        if "inbox_ms" in m:
            rows.append(Row(f"{mode}: of which waiting in the actuator's inbox, p50 / max",
                            f"{m['inbox_ms']['p50']:.3f} / {m['inbox_ms']['max']:.3f} ms"))
    if "demonstrations_refused" in modes.get("teaching", {}):
        t = modes["teaching"]
        rows.append(Row("teaching: stopped demonstrations refused (not stored)",
                        f"{t['demonstrations_refused']} of {t['rounds']}", "all",
                        t["demonstrations_refused"] == t["rounds"]))
    rows.append(Row("idle: joint drift 50 ms after the stop", f"{r['held_still_rad_after_50ms']:.2e} rad",
                    "holds still (≤ 1e-4 rad)", at_most(r["held_still_rad_after_50ms"], 1e-4)))
    return rows


def _ltm_rows(r: dict[str, Any]) -> list[Row]:
    rows = []
    for mode in ("agent", "direct"):
        m = r[mode]
        for op in ("write", "read"):
            rows.append(Row(f"{mode}: {op}s", f"{m[op]['per_s']:,.0f} /s"))
            rows.append(Row(f"{mode}: {op} p50 / p95", f"{m[op]['ms_p50']:.2f} / {m[op]['ms_p95']:.2f} ms"))
        rows.append(Row(f"{mode}: bit-identical", str(m["bit_identical"]), "True", m["bit_identical"] is True))
    return rows


def _chaos_rows(r: dict[str, Any]) -> list[Row]:
    kills = [k for k in r["kills"] if "error" not in k and not k.get("killed_after_answer")]
    answers = [k["answer_s"] for k in kills if k.get("answer_s") is not None]
    unanswered = [k for k in kills if k.get("answer_s") is None]
    late = [k for k in kills if k.get("answer_s") is not None and k["answer_s"] > 10.0]
    moved = [k for k in kills if not (k.get("moved_after_answer_rad", float("nan")) <= 1e-3)]
    stuck = [k for k in kills if k.get("stuck")]
    rows = [
        Row("kills (agent x moment)", f"{len(kills)} of {len(r['kills'])} scenarios",
            f"= {len(r['kills'])}", len(kills) == len(r["kills"])),
        Row("tasks answered within 10 s of the kill", f"{len(kills) - len(unanswered) - len(late)} / {len(kills)}",
            "all", not unanswered and not late),
        Row("answer after the kill, p50 / max", f"{np.percentile(answers, 50):.2f} / {max(answers):.2f} s"
            if answers else "-"),
        Row("unasked motions (> 1 mrad after the answer)", str(len(moved)), "0", not moved),
        Row("stuck states", str(len(stuck)), "0", not stuck),
        Row("acknowledged LTM entries lost", f"{len(r['lost_entries'])} of {r['acknowledged_entries']}", "0",
            not r["lost_entries"]),
    ]
    for k in r["kills"]:
        if "error" in k or k.get("killed_after_answer") or k.get("answer_s") is None or k.get("stuck"):
            rows.append(Row(f"  {k['agent']} while {k['moment']}",
                            str(k.get("error") or ("killed after the answer" if k.get("killed_after_answer")
                                                   else k.get("stuck") or "no answer"))[:60]))
    o = r.get("outsider")
    if o:
        rows += [
            Row("no credential: connected", "yes" if o["connected"] else "no (refused)"),
            Row("no credential: samples read / answers / arm moved",
                f"{o['samples_read']} / {o['answers']} / {o['arm_moved_rad'] or 0:.1e} rad", "0 / 0 / 0",
                o["samples_read"] == 0 and o["answers"] == 0 and not (o["arm_moved_rad"] or 0) > 1e-3),
        ]
    h = r.get("hostile")
    if h:
        rows.append(Row("fuzz and coercion cases: arm moved", f"{h['arm_moved_rad']:.1e} rad "
                        f"({len(h['setpoint_cases'])} setpoints, {len(h['commands'])} commands)", "0 motions",
                        h["arm_moved_rad"] <= 1e-3))
        obeyed = [c for c, code in h["commands"].items() if code == 0]
        rows.append(Row("fuzz commands answered as done", str(len(obeyed)) + (f" ({', '.join(obeyed)})" if obeyed
                                                                               else ""), "0", not obeyed))
    f = r.get("flood")
    if f:
        shares = [x["control_rate_share"] for x in r.get("floods", [])]
        rows += [
            Row("flood: messages sent on the actuator's keys", f"{f['messages_sent']:,} in {f['seconds']:g} s"),
            Row("flood: control rate / nominal" + (" (the lowest flood)" if len(r.get("floods", [])) > 1 else ""),
                f"{f['control_rate_share']:.1%} of {f['control_hz']:g} Hz", "≥ 95 %",
                at_least(f["control_rate_share"], 0.95)),
            *([Row("floods at ≥ 95 % of the control rate", f"{sum(x >= 0.95 for x in shares)} of {len(shares)} "
                   f"({', '.join(f'{x:.1%}' for x in shares)})")] if len(shares) > 1 else []),
            Row("flood: over-limit percepts that stopped the arm", f"{f['stops']} / {f['percepts_sent']}"),
            Row("flood: reactive stop p99", "-" if f["stop_steps_p99"] is None else
                f"{f['stop_steps_p99']:.0f} control steps", "≤ 1 step", at_most(f["stop_steps_p99"], 1.0)),
            Row("flood: percept → stop end to end, p99", "-" if f.get("stop_latency_ms_p99") is None else
                f"{f['stop_latency_ms_p99']:.2f} ms"),
            Row("flood: actuator memory growth", f"{f['rss_growth_mb']:.1f} MB", "≤ 50 MB",
                at_most(f["rss_growth_mb"], 50.0)),
        ]
    return rows


def _run_chaos(**kw: Any) -> dict[str, Any]:
    from .chaos import bench_chaos

    return bench_chaos(**kw)


def _run_ltm(**kw: Any) -> dict[str, Any]:
    from .ltm import bench_ltm

    return bench_ltm(**kw)


def _run_blackboard(**kw: Any) -> dict[str, Any]:
    from .blackboard import bench_blackboard

    return bench_blackboard(**kw)


def _run_reactive(**kw: Any) -> dict[str, Any]:
    from .reactive import bench_reactive

    return bench_reactive(**kw)


def _run_record(**kw: Any) -> dict[str, Any]:
    from .record import bench_record

    return bench_record(**kw)


def _record_rows(r: dict[str, Any]) -> list[Row]:
    from .record import rows

    return rows(r)


def _run_footprint(**kw: Any) -> dict[str, Any]:
    from .footprint import bench_footprint

    return bench_footprint(**kw)


def _footprint_rows(r: dict[str, Any]) -> list[Row]:
    from .footprint import rows

    return rows(r)


def _footprint_plots(r: dict[str, Any]) -> dict[str, Any]:
    from .footprint import plots

    return plots(r)


def _run_hosts(**kw: Any) -> dict[str, Any]:
    from .hosts import bench_hosts

    return bench_hosts(**kw)


def _hosts_rows(r: dict[str, Any]) -> list[Row]:
    from .hosts import rows

    return rows(r)


def core_benchmarks() -> list[Benchmark]:
    return [
        Benchmark("blackboard", "Blackboard layer vs raw Zenoh (across processes, loopback)", _run_blackboard,
                  _blackboard_rows, {"n": 3000, "flood": 50_000}, issue="#2"),
        Benchmark("reactive", "Reactive loop: over-limit percept to the arm's stop (idle, teaching, moving)",
                  _run_reactive, _reactive_rows, {"rounds": 50}, issue="#3, #12"),
        Benchmark("ltm", "Long-term memory: behaviour-model-sized entries", _run_ltm, _ltm_rows, {}, issue="#3"),
        Benchmark("chaos", "Faults during work (kill -9 of each agent teaching, planning, writing) and floods",
                  _run_chaos, _chaos_rows, {"flood_s": 20.0}, issue="#18"),
        Benchmark("record", "isac record: every key to MCAP at the full sensor rate", _run_record, _record_rows,
                  {"seconds": 20.0}, issue="#15"),
        Benchmark("footprint", "The group at rest: CPU and PSS per process, time to ready, what each agent imports",
                  _run_footprint, _footprint_rows, {"idle_s": 30.0, "warm": 5, "taught": 100}, issue="#26", plots=_footprint_plots),
        Benchmark("hosts", "Brain and arm on two network hosts: TLS, 0 and 20 ms each way, 10 link cuts", _run_hosts,
                  _hosts_rows, {"cuts": 10}, issue="#29"),
    ]


def all_benchmarks() -> list[Benchmark]:
    out = core_benchmarks()
    for ep in entry_points(group="isac_arch.benchmark_specs"):
        try:
            obj = ep.load()
        except Exception as exc:
            log.error("benchmark spec %s = %s cannot be loaded: %s", ep.name, ep.value, exc)
            continue
        out.extend(obj if isinstance(obj, (list, tuple)) else [obj])
    return out
