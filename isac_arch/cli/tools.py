"""``isac logs``, ``isac topics``, ``isac call``: the group as ROS 2 and dora users look at one (``ros2 topic
list/hz/bw``, ``ros2 service call``, ``dora logs``; ``rqt_graph`` is ``isac graph``, in :mod:`.graph`)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from pydantic import ValidationError
from rich.table import Table

from .. import keys as K
from ..blackboard import QueryFailed, _source_of
from ..config import Config
from .common import (ConfigOpt, JsonOpt, check_out_file, checked_keyexpr, client_endpoints, connected, console, fail,
                     get_config, print_json, reachable)

__all__ = ["logs_cmd", "topics_cmd", "call_cmd", "op_schema"]


# --- isac logs --------------------------------------------------------------------------------------------
def logs_cmd(
    agent: Annotated[Optional[str], typer.Argument(help="One agent (or 'supervisor'); default: all, merged")] = None,
    follow: Annotated[bool, typer.Option("--follow", "-f", help="Keep printing what is written, as it comes")] = False,
    lines: Annotated[int, typer.Option("--lines", "-n", help="Print the last N records first (0: none, as "
                                                          "tail -n 0)")] = 100,
    all_: Annotated[bool, typer.Option("--all", help="Print every record kept (the rotated files' too)")] = False,
    req: Annotated[Optional[str], typer.Option("--req", help="Only the work done for one command, across agents: "
                                                             "its id, as the lines say it ([req ID]); 'last': "
                                                             "the latest command's")] = None,
    config: ConfigOpt = None,
) -> None:
    """The group's logs: one agent's (its own rotated file), or every process's merged in time order; with
    --req, the lines of one command only (what each agent did for it), with -f as they come."""
    from ..logs import follow as follow_files
    from ..logs import for_request, last_request, log_dir, log_files, merged

    if lines < 0:
        fail(f"--lines must be >= 0 (--all prints everything); got {lines}", 2)
    cfg = get_config(config)
    files = log_files(cfg)
    known = ["supervisor", *cfg.agents]
    if agent is not None:
        if agent not in files:
            if agent not in known:
                fail(f"no agent {agent!r} in robot {cfg.robot}'s config: its agents are {', '.join(cfg.agents)} "
                     "(and 'supervisor')", 2)
            fail(f"no log of {agent} in {log_dir(cfg)} yet: it has not run with this data dir "
                 f"(paths.data_dir, from {cfg.origin('paths.data_dir')})")
        files = {agent: files[agent]}
    elif not files:
        fail(f"no logs in {log_dir(cfg)} (paths.data_dir, from {cfg.origin('paths.data_dir')}): no group ran with "
             "this data dir; run from the group's folder, or name it with --config/--robot/--port")
    recs = merged(files)
    if req is not None:
        if req == "last":
            req = last_request(recs)
            if req is None:
                fail(f"no command's work is logged in {log_dir(cfg)} yet: no line says [req ID]")
        elif not req.strip() or any(c in req for c in "[] \n"):
            fail(f"--req wants a command's id, as a line says it ([req ID]), or 'last'; got {req!r}", 2)
        recs = for_request(recs, req)
        if not recs and not follow:
            fail(f"no line of {', '.join(files) if agent else 'the group'} says [req {req}] (in {log_dir(cfg)}): "
                 "`isac logs` shows the ids of the commands done")
    for r in recs if all_ or req is not None else recs[len(recs) - lines:] if lines else []:
        sys.stdout.write(r.text + "\n")
    sys.stdout.flush()
    if follow:
        lines_of = follow_files(files) if req is None else for_request(follow_files(files), req)
        try:
            for line in lines_of:
                sys.stdout.write(line + "\n")
                sys.stdout.flush()
        except KeyboardInterrupt:
            pass


# --- isac topics ------------------------------------------------------------------------------------------
class _Counter:
    """Per key: messages, bytes, first and last arrival, publishers (from the frame's header, not decoded)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.keys: dict[str, list[Any]] = {}

    def on_sample(self, sample: Any) -> None:
        # Zenoh's thread: count and return, nothing else
        raw = sample.payload.to_bytes()
        now = time.monotonic()
        src = _source_of(raw).decode("utf-8", "replace")
        with self.lock:
            e = self.keys.get(str(sample.key_expr))
            if e is None:
                self.keys[str(sample.key_expr)] = [1, len(raw), now, now, {src}]
            else:
                e[0] += 1
                e[1] += len(raw)
                e[3] = now
                e[4].add(src)


def topics_cmd(
    duration: Annotated[float, typer.Option("--duration", "-d", help="Seconds to listen")] = 2.0,
    keyexpr: Annotated[str, typer.Argument(help="Which keys, relative to isac/<robot>/")] = "**",
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Live keys: who publishes each, its rate (Hz) and bandwidth, measured over --duration seconds."""
    if not duration > 0:
        fail(f"--duration must be > 0 seconds; got {duration}", 2)
    cfg = get_config(config)
    key = checked_keyexpr(cfg, keyexpr)
    c = _Counter()
    with connected(cfg) as bb:
        sub = bb.session.declare_subscriber(key, c.on_sample)
        t0 = time.monotonic()
        time.sleep(duration)
        sub.undeclare()
        span = time.monotonic() - t0
    prefix = f"{K.ROOT}/{cfg.robot}/"
    rows = []
    with c.lock:
        for k, (n, nbytes, first, last, srcs) in sorted(c.keys.items()):
            spec = K.match(k)
            # the rate between first and last message (as ros2 topic hz): a window's edges do not count
            hz = (n - 1) / (last - first) if n > 1 and last > first else None
            rows.append({"key": k[len(prefix):] if k.startswith(prefix) else k, "name": spec.name if spec else None,
                         "publishers": sorted(srcs), "messages": n, "rate_hz": None if hz is None else round(hz, 1),
                         "bandwidth_Bps": round(nbytes / span, 1), "mean_size_B": round(nbytes / n, 1)})
    if json_:
        print_json({"robot": cfg.robot, "duration_s": round(span, 3), "keys": rows})
        return
    t = Table(title=f"robot {cfg.robot} · {len(rows)} live keys over {span:.1f} s", title_justify="left")
    for col, j in (("key", "left"), ("publisher", "left"), ("msgs", "right"), ("rate", "right"), ("bandwidth", "right")):
        t.add_column(col, justify=j, overflow="fold")
    for r in rows:
        t.add_row(r["key"], ", ".join(r["publishers"]), str(r["messages"]),
                  "-" if r["rate_hz"] is None else f"{r['rate_hz']:.1f} Hz", _bytes(r["bandwidth_Bps"]) + "/s")
    console.print(t)
    if not rows:
        console.print(f"nothing was published on {key} in {span:.1f} s", highlight=False)


def _bytes(n: float) -> str:
    for unit in ("B", "kB", "MB"):
        if n < 1000 or unit == "MB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n:.1f} MB"


# --- isac call --------------------------------------------------------------------------------------------
GROUP_OPS = {"ps": None, "restart": "agent", "stop": None}


def _served_key(cfg: Config, agent: str) -> tuple[str, Any]:
    """The key name ``agent`` serves and its class (None for the supervisor, ``group``); exit 2 if unknown."""
    from ..agent import load_agent_class

    if agent in ("group", "supervisor"):
        return "group.query", None
    acfg = cfg.agents.get(agent)
    if acfg is None:
        fail(f"no agent {agent!r} in robot {cfg.robot}'s config: its agents are {', '.join(cfg.agents)} "
             "(and 'group', the supervisor)", 2)
    try:
        cls = load_agent_class(acfg.module)
    except (ImportError, TypeError) as exc:
        fail(str(exc), 2)
    if not cls.serves:
        fail(f"{agent} serves no queries (it only publishes and subscribes): see `isac topics`", 2)
    return cls.serves[0], cls


def op_schema(cls: Any, op: str) -> dict[str, Any] | None:
    """The arguments of ``cls``'s operation ``op``, name -> its JSON schema (``required`` said in each): from
    its typed model (``op_args``), else from the table it checks them with (the memory agents' ``arg_table``);
    ``ping`` takes none. None only for an operation that declares its arguments nowhere."""
    model = cls.op_args.get(op)
    if model is not None:
        schema = model.model_json_schema()
        needed = set(schema.get("required", []))
        return {n: {**p, "required": n in needed} for n, p in schema.get("properties", {}).items()}
    table = getattr(cls, "arg_table", {}).get(op)
    if table is not None:
        out = {}
        for n, a in table.items():
            out[n] = {"expected": a.expected, "required": a.required}
            if a.choices is not None:
                out[n]["enum"] = list(a.choices)
            if not a.required and a.default is not None:
                out[n]["default"] = a.default
        return out
    return {} if op == "ping" else None


def call_cmd(
    agent: Annotated[str, typer.Argument(help="The agent to ask (as `isac ps` names it), or 'group'")],
    op: Annotated[str, typer.Argument(help="Its operation, e.g. ping, state, query, items (see --list)")] = "",
    args: Annotated[str, typer.Argument(metavar="[ARGS-JSON]", help="The operation's arguments, a JSON object")] = "{}",
    list_: Annotated[bool, typer.Option("--list", help="The agent's operations and their arguments")] = False,
    timeout: Annotated[float, typer.Option(help="Seconds to wait for the answer")] = 10.0,
    config: ConfigOpt = None,
) -> None:
    """Any query operation of an agent (``ros2 service call``): the arguments are checked against the
    operation's typed model before anything is sent; the answer is printed as JSON."""
    cfg = get_config(config)
    key_name, cls = _served_key(cfg, agent)
    # `op_args` is the table of argument models, not an operation, though its name says op_
    ops = sorted(GROUP_OPS) if cls is None else [o for o in cls.ops() if callable(getattr(cls, f"op_{o}"))]
    if list_ or not op:
        out = {o: ({"agent": {"type": "string", "required": True}} if GROUP_OPS[o] else {}) if cls is None
               else op_schema(cls, o) for o in ops}
        print_json({"agent": agent, "key": K.spelling(key_name), "ops": out})
        if not op and not list_:
            fail(f"say which operation: isac call {agent} OP [ARGS-JSON] (the list above)", 2)
        return
    if op not in ops:
        fail(f"{agent} has no operation {op!r}: it has {', '.join(ops)}", 2)
    try:
        a = json.loads(args)
    except json.JSONDecodeError as exc:
        fail(f"ARGS-JSON is not JSON ({exc.msg} at character {exc.pos}): give an object, e.g. '{{\"id\": \"ep-000001\"}}'", 2)
    if not isinstance(a, dict):
        fail(f"ARGS-JSON must be a JSON object of named arguments, got {type(a).__name__}", 2)
    model = None if cls is None else cls.op_args.get(op)
    if model is not None:
        try:
            a = model.model_validate(a).model_dump(mode="json", exclude_unset=True)
        except ValidationError as exc:
            what = "; ".join(f"{'.'.join(map(str, e['loc'])) or '<args>'}: {e['msg']}" for e in exc.errors()[:4])
            fail(f"{agent}.{op}: bad arguments: {what} (isac call {agent} --list)", 2)
    if not timeout > 0:
        fail(f"--timeout must be > 0 seconds; got {timeout}", 2)
    with connected(cfg) as bb:
        try:
            r = bb.request(bb.key(key_name), op, a, timeout=timeout)
        except QueryFailed as exc:
            fail(str(exc))
    if not r.ok:
        fail(f"{agent}.{op}: {r.error}")
    out: dict[str, Any] = {"ok": True, "data": r.data}
    if r.arrays:  # described, not dumped: `isac memory export` writes arrays
        out["arrays"] = {k: {"dtype": v.dtype, "shape": list(v.shape)} for k, v in r.arrays.items()}
    print_json(out)
