"""``isac bench all``: run every registered benchmark, write ``report.json``, ``report.md`` and plots."""

from __future__ import annotations

import json
import platform
import time
import traceback
from pathlib import Path
from typing import Any

from ..messages import json_safe
from .registry import Benchmark, Row, all_benchmarks

__all__ = ["run_all", "markdown", "missed_goals"]


def missed_goals(rep: dict[str, Any]) -> list[str]:
    """One line per missed goal or failed benchmark of a report: ``"<bench>: <figure> = <value> (goal <goal>)"``."""
    out = []
    for b in rep["benchmarks"]:
        if b.get("error"):
            out.append(f"{b['name']}: failed to run ({b['error'].splitlines()[0]})")
        out += [f"{b['name']}: {f} = {v} (goal {g})" for f, v, g, met in b["rows"] if met is False]
    return out


def _mark(goal: str, met: bool | None) -> str:
    return goal if met is None else f"{'✅' if met else '❌'} {goal}"


def markdown(rep: dict[str, Any]) -> str:
    lines = ["# isac-arch benchmark report", "",
             f"Generated {rep['generated']} on {rep['machine']} with `isac bench all` "
             f"({rep['seconds']:.0f} s in all).", ""]
    miss = missed_goals(rep)
    n_goals = sum(met is not None for b in rep["benchmarks"] for *_, met in b["rows"])
    if miss:
        lines += [f"**{len(miss)} missed** (of {n_goals} goals; `isac bench all --check` exits 1 on them):", ""]
        lines += [f"- ❌ {m}" for m in miss] + [""]
    else:
        lines += [f"All {n_goals} goals met.", ""]
    for b in rep["benchmarks"]:
        lines += [f"## {b['title']} (`isac bench {b['name']}`{', issue ' + b['issue'] if b['issue'] else ''})", ""]
        if b.get("error"):
            lines += [f"**failed**: `{b['error'].splitlines()[0]}`", ""]
            continue
        lines += ["| figure | value | goal |", "| --- | --- | --- |"]
        lines += [f"| {f} | {v} | {_mark(g, met)} |" for f, v, g, met in b["rows"]]
        for p in b.get("plots", []):
            lines += ["", f"![{Path(p).stem}]({Path(p).name})"]
        lines += ["", f"_{b['seconds']:.0f} s_", ""]
    return "\n".join(lines) + "\n"


def _plots(b: Benchmark, r: dict[str, Any], out: Path) -> list[str]:
    """Write the benchmark's figures as ``<name>.png`` in ``out``; without matplotlib, none."""
    if b.plots is None:
        return []
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    paths = []
    for name, fig in b.plots(r).items():
        fig.tight_layout()
        p = out / f"{name}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    return paths


def replot(report: str | Path, out: str | Path) -> list[str]:
    """Draw the figures of a ``report.json`` written by :func:`run_all` again, with today's plotting functions,
    into ``out`` (the results are the report's: nothing is measured); the paths written."""
    rep = json.loads(Path(report).read_text())
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    benches = {b.name: b for b in all_benchmarks()}
    paths: list[str] = []
    for entry in rep["benchmarks"]:
        b = benches.get(entry["name"])
        if b is not None and entry.get("result"):
            paths += _plots(b, entry["result"], out)
    return paths


def run_all(out: Path, *, names: list[str] | None = None, progress: bool = True) -> dict[str, Any]:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    benches = [b for b in all_benchmarks() if names is None or b.name in names]
    if names:
        unknown = set(names) - {b.name for b in benches}
        if unknown:
            raise SystemExit(f"unknown benchmarks {sorted(unknown)}: expected some of "
                             f"{[b.name for b in all_benchmarks()]}")
    t0 = time.time()
    done = []
    from rich.console import Console

    con = Console(stderr=True)
    for b in benches:
        if progress:
            con.print(f"[bold]bench {b.name}[/]: {b.title} ...")
        t = time.time()
        entry: dict[str, Any] = {"name": b.name, "title": b.title, "issue": b.issue, "defaults": b.defaults}
        try:
            r = b.run(**b.defaults)
            entry["result"] = json_safe(r)
            entry["rows"] = [list(Row(*row)) for row in b.rows(r)]  # a skill's 3-tuples: no goal judged
            entry["plots"] = _plots(b, entry["result"], out)
        except Exception as exc:  # one failing benchmark must not lose the others' figures
            entry["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=5)}"
            entry["result"], entry["rows"] = {}, []
            con.print(f"[red]bench {b.name} failed: {exc}[/]")
        entry["seconds"] = time.time() - t
        done.append(entry)
        rep = {"generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               "machine": f"{platform.machine()}, {__import__('os').cpu_count()} cores, Python {platform.python_version()}",
               "seconds": time.time() - t0, "benchmarks": done}
        (out / "report.json").write_text(json.dumps(rep, indent=1, default=str))
        (out / "report.md").write_text(markdown(rep))
    return rep
