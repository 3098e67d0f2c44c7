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
from rich.table import Table

from .. import keys as K
from ..blackboard import BadMessage, Incoming
from ..config import Config
from ..messages import MessageError, TextCommand, decode, encode, make, payload_from
from .common import ConfigOpt, JsonOpt, connected, console, err_console, fail, get_config, print_json

app = typer.Typer(
    name="isac",
    help="isac-arch: the ISAC cognitive architecture on a Zenoh blackboard, with a simulated arm.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)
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
    e.g. the writing skill's ``isac demo``. A broken one is skipped with a log line."""
    from importlib.metadata import entry_points

    for ep in entry_points(group="isac_arch.commands"):
        try:
            obj = ep.load()
            if isinstance(obj, typer.Typer):  # a group of verbs a skill ships
                app.add_typer(obj, name=ep.name)
            else:
                app.command(ep.name)(obj)
        except Exception as exc:  # a broken skill must not take the CLI down
            logging.getLogger("isac.cli").error("command %s = %s cannot be loaded: %s", ep.name, ep.value, exc)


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
    cfg = get_config(config)
    timeout = cfg.supervisor.start_timeout_s if timeout is None else timeout
    from ..config import ConfigError
    from ..params import check_agents
    from ..supervisor import TOKEN_ENV, Group, pidfile_path, trusted_pid

    try:  # here too, not only in the group: a detached group's refusal would be in its log, not on screen
        check_agents(cfg, host=host, load=True)
    except (ConfigError, ImportError, TypeError) as exc:
        fail(f"{cfg.source}: {exc}", 2)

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
    if detach:
        log_dir = cfg.data_path("logs")
        log_dir.mkdir(parents=True, exist_ok=True)
        args = [sys.executable, "-m", "isac_arch.cli.main", "up", "--timeout", str(timeout)]
        if config:
            args += ["--config", str(config)]
        if connect:
            args += ["--connect", connect]
        if host:
            args += ["--host", host]
        logf = open(log_dir / "group.log", "ab")
        proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=logf, stderr=logf, start_new_session=True,
                                env={**os.environ, TOKEN_ENV: uuid.uuid4().hex})
        deadline = time.time() + timeout
        status = None
        with connected(cfg, connect=[connect] if connect else (cfg.zenoh.connect if cfg.zenoh.mode == "connect"
                                                               else None)) as bb:
            while time.time() < deadline:
                if proc.poll() is not None:
                    fail(f"the group exited with {proc.returncode} while starting; see {log_dir / 'group.log'}")
                # several supervisors may answer (one per host): wait for this one, the process just started
                mine = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=1.0)
                        if r.ok and r.data and r.data.get("supervisor_pid") == proc.pid]
                status = mine[0] if mine else None
                if status and all(a["alive"] for a in status["agents"]):
                    break
                time.sleep(0.2)
            else:
                fail(f"not every agent was alive within {timeout} s; see {log_dir / 'group.log'} "
                     "(the group keeps running: `isac ps`, `isac down`)")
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
    group.run(pidfile=pidfile)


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


def _print_ps(status: dict) -> None:
    t = Table(title=f"robot {status['robot']} · supervisor {_where(status)}")
    for col in ("agent", "state", "pid", "restarts", "uptime", "policy", "reads", "writes", "serves"):
        t.add_column(col)
    for a in status["agents"]:
        t.add_row(a["name"], ("[green]" if a["alive"] else "[red]") + a["state"], str(a["pid"] or "-"),
                  str(a["restarts"]), f"{a['uptime_s']:.0f}s", f"{a['restart']}/{a['max_restarts']}",
                  ", ".join(a["reads"]), ", ".join(a["writes"]), ", ".join(a["serves"]))
    console.print(t)
    for a in status["agents"]:  # up, but not well: said under the table, one line each
        if a.get("problem"):
            console.print(f"[red]{a['name']}: {a['problem']}[/]", highlight=False, soft_wrap=True)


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
def ps(config: ConfigOpt = None, json_: JsonOpt = False) -> None:
    """Every agent of every supervisor of this robot: state, pid, restarts, uptime and declared keys."""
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
    for r in replies:
        _print_ps(r.data)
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
    """Print blackboard traffic, decoded (invalid messages are shown with the reason)."""
    cfg = get_config(config)
    import queue as _q

    n = 0
    t_end = time.time() + timeout if timeout else None
    with connected(cfg) as bb:
        bb.subscribe(_abs_key(cfg, keyexpr))
        try:
            while (not count or n < count) and (t_end is None or time.time() < t_end):
                try:
                    item = bb.inbox.get(timeout=0.2)
                except _q.Empty:
                    continue
                n += 1
                if isinstance(item, Incoming):
                    if json_:
                        print_json({"key": item.key, **item.env.model_dump(mode="json")})
                    else:
                        console.print(f"[cyan]{item.key}[/] [bold]{item.env.kind}[/] from {item.env.source} "
                                      f"#{item.env.seq}: {item.env.payload.model_dump_json()[:300]}", highlight=False)
                elif isinstance(item, BadMessage):
                    console.print(f"[red]{item.key} INVALID[/]: {item.error.reason}", highlight=False)
        except KeyboardInterrupt:
            pass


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
    text: Annotated[str, typer.Argument(help='What to say, e.g. "Write six"')],
    config: ConfigOpt = None,
    timeout: Annotated[float, typer.Option(help="Seconds to wait for the answer")] = 120.0,
    json_: JsonOpt = False,
) -> None:
    """Publish a text command percept, as the text perceptual agent would, and print the response."""
    cfg = get_config(config)
    rid = uuid.uuid4().hex[:12]
    with connected(cfg) as bb:
        bb.subscribe(bb.pattern("event"))
        bb.subscribe(bb.pattern("error"))
        time.sleep(0.2)
        bb.publish(bb.key("percept.text"), TextCommand(text=text, request_id=rid))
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
