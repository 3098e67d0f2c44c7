"""The process group: an embedded Zenoh router and the agents' spawned processes, supervised.

``Group.run()`` is what ``isac up`` runs. The router is a Zenoh session in router mode inside this process
(unless ``connect`` is given: then the group joins an existing network). Each process is started with the
``spawn`` method; it runs one agent, or the agents configured with the same ``process`` name, each in its own
thread with its own session (its own credential), loop, liveliness token and log file. A process reports its
agents' start-up phases (spawned, imported, connected, ready) over a pipe; one that makes no progress for
``supervisor.start_stall_s`` is killed. A process that exits (or whose agent's loop ends by an exception, which
ends the process) is restarted per the policy of its most eager agent (``always`` > ``on-failure`` >
``never``; at most ``max_restarts`` times within ``restart_window_s``) after an exponential backoff, and
``event/agent_exited`` is said for each of its agents. SIGTERM or Ctrl-C stops the processes in reverse order
of the config, then the router.

The supervisor imports no agent's module (nor MuJoCo, Pinocchio, SciPy...): the classes are imported and
checked in a child process (:func:`isac_arch.params.describe_agents`) before anything is spawned.
"""

from __future__ import annotations

import hashlib
import json
import logging
import multiprocessing as mp
import multiprocessing.connection
import os
import queue
import secrets
import signal
import socket
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import zenoh
from pydantic import Field, ValidationError

from . import credential
from . import keys as K
from .agent import declared_keys, run_process
from .agent_class import declaration, described, register_described
from .body.gl import hide_gl
from .blackboard import Blackboard, Inbox, Incoming, QueryIn, SourceCheck, open_session
from .config import AgentConfig, Config
from .messages import Event, Reply
from .messages import OpArgs
from .params import describe_agents


class RestartArgs(OpArgs):
    agent: Annotated[str, Field(min_length=1, max_length=100)]

__all__ = ["AgentProcess", "ProcessSlot", "Group", "pidfile_path", "trusted_pid", "registry_dir", "registered_groups",
           "set_process_title"]

log = logging.getLogger("isac.supervisor")


def yield_io_threads(nice: int = 5) -> None:
    """Lower the priority of every thread of this process but the calling one (Zenoh's I/O threads)."""
    # the router's threads (Zenoh's, in the supervisor) give way to the agents when the machine is short of
    # CPU: a flood from a client then slows down at the router instead of starving the arm's control loop.
    # The calling thread keeps its priority: the agents it spawns inherit the spawning thread's.
    main = threading.get_native_id()
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return
    for tid in tids:
        if tid != main:
            try:
                os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
            except OSError:
                pass


def pidfile_path(cfg: Config) -> Path:
    return cfg.data_path(f"group-{cfg.robot}.json")


def set_process_title(robot: str, name: str) -> None:
    """``isac:<robot>:<name>`` in ``ps``/``top``: setproctitle when installed (the whole command line), else
    the kernel's 15-character comm name (prctl PR_SET_NAME), which ``ps -o comm`` and ``top`` show."""
    title = f"isac:{robot}:{name}"
    try:
        import setproctitle

        setproctitle.setproctitle(title)
        return
    except ImportError:
        pass
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(15, ctypes.c_char_p(title.encode()[:15]), 0, 0, 0)  # 15: PR_SET_NAME
    except (OSError, AttributeError):
        pass


def registry_dir() -> Path:
    """Where running supervisors say where they are (``$ISAC_RUN_DIR``, else ``$XDG_RUNTIME_DIR/isac``, else
    ``~/.cache/isac/run``): how ``isac ps``, ``down`` and ``logs`` find a group from any folder."""
    if os.environ.get("ISAC_RUN_DIR"):
        return Path(os.environ["ISAC_RUN_DIR"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "isac"
    return Path.home() / ".cache" / "isac" / "run"


def _register(cfg: Config, entry: dict[str, Any]) -> Path | None:
    # no secret here (paths and endpoints only): the credential stays in the data dir, 0600
    d = registry_dir()
    try:
        d.mkdir(parents=True, exist_ok=True, mode=0o700)
        p = d / f"group-{cfg.robot}-{os.getpid()}.json"
        tmp = p.with_suffix(".tmp")
        tmp.write_text(json.dumps(entry))
        os.replace(tmp, p)
        return p
    except OSError as exc:  # a read-only home: the group runs, found only from its own folder
        log.warning("cannot register the group in %s: %s", d, exc)
        return None


def registered_groups(robot: str | None = None) -> list[dict[str, Any]]:
    """The live supervisors of this machine (of ``robot``), as they registered; stale entries are removed."""
    out = []
    try:
        files = sorted(registry_dir().glob("group-*.json"))
    except OSError:
        return out
    for f in files:
        try:
            e = json.loads(f.read_text())
            pid, start = int(e["pid"]), e["start_time"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        if _proc_start_time(pid) != start:
            f.unlink(missing_ok=True)
            continue
        if robot is None or e.get("robot") == robot:
            out.append(e)
    return out


#: a detached group's token, set by the CLI that starts it: it is then in /proc/<pid>/environ, checkable
TOKEN_ENV = "ISAC_GROUP_TOKEN"


def _proc_start_time(pid: int) -> int | None:
    """The process's start time (clock ticks since boot, /proc/<pid>/stat field 22), or None if no such
    process: with the pid, it names one process for the life of the machine (a pid alone gets reused)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # the command name (field 2) is in parentheses and may hold spaces or ')': the fields follow the last ')'
    return int(stat[stat.rindex(")") + 2:].split()[19])


def _proc_token(pid: int) -> str | None:
    try:
        environ = Path(f"/proc/{pid}/environ").read_bytes()
    except OSError:
        return None
    for item in environ.split(b"\0"):
        if item.startswith(TOKEN_ENV.encode() + b"="):
            return item.split(b"=", 1)[1].decode(errors="replace")
    return None


def trusted_pid(pidfile: Path) -> tuple[int | None, str | None]:
    """The supervisor's pid if the pidfile names the live process that wrote it, else ``(None, why)``.

    A pidfile whose process is gone, or whose pid now belongs to another process (its start time, or its
    group token, differs), is stale: it is removed, and the pid is never signalled. ``(None, None)``: no file.
    """
    if not pidfile.exists():
        return None, None
    try:
        info = json.loads(pidfile.read_text())
        pid, start, token = int(info["pid"]), info.get("start_time"), info.get("token")
    except (OSError, ValueError, KeyError, TypeError):
        pid, start, token = None, None, None
    if pid is None or start is None:
        why = f"stale pidfile {pidfile} (unreadable, or written without a start time): removed it"
    elif (now := _proc_start_time(pid)) is None:
        why = f"stale pidfile {pidfile}: its supervisor (pid {pid}) is gone; removed it"
    elif now != start:
        why = f"stale pidfile {pidfile}: pid {pid} is now another process (started later); removed it, signalled nothing"
    elif token is not None and (seen := _proc_token(pid)) is not None and seen != token:
        why = f"stale pidfile {pidfile}: pid {pid} belongs to another group (its token differs); removed it, signalled nothing"
    else:
        return pid, None
    pidfile.unlink(missing_ok=True)
    return None, why


#: the modules the fork server imports (comma-separated), and its title in ``ps``: for :mod:`isac_arch._preload`
PRELOAD_ENV = "ISAC_PRELOAD"
TITLE_ENV = "ISAC_PRELOAD_TITLE"

#: how eagerly a policy restarts: a process follows the most eager of its agents' policies
_EAGER = {"never": 0, "on-failure": 1, "always": 2}


@dataclass
class AgentProcess:
    """One agent of the group, as the supervisor sees it: its start-up phase, liveliness, and the process it
    runs in (:class:`ProcessSlot`, which is what is spawned, reaped and restarted)."""

    name: str
    acfg: AgentConfig
    role: str = ""
    keys: dict[str, list[str]] = field(default_factory=dict)
    #: its class's ``shared_imports`` (what the fork server may preload: ``supervisor.fork_server_preload``)
    shared_imports: tuple[str, ...] = ()
    slot: "ProcessSlot | None" = None
    alive: bool = False
    #: the last start-up phase its process reported (agent.PHASES), and when (monotonic)
    phase: str = ""
    phase_at: float | None = None
    #: why its last start failed (a crash before ready, or no progress), and how many starts failed
    start_failure: str | None = None
    start_failures: int = 0
    #: the exception that ended it, as its process said
    error: str | None = None
    #: what the agent says is wrong while it stays up (``event/agent_degraded``), e.g. a corrupt LTM file
    problem: str | None = None

    @property
    def state(self) -> str:
        st = self.slot.state if self.slot is not None else "stopped"
        if st == "starting":  # its process is starting: each of its agents is alive once its token is seen
            return "alive" if self.alive else "starting"
        return st

    def status(self) -> dict[str, Any]:
        s = self.slot
        running = s is not None and s.proc is not None and s.proc.is_alive()
        up = (time.time() - s.started_at) if (running and s.started_at) else 0.0
        return {
            "name": self.name,
            "role": self.role,
            "module": self.acfg.module,
            "state": self.state,
            "alive": self.alive,
            "phase": self.phase,
            "phase_s": round(time.monotonic() - self.phase_at, 1) if self.phase_at is not None else None,
            "process": s.name if s else self.name,
            "pid": s.proc.pid if running else None,
            "restarts": s.restarts if s else 0,
            "uptime_s": round(up, 1),
            "restart": self.acfg.restart,
            "max_restarts": self.acfg.max_restarts,
            "restart_window_s": self.acfg.restart_window_s,
            "host": self.acfg.host,
            "last_exit": s.last_exit if s else None,
            "start_failure": self.start_failure,
            "start_failures": self.start_failures,
            "error": self.error,
            "problem": self.problem,
            **self.keys,
        }


@dataclass
class ProcessSlot:
    """A spawned process and the agents it runs (one, or several sharing it: ``process = "NAME"``)."""

    name: str
    agents: list[AgentProcess]
    proc: Any = None
    conn: Any = None  # the supervisor's end of the process's pipe (phases in; its closing tells the agents)
    state: str = "stopped"  # starting | alive | backoff | failed | stopped | exited
    restarts: int = 0
    restart_times: list[float] = field(default_factory=list)  # of the automatic restarts still in the window
    failures_in_row: int = 0
    started_at: float | None = None
    #: monotonic: when the process last made start-up progress (spawn, or any of its agents' phases)
    progress_at: float = 0.0
    spawned_at: float = 0.0
    longest_gap: tuple[float, str] = (0.0, "")
    next_start: float = 0.0
    last_exit: int | None = None
    stalled: bool = False

    @property
    def lead(self) -> AgentProcess:
        """The agent whose restart settings the process follows: the most eager policy (always, on-failure,
        never), the first such in the config."""
        return max(self.agents, key=lambda a: _EAGER[a.acfg.restart])

    @property
    def ready(self) -> bool:
        return all(a.phase == "ready" for a in self.agents)

    def status(self) -> dict[str, Any]:
        running = self.proc is not None and self.proc.is_alive()
        lead = self.lead.acfg
        return {"name": self.name, "agents": [a.name for a in self.agents], "state": self.state,
                "pid": self.proc.pid if running else None, "restarts": self.restarts, "last_exit": self.last_exit,
                "restart": lead.restart, "max_restarts": lead.max_restarts,
                "restart_window_s": lead.restart_window_s, "policy_of": self.lead.name}


def process_main(process: str, cfg_jsons: dict[str, str], connect: list[str] | None, conn: Any,
                 environ: dict[str, str] | None = None) -> None:
    """A spawned process: its title (``isac:<robot>:<process>`` instead of ``python -c from
    multiprocessing...``), then its agents (:func:`isac_arch.agent.run_process`), and their exit status.

    MuJoCo is told to load no OpenGL when it is imported (``MUJOCO_GL=disable``: OSMesa and its LLVM are 64 MB
    in every process that imports MuJoCo): most agents never draw a picture, and the one that does loads it
    at its first (:func:`isac_arch.body.render.ensure_gl`, with the backend the environment had asked for).

    ``environ``: the supervisor's environment when it started the process, which a process forked from the fork
    server (:mod:`isac_arch._preload`) takes instead of the server's."""
    if environ is not None:
        for k in set(os.environ) - set(environ):
            del os.environ[k]
        os.environ.update(environ)
    hide_gl()
    robot = json.loads(next(iter(cfg_jsons.values()))).get("robot", "isac")
    set_process_title(robot, process)
    code = run_process(process, cfg_jsons, connect, conn)
    if code:
        raise SystemExit(code)


class _WakingInbox(Inbox):
    """The supervisor's inbox: what Zenoh's threads offer it also wakes the supervisor (one byte in its pipe)."""

    def __init__(self, poke: Any):
        super().__init__()
        self._poke = poke

    def offer(self, *args: Any, **kw: Any) -> None:
        super().offer(*args, **kw)
        self._poke()


class Group:
    """The supervisor: the router, and the agents' processes, watched without a clock.

    It sleeps in one ``multiprocessing.connection.wait`` until something happens: a process exits (its
    sentinel), one reports a start-up phase (its pipe), a liveliness change or a query arrives (Zenoh's
    callbacks put it in a queue and write a byte to a non-blocking self-pipe), a signal (the same pipe, by
    ``signal.set_wakeup_fd``), or the nearest deadline (a backoff's end, a start-up stall).
    """

    def __init__(self, cfg: Config, *, connect: list[str] | None = None, host: str | None = None,
                 classes: dict[str, Any] | None = None):
        self.cfg = cfg
        self.connect = connect
        self.host = host
        self.ctx = mp.get_context("spawn")
        self._fork_ctx: Any = None  # multiprocessing's forkserver context, made at the first forked process
        # every agent's class is imported and checked (its parameters too) before any process: a bad one is
        # refused, not crash-looped. In a child process: this one never loads what the agents carry
        # (``classes``: what the caller had described just now, by describe_agents for this cfg and host)
        classes = classes or _declarations_from_env(cfg, host) or describe_agents(cfg, host)
        self.agents: dict[str, AgentProcess] = {}
        for name, acfg in cfg.enabled_agents(host).items():
            cls = classes[acfg.module]
            self.agents[name] = AgentProcess(name, acfg, role=cls.role, keys=declared_keys(cls),
                                             shared_imports=tuple(getattr(cls, "shared_imports", ())))
        self.slots: dict[str, ProcessSlot] = {}
        for pname, names in cfg.processes(host).items():
            slot = self.slots[pname] = ProcessSlot(pname, [self.agents[n] for n in names])
            for n in names:
                self.agents[n].slot = slot
        self._stop = threading.Event()
        self._session: zenoh.Session | None = None
        self._bb: Blackboard | None = None
        self._alive_q: "queue.Queue[tuple[str, bool]]" = queue.Queue()
        #: the agents of the config that other hosts run (name -> host), and whether each one's token is up
        self._others = {n: a.host for n, a in cfg.enabled_agents().items() if n not in self.agents}
        self._remote: dict[str, bool] = {}
        self._wake_r, self._wake_w = os.pipe2(os.O_NONBLOCK | os.O_CLOEXEC)
        self._inbox = _WakingInbox(self._poke)
        self.started = time.time()

    def _poke(self) -> None:
        # from Zenoh's threads: one byte, never blocking (a full pipe already says "wake up")
        try:
            os.write(self._wake_w, b"\0")
        except (BlockingIOError, OSError):
            pass

    # -- the router and our own blackboard connection -----------------------------------------------
    def _open(self) -> None:
        self.cfg = credential.prepare(self.cfg, router=True, connect=self.connect)
        # the agents' processes are given the group's seal and who may speak for whom: what they publish on the
        # operator's keys is sealed, and their inboxes drop an envelope claiming an agent's name that its key or
        # its seal belies (isac_arch.credential, "An envelope's source is bound to its login")
        os.environ[credential.SOURCES_ENV] = credential.sources_env(self.cfg)
        if self.connect:
            # a router of this host's own, joined to the other host's: the agents here talk through it, so what
            # they say to each other (the control loop's 500 Hz) never crosses the link; only what the other
            # host's agents subscribe to does
            zc = self.cfg.zenoh.model_copy(update={"mode": "router", "listen": [self.local_endpoint],
                                                   "connect": list(self.connect)})
            self._session = open_session(self.cfg.model_copy(update={"zenoh": zc}), role="router")
        else:
            self._session = open_session(self.cfg, role="router")
        yield_io_threads()
        self._bb = Blackboard(self._session, robot=self.cfg.robot, source=credential.SUPERVISOR)
        self._bb.seal = credential.envelope_seal(self.cfg, role="client")  # the group's own user's
        # an agent_degraded claimed by a name that may not publish events is dropped
        self._inbox.vet = SourceCheck.from_env(self.cfg.robot)
        self._bb.serve(self._bb.pattern("group.query"), inbox=self._inbox)
        self._bb.subscribe(self._bb.key("event", name="agent_degraded"), inbox=self._inbox)
        prefix = self._bb.key("alive", agent="")

        def on_alive(sample: zenoh.Sample) -> None:
            self._alive_q.put((str(sample.key_expr)[len(prefix):], sample.kind == zenoh.SampleKind.PUT))
            self._poke()

        self._liv = self._session.liveliness().declare_subscriber(
            self._bb.pattern("alive"), on_alive, history=True)

    @property
    def local_endpoint(self) -> str:
        """Where a joining host's router listens: a Unix socket in its data dir, which no other host can reach
        (and which two groups of one machine never share); where that path is too long for a socket (``sun_path``
        holds 108 bytes), one named after the data dir in a folder of this user's under the system's temp dir."""
        data = Path(self.cfg.paths.data_dir).resolve()
        path = data / f"zenoh-{self.cfg.robot}.sock"
        if len(str(path)) > 100:
            short = Path(tempfile.gettempdir()) / f"isac-{os.getuid()}"
            short.mkdir(mode=0o700, exist_ok=True)
            if short.stat().st_uid != os.getuid() or short.stat().st_mode & 0o077:
                raise RuntimeError(f"{short} is not this user's alone: give paths.data_dir a shorter path (the "
                                   f"router's socket {path} is too long for a Unix socket)")
            path = short / f"zenoh-{self.cfg.robot}-{hashlib.sha256(str(data).encode()).hexdigest()[:12]}.sock"
        return f"unixsock-stream/{path}"

    @property
    def agent_endpoints(self) -> list[str]:
        if self.connect:
            return [self.local_endpoint]
        # agents reach the router on its first listen endpoint; 0.0.0.0 means "this host" to a client
        return [ep.replace("0.0.0.0", "127.0.0.1") for ep in self.cfg.zenoh.listen[:1]]

    # -- processes -----------------------------------------------------------------------------------
    @property
    def shared_imports(self) -> list[str]:
        """What the fork server imports besides the framework: every ``shared_imports`` its agents declare."""
        return sorted({m for ap in self.agents.values() for m in ap.shared_imports})

    @property
    def forks(self) -> bool:
        """Whether agent processes are forked from the fork server (``supervisor.fork_server``, where the platform
        has multiprocessing's forkserver): every one then is, those whose agents declare no shared imports too
        (they share the framework, and the others' libraries cost them nothing: memory they map, never copy)."""
        return self.cfg.supervisor.fork_server and "forkserver" in mp.get_all_start_methods()

    def _fork_server(self) -> Any:
        """multiprocessing's forkserver, with :mod:`isac_arch._preload` (started by the first process it forks,
        with the environment the supervisor has then)."""
        if self._fork_ctx is None:
            shared = self.cfg.supervisor.fork_server_preload == "shared"
            os.environ[PRELOAD_ENV] = ",".join(self.shared_imports) if shared else ""
            os.environ[TITLE_ENV] = f"isac:{self.cfg.robot}:fork-server"
            self._fork_ctx = mp.get_context("forkserver")
            self._fork_ctx.set_forkserver_preload(["isac_arch._preload"])
        return self._fork_ctx

    def _spawn(self, slot: ProcessSlot) -> None:
        # agents do small matrix work: threaded BLAS on a small machine makes it 10-70x slower
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        # (MALLOC_ARENA_MAX=2 in the environment of `isac up` holds the group in 16 MB less after 100 models taught,
        # 473 against 489 MB, but the arm's reactive p99 went over one control step in 2 of 5 runs with it, 0 of 4
        # without: glibc's default is kept. A forked process has the fork server's malloc, i.e. the environment the
        # supervisor had when the first forked process started.)
        os.environ["ISAC_GROUP_STARTED"] = repr(self.started)  # the group's age: clocks that outlive restarts
        cfgs = {a.name: credential.for_agent(self.cfg, a.name).model_dump_json() for a in slot.agents}
        forked = self.forks
        ctx = self._fork_server() if forked else self.ctx
        mine, theirs = ctx.Pipe(duplex=True)
        # a forked process has the fork server's environment: it is given the supervisor's, as a spawned one has
        slot.proc = ctx.Process(target=process_main, args=(slot.name, cfgs, self.agent_endpoints, theirs,
                                                           dict(os.environ) if forked else None),
                                name=f"isac-{slot.name}", daemon=False)
        slot.proc.start()
        theirs.close()  # the child holds its end: when it dies, ours reads EOF
        if slot.conn is not None:
            slot.conn.close()
        slot.conn = mine
        slot.state = "starting"
        slot.stalled = False
        slot.started_at = time.time()
        slot.progress_at = slot.spawned_at = time.monotonic()
        slot.longest_gap = (0.0, "")
        for ap in slot.agents:
            ap.alive = False
            ap.phase, ap.phase_at = "", time.monotonic()
            ap.error = None
            ap.problem = None  # a new process says again what is wrong, if anything still is
        log.info("started %s (pid %d)%s", slot.name, slot.proc.pid,
                 f": {', '.join(a.name for a in slot.agents)}" if len(slot.agents) > 1 or
                 slot.agents[0].name != slot.name else "")

    def _read_pipe(self, slot: ProcessSlot) -> None:
        conn = slot.conn
        try:
            while conn.poll():
                msg = conn.recv()
                ap = self.agents.get(msg[1]) if len(msg) > 1 else None
                if ap is None or ap.slot is not slot:
                    continue
                if msg[0] == "phase":
                    now = time.monotonic()
                    gap = now - slot.progress_at
                    if gap > slot.longest_gap[0]:
                        slot.longest_gap = (gap, f"{ap.name} {ap.phase or 'spawn'} -> {msg[2]}")
                    ap.phase, ap.phase_at = str(msg[2]), now
                    slot.progress_at = now
                    if slot.ready:
                        # what start_stall_s is measured against: the longest wait for a next phase
                        log.info("%s ready %.2f s after its spawn; its longest wait for progress %.2f s (%s)",
                                 slot.name, now - slot.spawned_at, *slot.longest_gap)
                elif msg[0] == "failed":
                    ap.error = f"{msg[3]} (in phase {msg[2]})"
        except (EOFError, OSError):
            conn.close()
            slot.conn = None  # the process closed it (it is ending): its sentinel says the rest

    def _reap(self, slot: ProcessSlot, now: float) -> None:
        code = slot.proc.exitcode
        slot.last_exit = code
        if slot.conn is not None:
            self._read_pipe(slot)  # what it said before it ended
        starting = slot.state == "starting"
        for ap in slot.agents:
            ap.alive = False
            if starting and ap.phase != "ready":
                ap.start_failures += 1
                why = (f"no progress for {self.cfg.supervisor.start_stall_s:g} s in phase {ap.phase or 'spawned'}"
                       if slot.stalled else f"exited with {code} in phase {ap.phase or 'spawned'}")
                ap.start_failure = why + (f": {ap.error}" if ap.error else "")
        ran = now - (slot.started_at or now)
        if ran > self.cfg.supervisor.stable_after_s:
            slot.failures_in_row = 0
        lead = slot.lead.acfg
        policy = lead.restart
        want = policy == "always" or (policy == "on-failure" and code != 0)
        what = slot.name if len(slot.agents) == 1 and slot.agents[0].name == slot.name else \
            f"process {slot.name} ({', '.join(a.name for a in slot.agents)})"
        if not want:
            slot.state = "exited" if code == 0 else "failed"
            log.warning("%s exited with %s; policy %s: not restarting", what, code, policy)
            return
        window = lead.restart_window_s
        slot.restart_times = [t for t in slot.restart_times if now - t < window]
        if len(slot.restart_times) >= lead.max_restarts:
            slot.state = "failed"
            log.error("%s exited with %s and has used its %d restarts within %g s: failed (`isac restart %s` "
                      "revives it)", what, code, lead.max_restarts, window, slot.agents[0].name)
            return
        s = self.cfg.supervisor
        delay = min(s.backoff_max_s, s.backoff_initial_s * (2 ** slot.failures_in_row))
        slot.failures_in_row += 1
        slot.state = "backoff"
        slot.next_start = now + delay
        log.warning("%s exited with %s; restarting in %.2f s", what, code, delay)

    def _announce_exit(self, slot: ProcessSlot) -> None:
        # every agent hears it (the framework subscribes them): requests waiting on the dead agent fail at
        # once instead of at their timeouts, and a task that needed it is answered within seconds
        if self._bb is None:
            return
        for ap in slot.agents:
            try:
                self._bb.publish(self._bb.key("event", name="agent_exited"), Event(name="agent_exited", data={
                    "agent": ap.name, "exit_code": slot.last_exit, "serves": list(ap.keys.get("serves", [])),
                    "state": ap.state, "process": slot.name}))
            except Exception as exc:  # the router is closing: nothing is waiting for the news
                log.warning("could not announce that %s exited: %s", ap.name, exc)

    def _announce_lost(self, name: str) -> None:
        # an agent of another host whose liveliness token went: its process ended there, or the link to its host
        # is lost (the routers' lease ran out). Either way it answers nothing now: the agents here hear it as an
        # exit (their requests waiting on it fail at once, an execution that needs it ends and is answered)
        if self._bb is None:
            return
        serves = [k.name for k in K.KEYS if k.name == f"{name}.query"]
        log.warning("agent %s of host %r is gone (its process ended there, or the link to that host is lost)", name,
                    self._others[name])
        try:
            self._bb.publish(self._bb.key("event", name="agent_exited"), Event(name="agent_exited", data={
                "agent": name, "exit_code": None, "serves": serves, "state": "unreachable",
                "host": self._others[name],
                "reason": f"agent {name} of host {self._others[name]!r} is unreachable: its process ended there, "
                          "or the link to that host is lost"}))
        except Exception as exc:
            log.warning("could not announce that %s is gone: %s", name, exc)

    def _stall(self, slot: ProcessSlot) -> None:
        late = [f"{a.name} ({a.phase or 'spawned'})" for a in slot.agents if a.phase != "ready"]
        log.error("%s made no start-up progress for %g s (%s): killing it", slot.name,
                  self.cfg.supervisor.start_stall_s, ", ".join(late))
        slot.stalled = True
        try:
            slot.proc.kill()
        except Exception:
            pass

    def poll(self) -> None:
        """Handle what happened (nothing waits here): liveliness, phases, exits, due restarts and stalls."""
        try:
            while os.read(self._wake_r, 4096):
                pass
        except (BlockingIOError, OSError):
            pass
        while True:
            try:
                name, up = self._alive_q.get_nowait()
            except queue.Empty:
                break
            ap = self.agents.get(name)
            if ap is not None and ap.slot is not None:
                ap.alive = up and ap.slot.proc is not None and ap.slot.proc.is_alive()
            elif ap is None and name in self._others:
                was = self._remote.get(name, False)
                self._remote[name] = up
                if was and not up:
                    self._announce_lost(name)
        now, mono = time.time(), time.monotonic()
        for slot in self.slots.values():
            if slot.conn is not None:
                self._read_pipe(slot)
            if slot.state in ("starting", "alive") and slot.proc is not None and not slot.proc.is_alive():
                slot.proc.join(0)
                self._reap(slot, now)
                self._announce_exit(slot)
            elif slot.state == "starting":
                if slot.ready and all(a.alive for a in slot.agents):
                    slot.state = "alive"
                elif not slot.ready and not slot.stalled and \
                        mono - slot.progress_at >= self.cfg.supervisor.start_stall_s:
                    self._stall(slot)
            elif slot.state == "backoff" and now >= slot.next_start:
                slot.restarts += 1
                slot.restart_times.append(now)
                self._spawn(slot)

    def _timeout(self) -> float | None:
        """Seconds to the nearest deadline: a backoff's end, a starting process's stall; None: none."""
        now, mono = time.time(), time.monotonic()
        waits = []
        for slot in self.slots.values():
            if slot.state == "backoff":
                waits.append(slot.next_start - now)
            elif slot.state == "starting" and not slot.stalled and not slot.ready:
                waits.append(slot.progress_at + self.cfg.supervisor.start_stall_s - mono)
        return max(0.0, min(waits)) if waits else None

    def _waitables(self) -> list[Any]:
        out: list[Any] = [self._wake_r]
        for slot in self.slots.values():
            if slot.state in ("starting", "alive") and slot.proc is not None:
                out.append(slot.proc.sentinel)
            if slot.conn is not None:
                out.append(slot.conn)
        return out

    def wait(self) -> None:
        """Sleep until something happens (see the class docstring); a signal ends the sleep too."""
        mp.connection.wait(self._waitables(), self._timeout())

    def status(self) -> dict[str, Any]:
        return {
            "robot": self.cfg.robot,
            "supervisor_pid": os.getpid(),
            "hostname": socket.gethostname(),
            "host": self.host,  # the --host this supervisor starts agents for (None: every agent)
            "router": None if self.connect else self.cfg.zenoh.listen,
            "connect": self.agent_endpoints,
            "uptime_s": round(time.time() - self.started, 1),
            "start_stall_s": self.cfg.supervisor.start_stall_s,
            "agents": [ap.status() for ap in self.agents.values()],
            "processes": [s.status() for s in self.slots.values()],
        }

    def _serve_queries(self) -> None:
        assert self._bb is not None
        for item in self._bb.drain(self._inbox):
            if isinstance(item, Incoming) and getattr(item.payload, "name", None) == "agent_degraded":
                ap = self.agents.get(str(item.payload.data.get("agent")))
                if ap is not None and item.env.source == ap.name:
                    ap.problem = str(item.payload.data.get("reason") or "degraded")[:500]
            if not isinstance(item, QueryIn):
                continue
            op = item.request.op if item.request else None
            if op == "ps":
                rep = Reply(ok=True, data=self.status())
            elif op == "stop":
                self._stop.set()
                rep = Reply(ok=True, data={"stopping": True})
            elif op == "restart":
                rep = self._restart_op(item.request.args)
            else:
                rep = Reply(ok=False, error=f"group serves 'ps', 'restart' and 'stop', not {op!r}")
            self._bb.reply(item, rep)

    def _restart_op(self, args: dict[str, Any]) -> Reply:
        try:
            agent = RestartArgs.model_validate(args).agent
        except ValidationError as exc:
            e = exc.errors()[0]
            return Reply(ok=False, error=f"group.restart: bad arguments: {'.'.join(map(str, e['loc'])) or '<args>'}: "
                                         f"{e['msg']}")
        ap = self.agents.get(agent)
        if ap is None:
            return Reply(ok=False, error=f"no agent {agent!r} in this group: its agents are {', '.join(self.agents)}")
        assert ap.slot is not None
        self.restart(ap.slot)
        return Reply(ok=True, data={**ap.status(), "agents": [a.name for a in ap.slot.agents]})

    def _terminate(self, slot: ProcessSlot) -> None:
        p = slot.proc
        if p is not None and p.is_alive():
            timeout = self.cfg.supervisor.stop_timeout_s
            p.terminate()
            p.join(timeout)
            if p.is_alive():
                log.warning("%s did not stop within %.1f s: killing it", slot.name, timeout)
                p.kill()
                p.join(2.0)
        if slot.conn is not None:
            slot.conn.close()
            slot.conn = None

    def restart(self, slot: ProcessSlot | AgentProcess) -> None:
        """Stop the process if it runs and start it now, whatever its state (a ``failed`` one too), with every
        agent it runs; asked for, so it does not count against its restart budget, and the budget starts afresh."""
        if isinstance(slot, AgentProcess):
            assert slot.slot is not None
            slot = slot.slot
        was_running = slot.proc is not None and slot.proc.is_alive()
        self._terminate(slot)
        if was_running:
            slot.last_exit = slot.proc.exitcode
            for ap in slot.agents:
                ap.alive = False
            slot.state = "stopped"
            self._announce_exit(slot)
        slot.restart_times.clear()
        slot.failures_in_row = 0
        log.info("restarting %s, as asked", slot.name)
        self._spawn(slot)

    # -- whole-group lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        self._open()
        for slot in self.slots.values():
            self._spawn(slot)

    def stop(self) -> None:
        """Stop every process, in reverse order of the config, then the router. Leaves no process behind."""
        for slot in reversed(list(self.slots.values())):
            self._terminate(slot)
            slot.state = "stopped"
            for ap in slot.agents:
                ap.alive = False
        if self._session is not None:
            # the router goes as a whole, its declarations with it (what follows undeclares nothing more): an
            # undeclaration sent to another host's router while the link is up would leave that router unable to
            # declare its own queryable of the same key (its supervisor's group.query) to the next router it meets
            # (Zenoh 1.10.2; docs/multi-host.md, "The router's host coming back")
            self._session.close()
        if getattr(self, "_liv", None) is not None:
            try:
                self._liv.undeclare()
            except Exception:
                pass
        if self._bb is not None:
            self._bb.close()
            self._bb = None
        log.info("group stopped")

    def request_stop(self, *_: Any) -> None:
        self._stop.set()

    def run(self, *, pidfile: Path | None = None, on_ready: Any = None) -> None:
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)
        try:  # a signal wakes the wait below: its byte lands in the self-pipe (main thread only)
            signal.set_wakeup_fd(self._wake_w, warn_on_full_buffer=False)
        except ValueError:
            pass
        set_process_title(self.cfg.robot, "supervisor")
        from .logs import add_file_log

        add_file_log(self.cfg, "supervisor")
        reg = None
        try:
            self.start()
            if pidfile is not None:
                pidfile.parent.mkdir(parents=True, exist_ok=True)
                # the start time and token let `isac down` / `isac up` tell this process from a later one that
                # got the same pid (a reboot, a crash that left the file): they never signal a stranger
                pidfile.write_text(json.dumps({"pid": os.getpid(), "robot": self.cfg.robot,
                                               "connect": self.agent_endpoints,
                                               "start_time": _proc_start_time(os.getpid()),
                                               "token": os.environ.get(TOKEN_ENV) or secrets.token_hex(16)}))
            reg = _register(self.cfg, {
                "pid": os.getpid(), "start_time": _proc_start_time(os.getpid()), "robot": self.cfg.robot,
                "data_dir": str(Path(self.cfg.paths.data_dir).resolve()),
                "ltm": str(Path(self.cfg.paths.ltm).resolve()),
                "credential_file": str(Path(self.cfg.zenoh.auth.credential_file).resolve())
                if self.cfg.zenoh.auth.credential_file else "",
                "config": self.cfg.source if self.cfg.source else None, "cwd": os.getcwd(),
                "listen": None if self.connect else self.cfg.zenoh.listen, "connect": self.agent_endpoints,
                "host": self.host})
            if on_ready is not None:
                on_ready(self)
            while not self._stop.is_set():
                self.poll()
                self._serve_queries()
                if self._stop.is_set():
                    break
                self.wait()
        finally:
            try:
                signal.set_wakeup_fd(-1)
            except ValueError:
                pass
            self.stop()
            if reg is not None:
                reg.unlink(missing_ok=True)
            if pidfile is not None and pidfile.exists():
                try:
                    if json.loads(pidfile.read_text()).get("pid") == os.getpid():
                        pidfile.unlink()
                except (OSError, ValueError):
                    pass


#: set by ``isac up --detach`` for the supervisor it starts: the agents' declarations it checked, and a digest of
#: the agents' config they are of (the supervisor takes them only for the same agents)
DECLARATIONS_ENV = "ISAC_AGENT_DECLARATIONS"


def agents_digest(cfg: Config, host: str | None) -> str:
    import hashlib

    agents = {n: a.model_dump() for n, a in cfg.enabled_agents(host).items()}
    return hashlib.sha256(json.dumps(agents, sort_keys=True, default=str).encode()).hexdigest()


def declarations_env(cfg: Config, host: str | None, classes: dict[str, Any]) -> str:
    """What ``isac up --detach`` passes its supervisor (:data:`DECLARATIONS_ENV`), so the classes it has just
    checked in a child process are not imported and checked once more there."""
    return json.dumps({"digest": agents_digest(cfg, host),
                       "classes": {m: declaration(c) for m, c in classes.items()}})


def _declarations_from_env(cfg: Config, host: str | None) -> dict[str, Any] | None:
    raw = os.environ.pop(DECLARATIONS_ENV, None)  # not passed on to the agents
    if not raw:
        return None
    try:
        data = json.loads(raw)
        if data.get("digest") != agents_digest(cfg, host):
            return None
        out = {m: described(m, d) for m, d in data["classes"].items()}
    except (ValueError, KeyError, TypeError, AttributeError):
        return None
    if any(a.module not in out for a in cfg.enabled_agents(host).values()):
        return None
    register_described(out)
    return out
