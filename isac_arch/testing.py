"""Test harness: start a real group (or a subset of agents) on a free port, inject, await, stop.

Skill authors use it the same way the project's own tests do::

    from isac_arch.testing import running_group

    def test_my_skill(tmp_path):
        with running_group(tmp_path, agents=["ltm", "goal", "executive"]) as g:
            g.inject("percept/text", TextCommand(text="reach pose"))
            ev = g.wait_event("response", timeout=10)

Everything is real: a Zenoh router inside the launched group, agents as spawned processes, SQLite on disk.
The group writes its credential in its data dir at start (:mod:`isac_arch.credential`); the handle's own
connection presents the group's user (every key of the robot), :meth:`GroupHandle.cli` the CLI's.

Every timeout here is a guard against what never happens, not a measure of speed (speed is the
benchmarks' business): each is multiplied by :func:`patience`, ``$ISAC_TEST_PATIENCE`` (default 1; the
project's own suite sets 3), so that a test on a loaded machine waits longer instead of failing.
"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import time
import tomllib
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator

from .bench.blackboard import free_port
from .blackboard import Blackboard, Incoming
from .config import DEFAULT_CONFIG, Config, load_config
from .credential import GROUP_USER, as_user
from .messages import Payload, Reply

__all__ = ["GroupHandle", "patience", "running_group", "write_config"]


def patience() -> float:
    """The factor every timeout of the harness is multiplied by: ``$ISAC_TEST_PATIENCE``, default 1."""
    raw = os.environ.get("ISAC_TEST_PATIENCE", "1")
    try:
        f = float(raw)
    except ValueError:
        f = float("nan")
    if not f >= 1.0:  # NaN too
        raise ValueError(f"ISAC_TEST_PATIENCE must be a number >= 1, got {raw!r}")
    return f


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _dump_toml(data: dict[str, Any], prefix: str = "") -> str:
    lines = []
    tables = {}
    for k, v in data.items():
        if isinstance(v, dict):
            tables[k] = v
        else:
            lines.append(f"{json.dumps(k)} = {_toml_value(v)}")
    out = ""
    if lines:
        if prefix:
            out += f"[{prefix}]\n"
        out += "\n".join(lines) + "\n\n"
    for k, v in tables.items():
        out += _dump_toml(v, f"{prefix}.{json.dumps(k)}" if prefix else json.dumps(k))
    return out


def write_config(path: Path, *, data_dir: Path, port: int | None = None, agents: list[str] | None = None,
                 overrides: dict[str, Any] | None = None, base: Path = DEFAULT_CONFIG) -> Path:
    """Write a config for a test group: its own port and data dir, optionally a subset of agents."""
    data = tomllib.loads(Path(base).read_text())
    port = port or free_port()
    data["zenoh"]["listen"] = [f"tcp/127.0.0.1:{port}"]
    data["paths"] = {"data_dir": str(data_dir), "ltm": str(data_dir / "ltm.sqlite")}
    # a guard, not a measure: on a loaded machine (two test workers, CI under load) agents start slowly, and
    # `isac up --detach` in a test waits for them as long as the harness waits for anything
    sup = data.setdefault("supervisor", {})
    sup["start_stall_s"] = max(float(sup.get("start_stall_s", 60.0)), 60.0 * patience())
    if agents is not None:
        unknown = set(agents) - set(data["agents"])
        if unknown:
            raise KeyError(f"no such agents in {base}: {sorted(unknown)}")
        data["agents"] = {k: v for k, v in data["agents"].items() if k in agents}
    for dotted, value in (overrides or {}).items():
        d = data
        parts = dotted.split(".")
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    path.write_text(_dump_toml(data))
    load_config(path)  # refuse a bad test config here, not in the group
    return path


class GroupHandle:
    """A running group and a client blackboard connection to it."""

    def __init__(self, cfg: Config, config_path: Path, proc: subprocess.Popen, log_path: Path):
        self.cfg = cfg
        self.config_path = config_path
        self.proc = proc
        self.log_path = log_path
        # the group's own user, not the CLI's: tests inject on any key (setpoints, events) as agents would
        self.bb = Blackboard.connect(as_user(cfg, GROUP_USER), source="test", role="client")
        self._subs: dict[str, "queue.Queue"] = {}

    # talking to it -------------------------------------------------------------------------------------
    def key(self, key_name: str, /, **parts: str) -> str:
        return self.bb.key(key_name, **parts)

    def abs_key(self, key: str) -> str:
        return key if key.startswith("isac/") else f"isac/{self.cfg.robot}/{key}"

    def inject(self, key: str, payload: Payload) -> None:
        """Publish a validated message on ``key`` (absolute, or relative to ``isac/<robot>/``)."""
        self.bb.publish(self.abs_key(key), payload)

    def inject_raw(self, key: str, data: bytes) -> None:
        """Publish raw bytes with bare Zenoh, bypassing validation (for bad-input tests)."""
        self.bb.session.put(self.abs_key(key), data)

    def listen(self, keyexpr: str) -> "queue.Queue":
        """Start collecting messages on ``keyexpr`` (call before the action whose result you await)."""
        k = self.abs_key(keyexpr)
        if k not in self._subs:
            q: "queue.Queue" = queue.Queue()
            self.bb.subscribe(k, q)
            self._subs[k] = q
            time.sleep(0.1)  # let the subscription reach the router
        return self._subs[k]

    def wait(self, keyexpr: str, predicate: Callable[[Incoming], bool] = lambda m: True,
             timeout: float = 10.0) -> Incoming:
        """The next message on ``keyexpr`` that satisfies ``predicate`` (listen first)."""
        q = self.listen(keyexpr)
        try:
            return self.bb.wait_for(predicate, timeout * patience(), inbox=q)
        except TimeoutError:
            raise TimeoutError(f"no matching message on {keyexpr} within {timeout * patience():g} s "
                               f"(group log: {self.log_path})") from None

    def wait_for(self, predicate: Callable[[Incoming], bool], timeout: float, *, inbox: "queue.Queue") -> Incoming:
        """The next message in ``inbox`` (from :meth:`listen`) that satisfies ``predicate``."""
        try:
            return self.bb.wait_for(predicate, timeout * patience(), inbox=inbox)
        except TimeoutError:
            raise TimeoutError(f"no matching message within {timeout * patience():g} s "
                               f"(group log: {self.log_path})") from None

    def wait_event(self, name: str, timeout: float = 10.0,
                   predicate: Callable[[Incoming], bool] = lambda m: True) -> Incoming:
        return self.wait(f"event/{name}", predicate, timeout)

    def request(self, name: str, op: str, args: dict[str, Any] | None = None, *, timeout: float = 10.0,
                arrays: dict[str, Any] | None = None) -> Reply:
        return self.bb.request(self.key(name), op, args, arrays=arrays, timeout=timeout * patience())

    def ps(self) -> dict[str, Any]:
        return self.request("group.query", "ps", timeout=3.0).data

    def agent(self, name: str) -> dict[str, Any]:
        return next(a for a in self.ps()["agents"] if a["name"] == name)

    def wait_until(self, cond: Callable[[], bool], timeout: float, what: str) -> None:
        timeout *= patience()
        deadline = time.time() + timeout
        while time.time() < deadline:
            try:
                if cond():
                    return
            except Exception:
                pass
            time.sleep(0.1)
        raise TimeoutError(f"{what} not within {timeout:g} s (group log: {self.log_path})")

    def cli(self, *args: str, timeout: float = 120.0, check: bool = True) -> subprocess.CompletedProcess:
        """Run ``isac ARGS --config <this group's config>``."""
        r = subprocess.run([sys.executable, "-m", "isac_arch.cli.main", *args, "--config",
                            str(self.config_path)], capture_output=True, text=True, timeout=timeout * patience())
        if check and r.returncode != 0:
            raise AssertionError(f"isac {' '.join(args)} exited {r.returncode}:\n{r.stdout}\n{r.stderr}")
        return r

    # stopping ------------------------------------------------------------------------------------------
    def stop(self, timeout: float = 30.0) -> int:
        self.bb.close()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        return self.proc.returncode


#: agents a test group leaves out unless they are named (``agents=[...]``, or ``agents="all"``): the speech
#: agent builds its decoders in ~2 s of CPU, in every group a test suite or a benchmark starts, and only
#: what listens needs it
OPTIONAL_IN_TESTS: tuple[str, ...] = ("speech",)


@contextmanager
def running_group(tmp_path: Path, *, agents: list[str] | str | None = None, overrides: dict[str, Any] | None = None,
                  timeout: float = 60.0, env: dict[str, str] | None = None,
                  data_dir: Path | None = None, port: int | None = None) -> Iterator[GroupHandle]:
    """Launch ``isac up`` with a fresh config in ``tmp_path`` and wait until every agent is alive.

    ``agents``: the default config's agents to run (default: all but :data:`OPTIONAL_IN_TESTS`; ``"all"``:
    every one). The group's data go to ``data_dir`` (default ``tmp_path / "isac-data"``), its config and log to
    ``tmp_path``; it listens on ``port`` (default: a free one). Its settings are the written config's and
    ``overrides`` only: ``ISAC__`` variables of the calling environment are left out (pass them in ``env``).
    """
    if agents is None or agents == "all":
        every = list(tomllib.loads(DEFAULT_CONFIG.read_text())["agents"])
        agents = every if agents == "all" else [a for a in every if a not in OPTIONAL_IN_TESTS]
    tmp_path.mkdir(parents=True, exist_ok=True)
    data_dir = data_dir if data_dir is not None else tmp_path / "isac-data"
    cfg_path = write_config(tmp_path / "isac.toml", data_dir=data_dir, agents=agents, overrides=overrides,
                            port=port)
    # the group is the one written here: a user's ISAC__ overrides (a port, a data dir) are not its settings
    clean = {k: v for k, v in os.environ.items() if not k.startswith("ISAC__")}
    cfg = load_config(cfg_path, environ=clean)
    log_path = tmp_path / "group.log"
    logf = open(log_path, "wb")
    proc = subprocess.Popen([sys.executable, "-m", "isac_arch.cli.main", "up", "--config", str(cfg_path)],
                            stdout=logf, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            start_new_session=True, env={**clean, **(env or {})})
    handle = None
    timeout *= patience()
    try:
        deadline = time.time() + timeout
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"isac up exited {proc.returncode}:\n{log_path.read_text()[-3000:]}")
            if handle is None:
                try:
                    handle = GroupHandle(cfg, cfg_path, proc, log_path)
                except Exception:
                    time.sleep(0.2)
                    continue
            try:
                st = handle.ps()
            except Exception:
                st = None
            if st is not None:
                failed = [f"{a['name']}: {a['start_failure']}" for a in st["agents"] if a.get("start_failures")]
                if failed:  # a crash while starting: said at once, not at the deadline
                    raise RuntimeError(f"an agent did not start ({'; '.join(failed)}):\n"
                                       f"{log_path.read_text()[-3000:]}")
                if all(a["alive"] for a in st["agents"]):
                    break
            if time.time() > deadline:
                raise TimeoutError(f"group not alive within {timeout:g} s:\n{log_path.read_text()[-3000:]}")
            time.sleep(0.2)
        yield handle
    finally:
        if handle is not None:
            handle.stop()
        elif proc.poll() is None:
            proc.terminate()
            proc.wait(30)
        logf.close()
