"""``isac docs``: write the documentation that is derived from the code (the blackboard's key table, the
agent table of docs/architecture.md), or check it is up to date."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .. import keys as K
from .common import ConfigOpt, console, fail, get_config

__all__ = ["docs_app"]

docs_app = typer.Typer(help="Generate the documentation that is derived from the code.", no_args_is_help=True)


@docs_app.command("blackboard")
def docs_blackboard(
    out: Annotated[Path, typer.Option(help="Where to write it")] = Path("docs/blackboard.md"),
    check: Annotated[bool, typer.Option(help="Exit 1 if the file differs from the code")] = False,
) -> None:
    """Write docs/blackboard.md from the key table in isac_arch/keys.py (or --check it)."""
    text = K.render_markdown()
    if check:
        if not out.exists() or out.read_text() != text:
            fail(f"{out} is out of date: run `isac docs blackboard`")
        console.print(f"{out} is up to date")
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    console.print(f"wrote {out}")


def _with_agent_table(text: str, table: str) -> str:
    from ..agent import AGENTS_BEGIN, AGENTS_END

    if AGENTS_BEGIN not in text or AGENTS_END not in text:
        raise ValueError(f"the file has no agent table markers ({AGENTS_BEGIN!r} ... {AGENTS_END!r})")
    a, rest = text.split(AGENTS_BEGIN, 1)
    _, b = rest.split(AGENTS_END, 1)
    return a + table + b


@docs_app.command("agents")
def docs_agents(
    out: Annotated[Path, typer.Option(help="The file holding the agent table")] = Path("docs/architecture.md"),
    check: Annotated[bool, typer.Option(help="Exit 1 if the table differs from the code")] = False,
    config: ConfigOpt = None,
) -> None:
    """Rewrite the agent table of docs/architecture.md from the agents' declarations (or --check it)."""
    from ..agent import render_agents_markdown

    try:
        text = out.read_text()
        new = _with_agent_table(text, render_agents_markdown(get_config(config)))
    except (OSError, ValueError) as exc:
        fail(f"{out}: {exc}", 2)
        return
    if check:
        if new != text:
            fail(f"the agent table of {out} is out of date: run `isac docs agents`")
        console.print(f"the agent table of {out} is up to date")
        return
    out.write_text(new)
    console.print(f"wrote the agent table of {out}")
