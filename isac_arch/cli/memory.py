"""``isac memory ...`` and ``isac skills``: inspect and correct long-term memory."""

from __future__ import annotations

import typer

memory_app = typer.Typer(help="Inspect and correct long-term memory.", no_args_is_help=True)
