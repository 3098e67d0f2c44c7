"""Why the group's router could not listen where its config says: the port tried here, and who holds it.

``isac up`` asks before it starts anything, so the real cause is said on screen, not in a detached group's log.
"""

from __future__ import annotations

import errno
import os
import socket
from pathlib import Path

from ..config import Config

__all__ = ["port_taken"]


def _listeners(port: int) -> list[tuple[int, str]]:
    """(pid, name) of the processes listening on TCP ``port`` here, from /proc (empty if unknown)."""
    inodes = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            f = row.split()
            if len(f) > 9 and f[3] == "0A" and int(f[1].rsplit(":", 1)[1], 16) == port:  # 0A: LISTEN
                inodes.add(f"socket:[{f[9]}]")
    out = []
    if not inodes:
        return out
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            for fd in (d / "fd").iterdir():
                if os.readlink(fd) in inodes:
                    title = (d / "cmdline").read_bytes().split(b"\0")[0].decode(errors="replace")
                    out.append((int(d.name), title or (d / "comm").read_text().strip()))
                    break
        except OSError:
            continue
    return out


def port_taken(cfg: Config) -> str | None:
    """Why the router could not listen where the config says, or None: tried here, so the real cause is said
    on screen instead of in the detached group's log."""
    for ep in cfg.zenoh.listen:
        proto, _, addr = ep.partition("/")
        if proto not in ("tcp", "tls"):
            continue
        host, _, port_s = addr.rpartition(":")
        try:
            port = int(port_s.split("#")[0])
        except ValueError:
            return f"zenoh.listen {ep}: not HOST:PORT"
        fam = socket.AF_INET6 if ":" in host.strip("[]") else socket.AF_INET
        with socket.socket(fam, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as Zenoh does: TIME_WAIT is no obstacle
            try:
                s.bind((host.strip("[]"), port))
            except OSError as exc:
                where = cfg.origin("zenoh.listen")
                if exc.errno == errno.EADDRINUSE:
                    who = ", ".join(f"pid {p} ({t})" for p, t in _listeners(port)) or "another process"
                    return (f"cannot listen on {ep} (zenoh.listen, from {where}): the port is taken by {who}; "
                            f"stop it, or give the group another port: isac up --port N")
                return f"cannot listen on {ep} (zenoh.listen, from {where}): {exc.strerror}"
    return None
