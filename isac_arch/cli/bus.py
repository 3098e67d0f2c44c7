"""The blackboard verbs: ``isac watch`` its traffic, ``inject`` one message, ``say`` a command and wait for the
answer."""

from __future__ import annotations

import json
import time
import uuid
from pathlib import Path
from typing import Annotated, Optional

import typer
from pydantic import ValidationError

from .. import keys as K
from ..blackboard import BadMessage, Incoming
from ..config import Config
from ..messages import MessageError, TextCommand, decode, encode, make, payload_from
from .common import (ConfigOpt, JsonOpt, abs_key, checked_keyexpr, connected, console, fail, get_config, print_json,
                     print_jsonl)

__all__ = ["watch_cmd", "inject_cmd", "say_cmd"]


def watch_cmd(
    keyexpr: Annotated[str, typer.Argument(help="Key expression, absolute or relative to isac/<robot>/")] = "**",
    config: ConfigOpt = None,
    count: Annotated[int, typer.Option(help="Stop after this many messages (0: never)")] = 0,
    timeout: Annotated[float, typer.Option(help="Stop after this many seconds (0: never)")] = 0.0,
    json_: JsonOpt = False,
) -> None:
    """Print blackboard traffic, decoded (invalid messages are shown with the reason); --json: JSON Lines.
    A sensor stream the key expression takes is demanded at its full rate while watching."""
    cfg = get_config(config)
    import queue as _q

    key = checked_keyexpr(cfg, keyexpr)
    if count < 0 or timeout < 0:
        fail(f"--count and --timeout must be >= 0 (0: no limit); got {count} and {timeout}", 2)

    n = 0
    t_end = time.time() + timeout if timeout else None
    with connected(cfg) as bb:
        bb.subscribe(key)
        for stream in K.on_demand_streams(cfg.robot, key):
            bb.want(stream)  # released when the connection closes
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
        return K.unknown_key(key) or (f"{key} is not a key of the blackboard: `isac docs blackboard` lists them "
                                      "(docs/blackboard.md)")
    if kind not in spec.kinds:
        expected = ", ".join(spec.kinds) if spec.kinds else "no message (it is a liveliness token)"
        return f"a message of kind {kind!r} does not belong on {key} ({spec.name}): it carries {expected}"
    return None


def _login_refusal(cfg: Config, key: str, data: bytes) -> str | None:
    """Why the operator's login (the CLI's, with the group's credential) may not publish ``data`` on ``key``:
    the router drops it on a key agents own, and the agents drop an envelope claiming one of them."""
    from ..credential import OPERATOR_KEYS, SUPERVISOR, CredentialError, Login, load_credential

    if cfg.zenoh.auth.mode != "group":
        return None
    try:
        login = load_credential(cfg)
    except CredentialError:
        login = None  # the connection says why, in one line
    if isinstance(login, Login) and login.login == "observer":
        return "this host holds the observer's login, which publishes nothing: the router would drop it"
    spec = K.match(key)
    if spec is not None and spec.name not in OPERATOR_KEYS:
        return (f"{key} ({spec.name}) is not a key the operator's login publishes (it publishes "
                f"{', '.join(OPERATOR_KEYS)}): the router would drop it; the agents' own keys are theirs")
    env, _ = decode(data)
    if env.source in cfg.enabled_agents() or env.source == SUPERVISOR:
        return (f"the envelope claims source {env.source!r}, one of the group's own: the operator's login cannot "
                "speak for it (every agent drops it); leave the source out, or give your own")
    return None


def inject_cmd(
    keyexpr: Annotated[str, typer.Argument(help="Key, absolute or relative to isac/<robot>/")],
    message: Annotated[str, typer.Argument(help='JSON: an envelope, or a payload with its kind, e.g. '
                                                '\'{"kind": "text_command", "text": "write six"}\'')],
    config: ConfigOpt = None,
) -> None:
    """Publish one message, validated first (a bad one is refused with the reason)."""
    cfg = get_config(config)
    from ..blackboard import expect_group_joints

    expect_group_joints(cfg)  # a joint vector of another length than the body's is refused here, not by the arm
    try:
        kind, data = _parse_message(cfg, message)
    except MessageError as exc:
        fail(f"refused: {exc.reason}", 2)
        return
    refusal = _inject_refusal(abs_key(cfg, keyexpr), kind) or _login_refusal(cfg, abs_key(cfg, keyexpr), data)
    if refusal is not None:
        fail(f"refused: {refusal}", 2)
    with connected(cfg) as bb:
        bb.put_raw(abs_key(cfg, keyexpr), data)
        time.sleep(0.2)  # let the router take it before the session closes
    console.print(f"published on {abs_key(cfg, keyexpr)}")


def say_cmd(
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
