"""The writing skill's benchmark commands: ``isac bench teaching|labelling|learning|writing|scale``.

Each runs its benchmark (``bench_teaching``, ``bench_labelling``, ``models.bench``, ``bench_writing``) and
prints the rows of :mod:`~isac_skill_writing.bench.specs`, the one place their goals are judged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from isac_arch.cli.bench import CheckOpt
from isac_arch.cli.common import fail

__all__ = ["teaching_cmd", "labelling_cmd", "learning_cmd", "writing_cmd", "scale_cmd", "sessions_cmd"]


def _body() -> str:
    """The body the benchmark teaches and writes with: the config's (``--body NAME`` on the command line)."""
    from isac_arch.cli.common import get_config

    return get_config(None, locate=False).body


def _labels_of(data: Path) -> set[str]:
    """Every label of a file in the shared format; a file that is not one is refused in one line (exit 2)."""
    from isac_handwriting.strokes import iter_records

    if not data.is_file():
        fail(f"--data {data}: no such file", code=2)
    try:
        labels = {str(r["label"]) for r in iter_records(data)}
    except (OSError, EOFError, ValueError, KeyError, TypeError) as exc:
        fail(f"--data {data} is not a file of the shared format (JSON lines with a label each; "
             f"../shared/data/README): {type(exc).__name__}: {exc}", code=2)
    if not labels:
        fail(f"--data {data} holds no records", code=2)
    return labels


def _span(labels: set[str] | frozenset[str]) -> str:
    """``0-9``, ``A-Z, a-z``: a set of labels said short."""
    out, run = [], []
    for c in sorted(labels) + [None]:
        if run and (c is None or len(c) != 1 or len(run[-1]) != 1 or ord(c) != ord(run[-1]) + 1):
            out.append(run[0] if len(run) == 1 else f"{run[0]}-{run[-1]}" if len(run) > 2 else ", ".join(run))
            run = []
        if c is not None:
            run.append(c)
    return ", ".join(out)


def _served_elsewhere(ctx: typer.Context, data: Optional[Path]) -> bool:
    """Run the installed benchmark that serves this one on ``data``'s labels (another skill's on its characters,
    :func:`isac_arch.bench.registry.for_labels`) if it is not this one; True if it ran.

    The options given here are passed on as given; one it does not take is refused (exit 2)."""
    if data is None:
        return False
    from isac_arch.bench.registry import all_benchmarks, for_labels
    from isac_arch.cli.common import err_console

    serves = ctx.info_name
    labels = _labels_of(data)
    specs = [b for b in all_benchmarks() if b.serves == serves]
    bench = for_labels(serves, labels, specs)
    if bench is None:
        known = "; ".join(f"{b.name}: {_span(b.labels)}" for b in specs) or "none"
        fail(f"--data {data}: its labels ({_span(labels)}) are not those of any installed `{serves}` "
             f"benchmark ({known})", code=2)
    if bench.name == serves:
        return False
    target = ctx.parent.command.get_command(ctx.parent, bench.name) if ctx.parent else None
    if target is None:
        fail(f"--data {data}: the {bench.name} benchmark for its labels has no command (`isac bench --help`)", code=2)
    theirs = {p.name: p for p in target.params}
    argv = ["--data", str(data)]
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name)
        if p.name == "data" or source is None or source.name not in ("COMMANDLINE", "ENVIRONMENT"):
            continue
        t = theirs.get(p.name)
        if t is None:
            fail(f"--data {data} holds {_span(labels)}: that is `isac bench {bench.name}`, which has no "
                 f"{p.opts[0]}", code=2)
        v = ctx.params[p.name]
        if getattr(t, "is_flag", False):
            argv += [t.opts[0]] if v else list(t.secondary_opts[:1])
        else:
            argv += [t.opts[0], str(v)]
    err_console.print(f"{data.name} holds {_span(labels)}: running `isac bench {bench.name}` ({bench.title})",
                      highlight=False, markup=False, soft_wrap=True)
    with target.make_context(bench.name, argv, parent=ctx.parent) as sub:
        target.invoke(sub)
    return True


def teaching_cmd(
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits")] = 30,
    seed: Annotated[int, typer.Option()] = 0,
    check: CheckOpt = False,
) -> None:
    """Teach N digits through the arm: teacher path vs FK of the recorded joints, contact, ink, real-time factor."""
    from isac_arch.cli.bench import report

    from .specs import _teaching_rows
    from isac_skill_writing.bench.teaching import bench_teaching

    r = bench_teaching(data, limit=limit, seed=seed, body=_body())
    report("kinesthetic teaching (40 mm digits, held-out writers)", r, _teaching_rows(r), json_, check)


def labelling_cmd(
    ctx: typer.Context,
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits (stratified by label)")] = 100,
    seed: Annotated[int, typer.Option()] = 0,
    tesseract: Annotated[bool, typer.Option(help="Run the paper's Tesseract recogniser too")] = True,
    by_writer: Annotated[bool, typer.Option("--by-writer", help="Draw the digits as even across writers as the "
                                            "labels allow, not by label alone")] = False,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach digits through the arm, learn and label each: recognisers' accuracy, confusion, times.

    A --data file of other characters (letters) runs the installed benchmark that knows them instead."""
    if _served_elsewhere(ctx, data):
        return
    from isac_arch.cli.bench import report

    from .specs import _labelling_rows

    from isac_skill_writing.bench.labelling import bench_labelling

    r = bench_labelling(data, limit=limit, seed=seed, use_tesseract=tesseract, by_writer=by_writer, body=_body())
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

    from isac_handwriting.bench.learning import bench_learning

    from .specs import _learning_rows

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
    ctx: typer.Context,
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit: Annotated[int, typer.Option(help="How many digits (stratified by label)")] = 20,
    seed: Annotated[int, typer.Option()] = 0,
    pacing: Annotated[str, typer.Option(help="The arm's pacing: fast (lock-step, as fast as it goes) or "
                                             "realtime (the control rate of the wall clock)")] = "fast",
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Teach, learn, label, command, write: ink against the teacher's path, read-back, latency, timing.

    A --data file of other characters (letters) runs the installed benchmark that knows them instead."""
    if _served_elsewhere(ctx, data):
        return
    from isac_arch.cli.bench import report

    from isac_skill_writing.bench.writing import bench_writing

    from .specs import _writing_rows

    if pacing not in ("fast", "realtime"):
        fail(f"--pacing is fast or realtime, not {pacing!r}", code=2)
    r = bench_writing(data, limit=limit, seed=seed, pacing=pacing, body=_body())
    rows = _writing_rows(r)
    report(f"writing through the group ({pacing} pacing)", r, rows, json_, check)


def _ints(text: str, option: str, low: int = 1) -> tuple[int, ...]:
    try:
        v = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        v = ()
    if not v or any(x < low for x in v):
        raise typer.BadParameter(f"expected comma-separated whole numbers of at least {low}, e.g. 10,100; "
                                 f"got {text!r}", param_hint=option)
    return v


def scale_cmd(
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: the shared UNIPEN "
                                                      "file, $ISAC_UNIPEN or ../shared/data; else the shipped subset)")] = None,
    sizes: Annotated[str, typer.Option(help="Behaviour models in memory, comma-separated")] = "10,100,1000,10000",
    lengths: Annotated[str, typer.Option(help="Digits per command, comma-separated")] = "1,5,20",
    robots: Annotated[str, typer.Option(help="Robots (groups) at once on this machine, comma-separated")] = "1,2,4",
    n_real: Annotated[int, typer.Option("--n-real", help="Real models taught and learned (then stored as copies)")] = 200,
    parts: Annotated[str, typer.Option(help="Which parts: memory, commands, robots")] = "memory,commands,robots",
    reps: Annotated[int, typer.Option(help="Retrievals per size")] = 20,
    label_reps: Annotated[int, typer.Option("--label-reps", help="Demonstrations labelled per size")] = 5,
    command_reps: Annotated[int, typer.Option("--command-reps", help="Commands per length")] = 3,
    idle_s: Annotated[float, typer.Option("--idle-s", help="Seconds of idle CPU measured")] = 10.0,
    rate_s: Annotated[float, typer.Option("--rate-s", help="Seconds of control rate measured")] = 5.0,
    seed: Annotated[int, typer.Option()] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: CheckOpt = False,
) -> None:
    """Cost as the work grows: long-term memory of 10 to 10,000 behaviour models (store, ls, retrieval,
    labelling, PSS), commands of 1 to 20 digits (command to first setpoint), 1 to 4 robots on one machine (idle
    CPU, control rate while one writes)."""
    from isac_arch.cli.bench import report

    from isac_skill_writing.bench.scale import bench_scale, rows

    chosen = tuple(p.strip() for p in parts.split(",") if p.strip())
    if not chosen or set(chosen) - {"memory", "commands", "robots"}:
        raise typer.BadParameter(f"parts are memory, commands, robots; got {parts!r}", param_hint="--parts")
    if n_real < 1 or min(reps, label_reps, command_reps) < 1 or not (idle_s > 0 and rate_s > 0):
        fail("--n-real and the repetitions must be at least 1, --idle-s and --rate-s above 0", code=2)
    if data is not None and not data.is_file():
        fail(f"--data {data}: no such file", code=2)
    r = bench_scale(data, sizes=_ints(sizes, "--sizes"), lengths=_ints(lengths, "--lengths"),
                    robots=_ints(robots, "--robots"), n_real=n_real, reps=reps, label_reps=label_reps,
                    command_reps=command_reps, idle_s=idle_s, rate_s=rate_s, parts=chosen, seed=seed, body=_body(),
                    progress=not json_)
    report("cost as the work grows (issue 26)", r, rows(r), json_, check)


def sessions_cmd(
    ctx: typer.Context,
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: shipped subset)")] = None,
    limit_writers: Annotated[Optional[int], typer.Option("--limit-writers", help="At most N writers (a seeded "
                                                         "draw)")] = None,
    per_writer: Annotated[Optional[int], typer.Option("--per-writer", help="At most N demonstrations per "
                                                      "writer (the first of their session)")] = None,
    min_per_writer: Annotated[int, typer.Option("--min-per-writer", help="Only writers of at least N digits")] = 1,
    seed: Annotated[int, typer.Option(help="Seed of the writers' draw and of each session's order")] = 0,
    tesseract: Annotated[bool, typer.Option(help="Run the paper's Tesseract recogniser too")] = True,
    cache: Annotated[Optional[Path], typer.Option(help="Cache of the arm's demonstrations (default "
                                                  "~/.cache/isac/demonstrations)")] = None,
    no_cache: Annotated[bool, typer.Option("--no-cache", help="Teach every demonstration through the arm")] = False,
    keep: Annotated[Optional[Path], typer.Option(help="Keep each session's LTM file in this folder")] = None,
    memory_models: Annotated[int, typer.Option("--memory-models", help="After the sessions, label 60 more "
                                               "demonstrations with N of their models in one person's LTM file "
                                               "(0: not)")] = 0,
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    check: Annotated[bool, typer.Option("--check", help="Exit 1, naming them, if any goal is missed")] = False,
) -> None:
    """Teaching sessions as a person gives them: each unseen writer's digits in a random order, taught through
    the arm, labelled, and corrected when wrong (through `isac memory relabel`'s path): accuracy of the session,
    of the first demonstration of each class, after the first correction, corrections per 50."""
    from isac_arch.cli.bench import report

    from .sessions import bench_sessions, rows, writer_table

    if _served_elsewhere(ctx, data):
        return
    for name, v in (("--limit-writers", limit_writers), ("--per-writer", per_writer),
                    ("--min-per-writer", min_per_writer)):
        if v is not None and v < 1:
            fail(f"{name} must be at least 1; got {v}", code=2)
    if memory_models < 0:
        fail(f"--memory-models must be at least 0; got {memory_models}", code=2)
    if keep is not None and keep.exists() and not keep.is_dir():
        fail(f"--keep {keep}: not a folder", code=2)
    try:
        r = bench_sessions(data, limit_writers=limit_writers, per_writer=per_writer, min_per_writer=min_per_writer,
                           seed=seed, use_tesseract=tesseract, body=_body(),
                           cache_dir=None if no_cache else cache if cache is not None else "default", keep=keep,
                           memory_models=memory_models, progress=True)
    except ValueError as exc:
        fail(str(exc), code=2)
        return
    if not json_:
        from rich.console import Console

        Console().print(writer_table(r))
    report(f"teaching sessions with corrections (issue 28; {r['seconds']:.0f} s)", r, rows(r), json_, check)
