"""The blackboard's key space: one table, from which ``docs/blackboard.md`` is generated.

Every key lives under a robot namespace, ``isac/<robot>/...``, so several robots share one Zenoh network.
``KEYS`` is the single source of truth: agents declare what they read and write by naming entries of it,
``isac ps`` shows those declarations, and a test checks ``docs/blackboard.md`` against :func:`render_markdown`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["ROOT", "KeySpec", "KEYS", "key", "match", "pattern", "spec", "on_demand_streams", "render_markdown",
           "normalise", "spelling", "is_query", "unknown_key"]

ROOT = "isac"


@dataclass(frozen=True)
class KeySpec:
    name: str
    #: relative to ``isac/<robot>/``; ``{x}`` parts are filled by :func:`key`, ``*`` in patterns
    path: str
    style: str  # "pub/sub" or "query" (a Zenoh queryable answering ``get``) or "liveliness"
    kinds: tuple[str, ...]
    doc: str
    #: Zenoh priority its publications are sent with ("real_time", "interactive_high", "data_high", "data"):
    #: what keeps the arm safe overtakes bulk traffic on every link, a flood included
    priority: str = "data"
    #: a stream its publisher sends at full rate only while someone declares a demand for it (a ``demand``
    #: liveliness token, :meth:`isac_arch.blackboard.Blackboard.want`), decimated otherwise
    on_demand: bool = False


KEYS: tuple[KeySpec, ...] = (
    KeySpec("percept.joint_state", "percept/joint_state", "pub/sub", ("joint_state",),
            "Encoder percept: six joint angles (rad) and their sample time, from the encoder perceptual agent."),
    KeySpec("percept.force", "percept/force", "pub/sub", ("force",),
            "Wrist force-torque and tool-tip contact percept.",
            priority="real_time"),
    KeySpec("percept.text", "percept/text", "pub/sub", ("text_command", "spoken_command"),
            "A typed or spoken command, from the text perceptual agent (or `isac say`); a spoken one, from the "
            "speech agent, carries its confidence and runners-up."),
    KeySpec("percept.audio", "percept/audio", "pub/sub", ("audio_chunk",),
            "Sound: mono 16-bit PCM chunks of a stream (`isac say --audio`, `isac listen`), for the speech "
            "perceptual agent."),
    KeySpec("sensor.joint_state", "sensor/joint_state", "pub/sub", ("joint_state",),
            "Raw encoder stream, from the actuator: at the control rate while someone demands it (`demand`: an "
            "execution, a demonstration, `isac record`, `isac watch`), else at its rest rate (5 Hz).",
            priority="data_high", on_demand=True),
    KeySpec("sensor.force", "sensor/force", "pub/sub", ("force",),
            "Raw force/contact stream, from the actuator: at the control rate while demanded, like "
            "`sensor.joint_state`, else at its rest rate.",
            priority="data_high", on_demand=True),
    KeySpec("marks", "marks/{observer}", "pub/sub", ("marks",),
            "What an observer of the actuator saw the tool leave on the work surface, as it is laid: new runs "
            "and points since the last message, at most `marks_hz` (10 Hz) while they come (`isac view`)."),
    KeySpec("plan.path", "plan/path", "pub/sub", ("plan_path",),
            "The tool's path of each plan the executive hands to the routine loop, decimated (`isac view`)."),
    KeySpec("plan.latent", "plan/latent", "pub/sub", ("plan_latent",),
            "The latent trajectories of the motion model behind each plan the executive hands to the routine "
            "loop, when its skill gives them, decimated (`isac view`)."),
    KeySpec("executive.state", "executive/state", "pub/sub", ("executive_state",),
            "The central executive's state (idle, retrieving, planning, ...), said at each change (`isac view`)."),
    KeySpec("cmd.actuator", "cmd/actuator", "pub/sub", ("setpoint",),
            "Joint position setpoints for the actuator agent.",
            priority="data_high"),
    KeySpec("cmd.control", "cmd/control/{agent}", "pub/sub", ("control",),
            "Non-setpoint commands to one agent (reset after an emergency stop, home, stop).",
            priority="real_time"),
    KeySpec("stm.query", "stm/query", "query", ("request", "reply"),
            "Short-term memory (Sensory EgoSphere): percepts by direction, time window and kind."),
    KeySpec("stm.registered", "stm/registered", "pub/sub", ("event",),
            "A percept was registered on the Sensory EgoSphere (node, salience)."),
    KeySpec("wms.query", "wms/query", "query", ("request", "reply"),
            "Working memory: put/get/list/remove task chunks (goal, retrieved model, plan)."),
    KeySpec("wms.changed", "wms/changed", "pub/sub", ("event",),
            "Working memory changed: a chunk was put, evicted or removed."),
    KeySpec("ltm.query", "ltm/query", "query", ("request", "reply"),
            "Long-term memory (procedural, semantic, episodic): the LTM agent is the only one that writes it."),
    KeySpec("ltm.changed", "ltm/changed", "pub/sub", ("event",),
            "An LTM entry was stored, relabelled or removed."),
    KeySpec("skills.query", "skills/query", "query", ("request", "reply"),
            "Installed skills, their lexicon, learning and planning (answered by the central executive)."),
    KeySpec("rehearsal.query", "rehearsal/query", "query", ("request", "reply"),
            "Internal rehearsal: try a plan in a private copy of the simulation before the arm moves."),
    KeySpec("routine.query", "routine/query", "query", ("request", "reply"),
            "The routine loop: execute a planned trajectory by tracking it at the control rate; abort; state."),
    KeySpec("goal.query", "goal/query", "query", ("request", "reply"),
            "The goal agent: parse a command with the lexicon without acting on it."),
    KeySpec("speech.query", "speech/query", "query", ("request", "reply"),
            "The speech agent: more hypotheses of a recent utterance, by more listeners, when the first were "
            "refused (the goal agent asks after a no)."),
    KeySpec("executive.query", "executive/query", "query", ("request", "reply"),
            "The central executive: state, current task."),
    KeySpec("actuator.query", "actuator/query", "query", ("request", "reply"),
            "The actuator: state, its observers (`observe`), kinesthetic teaching (`teach`, `teachers`), render, reset."),
    KeySpec("group.query", "group/query", "query", ("request", "reply"),
            "The supervisor: every configured agent with state, pid, restarts, uptime, declared keys."),
    KeySpec("event", "event/{name}", "pub/sub", ("event",),
            "Events: `estop`, `episode_stored`, `model_learned`, `label_needed`, `command_done`, `response`, ...",
            priority="interactive_high"),
    KeySpec("error", "error/{agent}", "pub/sub", ("error",),
            "Errors an agent met and survived (bad message, unknown word, failed rehearsal, ...)."),
    KeySpec("alive", "alive/{agent}", "liveliness", (),
            "Liveliness token: present while the agent's session is up."),
    KeySpec("demand", "demand/{stream}/{who}", "liveliness", (),
            "Liveliness token: `who` consumes the stream named `stream` (e.g. `sensor.joint_state`) and wants it "
            "at its full rate (`Blackboard.want`); its publisher counts them."),
)

_BY_NAME = {k.name: k for k in KEYS}


def spec(name: str) -> KeySpec:
    try:
        return _BY_NAME[name]
    except KeyError:
        raise KeyError(f"unknown key name {name!r}: expected one of {sorted(_BY_NAME)}") from None


def key(robot: str, name: str, /, **parts: str) -> str:
    """The concrete key for ``name`` under ``robot``, e.g. ``key("isac", "error", agent="ltm")``."""
    path = spec(name).path
    try:
        return f"{ROOT}/{robot}/" + path.format(**parts)
    except KeyError as exc:
        raise KeyError(f"key {name!r} ({path}) needs the part {exc.args[0]!r}") from None


def match(key: str) -> KeySpec | None:
    """The entry of ``KEYS`` a concrete key ``isac/<robot>/...`` is an instance of (None: not a blackboard key);
    a ``{x}`` part matches one chunk."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT or not parts[1]:
        return None
    rel = parts[2:]
    for k in KEYS:
        want = k.path.split("/")
        if len(want) == len(rel) and all(w == r or (w.startswith("{") and r) for w, r in zip(want, rel)):
            return k
    return None


def pattern(robot: str, name: str) -> str:
    """The key expression matching every key of ``name`` (``{x}`` parts become ``*``)."""
    path = spec(name).path
    import re

    return f"{ROOT}/{robot}/" + re.sub(r"\{[a-z_]+\}", "*", path)


def on_demand_streams(robot: str, keyexpr: str) -> list[str]:
    """The names of the on-demand streams (``KeySpec.on_demand``) whose keys ``keyexpr`` matches some of: what a
    subscriber on ``keyexpr`` wants at full rate (``isac watch``, ``isac record``)."""
    import zenoh

    ke = zenoh.KeyExpr(keyexpr)
    return [k.name for k in KEYS if k.on_demand and ke.intersects(zenoh.KeyExpr(pattern(robot, k.name)))]


def spelling(name: str) -> str:
    """How a key of ``KEYS`` is written on the wire, relative to ``isac/<robot>/``: its path, ``{x}`` parts as
    ``*`` (``sensor.force`` -> ``sensor/force``, ``cmd.control`` -> ``cmd/control/*``). What ``isac ps --wide`` and
    ``isac graph`` show, so that a key they show can be given as it is to ``watch``, ``topics``, ``record``.
    A name that is no key of the table is returned as it is."""
    import re

    return re.sub(r"\{[a-z_]+\}", "*", _BY_NAME[name].path) if name in _BY_NAME else name


def is_query(name: str) -> bool:
    """Is ``name`` a key of the table answered as a query (a Zenoh queryable)?"""
    return name in _BY_NAME and _BY_NAME[name].style == "query"


def normalise(keyexpr: str) -> str:
    """``keyexpr`` in the one spelling of the wire: a key named as in ``KEYS`` (``sensor.force``,
    ``cmd.control/actuator``) becomes its path (``sensor/force``, ``cmd/control/actuator``); a path is left as it
    is. Only the first chunk of the key (after ``isac/<robot>/``, when absolute) is a key's name: a later chunk may
    hold a dot of its own (``demand/sensor.joint_state/cli``). A bare name whose path has parts (``event``) takes
    them all (``event/*``)."""
    chunks = keyexpr.split("/")
    lead = 2 if len(chunks) > 2 and chunks[0] == ROOT else 0
    head = chunks[lead] if len(chunks) > lead else ""
    if head not in _BY_NAME or head == spec(head).path:
        return keyexpr
    path = spec(head).path.split("/")
    fixed = [c for c in path if not c.startswith("{")]
    rest = chunks[lead + 1:]
    if not rest:
        rest = ["*" for c in path if c.startswith("{")]
    return "/".join([*chunks[:lead], *fixed, *rest])


def unknown_key(keyexpr: str) -> str | None:
    """Why the absolute key expression ``keyexpr`` (``isac/<robot>/...``, normalised) can name no key of the
    blackboard, with the keys it is close to; None when it matches some (or is not under ``isac/``: another's)."""
    import difflib

    import zenoh

    chunks = keyexpr.split("/")
    if len(chunks) < 3 or chunks[0] != ROOT or chunks[1] in ("**",):
        return None
    robot, rel = chunks[1], "/".join(chunks[2:])
    ke = zenoh.KeyExpr(keyexpr)
    if any(ke.intersects(zenoh.KeyExpr(f"{ROOT}/{robot}/" + spelling(k.name))) for k in KEYS):
        return None
    known = sorted({spelling(k.name) for k in KEYS})
    close = difflib.get_close_matches(rel, known, n=3, cutoff=0.5)
    if not close:  # a key of the right family, if its first chunk is one's
        close = [k for k in known if k.split("/")[0] == rel.split("/")[0]][:3]
    hint = f": did you mean {' or '.join(close)}?" if close else ""
    shown = rel if len(rel) <= 120 else f"{rel[:120]}… ({len(rel)} characters)"
    return f"no key of the blackboard is {shown!r}{hint} (`isac docs blackboard` lists them; '**' is every key)"


def render_markdown() -> str:
    lines = [
        "# The blackboard's key space",
        "",
        "Generated from `isac_arch/keys.py` by `isac docs blackboard`; a test fails if this file drifts.",
        "Every key is under `isac/<robot>/`. Every payload is an envelope of `isac_arch/messages.py`",
        "(kind, schema version `v`, source agent, robot, time `t`, sequence number `seq`, payload).",
        "Queries (`style = query`) are Zenoh queryables: send a `request` envelope as the query payload,",
        "get a `reply` envelope back.",
        "Envelopes are JSON, except the sensor samples (`joint_state`, `force`): their publishers send them as",
        "fixed-layout binary frames (`_encode_binary` in `messages.py`), checked as strictly as the JSON; `decode`",
        "accepts both forms of them, so a hand-written JSON percept still works. Read any key with `isac watch`.",
        "Publications go with the key's Zenoh priority: what keeps the arm safe overtakes bulk traffic on every",
        "link, a flood included. The router forwards at most ten messages a control step on `cmd/actuator` and",
        "each `cmd/control/<agent>` (see `docs/architecture.md`, bounded intake).",
        "",
        "| name | key | style | kinds | priority | meaning |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k in KEYS:
        kinds = ", ".join(f"`{x}`" for x in k.kinds) or "—"
        prio = k.priority.replace("_", " ") if k.style == "pub/sub" else "—"
        lines.append(f"| `{k.name}` | `isac/<robot>/{k.path}` | {k.style} | {kinds} | {prio} | {k.doc} |")
    return "\n".join(lines) + "\n"
