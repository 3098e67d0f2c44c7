"""What every CLI verb shares: loading the config, connecting to the group, printing."""

from __future__ import annotations

import json
import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated, Any, Iterator, Optional

import typer
from rich.console import Console

from ..blackboard import Blackboard
from ..config import Config, ConfigError, load_config
from ..credential import CredentialError

__all__ = ["ConfigOpt", "JsonOpt", "console", "err_console", "get_config", "connected", "fail", "print_json"]

console = Console()
err_console = Console(stderr=True)

ConfigOpt = Annotated[
    Optional[Path],
    typer.Option("--config", "-c", help="Config file (default: the embedded config/default.toml; env ISAC_CONFIG)"),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")]


def fail(msg: str, code: int = 1) -> None:
    err_console.print(f"[bold red]error:[/] {msg}", highlight=False)
    raise typer.Exit(code)


def get_config(path: Path | None) -> Config:
    try:
        return load_config(path)
    except ConfigError as exc:
        fail(str(exc), 2)
        raise  # unreachable


@contextmanager
def connected(cfg: Config, *, source: str = "cli", connect: list[str] | None = None) -> Iterator[Blackboard]:
    """A blackboard connection for one CLI verb; refuses quickly if no group is reachable."""
    eps = connect or (cfg.zenoh.connect if cfg.zenoh.mode == "connect" else cfg.zenoh.listen)
    try:
        bb = Blackboard.connect(cfg, source=source, role="client", connect=eps)
    except CredentialError as exc:
        fail(str(exc))
        raise
    except Exception as exc:
        fail(f"no isac group reachable at {', '.join(eps)} ({exc}): start one with `isac up --detach`")
        raise
    try:
        yield bb
    finally:
        bb.close()


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=str) + "\n")
    sys.stdout.flush()
