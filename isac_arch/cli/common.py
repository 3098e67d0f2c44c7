"""What every CLI verb shares: the global options, loading the config, finding and connecting to the group,
printing, and one-line errors.

Exit status: 0 done; 1 the group said no, or is not there; 2 a bad argument or configuration (nothing was sent).
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Iterator, NoReturn, Optional

import typer
from rich.console import Console
from rich.text import Text

from .. import keys as K
from ..blackboard import Blackboard
from ..config import Config, ConfigError, load_config
from ..credential import CredentialError

__all__ = ["ConfigOpt", "JsonOpt", "OPTIONS", "console", "err_console", "get_config", "connected", "fail",
           "print_json", "print_jsonl", "client_endpoints", "reachable", "clean_error", "check_out_file", "abs_key",
           "checked_keyexpr"]

# soft wrap: a line is one line however narrow the terminal, and a pipe gets no hard breaks at 80 columns
console = Console(soft_wrap=True)
err_console = Console(stderr=True, soft_wrap=True)

ConfigOpt = Annotated[
    Optional[Path],
    typer.Option("--config", "-c", help="Config file (default: the embedded config/default.toml; env ISAC_CONFIG)"),
]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")]


@dataclass
class GlobalOptions:
    """``--config``, ``--port``, ``--robot``, ``--body`` given anywhere on the command line (see ``main.IsacTyper``)."""

    config: Optional[Path] = None
    port: Optional[int] = None
    robot: Optional[str] = None
    body: Optional[str] = None


OPTIONS = GlobalOptions()


def fail(msg: str, code: int = 1) -> NoReturn:
    # a Text, not markup: a message may hold brackets ("[tcp/...]") that are no style
    err_console.print(Text.assemble(("error:", "bold red"), " ", msg), highlight=False)
    raise typer.Exit(code)


_RUST_SOURCE = re.compile(r"\s*\bat\s+\S+\.rs:\d+\.?")


def clean_error(exc: BaseException | str) -> str:
    """An exception's message without the Rust source location Zenoh appends (``at .../orchestrator.rs:388.``)."""
    return _RUST_SOURCE.sub("", str(exc)).strip()


def get_config(path: Path | None = None, *, locate: bool = True) -> Config:
    """The config of this command: ``path`` (the verb's ``--config``), else the global one; the environment and
    ``--port``/``--robot``/``--body`` applied. With ``locate``, a group started in another folder is found (see
    :func:`_locate`)."""
    explicit = path or OPTIONS.config
    try:
        cfg = load_config(explicit, port=OPTIONS.port, robot=OPTIONS.robot, body=OPTIONS.body)
    except ConfigError as exc:
        fail(str(exc), 2)
    if locate and explicit is None and "ISAC_CONFIG" not in os.environ:
        cfg = _locate(cfg)
    if locate:
        cfg = _remembered_listen(cfg)
        cfg = _joined(cfg)
    return cfg


def _remembered_listen(cfg: Config) -> Config:
    """Where the group of this data dir listens, when it runs: ``isac up --port 7913`` in a folder, then a plain
    ``isac ps`` there finds it on 7913, as it does from another folder (its supervisor registered where it
    listens, see :func:`isac_arch.supervisor.registered_groups`). A port named on purpose (``--port``,
    ``ISAC__ZENOH__LISTEN``) is taken as it is."""
    from ..supervisor import registered_groups

    if "ISAC__ZENOH__LISTEN" in os.environ:
        return cfg
    info = _local_group(cfg)
    if info is None:
        return cfg
    mine = [g for g in registered_groups(cfg.robot)
            if g.get("pid") == info.get("pid") and g.get("start_time") == info.get("start_time")]
    if not mine or not mine[0].get("listen") or mine[0]["listen"] == cfg.zenoh.listen:
        return cfg  # not registered, joined another's router (see _joined), or already where the config says
    if OPTIONS.port is not None and not any(_port(ep) == OPTIONS.port for ep in mine[0]["listen"]):
        return cfg  # a port named on purpose, not this group's: taken as it is (on its port, the group's protocol)
    data = cfg.model_dump()
    data["zenoh"]["listen"] = mine[0]["listen"]
    new = _revalidated(cfg, data)
    new._origins["zenoh.listen"] = f"the group running from {cfg.paths.data_dir} (pid {info['pid']})"
    return new


def _joined(cfg: Config) -> Config:
    """On a host whose group joined another's router (``isac up --connect``), the CLI talks through the same
    router: the supervisor of this data dir registered where it connected."""
    from ..supervisor import registered_groups

    if cfg.zenoh.mode == "connect" or OPTIONS.port is not None or any(
            k.startswith("ISAC__ZENOH__") for k in os.environ):
        return cfg
    here = str(Path(cfg.paths.data_dir).resolve())
    joined = [g for g in registered_groups(cfg.robot) if not g.get("listen") and g.get("data_dir") == here]
    if not joined or reachable(client_endpoints(cfg), 0.2):
        return cfg
    data = cfg.model_dump()
    data["zenoh"].update(mode="connect", connect=joined[0]["connect"])
    return _revalidated(cfg, data)


def _revalidated(cfg: Config, data: dict[str, Any]) -> Config:
    new = Config.model_validate(data)
    new._origins = dict(cfg._origins)
    return new


def _locate(cfg: Config) -> Config:
    """The group of this robot started from another folder, when none runs from this one.

    A relative ``paths.data_dir`` names a folder under the current one; run from elsewhere, the CLI would
    find no credential and no pidfile (or stale ones). Running supervisors register where they are (see
    :func:`isac_arch.supervisor.registered_groups`): the one of this robot that listens on the port asked for
    (``--port``, else the config's, else any) is used, if there is exactly one. A config named on purpose
    (``--config``, ``$ISAC_CONFIG``) or a data dir set in the environment is taken as it is.
    """
    from ..supervisor import registered_groups

    if any(k.startswith("ISAC__PATHS__") for k in os.environ) or _local_group_runs(cfg):
        return cfg
    here = str(Path(cfg.paths.data_dir).resolve())
    groups = [g for g in registered_groups(cfg.robot) if g.get("listen")]
    port = OPTIONS.port if OPTIONS.port is not None else _port(cfg.zenoh.listen[0]) if cfg.zenoh.listen else None
    on_port = [g for g in groups if any(_port(ep) == port for ep in g["listen"])]
    if OPTIONS.port is not None or on_port:
        groups = on_port
    if len(groups) != 1 or groups[0]["data_dir"] == here:
        return cfg  # none, or several: the verb says what it finds here (and `isac ps` names the others)
    g = groups[0]
    data = cfg.model_dump()
    data["paths"] = {"data_dir": g["data_dir"], "ltm": g["ltm"]}
    data["zenoh"]["listen"] = g["listen"]
    if g.get("credential_file"):
        data["zenoh"]["auth"]["credential_file"] = g["credential_file"]
    return _revalidated(cfg, data)


def _port(endpoint: str) -> int | None:
    try:
        return int(endpoint.rsplit(":", 1)[1].split("#")[0])
    except (IndexError, ValueError):
        return None


def _local_group_runs(cfg: Config) -> bool:
    """Does this folder's pidfile name a live supervisor? (Read only: a stale one is left to up and down.)"""
    return _local_group(cfg) is not None


def _local_group(cfg: Config) -> dict[str, Any] | None:
    """This folder's pidfile, when it names a live supervisor, else None (read only, as above)."""
    from ..supervisor import _proc_start_time, pidfile_path

    try:
        info = json.loads(pidfile_path(cfg).read_text())
        return info if _proc_start_time(int(info["pid"])) == info.get("start_time") else None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _credential_file(cfg: Config) -> Path:
    return Path(cfg.zenoh.auth.credential_file) if cfg.zenoh.auth.credential_file else cfg.data_path(
        "credential.json")


def client_endpoints(cfg: Config) -> list[str]:
    eps = cfg.zenoh.connect if cfg.zenoh.mode == "connect" else cfg.zenoh.listen
    return [ep.replace("0.0.0.0", "127.0.0.1") for ep in eps]


def reachable(endpoints: list[str], timeout: float = 0.5) -> bool:
    """Does something listen on one of ``endpoints``? A TCP probe: refused in a millisecond when nothing
    listens, where a Zenoh client would retry for its whole connect timeout (5 s)."""
    for ep in endpoints:
        proto, _, addr = ep.partition("/")
        if proto not in ("tcp", "tls"):
            return True  # cannot probe cheaply (udp, unix socket): let Zenoh try
        host, _, port = addr.rpartition(":")
        try:
            with socket.create_connection((host.strip("[]"), int(port.split("#")[0])), timeout=timeout):
                return True
        except (OSError, ValueError):
            continue
    return False


def no_group(cfg: Config, eps: list[str]) -> str:
    """The one line said when no group answers at ``eps``, with what to do."""
    from ..supervisor import registered_groups

    others = [g for g in registered_groups() if g.get("listen") and g["listen"] != cfg.zenoh.listen]
    hint = ""
    if others:
        hint = "; running here: " + ", ".join(
            f"robot {g['robot']} on {g['listen'][0]} (isac --robot {g['robot']} --port "
            f"{g['listen'][0].rsplit(':', 1)[-1]} ...)" for g in others[:3])
    return (f"no isac group for robot {cfg.robot!r} at {', '.join(eps)}: nothing listens there; start one with "
            f"`isac up --detach`, or name the running one with --port/--config{hint}")


@contextmanager
def connected(cfg: Config, *, source: str = "cli", connect: list[str] | None = None) -> Iterator[Blackboard]:
    """A blackboard connection for one CLI verb; refuses at once, in one line, if no group is reachable."""
    eps = connect or client_endpoints(cfg)
    if not reachable(eps):
        from ..credential import zenoh_settings

        try:  # no credential here is the first thing to fix, group or not
            zenoh_settings(cfg, role="client")
        except CredentialError as exc:
            fail(str(exc))
        fail(no_group(cfg, eps))
    try:
        bb = Blackboard.connect(cfg, source=source, role="client", connect=eps)
    except CredentialError as exc:
        fail(str(exc))
    except Exception as exc:
        fail(f"cannot join the isac group at {', '.join(eps)}: {clean_error(exc)} (something else listens there, "
             f"or the group's credential differs from {_credential_file(cfg)})")
    try:
        yield bb
    finally:
        bb.close()


def abs_key(cfg: Config, keyexpr: str) -> str:
    """``keyexpr`` as it is when absolute (``isac/...``), else under ``isac/<robot>/``; a key named as ``isac ps``
    and ``isac graph`` name them (``sensor.force``) is spelled as on the wire (``sensor/force``, see
    :func:`isac_arch.keys.normalise`): both are taken everywhere."""
    key = keyexpr if keyexpr.startswith(K.ROOT + "/") else f"{K.ROOT}/{cfg.robot}/{keyexpr.lstrip('/')}"
    return K.normalise(key)


def checked_keyexpr(cfg: Config, keyexpr: str) -> str:
    """``keyexpr`` made absolute, or a one-line refusal (exit 2) saying what a key expression is, or naming the
    keys close to one that matches no key of the blackboard (never a watch that silently shows nothing)."""
    import zenoh

    key = abs_key(cfg, keyexpr)
    try:
        zenoh.KeyExpr(key)
    except Exception as exc:
        why = clean_error(exc).split(": ", 1)[-1]
        fail(f"{keyexpr!r} is not a key expression ({why}): chunks separated by '/', none empty, '*' and '**' "
             f"only as whole chunks; e.g. 'event/**' or 'percept/text'", 2)
    unknown = K.unknown_key(key)
    if unknown is not None:
        fail(unknown, 2)
    return key


def check_out_file(path: Path, what: str = "file") -> Path:
    """Refuse, before anything is asked of the group, a file that cannot be written here: its folder must
    exist (nothing is created that was not asked for) and be writable."""
    parent = path.expanduser().resolve().parent
    if not parent.is_dir():
        fail(f"cannot write {what} {path}: the folder {parent} does not exist (create it first)", 2)
    if not os.access(parent, os.W_OK):
        fail(f"cannot write {what} {path}: the folder {parent} is not writable", 2)
    if path.is_dir():
        fail(f"cannot write {what} {path}: it is a folder; give a file name", 2)
    return path


def print_json(obj: Any) -> None:
    sys.stdout.write(json.dumps(obj, indent=2, default=str) + "\n")
    sys.stdout.flush()


def print_jsonl(obj: Any) -> None:
    """One JSON object per line (JSON Lines), flushed: for ``jq`` and pipes."""
    sys.stdout.write(json.dumps(obj, default=str, separators=(",", ":")) + "\n")
    sys.stdout.flush()


def stop_on_signals() -> threading.Event:
    """An event set by Ctrl-C or SIGTERM, for a verb that runs until then (a recording then finishes its file, not
    left without its summary; a view closes its server)."""
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    return stop
