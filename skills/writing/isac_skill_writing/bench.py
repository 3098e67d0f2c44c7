"""The writing skill's benchmark commands: ``isac bench teaching|labelling|learning|writing``.

Each runs its benchmark (``bench_teaching``, ``bench_labelling``, ``models.bench``, ``bench_writing``) and
prints the rows of :mod:`~isac_skill_writing.bench_specs`, the one place their goals are judged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from isac_arch.cli.bench import CheckOpt

__all__ = ["teaching_cmd", "labelling_cmd", "learning_cmd", "writing_cmd"]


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
    by_writer: Annotated[bool, typer.Option("--by-writer", help="Draw the digits as even across writers as the "
                                            "labels allow, not by label alone")] = False,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach digits through the arm, learn and label each: recognisers' accuracy, confusion, times."""
    from isac_arch.cli.bench import report

    from .bench_specs import _labelling_rows

    from .bench_labelling import bench_labelling

    r = bench_labelling(data, limit=limit, seed=seed, use_tesseract=tesseract, by_writer=by_writer)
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
    pacing: Annotated[str, typer.Option(help="The arm's pacing: fast (lock-step, as fast as it goes) or "
                                             "realtime (the control rate of the wall clock)")] = "fast",
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach, learn, label, command, write: ink against the teacher's path, read-back, latency, timing."""
    from isac_arch.cli.bench import report

    from .bench_writing import bench_writing

    from .bench_specs import _writing_rows

    if pacing not in ("fast", "realtime"):
        from isac_arch.cli.common import err_console

        err_console.print(f"error: --pacing is fast or realtime, not {pacing!r}", highlight=False)
        raise typer.Exit(2)
    r = bench_writing(data, limit=limit, seed=seed, pacing=pacing)
    rows = _writing_rows(r)
    report(f"writing through the group ({pacing} pacing)", r, rows, json_, check)
