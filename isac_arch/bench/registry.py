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
from typing import Any, Callable, NamedTuple

import math

__all__ = ["Benchmark", "Row", "at_least", "at_most", "missed", "core_benchmarks", "all_benchmarks"]

log = logging.getLogger("isac.bench")


class Row(NamedTuple):
    """One line of a benchmark's table: the figure, its value as printed, and the goal it is held to.

    ``met`` is True or False when the row states a goal, None when it only reports; a NaN or missing
    value never meets a goal.
    """

    figure: str
    value: str
    goal: str = ""
    met: bool | None = None


def at_most(x: Any, bound: float) -> bool:
    """``x <= bound``, False for a missing or NaN ``x``."""
    return x is not None and not (isinstance(x, float) and math.isnan(x)) and x <= bound


def at_least(x: Any, bound: float) -> bool:
    """``x >= bound``, False for a missing or NaN ``x``."""
    return x is not None and not (isinstance(x, float) and math.isnan(x)) and x >= bound


def missed(rows: list[Row]) -> list[Row]:
    """The rows whose goal was missed."""
    return [r for r in rows if r.met is False]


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


def _run_ltm(**kw: Any) -> dict[str, Any]:
    from .ltm import bench_ltm

    return bench_ltm(**kw)


def _run_blackboard(**kw: Any) -> dict[str, Any]:
    from .blackboard import bench_blackboard

    return bench_blackboard(**kw)


def _run_reactive(**kw: Any) -> dict[str, Any]:
    from .reactive import bench_reactive

    return bench_reactive(**kw)


def core_benchmarks() -> list[Benchmark]:
    return [
        Benchmark("blackboard", "Blackboard layer vs raw Zenoh (across processes, loopback)", _run_blackboard,
                  _blackboard_rows, {"n": 3000, "flood": 50_000}, issue="#2"),
        Benchmark("reactive", "Reactive loop: over-limit percept to the arm's stop (idle, teaching, moving)",
                  _run_reactive, _reactive_rows, {"rounds": 50}, issue="#3, #12"),
        Benchmark("ltm", "Long-term memory: behaviour-model-sized entries", _run_ltm, _ltm_rows, {}, issue="#3"),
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
