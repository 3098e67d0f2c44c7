"""Agents: small classes with a py_trees-like lifecycle; the framework owns timing and the blackboard.

An agent subclasses :class:`Agent`, declares the keys it reads, writes and serves (names from
:mod:`isac_arch.keys`), and implements any of:

- ``setup()``: once, after the blackboard is connected (open files, build models);
- ``on_message(msg)``: one decoded message from a key it reads;
- ``on_query(qin) -> Reply``: one request to a key it serves (by default ``op_<name>(args, arrays)``);
- ``tick(now)``: periodic work at ``rate_hz`` (the config's, else the class's ``default_rate_hz``);
- ``shutdown()``: release what ``setup`` took.

None of these may block: the loop is single-threaded (one handler at a time, no locks in agent code), and
the reactive loop of the actuator, a ``stop`` or a ``reset`` must never wait behind a handler. An agent
that needs another agent's answer does not wait for it: it writes a *task*, a generator that yields
:meth:`Agent.call` requests and receives their replies where it yielded::

    def op_execute(self, args, arrays):             # an op may be such a task: it is answered on return
        r = yield self.call("wms.query", "get", {"key": args["wms_key"], "arrays": True})
        ...
        return Reply(ok=True)

    self.spawn(self.plan_goal(task))                # or start one from a handler

The framework sends each request without blocking, keeps the task aside, and resumes it from the loop when
the answer comes (every request is answered: a reply, or the reason none came within its timeout, raised
into the task as the call's ``error`` exception). A synchronous ``Blackboard.request`` raises in an agent.
A handler that raises does not kill the agent: the error goes to ``error/<agent>`` and the log. Bad
messages (invalid JSON, wrong schema, NaN joints) are reported the same way and dropped. An agent may only
publish to, and query, the keys it declares in ``writes`` (plus its own ``error/<name>``): the blackboard
refuses the rest (:class:`~isac_arch.blackboard.NotDeclared`).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import queue
import signal
import threading
import time
import traceback
import types

import zenoh
from pydantic import ValidationError
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Generator, Iterable, Iterator

from .agent_class import AgentBase
from .agent_class import import_agent_class as _load_class
from .agents._args import ArgError
from .blackboard import BadMessage, Blackboard, Dropped, Incoming, QueryFailed, QueryIn, ReplyIn
from .config import AgentConfig, Config, PriorityConfig
from .logs import setup_process_logging, tag_thread
from .messages import EVENTS, Control, Event, Reply

__all__ = ["Agent", "Call", "Deferred", "Future", "Task", "PHASES", "load_agent_class", "run_agent", "run_process",
           "declared_keys", "render_agents_markdown"]

log = logging.getLogger("isac.agent")

#: how much of one argument :meth:`Agent.log_work` writes (the rest is elided, its length said)
LOG_ARG_CHARS = 120

#: an agent that served a request or had a call answered, and then none for this long, gives the process's free heap
#: back to the system (:func:`_trim_heap`) once it is at rest (:meth:`Agent.at_rest`): once after work, never
#: periodically (issue 26)
TRIM_AFTER_S = 2.0


def _cut(value: Any) -> Any:
    if isinstance(value, (int, float)) or value is None:
        return value
    s = str(value)
    return s if len(s) <= LOG_ARG_CHARS else f"{s[:LOG_ARG_CHARS]}… ({len(s)} characters)"

#: a task: a generator that yields :class:`Call` requests and gets their results back
Task = Generator["Call", Any, Any]


@dataclass
class Call:
    """A request a task yields; the framework sends it and resumes the task with the outcome.

    ``key_name`` is a name of :mod:`isac_arch.keys` (``parts`` fill its ``{x}``). When the request fails
    (no answer within ``timeout``, or a reply with ``ok = False`` if ``result`` is given) ``error`` is raised
    into the task; otherwise the task gets ``result(reply)`` (default: the :class:`Reply` itself).
    """

    key_name: str
    op: str
    args: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, Any] | None = None
    timeout: float = 10.0
    parts: dict[str, str] = field(default_factory=dict)
    result: Callable[[Reply], Any] | None = None
    error: type[Exception] = QueryFailed

    def then(self, f: Callable[[Any], Any]) -> "Call":
        """The same request, its task given ``f`` of what this one would give (for :meth:`Agent.gather`)."""
        first = self.result
        return dataclasses.replace(self, result=lambda reply: f(reply if first is None else first(reply)))


class Future:
    """Something a task waits for that is not a request: an event, the end of a movement.

    ``yield fut`` parks the task until :meth:`set` (the task gets the value) or :meth:`fail` (the exception
    is raised into it); with a ``timeout`` the framework fails it with :class:`TimeoutError` naming ``what``,
    so a task never waits for good.
    """

    def __init__(self, agent: "Agent", *, timeout: float | None, what: str):
        self._agent = agent
        self.what = what
        self.timeout = timeout
        self.deadline = None if timeout is None else time.monotonic() + timeout
        self.done = False
        self._value: Any = None
        self._exc: BaseException | None = None
        self._parked: tuple[Task, Callable[[Any, BaseException | None], None]] | None = None

    def set(self, value: Any = None) -> None:
        self._finish(value, None)

    def fail(self, exc: BaseException) -> None:
        self._finish(None, exc)

    def _finish(self, value: Any, exc: BaseException | None) -> None:
        if self.done:
            return
        self.done, self._value, self._exc = True, value, exc
        self._agent._futures.discard(self)
        if self._parked is not None:
            task, then = self._parked
            self._parked = None
            self._agent._advance(task, then, send=value, throw=exc)


class Deferred:
    """A query's answer that will come later (returned by a handler that cannot answer yet).

    The query stays open on the caller's side until :meth:`resolve` (or its own timeout there).
    """

    def __init__(self, bb: Blackboard, qin: QueryIn | None = None):
        self._bb = bb
        self.qin = qin
        self.done = False
        self._early: Reply | None = None

    def attach(self, qin: QueryIn) -> None:
        """The query this answers (the framework attaches it when the handler returns)."""
        self.qin = qin
        if self._early is not None:
            self._bb.reply(qin, self._early)

    def resolve(self, reply: Reply | dict[str, Any]) -> None:
        if self.done:
            return
        self.done = True
        r = reply if isinstance(reply, Reply) else Reply(ok=True, data=reply)
        if self.qin is None:
            self._early = r  # resolved before the handler returned: sent on attach
        else:
            self._bb.reply(self.qin, r)

    def fail(self, error: str) -> None:
        self.resolve(Reply(ok=False, error=error))


class Agent(AgentBase):
    #: the agent's role in the ISAC architecture, for ``isac ps`` and the docs
    role: ClassVar[str] = ""
    reads: ClassVar[tuple[str, ...]] = ()
    writes: ClassVar[tuple[str, ...]] = ()
    serves: ClassVar[tuple[str, ...]] = ()
    default_rate_hz: ClassVar[float | None] = None
    #: the arguments of each query operation, as a model of :mod:`isac_arch.messages` (validated before the
    #: op runs: unknown arguments, wrong types and coercions are refused with a one-line reply)
    op_args: ClassVar[dict[str, type[Any]]] = {}
    #: how the inbox takes in a key of ``reads`` other than by ``queue`` (every message, up to ``inbox_limit``
    #: per key): ``latest`` (a stream: only the newest sample waits) or ``latest_by_source`` (see ``Inbox``)
    intake: ClassVar[dict[str, str]] = {}
    inbox_limit: ClassVar[int] = 1024
    #: at most this many messages are handled between two ticks, so a burst never delays a tick for long
    max_intake: ClassVar[int] = 1000

    @classmethod
    def polled_keys(cls, params: dict[str, Any]) -> tuple[str, ...]:
        """Keys of ``reads`` the loop polls from Zenoh's ring buffer once per iteration instead of taking each
        sample in a callback: for an agent that ticks fast anyway, a flood on them then costs nothing."""
        return ()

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
        # tasks waiting for an answer: token -> (task, the call, what to do with the task's result)
        self._waiting: dict[int, tuple[Task, Call, Callable[[Any, BaseException | None], None]]] = {}
        self._futures: set[Future] = set()
        self._worked = False  # work since the loop last looked (note_work): the heap is trimmed after it
        self._unknown_events: set[str] = set()
        # bad messages per key: (how many since the last report, when it was) - one report a second per key
        self._bad: dict[str, list[float]] = {}

    def log_work(self, request_id: str | None, message: str, *args: Any) -> None:
        """One line at info of the work this agent does for a request (a command, a teaching), tagged with
        the request's id, ``[req ID]``, so that ``isac logs`` follows one command across agents; every
        argument is cut to :data:`LOG_ARG_CHARS` characters (an utterance or a word may be long)."""
        cut = tuple(_cut(a) for a in args)
        self.log.info("[req %s] " + message, request_id or "-", *cut)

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
        args = qin.request.args
        model = self.op_args.get(op)
        if model is not None:
            try:
                args = model.model_validate(args).model_dump()
            except ValidationError as exc:
                what = "; ".join(f"{'.'.join(map(str, e['loc'])) or '<args>'}: {e['msg']}" for e in exc.errors()[:4])
                return Reply(ok=False, error=f"{self.name}.{op}: bad arguments: {what}")
        try:
            out = fn(args, arrays)
        except ArgError as exc:  # the caller's mistake (a missing, unknown or ill-typed argument), not ours
            return Reply(ok=False, error=str(exc))
        if isinstance(out, types.GeneratorType):  # a task: answered when it returns
            d = Deferred(self.bb)

            def answer(value: Any, exc: BaseException | None) -> None:
                if exc is not None:
                    d.fail(str(exc) if isinstance(exc, ArgError) else f"{type(exc).__name__}: {exc}")
                else:
                    d.resolve(value if isinstance(value, Reply) else Reply(ok=True, data=value))

            self.spawn(out, then=answer)
            return d
        if isinstance(out, Deferred):
            return out
        return out if isinstance(out, Reply) else Reply(ok=True, data=out)

    @classmethod
    def ops(cls) -> list[str]:
        return sorted(n[3:] for n in dir(cls) if n.startswith("op_"))

    def op_ping(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"agent": self.name, "role": self.role, "pid": os.getpid(), "ops": self.ops()}

    def tick(self, now: float) -> None:
        pass

    def on_agent_exited(self, name: str, data: dict[str, Any]) -> None:
        """Another agent's process ended (the supervisor says so; it is being restarted per its policy).

        The framework has already failed this agent's requests waiting on it; an agent whose task needs that
        agent in another way (an execution the routine loop runs, say) ends the task here.
        """

    def shutdown(self) -> None:
        pass

    # tasks: requests without waiting -----------------------------------------------------------------
    def call(self, key_name: str, op: str, args: dict[str, Any] | None = None, *,
             arrays: dict[str, Any] | None = None, timeout: float = 10.0, **parts: str) -> Call:
        """A request for a task to ``yield`` (see the module docstring)."""
        return Call(key_name, op, dict(args or {}), arrays, timeout, dict(parts))

    def gather(self, calls: Iterable[Call]) -> Future:
        """Every one of ``calls`` sent at once, for a task to ``yield``: it gets their results in order, or the
        first failure raised into it (each call keeps its own timeout). N lookups then cost one round trip
        instead of N."""
        calls = list(calls)
        fut = self.future(timeout=None, what=f"{len(calls)} requests")
        results: list[Any] = [None] * len(calls)
        left = [len(calls)]
        if not calls:
            fut.set(results)

        def one(call: Call) -> Iterator[Any]:
            return (yield call)

        def finished(i: int) -> Callable[[Any, BaseException | None], None]:
            def then(value: Any, exc: BaseException | None) -> None:
                if exc is not None:
                    fut.fail(exc)  # the others' answers are dropped when they come (the future is done)
                    return
                results[i] = value
                left[0] -= 1
                if left[0] == 0:
                    fut.set(results)
            return then

        for i, call in enumerate(calls):
            self.spawn(one(call), then=finished(i))
        return fut

    def future(self, *, timeout: float | None, what: str) -> Future:
        """A :class:`Future` for a task to ``yield``; set it from a handler."""
        fut = Future(self, timeout=timeout, what=what)
        self._futures.add(fut)
        return fut

    def _expire(self, now: float) -> None:
        """Fail every future past its deadline (the loop calls it between messages)."""
        for fut in [f for f in self._futures if f.deadline is not None and now >= f.deadline]:
            fut.fail(TimeoutError(f"{fut.what} not within {fut.timeout:g} s"))

    def defer(self) -> Deferred:
        """For a handler of a query that will be answered later: ``return self.defer()``, keep it, resolve it."""
        return Deferred(self.bb)

    def spawn(self, task: Task, *, then: Callable[[Any, BaseException | None], None] | None = None) -> None:
        """Run ``task`` up to its first request now, and on as answers come; ``then(result, exception)`` at
        its end (default: an exception is reported on ``error/<agent>``)."""
        self._advance(task, then or self._report_task_error)

    def _report_task_error(self, value: Any, exc: BaseException | None) -> None:
        if exc is not None:
            self.bb.error("task_failed", f"{type(exc).__name__}: {exc}\n"
                          f"{''.join(traceback.format_exception(exc, limit=4))}")

    def _advance(self, task: Task, then: Callable[[Any, BaseException | None], None], send: Any = None,
                 throw: BaseException | None = None) -> None:
        try:
            step = task.throw(throw) if throw is not None else task.send(send)
        except StopIteration as stop:
            then(stop.value, None)
            return
        except Exception as exc:
            then(None, exc)
            return
        if isinstance(step, Future):
            if step.done:
                self._advance(task, then, send=step._value, throw=step._exc)
            else:
                step._parked = (task, then)
            return
        if not isinstance(step, Call):
            task.close()
            then(None, TypeError(f"a task yields Agent.call(...) requests or futures, not {type(step).__name__}"))
            return
        try:
            token = self.bb.request_async(self.bb.key(step.key_name, **step.parts), step.op, step.args,
                                          arrays=step.arrays, timeout=step.timeout)
        except Exception as exc:  # not declared, unknown key, an array that cannot travel
            self._advance(task, then, throw=exc)
            return
        self._waiting[token] = (task, step, then)

    def _answered(self, ans: ReplyIn) -> None:
        entry = self._waiting.pop(ans.token, None)
        if entry is None:
            return
        task, step, then = entry
        if ans.reply is None:
            self._advance(task, then, throw=step.error(f"{step.op}: {ans.error}"))
        elif step.result is not None:
            if not ans.reply.ok:
                self._advance(task, then, throw=step.error(f"{step.op}: {ans.reply.error}"))
                return
            try:
                value = step.result(ans.reply)
            except Exception as exc:
                self._advance(task, then, throw=step.error(f"{step.op}: unexpected reply: {exc}"))
                return
            self._advance(task, then, send=value)
        else:
            self._advance(task, then, send=ans.reply)

    def _peer_exited(self, data: dict[str, Any]) -> None:
        name = str(data.get("agent", "?"))
        served = [zenoh.KeyExpr(self.bb.pattern(k)) for k in data.get("serves", []) if k]
        for token, (task, step, then) in list(self._waiting.items()):
            key = zenoh.KeyExpr(self.bb.key(step.key_name, **step.parts))
            if any(s.intersects(key) for s in served):
                del self._waiting[token]  # its late ReplyIn, if any, finds nothing and is ignored
                self._advance(task, then, throw=step.error(
                    f"{step.op}: the {name} agent exited before answering (the supervisor restarts it)"))
        self.on_agent_exited(name, data)

    def note_work(self) -> None:
        """Say that this loop did work (requests served and calls answered count by themselves): a subclass whose work
        comes as messages (the arm's setpoints) calls it, so that the heap is trimmed once after it (:data:`TRIM_AFTER_S`)."""
        self._worked = True

    def at_rest(self) -> bool:
        """Whether a pause of this agent's loop costs nothing now (the heap's trim waits for it, :data:`TRIM_AFTER_S`):
        always, unless a subclass says otherwise (the arm, while it moves)."""
        return True

    @property
    def waiting(self) -> int:
        """How many requests of this agent's tasks are still unanswered."""
        return len(self._waiting)

    # helpers ---------------------------------------------------------------------------------------
    def on_control(self, ctl: Control) -> None:
        """Commands sent to this agent on ``cmd/control/<name>``; ``stop`` ends it cleanly."""
        if ctl.command == "stop":
            self.running = False
        else:
            self.bb.error("unknown_control", f"{self.name} has no control command {ctl.command!r}")

    def publish_event(self, name: str, data: dict[str, Any] | None = None, *,
                      request_id: str | None = None) -> None:
        """Publish ``event/<name>``; numpy values become plain and NaN/inf ``None`` (what JSON can carry)."""
        from .messages import json_safe

        self.bb.publish(self.bb.key("event", name=name), Event(name=name, data=json_safe(data or {}),
                                                                request_id=request_id))


def declared_keys(cls: type[Agent]) -> dict[str, list[str]]:
    # every agent also reads its own cmd/control/<name> (the framework subscribes it)
    return {"reads": [*cls.reads, "cmd.control"], "writes": list(cls.writes), "serves": list(cls.serves)}


AGENTS_BEGIN = "<!-- agents: generated by `isac docs agents` from the agents' declarations; do not edit -->"
AGENTS_END = "<!-- agents: end -->"


def render_agents_markdown(cfg: Config) -> str:
    """The agent table of ``docs/architecture.md``, from the classes' own declarations (a test checks it)."""
    lines = [AGENTS_BEGIN, "",
             "| agent | class | role (its `role` string) | reads | writes | serves | operations (arguments) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]

    def names(xs: tuple[str, ...]) -> str:
        return ", ".join(f"`{x}`" for x in xs) or "—"

    def written(cls: type[Agent]) -> str:
        """Its ``writes``, a declared ``event`` followed by the events it names (``events``)."""
        return ", ".join(f"`{x}`" + (f" ({', '.join(cls.events)})" if x == "event" and cls.events is not None
                                      else "") for x in cls.writes) or "—"

    for name, acfg in cfg.agents.items():
        cls = load_agent_class(acfg.module)
        ops = []
        for op in cls.ops():
            model = cls.op_args.get(op)
            ops.append(f"`{op}`" + (f" ({', '.join(model.model_fields) or 'none'})" if model is not None else ""))
        cls_path = acfg.module.replace("isac_arch.", "")
        lines.append(f"| `{name}` | `{cls_path}` | {cls.role} | {names(cls.reads)} | {written(cls)} | "
                     f"{names(cls.serves)} | {', '.join(ops)} |")
    lines += ["", AGENTS_END]
    return "\n".join(lines)


def load_agent_class(module: str) -> type[Agent]:
    cls = _load_class(module)  # the loader the checks below the framework use (isac_arch.agent_class)
    if not issubclass(cls, Agent):
        raise TypeError(f"{module} is not an isac_arch Agent subclass")
    return cls


#: an agent's start-up phases, in order, as its process reports them to the supervisor (``isac ps``)
PHASES: tuple[str, ...] = ("spawned", "imported", "connected", "ready")


class _Wake:
    """Put into an agent's inbox to wake its loop (a stop): never dispatched."""


_WAKE = _Wake()


class _Reporter:
    """The agents' side of the supervisor's pipe: start-up phases and failures, from any agent's thread."""

    def __init__(self, conn: Any | None):
        self.conn = conn
        self._lock = threading.Lock()

    def __call__(self, *msg: Any) -> None:
        if self.conn is None:
            return
        with self._lock:
            try:
                self.conn.send(msg)
            except (OSError, ValueError):  # the supervisor is gone: the watcher below stops us
                pass


def _watch_supervisor(conn: Any, stop: threading.Event, done: threading.Event) -> None:
    # the supervisor never writes to the pipe: it closes with the supervisor (a kill -9 too), and then the
    # blocked read ends. No clock: an agent whose supervisor died leaves at once, not at its next check
    try:
        while True:
            conn.recv()
    except (EOFError, OSError):
        pass
    stop.set()
    done.set()


def run_process(process: str, cfg_jsons: dict[str, str], connect: list[str] | None = None,
                conn: Any | None = None) -> int:
    """Entry point of a spawned process running the agents of ``cfg_jsons`` (agent -> its config, with its own
    credential), each in its own thread with its own blackboard session, loop and liveliness token.

    The start-up phases of each agent (:data:`PHASES`) go to the supervisor over ``conn``. Signals are handled
    here, in the main thread only: SIGTERM stops every agent; SIGINT is ignored (the supervisor decides the
    order of shutdown). When one agent's loop ends (a ``stop`` control, or an exception) the process ends with
    it, its other agents stopped: the supervisor supervises the process. Returns the exit status: 1 if an agent
    ended by an exception (or failed to start), else 0.
    """
    names = list(cfg_jsons)
    cfg = Config.model_validate_json(cfg_jsons[names[0]])
    setup_process_logging(cfg, process, names)
    report = _Reporter(conn)
    for n in names:
        report("phase", n, "spawned")
    stop, done = threading.Event(), threading.Event()

    def on_term(signum: int, frame: Any) -> None:
        stop.set()
        done.set()

    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if conn is not None:
        threading.Thread(target=_watch_supervisor, args=(conn, stop, done), name="isac-watch", daemon=True).start()
    boards: dict[str, Blackboard] = {}
    codes: dict[str, int] = {}
    threads = []
    # the agents start one after the other (import, connect, setup, token: each on its own thread, which its
    # loop then keeps), and loop side by side: imports run by two threads at once can meet in a circular
    # import and fail (Python's import locks), and their start-up work is the GIL's one at a time anyway
    starting = threading.Lock()
    for n in names:
        t = threading.Thread(target=_run_one, args=(n, cfg_jsons[n], connect, report, stop, done, boards, codes,
                                                    starting), name=f"agent-{n}", daemon=True)
        threads.append(t)
    for t in threads:
        t.start()
    tag_thread(None)
    done.wait()  # interrupted for the signal handler (a lock wait is, on POSIX): no periodic wake
    stop.set()
    for bb in list(boards.values()):
        bb.inbox.put(_WAKE)
    deadline = time.monotonic() + max(0.5, cfg.supervisor.stop_timeout_s - 0.5)
    for t in threads:
        t.join(max(0.0, deadline - time.monotonic()))
    left = [t.name for t in threads if t.is_alive()]
    code = 1 if any(v != 0 for v in codes.values()) else 0
    if left:
        log.warning("%s: %s did not stop within %.1f s; leaving", process, ", ".join(left),
                    cfg.supervisor.stop_timeout_s)
        logging.shutdown()
        os._exit(code)
    return code


def run_agent(name: str, cfg_json: str, connect: list[str] | None = None) -> int:
    """One agent in this process (its own thread), until SIGTERM or its loop ends: :func:`run_process`."""
    return run_process(name, {name: cfg_json}, connect)


def _run_one(name: str, cfg_json: str, connect: list[str] | None, report: _Reporter, stop: threading.Event,
             done: threading.Event, boards: dict[str, Blackboard], codes: dict[str, int],
             starting: threading.Lock) -> None:
    """One agent of the process, on its own thread: import, connect, set up, declare alive (one agent of the
    process at a time, holding ``starting``), then loop."""
    tag_thread(name)
    phase = "spawned"
    bb: Blackboard | None = None
    try:
        with starting:
            if stop.is_set():
                return
            bb, agent, phase = _start_one(name, cfg_json, connect, report, boards)
        log.info("%s up (pid %d)", name, os.getpid())
        if agent.acfg.priority is not None:
            _ask_priority(name, agent.acfg.priority)
        if not stop.is_set():
            _loop(agent, bb, stop)
        agent.shutdown()
        codes[name] = 0
        log.info("%s stopped", name)
    except BaseException as exc:
        codes[name] = 1
        phase = getattr(exc, "isac_phase", phase)
        log.exception("%s ended by an exception (phase %s)", name, phase)
        report("failed", name, phase, f"{type(exc).__name__}: {exc}"[:500])
    finally:
        bb = bb or boards.get(name)
        if bb is not None:
            bb.close()
        done.set()  # one agent's end is its process's: the supervisor supervises processes


def _ask_priority(name: str, want: PriorityConfig) -> str | None:
    """The calling thread (an agent's loop) asks the OS for ``want``: SCHED_FIFO at ``want.fifo``, else (not
    asked, or refused) the nice value ``want.nice``. Only this thread: Zenoh's threads, started with the session,
    keep theirs. Returns what it got (``"fifo 10"``, ``"nice -10"``) or None; a refusal is one log line."""
    tid = threading.get_native_id()
    refused = []
    if want.fifo is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(want.fifo))  # 0: this thread, on Linux
            log.info("%s: its loop runs at SCHED_FIFO %d", name, want.fifo)
            return f"fifo {want.fifo}"
        except (OSError, AttributeError) as exc:  # EPERM; AttributeError: no SCHED_FIFO on this OS
            refused.append(f"SCHED_FIFO {want.fifo} ({exc})")
    if want.nice is not None:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, want.nice)  # a thread's own nice value, on Linux
            log.log(logging.WARNING if refused else logging.INFO, "%s: its loop runs at nice %d%s", name, want.nice,
                    f" (refused: {refused[0]})" if refused else "")
            return f"nice {want.nice}"
        except OSError as exc:
            refused.append(f"nice {want.nice} ({exc})")
    log.warning("%s: the OS refused %s: its loop runs at the priority it had (needs root, CAP_SYS_NICE or "
                "RLIMIT_RTPRIO / RLIMIT_NICE)", name, " and ".join(refused))
    return None


def _start_one(name: str, cfg_json: str, connect: list[str] | None, report: _Reporter,
               boards: dict[str, Blackboard]) -> tuple[Blackboard, Agent, str]:
    phase = "spawned"
    try:
        cfg = Config.model_validate_json(cfg_json)
        acfg = cfg.agents[name]
        cls = load_agent_class(acfg.module)
        phase = "imported"
        report("phase", name, phase)
        bb = Blackboard.connect(cfg, source=name, role="agent", connect=connect)
        boards[name] = bb
        phase = "connected"
        report("phase", name, phase)
        bb.restrict(list(cls.writes), cls.events)  # the declaration is enforced: nothing else goes out
        bb.forbid_blocking = True  # and no handler waits for another agent
        bb.inbox.limit = cls.inbox_limit
        agent = cls(name, cfg, acfg, bb)
        polled = cls.polled_keys(dict(acfg.params))
        for k in cls.reads:
            if k in polled:
                bb.subscribe_polled(bb.pattern(k), capacity=cls.inbox_limit)
            else:
                bb.subscribe(bb.pattern(k), policy=cls.intake.get(k, "queue"))
        if "cmd.control" in polled:
            bb.subscribe_polled(bb.key("cmd.control", agent=name), capacity=64)
        else:
            bb.subscribe(bb.key("cmd.control", agent=name))
        if "event" not in cls.reads:  # every agent hears that another one exited (see on_agent_exited)
            bb.subscribe(bb.key("event", name="agent_exited"))
        for k in cls.serves:
            bb.serve(bb.pattern(k))
        agent.setup()
        bb.alive_token(name)
    except BaseException as exc:
        exc.isac_phase = phase  # type: ignore[attr-defined]  # the phase it failed in, for the report
        raise
    phase = "ready"
    report("phase", name, phase)
    return bb, agent, phase


def _dispatch(agent: Agent, bb: Blackboard, item: Any) -> None:
    if isinstance(item, ReplyIn):
        agent._answered(item)
        return
    if isinstance(item, BadMessage):
        _report_bad(agent, bb, item)
        return
    if isinstance(item, Dropped):
        bb.error("inbox_full", f"{item.key}: {item.count} message(s) refused in the last second: {agent.name}'s "
                 f"inbox holds {item.limit} a key (a burst or a flood); the loop runs on", key=item.key)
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
        if isinstance(reply, Deferred):
            reply.attach(item)
            return  # answered when it resolves
        bb.reply(item, reply)
        return
    if isinstance(item.payload, Control) and item.key == bb.key("cmd.control", agent=agent.name):
        agent.on_control(item.payload)
        return
    p = item.payload
    if isinstance(p, Event) and p.name == "agent_exited" and item.key == bb.key("event", name="agent_exited"):
        if item.env.source == "supervisor":
            agent._peer_exited(p.data)
        if "event" not in type(agent).reads:
            return
    if isinstance(p, Event) and p.name not in EVENTS and p.name not in agent._unknown_events \
            and item.key == bb.key("event", name=p.name):
        agent._unknown_events.add(p.name)  # once per name: a skill's own events are allowed, but said
        log.warning("%s: event %r on %s is none of the core's events %s; passed on untyped (warned once)",
                    agent.name, p.name, item.key, sorted(EVENTS))
    agent.on_message(item)


def _report_bad(agent: Agent, bb: Blackboard, item: BadMessage) -> None:
    # one line a second per key: a flood of garbage must not become a flood of error events and log lines
    now = time.monotonic()
    seen = agent._bad.setdefault(item.key, [0, -1e9])
    if now - seen[1] < 1.0:
        seen[0] += 1
        return
    more = f" (and {int(seen[0])} more bad message(s) on this key in the last second)" if seen[0] else ""
    seen[0], seen[1] = 0, now
    bb.error("bad_message", f"{item.key}: {item.error.reason}{more}", key=item.key, raw=item.error.raw)


def _next_wake(agent: Agent, bb: Blackboard, period: float | None, next_tick: float) -> float | None:
    """How long the loop may sleep: until its next tick, the nearest deadline of a future, or (when Zenoh's
    ring buffers are polled) a fifth of a second; with none of these, until a message or a stop comes."""
    now = time.monotonic()
    waits = [next_tick - now] if period else []
    if agent._futures:
        waits += [f.deadline - now for f in agent._futures if f.deadline is not None]
    if bb.polls:
        waits.append(0.2)
    return max(0.0, min(waits)) if waits else None


class _HeapTrim:
    """glibc's ``malloc_trim(0)``: the free memory of every malloc arena returned to the system.

    CPython's small objects live in arenas it unmaps itself, but numpy's arrays, Zenoh's buffers and the
    libraries' own allocations come from malloc, whose arenas keep freed memory mapped (and count it in the
    process's memory) until trimmed. An agent's loop trims once when it falls idle after work (:data:`TRIM_AFTER_S`
    with no request or answer, at rest); the agents of one process share the heap, so a trim done in the last second is not
    repeated. Nothing where the C library has no ``malloc_trim`` (musl, macOS)."""

    def __init__(self) -> None:
        self._fn: Any = None
        self._lock = threading.Lock()
        self._last = 0.0

    def _load(self) -> Any:
        if self._fn is None:
            import ctypes
            import ctypes.util

            try:
                self._fn = getattr(ctypes.CDLL(ctypes.util.find_library("c") or None), "malloc_trim", False)
            except OSError:
                self._fn = False
        return self._fn

    def __call__(self) -> None:
        with self._lock:
            now = time.monotonic()
            if now - self._last < 1.0:
                return
            self._last = now
            fn = self._load()
            if fn:
                fn(0)


_trim_heap = _HeapTrim()


def _loop(agent: Agent, bb: Blackboard, stop: threading.Event) -> None:
    max_batch = agent.max_intake
    next_tick = time.monotonic()
    trim_at: float | None = None  # when this loop, idle since its last work, trims the heap (_HeapTrim)
    while not stop.is_set() and agent.running:
        period = 1.0 / agent.tick_hz if agent.tick_hz else None
        timeout = _next_wake(agent, bb, period, next_tick)
        if trim_at is not None and agent.at_rest():  # (not at rest: its ticks and messages wake it)
            wait = max(0.0, trim_at - time.monotonic())
            timeout = wait if timeout is None else min(timeout, wait)
        if bb.polls and bb.poll(max_batch):
            timeout = 0.0
        try:
            item = bb.inbox.get(timeout=timeout)
        except queue.Empty:
            item = None
        n = 0
        while item is not None:
            if item is _WAKE:
                break
            if isinstance(item, (QueryIn, ReplyIn)):  # work: a request served, a task's call answered
                agent._worked = True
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
        if agent._worked:  # the trim waits for this long after the last work (note_work)
            agent._worked = False
            trim_at = time.monotonic() + TRIM_AFTER_S
        elif trim_at is not None and time.monotonic() >= trim_at and agent.at_rest() and not bb.inbox.qsize():
            trim_at = None  # after what this wake brought, with nothing waiting: no message waits behind it
            _trim_heap()
        if agent._futures:
            agent._expire(time.monotonic())
        if period and time.monotonic() >= next_tick:
            try:
                agent.tick(time.monotonic())
            except Exception as exc:
                bb.error("tick_failed", f"{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=4)}")
            next_tick += period
            if next_tick < time.monotonic() - period:  # fell behind: do not try to catch up in a burst
                next_tick = time.monotonic() + period
