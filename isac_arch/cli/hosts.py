"""Another host's files: ``isac export`` writes what it needs to one file, ``isac import`` puts
that file's contents in place there (docs/multi-host.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import ConfigOpt, console, fail, get_config

__all__ = ["export_login_cmd", "import_login_cmd"]


def export_login_cmd(
    out: Annotated[Path, typer.Argument(help="The file to write (mode 0600; carry it privately, e.g. scp -p)")],
    config: ConfigOpt = None,
    login: Annotated[str, typer.Option(help="group: a host that runs agents (isac up --connect); operator: the "
                                            "CLI's verbs; observer: reads keys only")] = "group",
) -> None:
    """Write a login for another host: the group's credential or one login's, with the group's TLS host
    certificate (made now if the group has none yet). Run where the group's router runs."""
    from ..credential import CredentialError, _write_private, export_login

    cfg = get_config(config, locate=False)
    try:
        text = export_login(cfg, login)
        if out.exists():
            fail(f"{out} exists: it is kept (give another file name)", 2)
        _write_private(out, text, replace=False)
    except CredentialError as exc:
        fail(str(exc), 2)
    except OSError as exc:
        fail(f"cannot write {out}: {exc.strerror or exc}", 2)
    console.print(f"wrote the {login} login of robot [bold]{cfg.robot}[/] to {out} (mode 0600); on the other host: "
                  f"isac import {out.name}", highlight=False)


def import_login_cmd(
    file: Annotated[Path, typer.Argument(help="A file of `isac export`")],
    config: ConfigOpt = None,
    replace: Annotated[bool, typer.Option("--replace", help="Overwrite a credential already here")] = False,
) -> None:
    """Put a login written by `isac export` in this host's data dir (its credential and TLS certificate)."""
    from ..credential import CredentialError, import_login

    cfg = get_config(config, locate=False)
    try:
        text = file.read_text()
    except OSError as exc:
        fail(f"cannot read {file}: {exc.strerror or exc}", 2)
    try:
        written = import_login(cfg, text, replace=replace)
    except CredentialError as exc:
        fail(str(exc), 2)
    console.print(f"imported into {written[0].parent}: {', '.join(p.name for p in written)}", highlight=False)
