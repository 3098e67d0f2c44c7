"""``isac page ...``: the page the arm writes on (the writing skill's observer), through a running group."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from isac_arch.cli.arm import actuator_request
from isac_arch.cli.common import ConfigOpt, check_out_file, console, fail, get_config

from isac_handwriting.strokes import write_jsonl

__all__ = ["page_app"]

page_app = typer.Typer(help="The page the arm writes on: how much of it is used (no command), save it as PNG, "
                            "export the ink, take a new sheet, clear it.",
                       invoke_without_command=True)


@page_app.callback()
def page_status(ctx: typer.Context, config: ConfigOpt = None) -> None:
    """How much of the sheet is written, e.g. "sheet 2, lines 1-3 of 5 used, line 3 up to 84 mm of 180"."""
    if ctx.invoked_subcommand is not None:
        return
    from isac_handwriting.page import page_summary

    page = (actuator_request(get_config(config), "state", {}).data.get("observers") or {}).get("page")
    if not page:
        fail("the actuator has no page observer: is the writing skill installed in the group?")
    console.print(page_summary(page))


def _observe(config: Path | None, op: str, args: dict | None = None):
    return actuator_request(get_config(config), "observe", {"observer": "page", "op": op, "args": args or {}})


SheetOpt = Annotated[str, typer.Option("--sheet", help="page (what the arm wrote) or teaching (the last "
                                                       "demonstration's teaching sheet)")]


def _sheet(sheet: str) -> dict:
    if sheet not in ("page", "teaching"):
        raise typer.BadParameter(f"--sheet must be page or teaching, not {sheet!r}")
    return {"sheet": sheet}


@page_app.command("save")
def page_save(file: Annotated[Path, typer.Argument(help="PNG to write")], config: ConfigOpt = None,
              sheet: SheetOpt = "page") -> None:
    """Render the page (the ink the arm left) to a PNG."""
    args = _sheet(sheet)
    check_out_file(file, "the page")  # before asking the group: a folder that is not there is not made
    r = _observe(config, "png", args)
    file.write_bytes(r.arrays["png"].to_numpy().tobytes())
    console.print(f"saved {file.resolve()} ({r.data['n_strokes']} strokes)")


@page_app.command("export")
def page_export(file: Annotated[Path, typer.Argument(help=".jsonl to write (shared digit format, mm)")],
                config: ConfigOpt = None, sheet: SheetOpt = "page") -> None:
    """Export the ink as strokes in mm, in the JSON-lines format of the shared digits."""
    rec = _observe(config, "export", _sheet(sheet)).data["record"]
    p = write_jsonl([rec], file)
    console.print(f"exported {len(rec['strokes'])} strokes to {p.resolve()}")


@page_app.command("new")
def page_new(config: ConfigOpt = None) -> None:
    """Take a new sheet, the full one saved as a PNG in the group's data directory (pages/)."""
    d = _observe(config, "new_sheet").data
    if d.get("path") is None:
        console.print(f"sheet {d['sheet']} is blank: kept (nothing saved)")
        return
    console.print(f"sheet {d['sheet']}; the old one ({d['saved_strokes']} strokes) is saved as {d['path']}")


@page_app.command("clear")
def page_clear(config: ConfigOpt = None) -> None:
    """Wipe the sheet (nothing saved; `isac page new` keeps it)."""
    d = _observe(config, "clear").data
    console.print(f"cleared {d['cleared_strokes']} strokes")
