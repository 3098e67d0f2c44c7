"""``isac letters demo``: the letters of "ISAC" and "robot" taught through the arm, labelled by the robot, written.

A process group is started (its own router, memory in ``--data-dir``); the letter teacher demonstrates each
letter the words need, in the order of the words, without saying which it is; the robot learns and labels each
(the table shows its reading, right or wrong, and where a letter's case came from). A letter it read wrong is
relabelled by the teacher, as a person would (``isac memory relabel``). Then "write ISAC" and "write robot"
are said; the page, and a figure of the letters' knowledge models (as the paper's Figure 13 shows the
digits'), are left in ``<data-dir>/figures/``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

__all__ = ["WORDS", "correct", "demo_cmd", "page_op", "run_demo", "say", "teach_letters"]

WORDS = ("ISAC", "robot")
#: the page's region that holds the writing lines, page mm (x0, y0, x1, y1)
PAGE_REGION_MM = [10, 50, 200, 200]


def page_op(g: Any, op: str, args: dict[str, Any] | None = None) -> dict[str, Any]:
    """An operation of the page observer through the actuator; a failure raises."""
    r = g.request("actuator.query", "observe", {"observer": "page", "op": op, "args": args or {}})
    if not r.ok:
        raise RuntimeError(f"page {op}: {r.error}")
    return r.data


def say(g: Any, text: str) -> tuple[bool, str, dict[str, Any]]:
    """A command, as ``isac say`` gives it: whether it was done, the answer, the answer's data."""
    r = g.cli("say", text, "--json", check=False, timeout=300)
    try:
        data = json.loads(r.stdout)["payload"].get("data") or {}
    except (ValueError, KeyError):
        return False, (r.stdout + r.stderr).strip()[-300:], {}
    return bool(data.get("ok")) and r.returncode == 0, str(data.get("text", "")), data


def teach_letters(g: Any, letters: list[str], *, progress: Any = print, data: Path | None = None
                  ) -> list[dict[str, Any]]:
    """Teach each letter through the group (the teacher's own example of it, or the most typical one of ``data``,
    a file of the shared format); the robot's label of each."""
    from isac_arch.cli.arm import teach
    from isac_handwriting.teacher import pick_record

    out = []
    for i, ch in enumerate(letters):
        progress(f"teaching {ch!r} ({i + 1}/{len(letters)}) ...")
        r = teach(g.bb, ch, {"record": pick_record(ch, file=data)} if data else {}, teacher="letters")
        ev = r.get("evidence") or {}
        sheet = page_op(g, "sheet")
        out.append({"taught": ch, "model": r.get("model"), "found": r.get("label"),
                    "confidence": r.get("confidence"), "shape": ev.get("best"), "case_from": ev.get("case_from"),
                    "learning_ms": ev.get("learning_ms"), "labelling_ms": ev.get("labelling_ms"),
                    "strokes": [np.asarray(s, float) for s in sheet.get("strokes", [])]})
    return out


def correct(g: Any, taught: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """As a person would, the teacher corrects what the robot read wrong (``isac memory relabel``); those it did."""
    wrong = [r for r in taught if r["found"] != r["taught"] and r["model"]]
    for r in wrong:
        g.cli("memory", "relabel", r["model"], r["taught"])
    return wrong


def _knowledge_figure(g: Any, taught: list[dict[str, Any]], path: Path) -> Path:
    """The letters' knowledge models, as the robot stored them (its picture of each), with its labels."""
    import cv2
    from isac_arch.memory.client import LtmClient
    from isac_handwriting.figures import grid, write_png

    ltm = LtmClient(g.bb)
    tiles = []
    for r in taught:
        if not r["model"]:
            continue
        _, arrays = ltm.get(r["model"])
        png = arrays.get("png_knowledge")
        if png is None:
            continue
        img = cv2.imdecode(np.asarray(png, np.uint8), cv2.IMREAD_COLOR)
        tiles.append((img, f"{r['taught']}: read {r['found'] if r['found'] is not None else '?'}"))
    return write_png(grid(tiles, cols=4, title="Knowledge models of the letters (robot's labels)"), path)


def run_demo(data_dir: Path, *, pacing: str = "fast", port: int | None = None, console: Any = None) -> dict[str, Any]:
    from rich.console import Console
    from rich.table import Table

    from isac_arch.testing import running_group

    con = console or Console()
    t_start = time.perf_counter()
    data_dir = Path(data_dir).resolve()
    fig_dir = data_dir / "figures"
    result: dict[str, Any] = {"taught": [], "commands": [], "figures": {}}
    letters = list(dict.fromkeys(ch for w in WORDS for ch in w))
    with con.status("starting the process group (router and agents)...") as status:
        with running_group(data_dir / "letters-demo-run", data_dir=data_dir, **({"port": port} if port else {}),
                           overrides={"agents.actuator.params.pacing": pacing}) as g:
            taught = teach_letters(g, letters, progress=status.update)
            result["taught"] = [{k: v for k, v in r.items() if k != "strokes"} for r in taught]
            t = Table(title="Learning stage: one demonstration of each letter, labelled by the robot",
                      caption="found: the robot's label; shape: the reader's reading of the shape alone; case: "
                              "what settled the case (shape, the letters just taught, or a guess)")
            for c in ("taught", "found", "conf.", "shape", "case", "learn", "label"):
                t.add_column(c, justify="right")
            for r in taught:
                ok = r["found"] == r["taught"]
                t.add_row(r["taught"], ("[green]" if ok else "[red]") + str(r["found"] or "unlabelled"),
                          f"{r['confidence']:.2f}" if r["confidence"] is not None else "-", str(r["shape"]),
                          str(r["case_from"]), f"{r['learning_ms']:.0f} ms" if r["learning_ms"] else "-",
                          f"{r['labelling_ms']:.0f} ms" if r["labelling_ms"] else "-")
            con.print(t)
            wrong = [r for r in taught if r["found"] != r["taught"]]
            corrected = correct(g, taught)
            if corrected:
                con.print("[yellow]the teacher corrected " + "; ".join(
                    f"{r['found'] or 'unlabelled'} -> {r['taught']} ({r['model']})" for r in corrected)
                    + " (`isac memory relabel`)[/]", highlight=False)
            page_op(g, "clear")
            for w in WORDS:
                status.update(f"'write {w}': planning, rehearsing, writing ...")
                t0 = time.perf_counter()
                ok, text, data = say(g, f"write {w}")
                read = [x for res in data.get("results") or [] for x in (res.get("outcome") or {}).get("read_back", [])]
                result["commands"].append({"command": f"write {w}", "ok": ok, "answer": text,
                                           "read_back": [x.get("read") for x in read],
                                           "seconds": time.perf_counter() - t0})
                con.print(f"[bold]write {w}[/] -> {'[green]' if ok else '[red]'}{text}[/] "
                          f"(read back: {''.join(str(x.get('read') or '?') for x in read)}; "
                          f"{time.perf_counter() - t0:.1f} s)", highlight=False)
            status.update("figures ...")
            page = page_op(g, "save", {"name": f"{fig_dir.name}/page-isac-robot.png", "region_mm": PAGE_REGION_MM})
            result["figures"]["page"] = page["path"]
            result["figures"]["knowledge_models"] = str(_knowledge_figure(g, taught, fig_dir / "letters_knowledge.png"))
    n_right = len(letters) - len(wrong)
    result.update(seconds=time.perf_counter() - t_start, all_labelled_correctly=not wrong,
                  all_commands_written=all(c["ok"] for c in result["commands"]))
    con.print("\n".join(f"  {k}: {v}" for k, v in result["figures"].items()), highlight=False)
    colour = "green" if result["all_labelled_correctly"] and result["all_commands_written"] else "yellow"
    words = sum(c["ok"] for c in result["commands"])
    con.print(f"[{colour}]letters demo finished in {result['seconds']:.0f} s: {n_right}/{len(letters)} letters "
              f"labelled correctly, {words}/{len(WORDS)} words written[/]")
    (data_dir / "letters-demo.json").write_text(json.dumps(result, indent=2, default=str))
    return result


def demo_cmd(
    data_dir: Annotated[Path, typer.Option(help="Where memory, the page and figures go")] = Path("isac-data"),
    pacing: Annotated[str, typer.Option(help="fast (as fast as the loop goes) or realtime")] = "fast",
    port: Annotated[Optional[int], typer.Option(help="The group's router port (default: a free one)")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the result as JSON at the end")] = False,
    strict: Annotated[bool, typer.Option(help="Exit 1 unless every letter was labelled correctly and both words "
                                               "written")] = False,
) -> None:
    """Teach the letters of ISAC and robot through the arm, label them, write "ISAC" and "robot"; leave the page
    and the letters' knowledge models in DATA_DIR/figures. Also `isac demo --letters`."""
    from isac_arch.cli.common import fail

    if pacing not in ("fast", "realtime"):
        fail(f"--pacing is fast or realtime, not {pacing!r}", code=2)
    if port is not None and not 0 < port < 65536:
        fail(f"--port wants a TCP port, 1 to 65535; got {port}", code=2)
    r = run_demo(data_dir, pacing=pacing, port=port)
    if json_:
        sys.stdout.write(json.dumps(r, indent=2, default=str) + "\n")
    if strict and not (r["all_labelled_correctly"] and r["all_commands_written"]):
        raise typer.Exit(1)
