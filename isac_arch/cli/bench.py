"""``isac bench ...``: every benchmark prints a human table, or JSON with ``--json``."""

from __future__ import annotations

import sys

from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.table import Table

from ..bench.registry import Row, missed
from .common import JsonOpt, console, err_console, fail, print_json

bench_app = typer.Typer(help="Benchmarks: each prints the figures its issue names, --json for scripts; "
                             "--check exits 1 when a goal is missed.", no_args_is_help=True)

#: ``--check``, for every benchmark command (skills' too: ``from isac_arch.cli.bench import CheckOpt, report``)
CheckOpt = Annotated[bool, typer.Option("--check", help="Exit 1, naming them, if any goal is missed")]


def report(title: str, result: dict[str, Any], rows: list[Any], json_: bool, check: bool = False) -> None:
    """Print ``result`` as JSON (with the goals judged), or ``rows`` (:class:`Row`) as a table.

    With ``check``, exit 1 after printing when a row's goal is missed, naming each on stderr.
    """
    rows = [Row(*r) for r in rows]
    if json_:
        goals = [{"figure": r.figure, "value": r.value, "goal": r.goal, "met": r.met} for r in rows
                 if r.met is not None]
        print_json({**result, "goals": goals})
    else:
        t = Table(title=title)
        t.add_column("figure")
        t.add_column("value", justify="right")
        t.add_column("goal")
        for r in rows:
            goal = r.goal if r.met is None else f"{'[green]met[/]' if r.met else '[red]MISSED[/]'} {r.goal}"
            t.add_row(r.figure, r.value, goal)
        console.print(t)
    if check:
        bad = missed(rows)
        for r in bad:
            err_console.print(f"missed goal: {r.figure} = {r.value} (goal {r.goal})", highlight=False)
        if bad:
            raise typer.Exit(1)


@bench_app.command("blackboard")
def bench_blackboard_cmd(
    json_: JsonOpt = False,
    n: Annotated[int, typer.Option(help="Round trips per mode")] = 3000,
    flood: Annotated[int, typer.Option(help="Messages for the throughput run")] = 50_000,
    check: CheckOpt = False,
) -> None:
    """Round-trip latency (p50, p99) and throughput, isac's layer beside raw zenoh-python, across processes."""
    from ..bench.blackboard import bench_blackboard

    from ..bench.registry import _blackboard_rows

    r = bench_blackboard(n=n, flood=flood)
    rows = _blackboard_rows(r)
    report(f"blackboard ({r['message_bytes']} B joint-state messages)", r, rows, json_, check)


@bench_app.command("ltm")
def bench_ltm_cmd(
    json_: JsonOpt = False,
    n: Annotated[int, typer.Option(help="Entries written then read, per mode")] = 200,
    check: CheckOpt = False,
) -> None:
    """LTM writes and reads per second of behaviour-model-sized entries, through the LTM agent and direct."""
    from ..bench.ltm import bench_ltm

    from ..bench.registry import _ltm_rows

    r = bench_ltm(n=n)
    rows = _ltm_rows(r)
    rows.append(Row("agent / direct (write, read)",
                    f"{r['agent_over_direct_write']:.1f}x, {r['agent_over_direct_read']:.1f}x"))
    report(f"LTM ({r['entry_array_bytes']:,} B arrays + {r['entry_meta_bytes']:,} B meta per entry)", r, rows,
           json_, check)


@bench_app.command("record")
def bench_record_cmd(
    json_: JsonOpt = False,
    seconds: Annotated[float, typer.Option(help="Seconds of recording")] = 20.0,
    check: CheckOpt = False,
) -> None:
    """isac record at the full sensor rate: rate recorded, samples lost, write thread overhead, the arm's pace."""
    from ..bench.record import bench_record, rows

    if not seconds > 0:
        fail(f"--seconds must be > 0; got {seconds}", code=2)
    r = bench_record(seconds=seconds)
    report(f"record: every key to MCAP for {seconds:g} s (actuator at {r['control_hz']:g} Hz, realtime)", r,
           rows(r), json_, check)


@bench_app.command("chaos")
def bench_chaos_cmd(
    json_: JsonOpt = False,
    agents: Annotated[Optional[str], typer.Option(help="Comma-separated agents to kill (default: every one)")] = None,
    moments: Annotated[str, typer.Option(help="When to kill: teaching, planning, writing")] = \
        "teaching,planning,writing",
    flood_s: Annotated[float, typer.Option(help="Seconds of flood on the actuator's keys (0: none)")] = 20.0,
    floods: Annotated[int, typer.Option(help="How many floods, one after the other (the goal: every one)")] = 5,
    seed: Annotated[int, typer.Option(help="Seed of the moments' random delays")] = 7,
    item: Annotated[Optional[str], typer.Option(help="What to teach (default: the writing skill's '1')")] = None,
    command: Annotated[Optional[str], typer.Option(help="The command that uses it (default: 'write one')")] = None,
    check: CheckOpt = False,
) -> None:
    """kill -9 of each agent while teaching, planning and writing; a flood on every key the actuator reads."""
    from ..bench.chaos import MOMENTS, bench_chaos
    from ..bench.registry import _chaos_rows

    ms = tuple(m.strip() for m in moments.split(",") if m.strip())
    bad = [m for m in ms if m not in MOMENTS]
    if bad or not ms:
        fail(f"--moments takes {', '.join(MOMENTS)}; got {moments!r}", code=2)
    if floods < 0 or flood_s < 0:
        fail(f"--floods takes a count and --flood-s seconds, 0 or more (0: no flood); got {floods} and {flood_s:g}",
             code=2)
    names = [a.strip() for a in agents.split(",")] if agents else None
    try:
        r = bench_chaos(agents=names, moments=ms, flood_s=flood_s, floods=floods, seed=seed, item=item,
                        command=command,
                        progress=lambda s: err_console.print(s, highlight=False))
    except ValueError as exc:
        fail(str(exc), code=2)
    report("chaos: faults during work and floods", r, _chaos_rows(r), json_, check)


@bench_app.command("hosts")
def bench_hosts_cmd(
    json_: JsonOpt = False,
    cuts: Annotated[int, typer.Option(help="Link cuts at random moments of a command (at the last delay)")] = 10,
    restarts: Annotated[int, typer.Option(help="Times the router's host is stopped and started again (at the end)")] = 3,
    writes: Annotated[int, typer.Option(help="Commands given at each delay")] = 3,
    delays: Annotated[str, typer.Option(help="Milliseconds added each way, comma-separated")] = "0,20",
    seed: Annotated[int, typer.Option(help="Seed of the cuts' moments")] = 29,
    check: CheckOpt = False,
) -> None:
    """Brain and arm on two network namespaces (root): teach and command across them, cut the link (issue 29)."""
    from ..bench.hosts import bench_hosts, rows

    try:
        ds = tuple(float(x) for x in delays.split(",") if x.strip())
    except ValueError:
        fail(f"--delays takes milliseconds, comma-separated (e.g. 0,20); got {delays!r}", code=2)
    if cuts < 0 or restarts < 0 or writes < 1 or not ds or min(ds) < 0:
        fail(f"--cuts and --restarts 0 or more, --writes 1 or more, --delays 0 or more; got {cuts}, {restarts}, "
             f"{writes}, {delays!r}", code=2)
    r = bench_hosts(delays=ds, writes=writes, cuts=cuts, restarts=restarts, seed=seed,
                    progress=lambda s: err_console.print(s, highlight=False))
    report("hosts: brain and arm on two network hosts", r, rows(r), json_, check)


@bench_app.command("reactive")
def bench_reactive_cmd(
    json_: JsonOpt = False,
    rounds: Annotated[int, typer.Option(help="Over-limit percepts to inject at the standing arm")] = 50,
    teaching_rounds: Annotated[int, typer.Option(help="... while a teacher drags it")] = 15,
    moving_rounds: Annotated[int, typer.Option(help="... while the routine loop moves it")] = 15,
    check: CheckOpt = False,
) -> None:
    """Latency from an over-limit contact percept to the arm's stop (standing, taught, moving), in ms and steps."""
    from ..bench.reactive import bench_reactive

    from ..bench.registry import _reactive_rows

    for name, v in (("--rounds", rounds), ("--teaching-rounds", teaching_rounds), ("--moving-rounds", moving_rounds)):
        if v < 1:
            raise typer.BadParameter(f"must be at least 1, got {v}", param_hint=name)
    r = bench_reactive(rounds=rounds, teaching_rounds=teaching_rounds, moving_rounds=moving_rounds)
    rows = _reactive_rows(r)
    report(f"reactive loop ({r['rounds']} rounds, control at {r['control_hz']:.0f} Hz)", r, rows, json_, check)


@bench_app.command("footprint")
def bench_footprint_cmd(
    json_: JsonOpt = False,
    idle_s: Annotated[float, typer.Option("--idle-s", help="Seconds the group at rest is measured")] = 30.0,
    settle_s: Annotated[float, typer.Option("--settle-s", help="Seconds it is left to settle first")] = 5.0,
    warm: Annotated[int, typer.Option(help="Warm starts after the cold one (their p50 is judged)")] = 5,
    imports: Annotated[bool, typer.Option(help="Also import each agent's module in a fresh interpreter")] = True,
    taught: Annotated[int, typer.Option(help="Then teach this many items through the arm, give a command, and "
                                             "measure the rest again (the goal is judged at 100)")] = 0,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="A config key of the measured group, "
                                                      "KEY=VALUE (e.g. agents.executive.process=motion to "
                                                      "measure another layout); repeatable")] = None,
    plot: Annotated[Optional[Path], typer.Option(help="Write the CPU and PSS bars to this PNG file")] = None,
    check: CheckOpt = False,
) -> None:
    """The group at rest: idle CPU and PSS of every process, time to ready (cold, warm p50), what each agent
    imports (-X importtime) and carries."""
    from ..bench.footprint import bench_footprint, plots, rows

    if not idle_s > 0 or not settle_s >= 0:
        fail(f"--idle-s must be > 0 and --settle-s >= 0; got {idle_s:g}, {settle_s:g}", code=2)
    if warm < 1:
        fail(f"--warm must be at least 1; got {warm}", code=2)
    if taught < 0:
        fail(f"--taught must be 0 or more; got {taught}", code=2)
    from .arm import parse_sets

    try:
        overrides = parse_sets(set_)
        r = bench_footprint(idle_s=idle_s, settle_s=settle_s, warm=warm, imports=imports, taught=taught,
                            overrides=overrides, progress=lambda line: print(line, file=sys.stderr, flush=True))
    except ValueError as exc:  # a bad --set, or a config it makes that does not load
        fail(str(exc).splitlines()[0], code=2)
    if plot is not None:
        import matplotlib

        matplotlib.use("Agg")
        fig = plots(r)["footprint"]
        fig.tight_layout()
        fig.savefig(plot, dpi=110)
    la = r["load_average_idle_start"]
    report(f"footprint: the group at rest ({r['cores']} cores, load average {la[0]:.2f} {la[1]:.2f} {la[2]:.2f} at "
           "the window's start)", r, rows(r), json_, check)


@bench_app.command("all")
def bench_all_cmd(
    json_: JsonOpt = False,
    out: Annotated[Path, typer.Option(help="Directory for report.json, report.md and plots")] = Path("bench-out"),
    only: Annotated[Optional[str], typer.Option(help="Comma-separated benchmark names")] = None,
    check: CheckOpt = False,
) -> None:
    """Run every benchmark of the project and write one report (JSON, Markdown with the goals, plots)."""
    from ..bench.report import missed_goals, run_all

    names = only.split(",") if only else None
    rep = run_all(out, names=names, progress=not json_)
    if json_:
        print_json(rep)
    else:
        console.print((out / "report.md").read_text(), highlight=False)
    if check:
        miss = missed_goals(rep)
        for m in miss:
            err_console.print(f"missed goal: {m}", highlight=False)
        if miss:
            err_console.print(f"{len(miss)} goal(s) missed: see {out / 'report.md'}", highlight=False)
            raise typer.Exit(1)


def register_skill_benchmarks() -> None:
    """Benchmarks that skills ship: entry points in the group ``isac_arch.benchmarks`` naming a typer
    command function (it may use :func:`report`). A broken one is skipped with a log line."""
    import logging
    from importlib.metadata import entry_points

    for ep in entry_points(group="isac_arch.benchmarks"):
        try:
            fn = ep.load()
        except Exception as exc:  # a broken skill must not take the CLI down
            logging.getLogger("isac.cli").error("benchmark %s = %s cannot be loaded: %s", ep.name, ep.value, exc)
            continue
        bench_app.command(ep.name)(fn)
