"""``isac demo``: the paper's experiment end to end, on embedded defaults.

Launches the process group (Zenoh router inside it, long-term memory in ``./isac-data/``), teaches one
demonstration of each digit 0–9 through the simulated arm (digits of writers the templates never saw, the
most typical OK-quality one of each in the shipped subset; the robot is not told what they are), learns and
labels each, prints what it found, then takes the commands
"Write six", "Write ten" and "Write four and two" and writes them, saves the page and the figures, and
shuts the group down.

With ``--seed N`` the digits are drawn at random, and the demo is a teaching session with a person: it teaches
them as one person (``isac teach --by``), so the robot reads each with that person's models in memory (issue 28);
a wrong label or a question is corrected as soon as it is made (``isac memory relabel``) and the session's
accuracy so far is printed after each digit; then each digit that was corrected is taught again (another of the
same writer's, or the same one) to show the robot reading it with the correction, and the session's accuracy,
first round and second, is summed up (:func:`session_so_far`).
"""

from __future__ import annotations

import json
import random
import socket
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer
from isac_arch.cli.common import fail
from isac_handwriting.teacher import typical

__all__ = ["DEMOS_GROUP", "demo_cmd", "demo_variants", "run_demo", "session_so_far"]

#: entry points of the demos other skills ship: ``NAME = "pkg.module:command_function"`` makes
#: ``isac demo --NAME`` run that typer command function in place of the digits
DEMOS_GROUP = "isac_arch.demos"

COMMANDS = ("Write six", "Write ten", "Write four and two")
#: who teaches a seeded demo's digits (``isac teach --by``): its models are that person's memory
DEMO_PERSON = "demo-seed-{seed}"


def session_so_far(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The session's figures after ``rows`` (each ``{"taught", "found"}``, in order; ``found`` None: the robot
    asked): right, wrong, asked, corrections (wrong + asked), and accuracy among the labels given (None before
    any)."""
    right = sum(r["found"] == r["taught"] for r in rows)
    asked = sum(r["found"] is None for r in rows)
    wrong = len(rows) - right - asked
    return {"n": len(rows), "right": right, "wrong": wrong, "asked": asked, "corrections": wrong + asked,
            "accuracy": right / (right + wrong) if right + wrong else None}


def _so_far_text(rows: list[dict[str, Any]]) -> str:
    f = session_so_far(rows)
    acc = "-" if f["accuracy"] is None else f"{f['accuracy']:.0%}"
    return f"so far {f['right']}/{f['n']} right, {f['wrong']} wrong, {f['asked']} asked ({acc} of labels given)"


def _say(g: Any, cmd: str) -> tuple[bool, str | None, list[str]]:
    """Give the group a command as `isac say` does: whether it was done, its answer, the goals it did."""
    r = g.cli("say", cmd, "--json", check=False, timeout=180)
    try:
        resp = json.loads(r.stdout)["payload"]
        data = resp.get("data") or {}
        done = [str(x.get("words")) for x in data.get("results") or []]
        return bool(data.get("ok")) and r.returncode == 0, data.get("text") or resp.get("message"), done
    except (ValueError, KeyError):
        return False, (r.stdout + r.stderr).strip()[-300:], []


def _knowledge(arrays: dict[str, Any]) -> tuple[Any, Any]:
    """A stored model's knowledge model (embedding with pen-up samples, pen state), as recognised."""
    from isac_handwriting.skill import embed_full

    c = np.asarray(arrays["contact"], bool)
    return embed_full(np.asarray(arrays["km.embedding01_"]), c), c


def _port_free(port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False


def _page(g: Any, op: str, args: dict[str, Any] | None = None) -> dict[str, Any]:
    """An operation of the page observer, through the actuator; a failure is an error, not a silent miss."""
    r = g.request("actuator.query", "observe", {"observer": "page", "op": op, "args": args or {}})
    if not r.ok:
        raise RuntimeError(f"page {op}: {r.error}")
    return r.data


def _arm_at_paper(state: dict[str, Any], strokes: list[Any], path: Path) -> Path:
    """The arm where it stopped, the page's ink on the paper (:func:`isac_arch.body.render.render_png`).

    Rendered here, on a physics of the same body put at the actuator's joint angles, because the actuator's
    ``render`` does not draw the page observer's ink (yet)."""
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.body.render import render_png

    ph = BodyPhysics.of((state.get("body") or {}).get("name"), hand=False)  # the group's body (--body)
    ph.reset(state["q"])
    return render_png(ph, path, marks_mm=[np.asarray(s, float) for s in strokes])


def _reproduction_figures(ltm: Any, taught: list[dict[str, Any]], page: dict[str, Any], body: str | None,
                          fig_dir: Path) -> dict[str, Path]:
    """For each digit written, its demonstration over its reproduction, from LTM: the episode the model was
    learned from and the first execution of that model (``demo_vs_written_<digit>.png``); none without
    matplotlib."""
    try:
        from isac_handwriting.figures import reproduction_figure, save_figure
    except ImportError:
        return {}
    out: dict[str, Path] = {}
    by_model = {r["model"]: r for r in taught if r.get("model") and r.get("episode")}
    done: set[str] = set()
    for ex in ltm.list(kind="execution", status="succeeded"):
        r = by_model.get(ex.get("parent"))
        if r is None or ex.get("label") != r["taught"] or r["taught"] in done:  # "ten": a 1 and a 0, not a 1
            continue
        done.add(r["taught"])
        try:
            _, episode = ltm.get(r["episode"])
            _, execution = ltm.get(ex["id"])
            fig = reproduction_figure(episode, execution, page, body=body, title=(
                f"digit {r['taught']}: demonstration {r['episode']} (writer {r['writer']}) over its reproduction "
                f"{ex['id']}"))
        except ImportError:
            return out
        out[f"demo_vs_written_{r['taught']}"] = save_figure(fig, fig_dir / f"demo_vs_written_{r['taught']}.png")
    return out


def _correct_now(g: Any, con: Any, r: dict[str, Any]) -> None:
    """A seeded session's teacher at once corrects a wrong label, or answers a question, of taught ``r``."""
    if r["found"] == r["taught"] or not r["model"]:
        return
    g.cli("memory", "relabel", r["model"], r["taught"])
    r["corrected"] = True
    why = (f"asked (its reading and {r['memory_models']} of the person's models in memory disagree)"
           if r["memory_disagrees"] else "asked" if r["found"] is None else f"read it as {r['found']!r}")
    con.print(f"  [yellow]digit {r['taught']}: the robot {why}; the teacher said {r['taught']} "
              f"(`isac memory relabel {r['model']} {r['taught']}`)[/]", highlight=False)


def _second_round(g: Any, con: Any, taught: list[dict[str, Any]], digits: list[Any],
                  person: str) -> dict[str, Any]:
    """Each digit the person corrected, taught again by them (another of the same writer's, else the same one):
    how the robot reads it with the correction in memory; the session's figures, first round and all."""
    from isac_arch.cli.arm import teach

    again: list[dict[str, Any]] = []
    for r in [r for r in taught if r.get("corrected")]:
        same = [d for d in digits if d.writer == r["writer"] and d.label == r["taught"] and d.id != r["digit"]]
        d = same[0] if same else next(d for d in digits if d.id == r["digit"])
        out = teach(g.bb, d.label, {"record": d.to_record()}, person=person)
        ev = out.get("evidence") or {}
        row = {"taught": d.label, "digit": d.id, "writer": d.writer, "model": out.get("model"),
               "found": out.get("label"), "confidence": out.get("confidence"), "again_of": r["digit"],
               "memory_models": ev.get("memory_models"), "memory_disagrees": ev.get("memory_disagrees")}
        again.append(row)
        ok = row["found"] == row["taught"]
        con.print(f"taught again: {'another' if same else 'the same'} {d.label} of writer {d.writer} -> "
                  f"{'[green]' if ok else '[red]'}{row['found'] if row['found'] is not None else 'asked'}[/] "
                  f"(with {row['memory_models']} of the person's models in memory)", highlight=False)
        _correct_now(g, con, row)
        con.print(f"  {_so_far_text(taught + again)}", highlight=False)
    first, whole = session_so_far(taught), session_so_far(taught + again)
    con.print(f"[bold]session of {person}[/]: first round {first['right']}/10 right "
              f"({first['corrections']} corrected); "
              + (f"the corrected digits taught again: {session_so_far(again)['right']}/{len(again)} right; "
                 if again else "nothing to teach again; ")
              + f"whole session {whole['right']}/{whole['n']} right", highlight=False)
    return {"person": person, "first_round": first, "again": again, "second_round": session_so_far(again),
            "whole": whole}


def run_demo(data_dir: Path, *, seed: int | None = None, pacing: str = "fast", port: int = 7447,
             console: Any = None) -> dict[str, Any]:
    from rich.console import Console
    from rich.table import Table

    from isac_arch.cli.arm import teach
    from isac_arch.memory.client import LtmClient
    from isac_arch.testing import running_group
    from isac_handwriting.strokes import load_characters, write_jsonl

    from isac_handwriting.figures import paper_figures
    from .recognition import TemplateRecogniser, TesseractRecogniser

    con = console or Console()
    t_start = time.perf_counter()
    data_dir = Path(data_dir).resolve()
    fig_dir = data_dir / "figures"
    template_writers = TemplateRecogniser.load().template_writers
    digits = [d for d in load_characters() if d.writer not in template_writers]
    rng = random.Random(seed)
    chosen = {}
    for lab in "0123456789":
        # UNIPEN marks each segment's quality ("OK" or "?"): the demo teaches with clean ones, and by default
        # the most typical of them (a teacher's clear example); --seed draws one at random instead
        cands = [d for d in digits if d.label == lab and d.quality == "OK"] or [d for d in digits if d.label == lab]
        chosen[lab] = typical(cands) if seed is None else rng.choice(cands)
    if not _port_free(port):
        from isac_arch.bench.blackboard import free_port

        con.print(f"[yellow]port {port} is taken (another group?): using a free port[/]")
        port = free_port()
    result: dict[str, Any] = {"taught": [], "commands": [], "figures": {}}
    with con.status("starting the process group (router and agents)...") as status:
        with running_group(data_dir / "demo-run", data_dir=data_dir, port=port,
                           overrides={"agents.actuator.params.pacing": pacing}) as g:
            ps = g.ps()
            con.print(f"group up: {len(ps['agents'])} agents alive, router on {ps['router'][0]}, "
                      f"memory in {data_dir / 'ltm.sqlite'}")
            person = DEMO_PERSON.format(seed=seed) if seed is not None else None
            for i, (lab, d) in enumerate(chosen.items()):
                status.update(f"teaching digit {i + 1}/10 (writer {d.writer}) ...")
                # the teacher does not say what it writes: the robot must find out
                out = teach(g.bb, d.label, {"record": d.to_record()}, person=person)
                ev = out.get("evidence") or {}
                result["taught"].append({
                    "taught": lab, "digit": d.id, "writer": d.writer, "episode": out.get("episode"),
                    "model": out.get("model"), "found": out.get("label"), "confidence": out.get("confidence"),
                    "tesseract": ev.get("tesseract_label"), "template": ev.get("template_label"),
                    "tesseract_consulted": ev.get("tesseract_consulted"),
                    "learning_ms": ev.get("learning_ms"), "labelling_ms": ev.get("labelling_ms"),
                    "n_samples": out.get("n_samples"), "result": out.get("result"),
                    "memory_models": ev.get("memory_models"), "memory_disagrees": ev.get("memory_disagrees")})
                if person is not None:  # a session: the person corrects a wrong label (or answers) at once
                    _correct_now(g, con, result["taught"][-1])
                    con.print(f"  {_so_far_text(result['taught'])}", highlight=False)
            # what Tesseract alone says of every knowledge model (the paper's recogniser), read here in one
            # batch from the stored models: the skill consults it only when the templates are unsure
            ltm = LtmClient(g.bb)
            stored = {r_["model"]: ltm.get(r_["model"]) for r_ in result["taught"] if r_["model"]}
            status.update("Tesseract alone, on the 10 stored knowledge models ...")
            kms = [(r_["model"], _knowledge(stored[r_["model"]][1])) for r_ in result["taught"] if r_["model"]]
            for (mid, _), reading in zip(kms, TesseractRecogniser().recognise_many([km for _, km in kms])):
                for r_ in result["taught"]:
                    if r_["model"] == mid:
                        r_["tesseract"] = reading.label
            t = Table(title="Learning stage: one demonstration of each digit, labelled by the robot",
                      caption="found: the robot's label; Tesseract / templates: each recogniser alone "
                              "(-: no reading); learn / label: times")
            # short headers: an 80-column terminal (or a pipe) shows the whole table
            for c in ("taught", "found", "conf.", "Tesseract", "templates", "learn", "label", "samples"):
                t.add_column(c, justify="right")
            for r in result["taught"]:
                ok = r["found"] == r["taught"]
                t.add_row(r["taught"], ("[green]" if ok else "[red]") + str(r["found"] if r["found"] is not None
                                                                             else "unlabelled"),
                          f"{r['confidence']:.2f}" if r["confidence"] is not None else "-",
                          str(r["tesseract"] if r["tesseract"] is not None else "-"), str(r["template"]),
                          f"{r['learning_ms']:.0f} ms" if r["learning_ms"] else "-",
                          f"{r['labelling_ms']:.0f} ms" if r["labelling_ms"] else "-", str(r["n_samples"]))
            con.print(t)
            wrong = [r for r in result["taught"] if r["found"] != r["taught"]]
            if person is not None:
                result["session"] = _second_round(g, con, result["taught"], digits, person)
            for r in wrong if person is None else []:
                # as a person would: the teacher corrects the label, so the commands below can be served
                if r["model"]:
                    g.cli("memory", "relabel", r["model"], r["taught"])
                    con.print(f"[yellow]the robot read the {r['taught']} as {r['found']!r}: the teacher "
                              f"relabelled {r['model']} (`isac memory relabel`)[/]")
            _page(g, "clear")
            full_pages = 0
            for cmd in COMMANDS:
                status.update(f"{cmd!r}: planning, rehearsing, writing ...")
                t0 = time.perf_counter()
                ok, text, done = _say(g, cmd)
                new_page = not ok and "does not fit on the page" in (text or "")
                if new_page:
                    # wide digits fill the 150 mm writing band before the last command: as a person would,
                    # keep the full page (a figure of its own) and take a new one
                    full_pages += 1
                    kept = _page(g, "save", {"name": f"{fig_dir.name}/fig17_page_{full_pages}.png",
                                             "region_mm": [10, 50, 200, 200]})
                    result["figures"][f"fig17_page_{full_pages}"] = kept["path"]
                    _page(g, "clear")
                    con.print(f"[yellow]{cmd!r} does not fit on what is left of the page: a new page "
                              f"(the full one is {kept['path']})[/]", highlight=False)
                    # the goals already written stay on the full page; the rest go on the new one
                    goals = g.request("goal.query", "parse", {"text": cmd}).data.get("goals") or []
                    rest = [str(x.get("words")) for x in goals][len(done):]
                    ok, text, _ = _say(g, " and ".join(rest) if rest else cmd)
                    if done:
                        text = f"{', '.join(done)} on the full page; on a new page: {text}"
                result["commands"].append({"command": cmd, "ok": ok, "answer": text, "new_page": new_page,
                                           "seconds": time.perf_counter() - t0})
                con.print(f"[bold]{cmd}[/] -> {'[green]' if ok else '[red]'}{text}[/] "
                          f"({time.perf_counter() - t0:.1f} s)", highlight=False)
            status.update("figures ...")
            page = _page(g, "save", {"name": f"{fig_dir.name}/fig17_page.png", "region_mm": [10, 50, 200, 200]})
            result["figures"]["fig17_page"] = page["path"]
            write_jsonl([_page(g, "export")["record"]], data_dir / "page.jsonl")
            st = g.request("actuator.query", "state").data
            result["figures"]["arm_at_paper"] = str(_arm_at_paper(st, _page(g, "read")["strokes"],
                                                                  fig_dir / "arm_at_paper.png"))
            models = []
            for r_ in result["taught"]:
                if r_["model"]:
                    info, arrays = stored[r_["model"]]
                    models.append({"taught": r_["taught"], "found": r_["found"], "info": info, "arrays": arrays})
            for k, v in paper_figures(models, st["observers"]["page"], fig_dir).items():
                result["figures"][k] = str(v)
            for k, v in _reproduction_figures(ltm, result["taught"], st["observers"]["page"],
                                                    (st.get("body") or {}).get("name"), fig_dir).items():
                result["figures"][k] = str(v)
    result["seconds"] = time.perf_counter() - t_start
    result["all_labelled_correctly"] = not wrong
    result["all_commands_written"] = all(c["ok"] for c in result["commands"])
    con.print("figures:")
    for k, v in result["figures"].items():
        con.print(f"  {k}: {v}", highlight=False)
    verdict = result["all_labelled_correctly"] and result["all_commands_written"]
    con.print(("[green]" if verdict else "[red]") + f"demo finished in {result['seconds']:.0f} s: "
              f"{sum(r['found'] == r['taught'] for r in result['taught'])}/10 digits labelled correctly, "
              f"{sum(c['ok'] for c in result['commands'])}/{len(COMMANDS)} commands written[/]")
    (data_dir / "demo.json").write_text(json.dumps(result, indent=2, default=str))
    return result


def demo_variants() -> dict[str, Any]:
    """The demos installed skills ship (entry points :data:`DEMOS_GROUP`), by name, not loaded."""
    from importlib.metadata import entry_points

    return {ep.name: ep for ep in entry_points(group=DEMOS_GROUP)}


def _run_variant(ctx: typer.Context, extra: list[str]) -> None:
    """``isac demo --NAME``: the demo a skill ships under NAME, with the options given here that it takes."""
    variants = demo_variants()
    installed = ", ".join(f"--{n}" for n in sorted(variants)) or "none"
    names = [a[2:] for a in extra if a.startswith("--") and len(a) > 2 and "=" not in a]
    if len(names) != len(extra):
        fail(f"isac demo takes no argument {next(a for a in extra if a[2:] not in names)!r} (demos other "
             f"skills ship: {installed}; `isac demo --help`)", code=2)
    if len(names) > 1:
        fail(f"one demo at a time: {' '.join(extra)}", code=2)
    name = names[0]
    if name not in variants:
        fail(f"isac demo --{name}: no installed skill ships a {name!r} demo (installed: {installed}); install "
             f"the skill that does", code=2)
    try:
        fn = variants[name].load()
    except Exception as exc:  # a broken skill says so in one line, as a missing one does
        fail(f"isac demo --{name}: {variants[name].value} cannot be loaded: {type(exc).__name__}: {exc}", code=2)
    import inspect

    takes = inspect.signature(fn).parameters
    kwargs = {}
    for p in ctx.command.params:
        source = ctx.get_parameter_source(p.name)
        if source is None or source.name not in ("COMMANDLINE", "ENVIRONMENT"):
            continue  # the variant's own default, not the digits'
        if p.name not in takes:
            fail(f"isac demo --{name} takes no {p.opts[0]}", code=2)
        kwargs[p.name] = ctx.params[p.name]
    fn(**kwargs)


def demo_cmd(
    ctx: typer.Context,
    data_dir: Annotated[Path, typer.Option(help="Where memory, pages and figures go")] = Path("isac-data"),
    seed: Annotated[Optional[int], typer.Option(help="Draw the digits at random from the shipped subset "
                                                 "(default: the most typical of each)")] = None,
    pacing: Annotated[str, typer.Option(help="fast (as fast as the loop goes) or realtime")] = "fast",
    port: Annotated[int, typer.Option(help="The group's router port (a free one if it is taken)")] = 7447,
    json_: Annotated[bool, typer.Option("--json", help="Print the result as JSON at the end")] = False,
    strict: Annotated[bool, typer.Option(help="Exit 1 unless every digit was labelled correctly and every "
                                               "command written")] = False,
) -> None:
    """The paper's experiment: teach 0-9 through the arm, learn and label them, write 'six', 'ten', 'four and two'.

    --NAME: the demo an installed skill ships under NAME instead (entry points isac_arch.demos)."""
    if ctx.args:
        _run_variant(ctx, list(ctx.args))
        return
    r = run_demo(data_dir, seed=seed, pacing=pacing, port=port)
    if json_:
        sys.stdout.write(json.dumps(r, indent=2, default=str) + "\n")
    # the experiment ran to the end: its findings are printed above (and in isac-data/demo.json); --strict
    # makes a finding short of the goals an error, for scripts
    if strict and not (r["all_labelled_correctly"] and r["all_commands_written"]):
        raise typer.Exit(1)


#: ``isac demo --NAME`` reaches :func:`_run_variant` (the core registers the verb with these settings)
demo_cmd.context_settings = {"ignore_unknown_options": True, "allow_extra_args": True}
demo_cmd.__doc__ += f" Installed: {', '.join('--' + n for n in sorted(demo_variants())) or 'none'}."
