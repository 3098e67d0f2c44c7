"""The writing skill's benchmarks, registered as ``isac bench labelling|learning|writing``.

``labelling`` teaches digits through the simulated arm (in one process, through the same functions the
agents call: :func:`isac_sim.teaching.teach`, :meth:`WritingSkill.learn`), and measures the recognisers on
writers the templates never saw (the bench enforces it by the ``writer`` field).
"""

from __future__ import annotations

import json
import random
import statistics
import sys
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

from isac_arch.cli.bench import CheckOpt

__all__ = ["bench_labelling", "teaching_cmd", "labelling_cmd", "learning_cmd", "writing_cmd", "stratified"]


def stratified(digits: list[Any], limit: int, seed: int) -> list[Any]:
    """``limit`` digits, as even across labels as the file allows, seeded."""
    by: dict[str, list[Any]] = defaultdict(list)
    for d in digits:
        by[d.label].append(d)
    rng = random.Random(seed)
    for v in by.values():
        rng.shuffle(v)
    out: list[Any] = []
    labels = sorted(by)
    i = 0
    while len(out) < limit and any(by.values()):
        lab = labels[i % len(labels)]
        if by[lab]:
            out.append(by[lab].pop())
        i += 1
    return out


@contextmanager
def _progress(description: str, total: int, enabled: bool = True) -> Iterator[Callable[[], None]]:
    """A transient progress bar on stderr while the block runs; yields ``advance()`` (a no-op if not enabled)."""
    if not enabled:
        yield lambda: None
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=Console(stderr=True), transient=True) as prog:
        task = prog.add_task(description, total=total)
        yield lambda: prog.advance(task)


def bench_labelling(data: str | Path | None = None, *, limit: int = 100, seed: int = 0,
                    use_tesseract: bool = True, progress: bool = True) -> dict[str, Any]:
    from isac_arch.skills import Episode
    from isac_skill_writing.digits import load_digits, teacher_path
    from isac_sim.physics import HOME_Q, ArmPhysics
    from isac_skill_writing.teaching import UnreachablePathError, teach

    from .skill import WritingSkill, _embed_full

    skill = WritingSkill({"use_tesseract": use_tesseract})
    template_writers = set(skill.recogniser.template_.template_writers)
    digits = load_digits(data)
    usable = [d for d in digits if d.writer not in template_writers]
    excluded = len(digits) - len(usable)
    sample = stratified(usable, limit, seed)
    assert not ({d.writer for d in sample} & template_writers)
    ph = ArmPhysics()
    rows = []
    with _progress("teach, learn, label", len(sample), progress) as advance:
        for d in sample:
            ph.reset(HOME_Q)
            try:
                ep = teach(ph, teacher_path(d))
            except UnreachablePathError as exc:
                rows.append({"id": d.id, "label": d.label, "error": str(exc)})
                continue
            e = Episode(id=d.id, kind="demonstration", meta={},
                        arrays={"theta": ep.theta(), "contact": ep.contact, "force": ep.force})
            try:
                L = skill.learn(e)
            except Exception as exc:  # a demonstration that cannot be learned is a result too
                rows.append({"id": d.id, "label": d.label, "writer": d.writer, "error": str(exc)})
                continue
            r = L.meta["recognised"]
            tess_alone = (r["tesseract"] or {}).get("label")
            if use_tesseract and not r.get("tesseract_consulted", r["tesseract"] is not None):
                # the skill skipped Tesseract (templates confident): read it anyway, outside the
                # timed labelling, so that "Tesseract alone" is measured on every digit
                Y = _embed_full(np.asarray(L.arrays["km.embedding01_"]), np.asarray(L.arrays["contact"]))
                tess_alone = skill.recogniser.tesseract_.recognise(Y, np.asarray(L.arrays["contact"])).label
            rows.append({"id": d.id, "writer": d.writer, "label": d.label, "combined": L.label,
                         "best": r["best"], "confidence": L.confidence, "template": r["template"]["label"],
                         "tesseract": tess_alone, "tesseract_consulted": bool(r.get("tesseract_consulted")),
                         "learning_ms": L.meta["timings_ms"]["knowledge_ms"] + L.meta["timings_ms"]["motion_ms"],
                         "labelling_ms": L.meta["timings_ms"]["labelling_ms"], "n_samples": L.meta["n_samples"]})
            advance()
    ok = [r for r in rows if "error" not in r]
    n = max(len(ok), 1)
    labels = [str(i) for i in range(10)]
    conf = np.zeros((10, 11), int)  # last column: unlabelled
    for r in ok:
        conf[int(r["label"]), 10 if r["combined"] is None else int(r["combined"])] += 1
    # one demonstration of each digit, drawn from these writers, is all labelled right with this chance
    per_class = [conf[c, c] / conf[c].sum() if conf[c].sum() else float("nan") for c in range(10)]
    return {
        "per_class_accuracy": dict(zip(labels, per_class)),
        "p_all_ten": float(np.prod(per_class)),
        "n": len(rows), "n_learned": len(ok), "errors": [r for r in rows if "error" in r],
        "writers": len({r.get("writer") for r in ok}), "excluded_template_writer_digits": excluded,
        "accuracy_combined": sum(r["combined"] == r["label"] for r in ok) / n,
        "accuracy_tesseract": sum(r["tesseract"] == r["label"] for r in ok) / n,
        "accuracy_template": sum(r["template"] == r["label"] for r in ok) / n,
        "accuracy_best_guess": sum(r["best"] == r["label"] for r in ok) / n,
        "unlabelled": sum(r["combined"] is None for r in ok) / n,
        "tesseract_consulted": sum(r["tesseract_consulted"] for r in ok) / n,
        "median_learning_ms": statistics.median(r["learning_ms"] for r in ok) if ok else None,
        "median_labelling_ms": statistics.median(r["labelling_ms"] for r in ok) if ok else None,
        "confusion": {"rows": labels, "cols": labels + ["unlabelled"], "counts": conf.tolist()},
        "rows": rows,
    }


def teaching_cmd(
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits")] = 30,
    seed: Annotated[int, typer.Option()] = 0,
    check: CheckOpt = False,
) -> None:
    """Teach N digits through the arm: teacher path vs FK of the recorded joints, contact, ink, real-time factor."""
    from isac_arch.cli.bench import report

    from .bench_specs import _teaching_rows
    from .bench_teaching import bench_teaching

    r = bench_teaching(data, limit=limit, seed=seed)
    report("kinesthetic teaching (40 mm digits, held-out writers)", r, _teaching_rows(r), json_, check)


def labelling_cmd(
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits (stratified by label)")] = 100,
    seed: Annotated[int, typer.Option()] = 0,
    tesseract: Annotated[bool, typer.Option(help="Run the paper's Tesseract recogniser too")] = True,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach digits through the arm, learn and label each: recognisers' accuracy, confusion, times."""
    from isac_arch.cli.bench import report

    from .bench_specs import _labelling_rows

    r = bench_labelling(data, limit=limit, seed=seed, use_tesseract=tesseract)
    rows = _labelling_rows(r)
    if not json_:
        from rich.console import Console
        from rich.table import Table

        t = Table(title="confusion (rows: taught; columns: label found)")
        for c in ["taught"] + r["confusion"]["cols"]:
            t.add_column(c, justify="right")
        for lab, counts in zip(r["confusion"]["rows"], r["confusion"]["counts"]):
            t.add_row(lab, *[str(c) if c else "." for c in counts])
        Console().print(t)
    report("labelling through the simulated arm", r, rows, json_, check)


def learning_cmd(
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    sizes: Annotated[str, typer.Option(help="Comma-separated N")] = "100,300,1000,3000",
    check: CheckOpt = False,
) -> None:
    """Time of each learning stage for N samples, beside scikit-learn doing the same steps, and of learning
    both models from 20 real demonstrations."""
    from isac_arch.cli.bench import report

    from .models.bench import bench_learning

    from .bench_specs import _learning_rows

    try:
        Ns = tuple(int(x) for x in sizes.split(","))
    except ValueError:
        raise typer.BadParameter(f"expected comma-separated whole numbers, e.g. 100,300; got {sizes!r}",
                                 param_hint="--sizes") from None
    if any(n < 10 for n in Ns):
        raise typer.BadParameter(f"each N must be at least 10 samples; got {sizes!r}", param_hint="--sizes")
    r = {str(k): v for k, v in bench_learning(Ns).items()}
    rows = _learning_rows(r)
    report("learning stages", r, rows, json_, check)


def writing_cmd(
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits (stratified by label)")] = 20,
    seed: Annotated[int, typer.Option()] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach, learn, label, command, write: ink against the teacher's path, read-back, latency, timing."""
    from isac_arch.cli.bench import report

    from .bench_writing import bench_writing

    from .bench_specs import _writing_rows

    r = bench_writing(data, limit=limit, seed=seed)
    rows = _writing_rows(r)
    report("writing through the group", r, rows, json_, check)
