"""The process group: an embedded Zenoh router and one spawned process per agent, supervised.

``Group.run()`` is what ``isac up`` runs. The router is a Zenoh session in router mode inside this process
(unless ``connect`` is given: then the group joins an existing network). Each agent is started with the
``spawn`` method and opens its own session in the child. A crashed agent is restarted per its policy
(``never``, ``on-failure``, ``always``; at most ``max_restarts`` times) after an exponential backoff.
SIGTERM or Ctrl-C stops the agents in reverse order of the config, then the router.
"""

from __future__ import annotations

import json
import logging
import multiprocessing as mp
import os
import queue
import secrets
import signal
import socket
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import zenoh
from pydantic import Field, ValidationError

from . import credential
from .agent import declared_keys, load_agent_class, run_agent
from .blackboard import Blackboard, Incoming, QueryIn, open_session
from .config import AgentConfig, Config
from .messages import Event, Reply
from .messages import OpArgs
from .params import check_params


class RestartArgs(OpArgs):
    agent: Annotated[str, Field(min_length=1, max_length=100)]

__all__ = ["AgentProcess", "Group", "pidfile_path", "trusted_pid", "registry_dir", "registered_groups",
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


@dataclass
class AgentProcess:
    name: str
    acfg: AgentConfig
    role: str = ""
    keys: dict[str, list[str]] = field(default_factory=dict)
    proc: Any = None
    state: str = "stopped"  # starting | alive | backoff | failed | stopped | exited
    restarts: int = 0
    restart_times: list[float] = field(default_factory=list)  # of the automatic restarts still in the window
    failures_in_row: int = 0
    started_at: float | None = None
    next_start: float = 0.0
    last_exit: int | None = None
    alive: bool = False
    #: what the agent says is wrong while it stays up (``event/agent_degraded``), e.g. a corrupt LTM file
    problem: str | None = None

    def status(self) -> dict[str, Any]:
        up = (time.time() - self.started_at) if (self.started_at and self.proc and self.proc.is_alive()) else 0.0
        return {
            "name": self.name,
            "role": self.role,
            "module": self.acfg.module,
            "state": self.state,
            "alive": self.alive,
            "pid": self.proc.pid if self.proc is not None and self.proc.is_alive() else None,
            "restarts": self.restarts,
            "uptime_s": round(up, 1),
            "restart": self.acfg.restart,
            "max_restarts": self.acfg.max_restarts,
            "restart_window_s": self.acfg.restart_window_s,
            "host": self.acfg.host,
            "last_exit": self.last_exit,
            "problem": self.problem,
            **self.keys,
        }


def agent_main(name: str, cfg_json: str, connect: list[str] | None, parent_pid: int) -> None:
    """An agent's process: its title (``isac:<robot>:<agent>`` instead of ``python -c from multiprocessing...``),
    then the agent; an exception that ends it is written to the agent's own log, not only to the group's."""
    robot = json.loads(cfg_json).get("robot", "isac")
    set_process_title(robot, name)
    try:
        run_agent(name, cfg_json, connect, parent_pid)
    except BaseException:
        logging.getLogger("isac.agent").exception("%s ended by an exception", name)
        raise


class Group:
    def __init__(self, cfg: Config, *, connect: list[str] | None = None, host: str | None = None):
        self.cfg = cfg
        self.connect = connect
        self.host = host
        self.ctx = mp.get_context("spawn")
        self.agents: dict[str, AgentProcess] = {}
        for name, acfg in cfg.enabled_agents(host).items():
            cls = load_agent_class(acfg.module)
            check_params(name, acfg, cls)  # before any process: a bad parameter is refused, not crash-looped
            self.agents[name] = AgentProcess(name, acfg, role=cls.role, keys=declared_keys(cls))
        self._stop = threading.Event()
        self._session: zenoh.Session | None = None
        self._bb: Blackboard | None = None
        self._alive_q: "queue.Queue[tuple[str, bool]]" = queue.Queue()
        self.started = time.time()

    # -- the router and our own blackboard connection -----------------------------------------------
    def _open(self) -> None:
        self.cfg = credential.prepare(self.cfg, router=not self.connect)
        if self.connect:
            self._session = open_session(self.cfg, role="client", connect=self.connect)
        else:
            self._session = open_session(self.cfg, role="router")
        yield_io_threads()
        self._bb = Blackboard(self._session, robot=self.cfg.robot, source="supervisor")
        self._bb.serve(self._bb.pattern("group.query"))
        self._bb.subscribe(self._bb.key("event", name="agent_degraded"))
        prefix = self._bb.key("alive", agent="")

        def on_alive(sample: zenoh.Sample) -> None:
            self._alive_q.put((str(sample.key_expr)[len(prefix):], sample.kind == zenoh.SampleKind.PUT))

        self._liv = self._session.liveliness().declare_subscriber(
            self._bb.pattern("alive"), on_alive, history=True)

    @property
    def agent_endpoints(self) -> list[str]:
        if self.connect:
            return self.connect
        # agents reach the router on its first listen endpoint; 0.0.0.0 means "this host" to a client
        return [ep.replace("0.0.0.0", "127.0.0.1") for ep in self.cfg.zenoh.listen[:1]]

    # -- processes -----------------------------------------------------------------------------------
    def _spawn(self, ap: AgentProcess) -> None:
        # agents do small matrix work: threaded BLAS on a small machine makes it 10-70x slower
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ.setdefault(var, "1")
        os.environ["ISAC_GROUP_STARTED"] = repr(self.started)  # the group's age: clocks that outlive restarts
        ap.proc = self.ctx.Process(
            target=agent_main,
            args=(ap.name, credential.for_agent(self.cfg, ap.name).model_dump_json(), self.agent_endpoints,
                  os.getpid()),
            name=f"isac-{ap.name}",
            daemon=False,
        )
        ap.proc.start()
        ap.state = "starting"
        ap.alive = False
        ap.started_at = time.time()
        ap.problem = None  # a new process says again what is wrong, if anything still is
        log.info("started %s (pid %d)", ap.name, ap.proc.pid)

    def _reap(self, ap: AgentProcess, now: float) -> None:
        code = ap.proc.exitcode
        ap.last_exit = code
        ap.alive = False
        ran = now - (ap.started_at or now)
        if ran > self.cfg.supervisor.stable_after_s:
            ap.failures_in_row = 0
        policy = ap.acfg.restart
        want = policy == "always" or (policy == "on-failure" and code != 0)
        if not want:
            ap.state = "exited" if code == 0 else "failed"
            log.warning("%s exited with %s; policy %s: not restarting", ap.name, code, policy)
            return
        window = ap.acfg.restart_window_s
        ap.restart_times = [t for t in ap.restart_times if now - t < window]
        if len(ap.restart_times) >= ap.acfg.max_restarts:
            ap.state = "failed"
            log.error("%s exited with %s and has used its %d restarts within %g s: failed (`isac restart %s` "
                      "revives it)", ap.name, code, ap.acfg.max_restarts, window, ap.name)
            return
        s = self.cfg.supervisor
        delay = min(s.backoff_max_s, s.backoff_initial_s * (2 ** ap.failures_in_row))
        ap.failures_in_row += 1
        ap.state = "backoff"
        ap.next_start = now + delay
        log.warning("%s exited with %s; restarting in %.2f s", ap.name, code, delay)

    def _announce_exit(self, ap: AgentProcess) -> None:
        # every agent hears it (the framework subscribes them): requests waiting on the dead agent fail at
        # once instead of at their timeouts, and a task that needed it is answered within seconds
        if self._bb is None:
            return
        try:
            self._bb.publish(self._bb.key("event", name="agent_exited"), Event(name="agent_exited", data={
                "agent": ap.name, "exit_code": ap.last_exit, "serves": list(ap.keys.get("serves", [])),
                "state": ap.state}))
        except Exception as exc:  # the router is closing: nothing is waiting for the news
            log.warning("could not announce that %s exited: %s", ap.name, exc)

    def poll(self) -> None:
        while True:
            try:
                name, up = self._alive_q.get_nowait()
            except queue.Empty:
                break
            ap = self.agents.get(name)
            if ap is not None:
                ap.alive = up and ap.proc is not None and ap.proc.is_alive()
                if ap.alive:
                    ap.state = "alive"
        now = time.time()
        for ap in self.agents.values():
            if ap.state in ("starting", "alive") and ap.proc is not None and not ap.proc.is_alive():
                ap.proc.join(0)
                self._reap(ap, now)
                self._announce_exit(ap)
            elif ap.state == "backoff" and now >= ap.next_start:
                ap.restarts += 1
                ap.restart_times.append(now)
                self._spawn(ap)

    def status(self) -> dict[str, Any]:
        return {
            "robot": self.cfg.robot,
            "supervisor_pid": os.getpid(),
            "hostname": socket.gethostname(),
            "host": self.host,  # the --host this supervisor starts agents for (None: every agent)
            "router": None if self.connect else self.cfg.zenoh.listen,
            "connect": self.agent_endpoints,
            "uptime_s": round(time.time() - self.started, 1),
            "agents": [ap.status() for ap in self.agents.values()],
        }

    def _serve_queries(self) -> None:
        assert self._bb is not None
        for item in self._bb.drain():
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
        self.restart(ap)
        return Reply(ok=True, data=ap.status())

    def restart(self, ap: AgentProcess) -> None:
        """Stop the agent if it runs and start it now, whatever its state (a ``failed`` one too); asked for, so
        it does not count against its restart budget, and the budget starts afresh."""
        p = ap.proc
        if p is not None and p.is_alive():
            p.terminate()
            p.join(self.cfg.supervisor.stop_timeout_s)
            if p.is_alive():
                p.kill()
                p.join(2.0)
        ap.restart_times.clear()
        ap.failures_in_row = 0
        log.info("restarting %s, as asked", ap.name)
        self._spawn(ap)

    # -- whole-group lifecycle ------------------------------------------------------------------------
    def start(self) -> None:
        self._open()
        for ap in self.agents.values():
            self._spawn(ap)

    def stop(self) -> None:
        """Stop every agent, in reverse order of the config, then the router. Leaves no process behind."""
        timeout = self.cfg.supervisor.stop_timeout_s
        for ap in reversed(list(self.agents.values())):
            p = ap.proc
            if p is not None and p.is_alive():
                p.terminate()
                p.join(timeout)
                if p.is_alive():
                    log.warning("%s did not stop within %.1f s: killing it", ap.name, timeout)
                    p.kill()
                    p.join(2.0)
            ap.state = "stopped"
            ap.alive = False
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
                self._stop.wait(0.05)
        finally:
            self.stop()
            if reg is not None:
                reg.unlink(missing_ok=True)
            if pidfile is not None and pidfile.exists():
                try:
                    if json.loads(pidfile.read_text()).get("pid") == os.getpid():
                        pidfile.unlink()
                except (OSError, ValueError):
                    pass
