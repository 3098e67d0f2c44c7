"""The process group's lifecycle: ``isac up`` (in the foreground, or detached until every agent is alive),
``down``, ``ps`` and ``restart``."""

from __future__ import annotations

import logging
import os
import signal
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from ..config import Config
from .common import (OPTIONS, ConfigOpt, JsonOpt, clean_error, client_endpoints, connected, console, err_console,
                     fail, get_config, print_json, reachable)
from .ports import port_taken

__all__ = ["up_cmd", "down_cmd", "ps_cmd", "restart_cmd", "merge_ps"]


def _log_setup(cfg: Config) -> None:
    logging.basicConfig(level=getattr(logging, cfg.log_level),
                        format="%(asctime)s %(levelname)s [supervisor] %(name)s: %(message)s", force=True)



def up_cmd(
    config: ConfigOpt = None,
    detach: Annotated[bool, typer.Option("--detach", "-d", help="Return once every agent is alive")] = False,
    connect: Annotated[Optional[str], typer.Option(help="Join an existing Zenoh network (tcp/HOST:PORT) "
                                                        "instead of starting a router")] = None,
    host: Annotated[Optional[str], typer.Option(help="Start only the agents whose `host` is this name")] = None,
    timeout: Annotated[Optional[float], typer.Option(
        help="Seconds a starting process may go without start-up progress (an agent's next phase: spawned, "
             "imported, connected, ready) before it counts as stalled; default supervisor.start_stall_s")] = None,
) -> None:
    """Start the group: a Zenoh router inside it, and every configured agent, supervised (one process each, or
    sharing one by their `process` setting). With --detach: return once every agent is alive, or fail at the
    first agent that crashed while starting or made no progress for supervisor.start_stall_s (--timeout)."""
    cfg = get_config(config, locate=False)
    if timeout is not None:
        if not 0 < timeout <= 3600:
            fail(f"--timeout {timeout:g}: give the seconds of no start-up progress, more than 0 and at most 3600", 2)
        cfg = _with_stall(cfg, timeout)
    stall = cfg.supervisor.start_stall_s
    from ..config import ConfigError
    from ..params import describe_agents
    from ..supervisor import DECLARATIONS_ENV, TOKEN_ENV, Group, declarations_env, pidfile_path, trusted_pid

    try:  # here too, not only in the group: a detached group's refusal would be in its log, not on screen
        # (in a child process: the supervisor this process may become carries no agent's module)
        classes = describe_agents(cfg, host)
    except (ConfigError, ImportError, TypeError) as exc:
        fail(f"{cfg.origin(str(exc).split(':', 1)[0])}: {exc}", 2)
    chosen = cfg.enabled_agents(host)
    if host is not None and not chosen:
        hosts = sorted({a.host for a in cfg.enabled_agents().values()})
        fail(f"no agent of {cfg.source} runs on host {host!r}: their hosts are {', '.join(hosts) or 'none'} (the "
             f"`host` of each [agents.NAME]); nothing to start", 2)

    pidfile = pidfile_path(cfg)
    pid, stale = trusted_pid(pidfile)
    if stale:
        err_console.print(stale, highlight=False, soft_wrap=True)
    if pid is not None:
        fail(f"a group for robot {cfg.robot!r} is already running (pid {pid}); `isac down` stops it")
    from ..credential import CredentialError, prepare

    try:  # before a detached group starts: its refusal would be in its log, and this CLI needs the credential
        prepare(cfg, router=True, connect=[connect] if connect else
                cfg.zenoh.connect if cfg.zenoh.mode == "connect" else None)
    except CredentialError as exc:
        fail(str(exc), 2)
    if not (connect or cfg.zenoh.mode == "connect"):
        taken = port_taken(cfg)
        if taken:
            fail(taken, 2)
    if detach:
        log_dir = cfg.data_path("logs")
        log_dir.mkdir(parents=True, exist_ok=True)
        args = [sys.executable, "-m", "isac_arch.cli.main", "up", "--timeout", repr(stall)]
        if config or OPTIONS.config:
            args += ["--config", str(config or OPTIONS.config)]
        if OPTIONS.port is not None:  # the detached group must listen where this CLI then looks for it
            args += ["--port", str(OPTIONS.port)]
        if OPTIONS.robot is not None:
            args += ["--robot", OPTIONS.robot]
        if OPTIONS.body is not None:  # the detached group drives the body this CLI was told of
            args += ["--body", OPTIONS.body]
        if connect:
            args += ["--connect", connect]
        if host:
            args += ["--host", host]
        logf = open(log_dir / "group.log", "ab")
        # the classes were just checked here: the supervisor takes their declarations instead of checking again
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=logf, stderr=logf, start_new_session=True,
                                env={**os.environ, TOKEN_ENV: uuid.uuid4().hex,
                                     DECLARATIONS_ENV: declarations_env(cfg, host, classes)})
        status = _wait_started(cfg, proc, [connect] if connect else client_endpoints(cfg), stall, log_dir)
        console.print(f"group for robot [bold]{cfg.robot}[/] up (supervisor pid {proc.pid}); "
                      f"logs in {log_dir / 'group.log'}")
        if status:
            _print_ps(status)
        return
    _log_setup(cfg)
    eps = [connect] if connect else (cfg.zenoh.connect if cfg.zenoh.mode == "connect" else None)
    if cfg.zenoh.mode == "connect" and not eps:
        fail("zenoh.mode is 'connect' but zenoh.connect names no endpoint: give one, or --connect tcp/HOST:PORT", 2)
    group = Group(cfg, connect=eps, host=host, classes=classes)
    try:
        group.run(pidfile=pidfile)
    except Exception as exc:  # the router could not open (a port taken since the check, a bad endpoint)
        logging.getLogger("isac.supervisor").error("the group could not start: %s", clean_error(exc))
        fail(f"the group could not start: {clean_error(exc)}", 2 if "listener" in str(exc) else 1)


def _with_stall(cfg: Config, stall: float) -> Config:
    new = cfg.model_copy(update={"supervisor": cfg.supervisor.model_copy(update={"start_stall_s": stall})})
    new._origins = {**cfg._origins, "supervisor.start_stall_s": f"--timeout {stall:g}"}
    return new


def _mine(bb, pid: int) -> dict | None:
    # several supervisors may answer (one per host): this one is the process just started
    got = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=1.0)
           if r.ok and r.data and r.data.get("supervisor_pid") == pid]
    return got[0] if got else None


def _wait_started(cfg: Config, proc: subprocess.Popen, eps: list[str], stall: float, log_dir: Path) -> dict | None:
    """Wait for a detached group while it makes progress: until every agent is alive, or its first agent that
    crashed while starting or made no progress for ``stall`` s (the supervisor kills that one), or the
    supervisor itself is stuck as long. A group half up serves no one well, and one left behind by a script that
    gave up holds the port and the cores: on failure it is stopped (its supervisor stops its agents in order)."""
    def give_up(msg: str) -> None:
        _stop_detached(proc, cfg.supervisor.stop_timeout_s * (len(cfg.processes()) + 2))
        fail(f"{msg}: stopped the group (see {log_dir / 'group.log'})")

    t0 = time.monotonic()
    while not reachable(eps, 0.2):  # the router opens first, once the agents are checked: until then, no one to ask
        if proc.poll() is not None:
            fail(f"the group exited with {proc.returncode} while starting: {_cause(log_dir / 'group.log')}")
        if time.monotonic() - t0 > stall:
            give_up(f"the group's router was not listening on {', '.join(eps)} within {stall:g} s "
                    f"(supervisor.start_stall_s; give it longer with --timeout N)")
        time.sleep(0.1)
    status = None
    with connected(cfg, connect=eps) as bb:
        heard = time.monotonic()
        while True:
            if proc.poll() is not None:
                fail(f"the group exited with {proc.returncode} while starting: {_cause(log_dir / 'group.log')}")
            st = _mine(bb, proc.pid)
            if st is not None:
                status, heard = st, time.monotonic()
                bad = [a for a in st["agents"] if a.get("start_failures")]
                if bad:
                    a = bad[0]
                    hint = "; give it longer with --timeout N" if "no progress" in (a["start_failure"] or "") else ""
                    give_up(f"{a['name']} did not start: {a['start_failure']}{hint}")
                if all(a["alive"] for a in st["agents"]):
                    break
            elif time.monotonic() - heard > stall:
                give_up(f"the supervisor did not answer for {stall:g} s while starting")
            time.sleep(0.2)
        # an agent that is up but not well says so just before its liveliness token, on another key, so the
        # word may reach the supervisor just after it: ask once more, a moment later, to show it
        time.sleep(0.5)
        status = _mine(bb, proc.pid) or status
    return status


def _stop_detached(proc: subprocess.Popen, timeout: float) -> None:
    """Stop a detached supervisor this command started, and wait for it; killed with its session if stuck."""
    proc.terminate()
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # it leads its own session (start_new_session): its agents too
        proc.wait(5)


def _cause(log: Path) -> str:
    """The last error line of a group's log: why it exited, said where the user looks."""
    try:
        lines = log.read_text(errors="replace").splitlines()[-200:]
    except OSError:
        return f"see {log}"
    for line in reversed(lines):
        if line.startswith("error:") or " ERROR " in line:
            return clean_error(line.split("error:", 1)[-1] if line.startswith("error:") else line.split(": ", 1)[-1])
    return f"see {log}"



def down_cmd(
    config: ConfigOpt = None,
    timeout: Annotated[float, typer.Option(help="Seconds to wait before killing")] = 30.0,
) -> None:
    """Stop a detached group: every agent in order, then the router; leaves no process behind."""
    cfg = get_config(config)
    from ..supervisor import pidfile_path, trusted_pid

    pidfile = pidfile_path(cfg)
    if not pidfile.exists():
        fail(f"no group is running for robot {cfg.robot!r} (no {pidfile})")
    pid, stale = trusted_pid(pidfile)
    if pid is None:
        fail(stale or f"no group is running for robot {cfg.robot!r} (no {pidfile})")
        return
    try:
        os.kill(pid, signal.SIGTERM)
    except ProcessLookupError:
        pidfile.unlink(missing_ok=True)
        fail(f"the group's supervisor (pid {pid}) was already gone; removed the stale {pidfile}")
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        time.sleep(0.1)
    else:
        # a detached supervisor leads its own session; one started in a terminal does not, and its group is
        # the shell's
        if os.getpgid(pid) == pid:
            os.killpg(pid, signal.SIGKILL)
        else:
            os.kill(pid, signal.SIGKILL)
        err_console.print(f"the supervisor did not stop within {timeout} s: killed its process group")
    pidfile.unlink(missing_ok=True)
    console.print(f"group for robot [bold]{cfg.robot}[/] stopped")


def _where(status: dict) -> str:
    return f"{status.get('hostname', '?')}:{status['supervisor_pid']}" + (f" (--host {status['host']})"
                                                                         if status.get("host") else "")


def _print_ps(status: dict, wide: bool = False) -> None:
    t = Table(title=f"robot {status['robot']} · supervisor {_where(status)}", title_justify="left")
    cols = ["agent", "state", "process", "pid", "restarts", "uptime"] + (
        ["host", "policy", "reads", "writes", "serves"] if wide else ["serves"])
    for col in cols:
        # narrow columns never wrap; the key lists may (only they are long), so the table fits 80 columns
        t.add_column(col, no_wrap=col not in ("reads", "writes", "serves"), overflow="fold")
    for a in status["agents"]:
        state = a["state"] + (f" ({a['phase'] or 'spawned'})" if a["state"] == "starting" else "")
        row = [a["name"], ("[green]" if a["alive"] else "[yellow]" if a["state"] == "starting" else "[red]") + state,
               a.get("process") or a["name"], str(a["pid"] or "-"), str(a["restarts"]), _dur(a["uptime_s"])]
        if wide:
            row += [a.get("host") or "-", f"{a['restart']}/{a['max_restarts']}", _keys(a["reads"]),
                    _keys(a["writes"]), _keys(a["serves"])]
        else:
            row += [_keys(a["serves"]) or "-"]
        t.add_row(*row)
    # --wide is wide on purpose (as ps -w): the key lists get the room they need, not the terminal's 80 columns
    out = Console(file=console.file, width=max(console.width, 220), soft_wrap=True) if wide else console
    out.print(t)
    for a in status["agents"]:  # up, but not well: said under the table, one line each
        if a.get("problem"):
            console.print(f"[red]{a['name']}: {a['problem']}[/]", highlight=False, soft_wrap=True)


def _keys(names: list[str]) -> str:
    """Declared keys as the wire spells them (``sensor/force``): what ``watch``, ``topics``, ``record`` take."""
    from .. import keys as K

    return ", ".join(K.spelling(n) for n in names)


def _dur(s: float) -> str:
    s = int(s)
    return f"{s}s" if s < 60 else f"{s // 60}m{s % 60:02d}s" if s < 3600 else f"{s // 3600}h{s % 3600 // 60:02d}m"


def merge_ps(statuses: list[dict]) -> dict:
    """One view of every supervisor of a robot: each agent says which supervisor runs it."""
    statuses = sorted(statuses, key=lambda s: (s.get("router") is None, s.get("hostname", ""), s["supervisor_pid"]))
    agents = [{**a, "supervisor": _where(s), "supervisor_pid": s["supervisor_pid"]}
              for s in statuses for a in s["agents"]]
    names = [a["name"] for a in agents]
    return {"robot": statuses[0]["robot"] if statuses else None,
            "supervisors": [{k: v for k, v in s.items() if k != "agents"} for s in statuses],
            "agents": agents,
            # an agent several supervisors run (host = "any"): each copy answers its queries on its own
            "duplicated": sorted({n for n in names if names.count(n) > 1})}


def ps_cmd(config: ConfigOpt = None, json_: JsonOpt = False,
       wide: Annotated[bool, typer.Option("--wide", "-w", help="Every column: host, restart policy, "
                                                            "declared reads, writes and serves")] = False) -> None:
    """Every agent of every supervisor of this robot: state, pid, restarts, uptime (--wide: declared keys)."""
    cfg = get_config(config)
    with connected(cfg) as bb:
        replies = [r for r in bb.request_all(bb.key("group.query"), "ps", timeout=3.0) if r.ok and r.data]
    if not replies:
        fail(f"no supervisor answered on {cfg.robot}'s group.query within 3 s: is a group up (`isac up`)?")
        return
    merged = merge_ps([r.data for r in replies])
    if json_:
        print_json(merged)
        return
    for status in sorted((r.data for r in replies), key=lambda s: (s.get("router") is None, s.get("hostname", ""),
                                                                   s["supervisor_pid"])):
        _print_ps(status, wide)  # the router's supervisor first, as merge_ps orders them
    if merged["duplicated"]:
        console.print(f"[yellow]run by more than one supervisor (each copy has its own state): "
                      f"{', '.join(merged['duplicated'])}[/]")


def restart_cmd(
    agent: Annotated[str, typer.Argument(help="The agent to restart (as `isac ps` names it)")],
    config: ConfigOpt = None,
) -> None:
    """Restart one agent now, whatever its state: a `failed` one is revived, with its restart budget afresh. It is
    its process that restarts: agents sharing it (`process = "NAME"`) restart with it."""
    cfg = get_config(config)
    with connected(cfg) as bb:
        replies = bb.request_all(bb.key("group.query"), "restart", {"agent": agent}, timeout=30.0)
    done = [r for r in replies if r.ok]
    if not replies:
        fail(f"no supervisor answered on {cfg.robot}'s group.query within 30 s: is a group up (`isac up`)?")
    if not done:
        # several supervisors (one per host) each say which agents they run
        fail("; ".join(dict.fromkeys(r.error or "refused" for r in replies)))
    for r in done:
        others = [n for n in r.data.get("agents", []) if n != agent]
        with_ = f"; its process {r.data.get('process')} was restarted with {', '.join(others)}" if others else ""
        console.print(f"restarted {agent} (pid {r.data.get('pid') or '-'}, {r.data.get('state')}{with_})",
                      highlight=False)
