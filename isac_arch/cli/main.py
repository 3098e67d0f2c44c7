"""``isac``: launch the architecture, watch and talk to its blackboard, inspect its memory, benchmark it."""

from __future__ import annotations

import json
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
from pydantic import ValidationError
from rich.console import Console
from rich.table import Table

from .. import keys as K
from ..blackboard import BadMessage, Incoming
from ..config import Config
from ..messages import MessageError, TextCommand, decode, encode, make, payload_from
from .common import (OPTIONS, ConfigOpt, JsonOpt, clean_error, client_endpoints, connected, console, err_console,
                     fail, get_config, print_json, print_jsonl, reachable)

#: options every verb takes, wherever they stand on the line (a verb's own option of the same name wins)
GLOBAL_OPTIONS = {"--config": "config", "-c": "config", "--port": "port", "--robot": "robot"}


def _leaf_options(root: "typer.main.click.Command", argv: list[str]) -> set[str]:
    """The option names the verb named by ``argv`` declares itself (walking the groups by their names)."""
    cmd = root
    for tok in argv:
        sub = getattr(cmd, "commands", {}).get(tok) if not tok.startswith("-") else None
        if sub is not None:
            cmd = sub
    if cmd is root:
        return set()
    return {o for p in cmd.params for o in getattr(p, "opts", [])}


def take_global_options(argv: list[str], root: "typer.main.click.Command") -> list[str]:
    """Set :data:`OPTIONS` from ``--config``/``-c``, ``--port``, ``--robot`` anywhere in ``argv``; the rest.

    Raises ValueError (said in one line, exit 2) for a missing or bad value.
    """
    owned = _leaf_options(root, argv)
    rest: list[str] = []
    it = iter(argv)
    for tok in it:
        name, eq, value = tok.partition("=") if tok.startswith("--") else (tok, "", "")
        if name not in GLOBAL_OPTIONS or name in owned or tok == "--":
            rest.append(tok)
            continue
        if not eq:
            value = next(it, None)
            if value is None or (value.startswith("-") and value != "-"):
                raise ValueError(f"{name} wants a value")
        field = GLOBAL_OPTIONS[name]
        if field == "port":
            if not value.isdigit() or not 0 < int(value) < 65536:
                raise ValueError(f"--port wants the group's TCP port, a number from 1 to 65535; got {value!r}")
            OPTIONS.port = int(value)
        elif field == "robot":
            OPTIONS.robot = value
        else:
            OPTIONS.config = Path(value)
    return rest


class IsacTyper(typer.Typer):
    """The ``isac`` app: global options taken from anywhere on the line, and a mistake said in one line,
    never as a traceback (``ISAC_DEBUG=1`` shows it)."""

    def __call__(self, *args, **kwargs):  # noqa: ANN002, ANN003
        argv = kwargs.pop("args", None)
        argv = list(sys.argv[1:] if argv is None else argv)
        cmd = typer.main.get_command(self)  # built once: it costs a tenth of a second each time
        try:
            argv = take_global_options(argv, cmd)
        except ValueError as exc:
            err_console.print(f"error: {exc}", highlight=False, markup=False)
            sys.exit(2)
        try:
            return cmd(*args, args=argv, prog_name="isac", **kwargs)
        except KeyboardInterrupt:
            sys.exit(130)
        except Exception as exc:
            if os.environ.get("ISAC_DEBUG"):
                raise
            err_console.print(f"error: {type(exc).__name__}: {clean_error(exc)} (ISAC_DEBUG=1 shows where)",
                              highlight=False, markup=False)
            sys.exit(1)


app = IsacTyper(
    name="isac",
    help="isac-arch: the ISAC cognitive architecture on a Zenoh blackboard, with a simulated arm.",
    no_args_is_help=True,
    add_completion=True,  # isac --install-completion / --show-completion [bash|zsh|fish]
    pretty_exceptions_enable=False,
)


def _version(value: bool) -> None:
    if value:
        from importlib.metadata import PackageNotFoundError, version

        try:
            v = version("isac-arch")
        except PackageNotFoundError:
            v = "unknown (not installed)"
        try:
            zv = version("eclipse-zenoh")
        except PackageNotFoundError:
            zv = "?"
        console.print(f"isac-arch {v} (eclipse-zenoh {zv}, python {sys.version.split()[0]})", highlight=False)
        raise typer.Exit()


@app.callback()
def _global(
    version: Annotated[bool, typer.Option("--version", is_eager=True, callback=_version,
                                          help="Print the version and exit")] = False,
    config: Annotated[Optional[Path], typer.Option("--config", "-c", help="Config file, for every verb "
                                                   "(env ISAC_CONFIG; default: the embedded default.toml)")] = None,
    port: Annotated[Optional[int], typer.Option(help="The group's router port, for every verb (beats "
                                                "ISAC__ZENOH__LISTEN and the file)")] = None,
    robot: Annotated[Optional[str], typer.Option(help="The robot's name, for every verb (beats ISAC__ROBOT "
                                                 "and the file)")] = None,
) -> None:
    """isac-arch: the ISAC cognitive architecture on a Zenoh blackboard, with a simulated arm.

    --config, --port and --robot may stand anywhere on the line: the flag beats the environment
    (ISAC__...), which beats the file. Exit status: 0 done, 1 the group said no or is not there, 2 a bad
    argument (nothing was sent)."""
docs_app = typer.Typer(help="Generate the documentation that is derived from the code.", no_args_is_help=True)
app.add_typer(docs_app, name="docs")

from .bench import bench_app, register_skill_benchmarks  # noqa: E402

register_skill_benchmarks()  # here, not on import: a skill's bench module imports isac_arch.cli.bench
app.add_typer(bench_app, name="bench")

from .memory import memory_app, skills_cmd  # noqa: E402

app.add_typer(memory_app, name="memory")

from .arm import observe_cmd, render_cmd, reset_cmd, teach_cmd  # noqa: E402

app.command("teach")(teach_cmd)
app.command("render")(render_cmd)
app.command("reset")(reset_cmd)
app.command("observe")(observe_cmd)


def _register_skill_commands() -> None:
    """CLI verbs that skills ship (entry-point group ``isac_arch.commands``, a typer command function),
    e.g. the writing skill's ``isac demo``. A function may carry click's ``context_settings`` for its verb
    (``isac demo`` takes the flags of the demos other skills ship). A broken one is skipped with a log line."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="isac_arch.commands"):
        try:
            obj = ep.load()
            if isinstance(obj, typer.Typer):  # a group of verbs a skill ships
                app.add_typer(obj, name=ep.name)
            else:
                app.command(ep.name, context_settings=getattr(obj, "context_settings", None))(obj)
        except Exception as exc:  # a broken skill must not take the CLI down
            logging.getLogger("isac.cli").error("command %s = %s cannot be loaded: %s", ep.name, ep.value, exc)


from .tools import call_cmd, graph_cmd, logs_cmd, topics_cmd  # noqa: E402

app.command("logs")(logs_cmd)
app.command("topics")(topics_cmd)
app.command("call")(call_cmd)
app.command("graph")(graph_cmd)

from .bag import record_cmd, replay_cmd  # noqa: E402

app.command("record")(record_cmd)
app.command("replay")(replay_cmd)

from .speech import listen_cmd  # noqa: E402

app.command("listen")(listen_cmd)

_register_skill_commands()
app.command("skills")(skills_cmd)


def _log_setup(cfg: Config) -> None:
    logging.basicConfig(level=getattr(logging, cfg.log_level),
                        format="%(asctime)s %(levelname)s [supervisor] %(name)s: %(message)s", force=True)


# --- the process group ------------------------------------------------------------------------------
@app.command()
def up(
    config: ConfigOpt = None,
    detach: Annotated[bool, typer.Option("--detach", "-d", help="Return once every agent is alive")] = False,
    connect: Annotated[Optional[str], typer.Option(help="Join an existing Zenoh network (tcp/HOST:PORT) "
                                                        "instead of starting a router")] = None,
    host: Annotated[Optional[str], typer.Option(help="Start only the agents whose `host` is this name")] = None,
    timeout: Annotated[Optional[float], typer.Option(
        help="With --detach: seconds to wait for every agent (default: supervisor.start_timeout_s)")] = None,
) -> None:
    """Start the group: a Zenoh router inside it, and every configured agent as a supervised process."""
    cfg = get_config(config, locate=False)
    timeout = cfg.supervisor.start_timeout_s if timeout is None else timeout
    from ..config import ConfigError
    from ..params import check_agents
    from ..supervisor import TOKEN_ENV, Group, pidfile_path, trusted_pid

    try:  # here too, not only in the group: a detached group's refusal would be in its log, not on screen
        check_agents(cfg, host=host, load=True)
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
        prepare(cfg, router=not (connect or cfg.zenoh.mode == "connect"))
    except CredentialError as exc:
        fail(str(exc), 2)
    if not (connect or cfg.zenoh.mode == "connect"):
        taken = port_taken(cfg)
        if taken:
            fail(taken, 2)
    if detach:
        log_dir = cfg.data_path("logs")
        log_dir.mkdir(parents=True, exist_ok=True)
        args = [sys.executable, "-m", "isac_arch.cli.main", "up", "--timeout", str(timeout)]
        if config or OPTIONS.config:
            args += ["--config", str(config or OPTIONS.config)]
        if OPTIONS.port is not None:  # the detached group must listen where this CLI then looks for it
            args += ["--port", str(OPTIONS.port)]
        if OPTIONS.robot is not None:
            args += ["--robot", OPTIONS.robot]
        if connect:
            args += ["--connect", connect]
        if host:
            args += ["--host", host]
        logf = open(log_dir / "group.log", "ab")
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=logf, stderr=logf, start_new_session=True,
                                env={**os.environ, TOKEN_ENV: uuid.uuid4().hex})
        deadline = time.time() + timeout
        status = None
        eps = [connect] if connect else client_endpoints(cfg)
        while not reachable(eps, 0.2):  # the router opens first: until then there is nothing to ask
            if proc.poll() is not None:
                fail(f"the group exited with {proc.returncode} while starting: {_cause(log_dir / 'group.log')}")
            if time.time() > deadline:
                _stop_detached(proc, 30.0)  # a group that never got its router up serves no one
                fail(f"the group's router was not listening on {', '.join(eps)} within {timeout} s; stopped it "
                     f"(see {log_dir / 'group.log'})")
            time.sleep(0.1)
        with connected(cfg, connect=eps) as bb:
            while time.time() < deadline:
                if proc.poll() is not None:
                    fail(f"the group exited with {proc.returncode} while starting: {_cause(log_dir / 'group.log')}")
                # several supervisors may answer (one per host): wait for this one, the process just started
                mine = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=1.0)
                        if r.ok and r.data and r.data.get("supervisor_pid") == proc.pid]
                status = mine[0] if mine else None
                if status and all(a["alive"] for a in status["agents"]):
                    break
                time.sleep(0.2)
            else:
                # a group half up serves no one well, and one left behind by a script that gave up holds the port
                # and the cores: stop it (its supervisor stops its agents in order), and say how to give it time
                late = [a["name"] for a in (status or {}).get("agents", []) if not a["alive"]] or ["every agent"]
                _stop_detached(proc, cfg.supervisor.stop_timeout_s * (len(late) + 2))
                fail(f"not every agent was alive within {timeout} s ({', '.join(late)} not yet): stopped the "
                     f"group; give it longer with --timeout N (see {log_dir / 'group.log'})")
            # an agent that is up but not well says so just before its liveliness token, on another key, so the
            # word may reach the supervisor just after it: ask once more, a moment later, to show it
            time.sleep(0.5)
            again = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=1.0)
                     if r.ok and r.data and r.data.get("supervisor_pid") == proc.pid]
            status = again[0] if again else status
        console.print(f"group for robot [bold]{cfg.robot}[/] up (supervisor pid {proc.pid}); "
                      f"logs in {log_dir / 'group.log'}")
        if status:
            _print_ps(status)
        return
    _log_setup(cfg)
    eps = [connect] if connect else (cfg.zenoh.connect if cfg.zenoh.mode == "connect" else None)
    if cfg.zenoh.mode == "connect" and not eps:
        fail("zenoh.mode is 'connect' but zenoh.connect names no endpoint: give one, or --connect tcp/HOST:PORT", 2)
    group = Group(cfg, connect=eps, host=host)
    try:
        group.run(pidfile=pidfile)
    except Exception as exc:  # the router could not open (a port taken since the check, a bad endpoint)
        logging.getLogger("isac.supervisor").error("the group could not start: %s", clean_error(exc))
        fail(f"the group could not start: {clean_error(exc)}", 2 if "listener" in str(exc) else 1)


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
    import errno
    import socket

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


@app.command()
def down(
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
    cols = ["agent", "state", "pid", "restarts", "uptime"] + (
        ["host", "policy", "reads", "writes", "serves"] if wide else ["serves"])
    for col in cols:
        # narrow columns never wrap; the key lists may (only they are long), so the table fits 80 columns
        t.add_column(col, no_wrap=col not in ("reads", "writes", "serves"), overflow="fold")
    for a in status["agents"]:
        row = [a["name"], ("[green]" if a["alive"] else "[red]") + a["state"], str(a["pid"] or "-"),
               str(a["restarts"]), _dur(a["uptime_s"])]
        if wide:
            row += [a.get("host") or "-", f"{a['restart']}/{a['max_restarts']}", ", ".join(a["reads"]),
                    ", ".join(a["writes"]), ", ".join(a["serves"])]
        else:
            row += [", ".join(a["serves"]) or "-"]
        t.add_row(*row)
    # --wide is wide on purpose (as ps -w): the key lists get the room they need, not the terminal's 80 columns
    out = Console(file=console.file, width=max(console.width, 220), soft_wrap=True) if wide else console
    out.print(t)
    for a in status["agents"]:  # up, but not well: said under the table, one line each
        if a.get("problem"):
            console.print(f"[red]{a['name']}: {a['problem']}[/]", highlight=False, soft_wrap=True)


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


@app.command()
def ps(config: ConfigOpt = None, json_: JsonOpt = False,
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


@app.command()
def restart(
    agent: Annotated[str, typer.Argument(help="The agent to restart (as `isac ps` names it)")],
    config: ConfigOpt = None,
) -> None:
    """Restart one agent now, whatever its state: a `failed` one is revived, with its restart budget afresh."""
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
        console.print(f"restarted {agent} (pid {r.data.get('pid') or '-'}, {r.data.get('state')})", highlight=False)


# --- the blackboard -----------------------------------------------------------------------------------
def _abs_key(cfg: Config, keyexpr: str) -> str:
    return keyexpr if keyexpr.startswith(K.ROOT + "/") else f"{K.ROOT}/{cfg.robot}/{keyexpr.lstrip('/')}"


@app.command()
def watch(
    keyexpr: Annotated[str, typer.Argument(help="Key expression, absolute or relative to isac/<robot>/")] = "**",
    config: ConfigOpt = None,
    count: Annotated[int, typer.Option(help="Stop after this many messages (0: never)")] = 0,
    timeout: Annotated[float, typer.Option(help="Stop after this many seconds (0: never)")] = 0.0,
    json_: JsonOpt = False,
) -> None:
    """Print blackboard traffic, decoded (invalid messages are shown with the reason); --json: JSON Lines."""
    cfg = get_config(config)
    import queue as _q

    key = checked_keyexpr(cfg, keyexpr)
    if count < 0 or timeout < 0:
        fail(f"--count and --timeout must be >= 0 (0: no limit); got {count} and {timeout}", 2)

    n = 0
    t_end = time.time() + timeout if timeout else None
    with connected(cfg) as bb:
        bb.subscribe(key)
        try:
            while (not count or n < count) and (t_end is None or time.time() < t_end):
                try:
                    item = bb.inbox.get(timeout=0.2)
                except _q.Empty:
                    continue
                n += 1
                if isinstance(item, Incoming):
                    if json_:
                        print_jsonl({"key": item.key, **item.env.model_dump(mode="json")})
                    else:
                        console.print(f"[cyan]{item.key}[/] [bold]{item.env.kind}[/] from {item.env.source} "
                                      f"#{item.env.seq}: {item.env.payload.model_dump_json()[:300]}", highlight=False,
                                      markup=True)
                elif isinstance(item, BadMessage):
                    if json_:
                        print_jsonl({"key": item.key, "invalid": item.error.reason})
                    else:
                        console.print(f"[red]{item.key} INVALID[/]: {item.error.reason}", highlight=False)
        except KeyboardInterrupt:
            pass


def checked_keyexpr(cfg: Config, keyexpr: str) -> str:
    """``keyexpr`` made absolute, or a one-line refusal (exit 2) saying what a key expression is."""
    import zenoh

    key = _abs_key(cfg, keyexpr)
    try:
        zenoh.KeyExpr(key)
    except Exception as exc:
        why = clean_error(exc).split(": ", 1)[-1]
        fail(f"{keyexpr!r} is not a key expression ({why}): chunks separated by '/', none empty, '*' and '**' "
             f"only as whole chunks; e.g. 'event/**' or 'percept/text'", 2)
    return key


def _parse_message(cfg: Config, text: str) -> tuple[str, bytes]:
    """A full envelope, or a payload with its ``kind`` (the envelope is then added); validated. Returns the
    message's kind and its wire form."""
    try:
        obj = json.loads(text)
    except json.JSONDecodeError as exc:
        raise MessageError(f"not JSON: {exc}") from exc
    if isinstance(obj, dict) and "payload" not in obj and "kind" in obj:
        kind = obj.pop("kind")
        payload = payload_from(kind, obj)
        return kind, encode(make(payload, source="cli", robot=cfg.robot, seq=0))
    env, _ = decode(text)
    return env.kind, text.encode()


def _inject_refusal(key: str, kind: str) -> str | None:
    """Why ``kind`` may not be published on ``key``, or None: one concrete key of the table, of its kinds."""
    chunks = key.split("/")
    if any("*" in c or "$" in c for c in chunks):
        return (f"{key} is a key expression with wildcards (*, **, $*): inject publishes on one concrete key, "
                f"e.g. percept/text")
    spec = K.match(key)
    if spec is None:
        return f"{key} is not a key of the blackboard: `isac docs blackboard` lists them (docs/blackboard.md)"
    if kind not in spec.kinds:
        expected = ", ".join(spec.kinds) if spec.kinds else "no message (it is a liveliness token)"
        return f"a message of kind {kind!r} does not belong on {key} ({spec.name}): it carries {expected}"
    return None


@app.command()
def inject(
    keyexpr: Annotated[str, typer.Argument(help="Key, absolute or relative to isac/<robot>/")],
    message: Annotated[str, typer.Argument(help='JSON: an envelope, or a payload with its kind, e.g. '
                                                '\'{"kind": "text_command", "text": "write six"}\'')],
    config: ConfigOpt = None,
) -> None:
    """Publish one message, validated first (a bad one is refused with the reason)."""
    cfg = get_config(config)
    try:
        kind, data = _parse_message(cfg, message)
    except MessageError as exc:
        fail(f"refused: {exc.reason}", 2)
        return
    refusal = _inject_refusal(_abs_key(cfg, keyexpr), kind)
    if refusal is not None:
        fail(f"refused: {refusal}", 2)
    with connected(cfg) as bb:
        bb.put_raw(_abs_key(cfg, keyexpr), data)
        time.sleep(0.2)  # let the router take it before the session closes
    console.print(f"published on {_abs_key(cfg, keyexpr)}")


@app.command()
def say(
    text: Annotated[Optional[str], typer.Argument(help='What to say, e.g. "Write six"')] = None,
    config: ConfigOpt = None,
    timeout: Annotated[float, typer.Option(help="Seconds to wait for the answer")] = 120.0,
    audio: Annotated[Optional[Path], typer.Option("--audio", help="Say it aloud instead: a WAV file (any rate; "
                                                  "'-': standard input) for the speech agent")] = None,
    json_: JsonOpt = False,
) -> None:
    """Publish a text command percept, as the text perceptual agent would, and print the response.
    With --audio, the speech agent hears the command (docs/speech.md)."""
    if timeout <= 0:
        fail(f"--timeout must be > 0 seconds; got {timeout}", 2)
    if audio is not None:
        if text is not None:
            fail("say either the text or --audio FILE, not both", 2)
        from .speech import say_audio

        say_audio(audio, config, timeout, json_)
        return
    if text is None or not text.strip():
        fail('say what? give the command as text, e.g. isac say "write six"', 2)
    try:
        command = TextCommand(text=text, request_id=uuid.uuid4().hex[:12])
    except ValidationError as exc:
        e = exc.errors()[0]
        fail(f"cannot say that: {'.'.join(map(str, e['loc']))}: {e['msg']}", 2)
    cfg = get_config(config)
    rid = command.request_id
    with connected(cfg) as bb:
        if "goal" not in bb.alive(timeout=1.0):
            # without it nobody takes the text: say so now, not after the whole timeout
            fail(f"robot {cfg.robot}'s group has no goal agent alive (`isac ps`): no one would take {text!r}; "
                 "start the agents of the brain host (isac up --host local) or `isac restart goal`")
        bb.subscribe(bb.pattern("event"))
        bb.subscribe(bb.pattern("error"))
        time.sleep(0.2)
        bb.publish(bb.key("percept.text"), command)
        def response(m: Incoming) -> bool:
            return getattr(m.payload, "request_id", None) == rid and getattr(m.payload, "name", "") == "response"

        taken = []  # the goal agent turned the text into a goal: from then on the executive answers

        def answer(m: Incoming) -> bool:
            if getattr(m.payload, "request_id", None) == rid and getattr(m.payload, "name", "") == "goal":
                taken.append(m)
            lost = (not taken and getattr(m.payload, "name", "") == "agent_exited" and m.env.source == "supervisor"
                    and m.payload.data.get("agent") == "goal")
            return lost or response(m) or (getattr(m.payload, "request_id", None) == rid and m.env.kind == "error")

        try:
            msg = bb.wait_for(answer, timeout)
            if getattr(msg.payload, "name", "") == "agent_exited":
                fail(f"the goal agent exited before it took {text!r}: nothing was done; say it again")
                return
            if msg.env.kind == "error":
                # the agent that failed also answers with a response (what was done before the failure): prefer it
                try:
                    msg = bb.wait_for(response, 2.0)
                except TimeoutError:
                    pass
        except TimeoutError:
            fail(f"no response to {text!r} within {timeout} s")
            return
    p = msg.payload
    if json_:
        print_json(msg.env.model_dump(mode="json"))
    elif msg.env.kind == "error":
        console.print(f"[red]{p.message}[/]", highlight=False)
    else:
        console.print(p.data.get("text", json.dumps(p.data)), highlight=False)
    if msg.env.kind == "error" or not p.data.get("ok", True):
        raise typer.Exit(1)


@docs_app.command("blackboard")
def docs_blackboard(
    out: Annotated[Path, typer.Option(help="Where to write it")] = Path("docs/blackboard.md"),
    check: Annotated[bool, typer.Option(help="Exit 1 if the file differs from the code")] = False,
) -> None:
    """Write docs/blackboard.md from the key table in isac_arch/keys.py (or --check it)."""
    text = K.render_markdown()
    if check:
        if not out.exists() or out.read_text() != text:
            fail(f"{out} is out of date: run `isac docs blackboard`")
        console.print(f"{out} is up to date")
        return
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    console.print(f"wrote {out}")


def _with_agent_table(text: str, table: str) -> str:
    from ..agent import AGENTS_BEGIN, AGENTS_END

    if AGENTS_BEGIN not in text or AGENTS_END not in text:
        raise ValueError(f"the file has no agent table markers ({AGENTS_BEGIN!r} ... {AGENTS_END!r})")
    a, rest = text.split(AGENTS_BEGIN, 1)
    _, b = rest.split(AGENTS_END, 1)
    return a + table + b


@docs_app.command("agents")
def docs_agents(
    out: Annotated[Path, typer.Option(help="The file holding the agent table")] = Path("docs/architecture.md"),
    check: Annotated[bool, typer.Option(help="Exit 1 if the table differs from the code")] = False,
    config: ConfigOpt = None,
) -> None:
    """Rewrite the agent table of docs/architecture.md from the agents' declarations (or --check it)."""
    from ..agent import render_agents_markdown

    try:
        text = out.read_text()
        new = _with_agent_table(text, render_agents_markdown(get_config(config)))
    except (OSError, ValueError) as exc:
        fail(f"{out}: {exc}", 2)
        return
    if check:
        if new != text:
            fail(f"the agent table of {out} is out of date: run `isac docs agents`")
        console.print(f"the agent table of {out} is up to date")
        return
    out.write_text(new)
    console.print(f"wrote the agent table of {out}")


def main() -> None:  # pragma: no cover - console script
    app()


if __name__ == "__main__":
    app()
