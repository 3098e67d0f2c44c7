"""Agents: small classes with a py_trees-like lifecycle; the framework owns timing and the blackboard.

An agent subclasses :class:`Agent`, declares the keys it reads, writes and serves (names from
:mod:`isac_arch.keys`), and implements any of:

- ``setup()``: once, after the blackboard is connected (open files, build models);
- ``on_message(msg)``: one decoded message from a key it reads;
- ``on_query(qin) -> Reply``: one request to a key it serves;
- ``tick(now)``: periodic work at ``rate_hz`` (the config's, else the class's ``default_rate_hz``);
- ``shutdown()``: release what ``setup`` took.

None of these may block for long: the loop is single-threaded, so one handler at a time and no locks in
agent code. A handler that raises does not kill the agent: the error goes to ``error/<agent>`` and the log.
Bad messages (invalid JSON, wrong schema, NaN joints) are reported the same way and dropped.
"""

from __future__ import annotations

import importlib
import logging
import os
import queue
import signal
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, ClassVar

from .agents._args import ArgError
from .blackboard import BadMessage, Blackboard, Incoming, QueryIn
from .config import AgentConfig, Config
from .messages import Control, Reply

__all__ = ["Agent", "AgentDecl", "load_agent_class", "run_agent", "declared_keys"]

log = logging.getLogger("isac.agent")


@dataclass(frozen=True)
class AgentDecl:
    """What an agent says it touches, as shown by ``isac ps`` and the docs."""

    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    serves: tuple[str, ...] = ()


class Agent:
    #: the agent's role in the ISAC architecture, for ``isac ps`` and the docs
    role: ClassVar[str] = ""
    reads: ClassVar[tuple[str, ...]] = ()
    writes: ClassVar[tuple[str, ...]] = ()
    serves: ClassVar[tuple[str, ...]] = ()
    default_rate_hz: ClassVar[float | None] = None

    def __init__(self, name: str, cfg: Config, acfg: AgentConfig, bb: Blackboard):
        self.name = name
        self.cfg = cfg
        self.acfg = acfg
        self.params = dict(acfg.params)
        self.bb = bb
        self.log = logging.getLogger(f"isac.{name}")
        self.running = True
        #: how often ``tick`` runs (None: never); an agent may change it, e.g. in ``setup``
        self.tick_hz: float | None = acfg.rate_hz or self.default_rate_hz

    # lifecycle hooks -------------------------------------------------------------------------------
    def setup(self) -> None:
        pass

    def on_message(self, msg: Incoming) -> None:
        pass

    def on_query(self, qin: QueryIn) -> Reply:
        """Dispatch a request to ``op_<name>(args, arrays)``; it returns a :class:`Reply` or the data."""
        assert qin.request is not None
        op = qin.request.op
        fn = getattr(self, f"op_{op}", None)
        if fn is None:
            return Reply(ok=False, error=f"{self.name} has no operation {op!r}: expected one of {self.ops()}")
        arrays = {k: v.to_numpy() for k, v in qin.request.arrays.items()}
        try:
            out = fn(qin.request.args, arrays)
        except ArgError as exc:  # the caller's mistake (a missing, unknown or ill-typed argument), not ours
            return Reply(ok=False, error=str(exc))
        return out if isinstance(out, Reply) else Reply(ok=True, data=out)

    @classmethod
    def ops(cls) -> list[str]:
        return sorted(n[3:] for n in dir(cls) if n.startswith("op_"))

    def op_ping(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"agent": self.name, "role": self.role, "pid": os.getpid(), "ops": self.ops()}

    def tick(self, now: float) -> None:
        pass

    def shutdown(self) -> None:
        pass

    # helpers ---------------------------------------------------------------------------------------
    def on_control(self, ctl: Control) -> None:
        """Commands sent to this agent on ``cmd/control/<name>``; ``stop`` ends it cleanly."""
        if ctl.command == "stop":
            self.running = False
        else:
            self.bb.error("unknown_control", f"{self.name} has no control command {ctl.command!r}")

    def publish_event(self, name: str, data: dict[str, Any] | None = None, *,
                      request_id: str | None = None) -> None:
        from .messages import Event

        self.bb.publish(self.bb.key("event", name=name), Event(name=name, data=data or {},
                                                                request_id=request_id))

    @classmethod
    def declaration(cls) -> AgentDecl:
        return AgentDecl(tuple(cls.reads), tuple(cls.writes), tuple(cls.serves))


def declared_keys(cls: type[Agent]) -> dict[str, list[str]]:
    # every agent also reads its own cmd/control/<name> (the framework subscribes it)
    return {"reads": [*cls.reads, "cmd.control"], "writes": list(cls.writes), "serves": list(cls.serves)}


def load_agent_class(module: str) -> type[Agent]:
    mod_name, _, cls_name = module.partition(":")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as exc:
        raise ImportError(f"agent module {mod_name!r} cannot be imported: {exc}") from exc
    try:
        cls = getattr(mod, cls_name)
    except AttributeError:
        raise ImportError(f"agent module {mod_name!r} has no class {cls_name!r}") from None
    if not (isinstance(cls, type) and issubclass(cls, Agent)):
        raise TypeError(f"{module} is not an isac_arch Agent subclass")
    return cls


def _watch_parent(parent_pid: int, stop: threading.Event) -> None:
    # an agent whose supervisor died (kill -9) must not linger: leave when re-parented
    while not stop.wait(0.5):
        if os.getppid() != parent_pid:
            os.kill(os.getpid(), signal.SIGTERM)
            return


def _setup_logging(cfg: Config, name: str) -> None:
    logging.basicConfig(
        level=getattr(logging, cfg.log_level),
        format=f"%(asctime)s %(levelname)s [{name}] %(name)s: %(message)s",
        stream=sys.stderr,
        force=True,
    )


def run_agent(name: str, cfg_json: str, connect: list[str] | None = None,
              parent_pid: int | None = None) -> None:
    """Entry point of an agent's process (spawned): open the session here, in the child, and loop."""
    cfg = Config.model_validate_json(cfg_json)
    _setup_logging(cfg, name)
    acfg = cfg.agents[name]
    cls = load_agent_class(acfg.module)
    stop = threading.Event()

    def on_term(signum: int, frame: Any) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the supervisor decides the order of shutdown
    if parent_pid is not None:
        threading.Thread(target=_watch_parent, args=(parent_pid, stop), daemon=True).start()

    bb = Blackboard.connect(cfg, source=name, role="agent", connect=connect)
    try:
        agent = cls(name, cfg, acfg, bb)
        for k in cls.reads:
            bb.subscribe(bb.pattern(k))
        bb.subscribe(bb.key("cmd.control", agent=name))
        for k in cls.serves:
            bb.serve(bb.pattern(k))
        agent.setup()
        bb.alive_token(name)
        log.info("%s up (pid %d)", name, os.getpid())
        _loop(agent, bb, stop)
        agent.shutdown()
    finally:
        bb.close()
        stop.set()
    log.info("%s stopped", name)


def _dispatch(agent: Agent, bb: Blackboard, item: Any) -> None:
    if isinstance(item, BadMessage):
        bb.error("bad_message", f"{item.key}: {item.error.reason}", key=item.key, raw=item.error.raw)
        return
    if isinstance(item, QueryIn):
        if item.error is not None:
            reply = Reply(ok=False, error=f"bad request: {item.error.reason}")
            bb.error("bad_request", f"{item.key}: {item.error.reason}", key=item.key, raw=item.error.raw)
        elif item.request is None:
            reply = Reply(ok=False, error="empty query: send a request envelope as the query payload")
        else:
            try:
                reply = agent.on_query(item)
            except Exception as exc:
                tb = traceback.format_exc(limit=3)
                bb.error("query_failed", f"{item.request.op}: {exc}\n{tb}", key=item.key)
                reply = Reply(ok=False, error=f"{type(exc).__name__}: {exc}")
        bb.reply(item, reply)
        return
    if isinstance(item.payload, Control) and item.key == bb.key("cmd.control", agent=agent.name):
        agent.on_control(item.payload)
        return
    agent.on_message(item)


def _loop(agent: Agent, bb: Blackboard, stop: threading.Event, max_batch: int = 1000) -> None:
    next_tick = time.monotonic()
    while not stop.is_set() and agent.running:
        period = 1.0 / agent.tick_hz if agent.tick_hz else None
        timeout = max(0.0, next_tick - time.monotonic()) if period else 0.2
        try:
            item = bb.inbox.get(timeout=timeout)
        except queue.Empty:
            item = None
        n = 0
        while item is not None:
            try:
                _dispatch(agent, bb, item)
            except Exception as exc:  # a bug in a handler: report and keep serving
                bb.error("handler_failed", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
            n += 1
            if n >= max_batch or not agent.running:
                break
            try:  # drain what is queued before the next tick, so ticks see the latest messages
                item = bb.inbox.get_nowait()
            except queue.Empty:
                item = None
        if period and time.monotonic() >= next_tick:
            try:
                agent.tick(time.monotonic())
            except Exception as exc:
                bb.error("tick_failed", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
            next_tick += period
            if next_tick < time.monotonic() - period:  # fell behind: do not try to catch up in a burst
                next_tick = time.monotonic() + period
