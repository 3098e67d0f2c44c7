"""``isac letters ...``: the letters skill's verbs (its demo; the benchmarks are ``isac bench letters-*``)."""

from __future__ import annotations

import typer

from .demo import demo_cmd

__all__ = ["letters_app"]

letters_app = typer.Typer(help="Letters and words (issue 17): `isac letters demo` teaches the letters of ISAC and "
                               "robot through the arm and writes both words.", no_args_is_help=True)
letters_app.command("demo")(demo_cmd)
