"""Test hosts of the project's own: two Linux network namespaces joined by a veth pair.

A brain host and an arm host, each with its own network stack (its own loopback, its own address on the link),
its own folder and data dir, and nothing else on the link: traffic goes only between the two namespaces (the
veth pair is the only interface of each besides its loopback, and no route leads out)::

    from isac_arch.testing_hosts import TestHosts, hosts_unavailable

    with TestHosts(tmp_path) as hosts:
        hosts.run("brain", ["isac", "up", "--detach", ...])
        hosts.cut()          # the link down (ip link set down, both ends): a lost link
        hosts.restore()      # and back

Making namespaces needs root (CAP_NET_ADMIN) and ``ip`` (iproute2); :func:`hosts_unavailable` says in one line
why they cannot be made here, so that exactly the tests that need them skip. :meth:`TestHosts.close` (also on
failure: the ``with`` block) kills the processes still running inside the namespaces it made, then deletes
them (which removes the veth pair).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, Sequence

__all__ = ["Host", "TestHosts", "hosts_unavailable"]

#: the link's addresses: the brain host's, then the arm host's (a /24 of their own inside each namespace)
BRAIN_ADDR, ARM_ADDR = "10.77.0.1", "10.77.0.2"


def hosts_unavailable() -> str | None:
    """Why two network namespaces cannot be made here (one line), or None when they can."""
    if os.geteuid() != 0:
        return "test hosts need root (network namespaces, ip netns): not root here"
    if shutil.which("ip") is None:
        return "test hosts need iproute2's `ip`: not installed (apt install iproute2)"
    name = f"isacprobe{os.getpid() % 100000}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if r.returncode != 0:
        return f"test hosts: cannot make a network namespace here: {r.stderr.strip() or r.returncode}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


@dataclass
class Host:
    """One test host: its namespace, its address on the link, its folder (the working directory of what runs
    there) and its data dir (``<folder>/isac-data``, the example config's ``./isac-data``)."""

    name: str
    netns: str
    addr: str
    veth: str
    folder: Path

    @property
    def data_dir(self) -> Path:
        return self.folder / "isac-data"


class TestHosts:
    """Two network namespaces, ``brain`` and ``arm``, joined by a veth pair (see the module docstring).

    Names carry this process's pid, so that several test sessions of one machine never share a namespace.
    """

    __test__ = False  # not a pytest class, whatever its name

    def __init__(self, root: Path, *, tag: str | None = None):
        self.root = Path(root)
        tag = tag or f"{os.getpid() % 100000}"
        self.hosts: dict[str, Host] = {
            "brain": Host("brain", f"isac-brain-{tag}", BRAIN_ADDR, f"isb{tag}", self.root / "brain"),
            "arm": Host("arm", f"isac-arm-{tag}", ARM_ADDR, f"isa{tag}", self.root / "arm"),
        }
        self._made: list[str] = []
        self._procs: list[subprocess.Popen] = []

    def __getitem__(self, name: str) -> Host:
        return self.hosts[name]

    # -- lifecycle -----------------------------------------------------------------------------------
    def up(self) -> "TestHosts":
        why = hosts_unavailable()
        if why:
            raise RuntimeError(why)
        b, a = self.hosts["brain"], self.hosts["arm"]
        try:
            for h in (b, a):
                _ip("netns", "add", h.netns)
                self._made.append(h.netns)
                h.folder.mkdir(parents=True, exist_ok=True)
                h.data_dir.mkdir(exist_ok=True)
            _ip("link", "add", b.veth, "type", "veth", "peer", "name", a.veth)
            for h in (b, a):
                _ip("link", "set", h.veth, "netns", h.netns)
                _ip("-n", h.netns, "addr", "add", f"{h.addr}/24", "dev", h.veth)
                _ip("-n", h.netns, "link", "set", "lo", "up")
                _ip("-n", h.netns, "link", "set", h.veth, "up")
        except Exception:
            self.close()
            raise
        return self

    def close(self) -> None:
        """Stop what still runs in the namespaces (SIGTERM, then SIGKILL after 10 s), then delete them."""
        for p in self._procs:
            if p.poll() is None:
                p.terminate()
        for ns in self._made:
            for pid in self.pids(ns):
                _signal(pid, signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and any(self.pids(ns) for ns in self._made):
            time.sleep(0.2)
        for ns in self._made:
            for pid in self.pids(ns):
                _signal(pid, signal.SIGKILL)
        for p in self._procs:
            try:
                p.wait(5)
            except subprocess.TimeoutExpired:
                pass
        for ns in reversed(self._made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
        self._made.clear()

    def __enter__(self) -> "TestHosts":
        return self.up()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @staticmethod
    def pids(netns: str) -> list[int]:
        r = subprocess.run(["ip", "netns", "pids", netns], capture_output=True, text=True)
        return [int(x) for x in r.stdout.split()] if r.returncode == 0 else []

    # -- running things on a host --------------------------------------------------------------------
    def argv(self, host: str, argv: Sequence[str]) -> list[str]:
        return ["ip", "netns", "exec", self.hosts[host].netns, *argv]

    def env(self, host: str, extra: dict[str, str] | None = None) -> dict[str, str]:
        """The environment of a command on ``host``: its own registry of running groups (``ISAC_RUN_DIR``),
        so that neither host finds the other's supervisor through the shared file system."""
        h = self.hosts[host]
        return {**os.environ, "ISAC_RUN_DIR": str(h.folder / "run"), **(extra or {})}

    def run(self, host: str, argv: Sequence[str], *, timeout: float = 120.0, check: bool = True,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
        """Run ``argv`` on ``host`` in its folder; its output captured. ``check``: raise on a non-zero exit,
        with its output."""
        r = subprocess.run(self.argv(host, argv), cwd=self.hosts[host].folder, env=self.env(host, env),
                           capture_output=True, text=True, timeout=timeout, stdin=subprocess.DEVNULL)
        if check and r.returncode != 0:
            raise AssertionError(f"on {host}: {' '.join(argv)} exited with {r.returncode}\n"
                                 f"stdout: {r.stdout[-3000:]}\nstderr: {r.stderr[-3000:]}")
        return r

    def popen(self, host: str, argv: Sequence[str], *, env: dict[str, str] | None = None,
              **kw: object) -> subprocess.Popen:
        """Start ``argv`` on ``host`` (stopped by :meth:`close` if still running)."""
        p = subprocess.Popen(self.argv(host, argv), cwd=self.hosts[host].folder, env=self.env(host, env),
                             stdin=subprocess.DEVNULL, **kw)  # type: ignore[arg-type]
        self._procs.append(p)
        return p

    # -- the link ------------------------------------------------------------------------------------
    def cut(self) -> None:
        """The link down at both ends: nothing passes, and neither side is told (no reset, no FIN)."""
        for h in self.hosts.values():
            _ip("-n", h.netns, "link", "set", h.veth, "down")

    def restore(self) -> None:
        for h in self.hosts.values():
            _ip("-n", h.netns, "link", "set", h.veth, "up")
        # the addresses stay; a veth that comes back up is usable once both ends are up
        for h in self.hosts.values():
            _ip("-n", h.netns, "addr", "replace", f"{h.addr}/24", "dev", h.veth)

    def link_up(self) -> bool:
        h = self.hosts["brain"]
        r = subprocess.run(["ip", "-n", h.netns, "-o", "link", "show", h.veth], capture_output=True, text=True)
        return "state UP" in r.stdout or "LOWER_UP" in r.stdout.split(">")[0]

    @contextmanager
    def capture(self, path: Path, *, host: str = "brain") -> Iterator[Path]:
        """A tcpdump capture (pcap, whole packets) of ``host``'s end of the link while the block runs."""
        if shutil.which("tcpdump") is None:
            raise RuntimeError("the capture needs tcpdump: apt install tcpdump (scripts/system-deps.sh)")
        h = self.hosts[host]
        p = subprocess.Popen(self.argv(host, ["tcpdump", "-i", h.veth, "-U", "-s", "0", "-w", str(path)]),
                             stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self._procs.append(p)
        try:
            assert p.stderr is not None
            line = p.stderr.readline()  # "tcpdump: listening on ...": the capture runs from here
            if "listening" not in line:
                raise RuntimeError(f"tcpdump did not start: {line.strip()}")
            yield path
        finally:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5)


def _ip(*args: str) -> None:
    r = subprocess.run(["ip", *args], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip()}")


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except OSError:
        pass
