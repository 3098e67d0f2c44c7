"""``isac bench all``: run every registered benchmark, write ``report.json``, ``report.md`` and plots."""

from __future__ import annotations

import json
import platform
import time
import traceback
from pathlib import Path
from typing import Any

import numpy as np

from ..messages import json_safe
from .registry import Benchmark, all_benchmarks

__all__ = ["run_all", "markdown"]


def markdown(rep: dict[str, Any]) -> str:
    lines = ["# isac-arch benchmark report", "",
             f"Generated {rep['generated']} on {rep['machine']} with `isac bench all` "
             f"({rep['seconds']:.0f} s in all).", ""]
    for b in rep["benchmarks"]:
        lines += [f"## {b['title']} (`isac bench {b['name']}`{', issue ' + b['issue'] if b['issue'] else ''})", ""]
        if b.get("error"):
            lines += [f"**failed**: `{b['error'].splitlines()[-1]}`", ""]
            continue
        lines += ["| figure | value | goal |", "| --- | --- | --- |"]
        lines += [f"| {f} | {v} | {g} |" for f, v, g in b["rows"]]
        goals = b["result"].get("goals") if isinstance(b["result"], dict) else None
        if goals:
            met = []
            for k, v in goals.items():
                ok = v.get("met") if isinstance(v, dict) else v
                met.append(f"{'✅' if ok else '❌'} {k}")
            lines += ["", "Goals: " + "; ".join(met)]
        for p in b.get("plots", []):
            lines += ["", f"![{Path(p).stem}]({Path(p).name})"]
        lines += [f"", f"_{b['seconds']:.0f} s_", ""]
    return "\n".join(lines) + "\n"


def _plots(b: Benchmark, r: dict[str, Any], out: Path) -> list[str]:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    paths = []
    if b.name == "labelling" and "confusion" in r:
        c = np.asarray(r["confusion"]["counts"])
        fig, ax = plt.subplots(figsize=(5.5, 4.5))
        ax.imshow(c, cmap="Blues")
        ax.set_xticks(range(c.shape[1]), r["confusion"]["cols"], rotation=45)
        ax.set_yticks(range(c.shape[0]), r["confusion"]["rows"])
        for i in range(c.shape[0]):
            for j in range(c.shape[1]):
                if c[i, j]:
                    ax.text(j, i, str(c[i, j]), ha="center", va="center", fontsize=8)
        ax.set_xlabel("label found")
        ax.set_ylabel("digit taught")
        ax.set_title("Labelling through the arm (combined recogniser)")
        fig.tight_layout()
        p = out / "labelling_confusion.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
    if b.name == "learning":
        Ns = sorted(int(k) for k in r if k.isdigit())
        if Ns:
            fig, ax = plt.subplots(figsize=(5.5, 4))
            ax.loglog(Ns, [r[str(n)]["total"] for n in Ns], "o-", label="isac-arch (all stages)")
            ax.loglog(Ns, [r[str(n)]["sk_isomap"] + r[str(n)]["sk_gp"] for n in Ns], "s--",
                      label="scikit-learn Isomap + GPR")
            ax.set_xlabel("samples N")
            ax.set_ylabel("seconds")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
            ax.set_title("Learning time against N")
            fig.tight_layout()
            p = out / "learning_vs_N.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(str(p))
    if b.name == "writing" and r.get("rows"):
        rows = [x for x in r["rows"] if "rms_mm" in x]
        if rows:
            fig, ax = plt.subplots(figsize=(6, 3.5))
            ax.bar(range(len(rows)), [x["rms_mm"] for x in rows], color="0.4")
            ax.axhline(1.0, color="r", lw=1, label="goal 1.0 mm")
            ax.set_xticks(range(len(rows)), [x["label"] for x in rows])
            ax.set_ylabel("ink vs teacher RMS, mm")
            ax.set_title("Written digits against the teacher's path")
            ax.legend()
            fig.tight_layout()
            p = out / "writing_rms.png"
            fig.savefig(p, dpi=110)
            plt.close(fig)
            paths.append(str(p))
    if b.name == "teaching" and r.get("rows"):
        rows = r["rows"]
        fig, ax = plt.subplots(figsize=(6, 3.5))
        ax.hist([x["rms_fk_mm"] for x in rows], bins=15, color="0.4")
        ax.axvline(0.5, color="r", lw=1, label="goal 0.5 mm")
        ax.set_xlabel("teacher path vs FK of recorded joints, RMS mm")
        ax.set_ylabel("digits")
        ax.legend()
        fig.tight_layout()
        p = out / "teaching_rms.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(str(p))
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
            entry["rows"] = b.rows(r)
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
