"""An agent process started as a plain ``subprocess`` of the supervisor, with a duplex pipe to it.

``multiprocessing``'s spawn start method does the same, and also starts its *resource tracker*, a Python process
of its own (7 MB) that the group never uses (it has no named semaphores or shared memory to clean up): issue 26.
:class:`ChildProcess` keeps the part of ``multiprocessing.Process``'s interface the supervisor uses (``start``,
``pid``, ``is_alive``, ``join``, ``exitcode``, ``terminate``, ``kill``, ``sentinel``), the child runs
``target(*args, conn)`` with ``conn`` a ``multiprocessing.connection.Connection`` over a socket pair, and its
sentinel is a pidfd (Linux 5.3), readable when the process ends, so the supervisor still waits on it with
``multiprocessing.connection.wait`` and no clock. Where there is no pidfd (not Linux), :func:`available` is false and
the supervisor uses ``multiprocessing`` as before.
"""

from __future__ import annotations

import importlib
import os
import socket
import subprocess
import sys
from multiprocessing.connection import Connection
from typing import Any

__all__ = ["ChildProcess", "available", "child_main"]

_BOOT = "from isac_arch._spawn import child_main; child_main()"


def available() -> bool:
    """Whether :class:`ChildProcess` can be used here (a pidfd to wait on)."""
    return hasattr(os, "pidfd_open") and sys.platform.startswith("linux")


class ChildProcess:
    """``target(*args, conn)`` in a new interpreter; ``target`` is named by module and name (as spawn pickles it)."""

    def __init__(self, target: Any, args: tuple[Any, ...], *, name: str) -> None:
        self.target = f"{target.__module__}:{target.__qualname__}"
        self.args, self.name = args, name
        self._popen: subprocess.Popen | None = None
        self._pidfd: int | None = None
        #: the parent's end of the duplex pipe (made by :meth:`start`)
        self.conn: Connection | None = None

    def start(self) -> Connection:
        """Start it; returns the parent's end of its pipe (the child got the other one and, first thing, the args)."""
        mine, theirs = socket.socketpair()
        try:
            self._popen = subprocess.Popen([sys.executable, "-c", _BOOT, str(theirs.fileno())],
                                           pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL)
        finally:
            theirs.close()  # the child holds its end: when it dies, ours reads EOF
        self._pidfd = os.pidfd_open(self._popen.pid)
        self.conn = Connection(mine.detach())
        self.conn.send((self.target, self.args))
        return self.conn

    @property
    def pid(self) -> int | None:
        return self._popen.pid if self._popen is not None else None

    @property
    def exitcode(self) -> int | None:
        """None while it runs; its exit status, or minus the signal that ended it (as ``multiprocessing``)."""
        return self._popen.poll() if self._popen is not None else None

    def is_alive(self) -> bool:
        return self._popen is not None and self._popen.poll() is None

    def join(self, timeout: float | None = None) -> None:
        if self._popen is None:
            return
        try:
            self._popen.wait(timeout)
        except subprocess.TimeoutExpired:
            pass

    def terminate(self) -> None:
        if self.is_alive():
            self._popen.terminate()

    def kill(self) -> None:
        if self.is_alive():
            self._popen.kill()

    @property
    def sentinel(self) -> int:
        """A file descriptor readable once the process has ended (its pidfd)."""
        if self._pidfd is None:
            raise ValueError(f"{self.name} was not started")
        return self._pidfd

    def close(self) -> None:
        if self._pidfd is not None:
            os.close(self._pidfd)
            self._pidfd = None

    def __del__(self) -> None:
        self.close()


def child_main() -> None:
    """The child's side: the pipe's fd from argv, the target and its args from the pipe, then ``target(*args, conn)``."""
    conn = Connection(int(sys.argv[1]))
    target, args = conn.recv()
    module, _, qualname = target.partition(":")
    fn: Any = importlib.import_module(module)
    for part in qualname.split("."):
        fn = getattr(fn, part)
    fn(*args, conn)
