"""The blackboard: a thin, validated layer over one Zenoh session.

Rules it enforces (from zenoh-python's issue tracker): a Zenoh callback never blocks and never calls Zenoh;
it hands the sample to a queue. Sessions are closed explicitly (:meth:`Blackboard.close`, or ``with``): an
open session can hang interpreter exit.

Every publication and reply is sent with congestion control BLOCK. Zenoh's default for a put is DROP: when
a link's queue stays full for about a millisecond (a burst of 500 Hz sensor samples on a loaded 2-core
machine is enough), the message is silently lost: a lost ``teach_finished`` is a demonstration never
stored, a lost ``response`` a teacher left waiting. Nothing on the blackboard may be lost silently, so a fast
publisher waits for a slow subscriber instead. Order is kept per key only (see ``docs/architecture.md``).

An envelope's ``source`` is held to its login (:class:`SourceCheck`, :mod:`isac_arch.credential`): what the
group's own logins publish on the keys the operator's login may publish too is sealed (the seal in the
sample's Zenoh attachment), and an agent's inbox drops an envelope that claims the name of one of the group's
agents unless it is on a key that agent declares it writes and, there, sealed.
"""

from __future__ import annotations

import itertools
import json
import logging
import queue
import threading
import time
import uuid
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

import zenoh

from . import keys as K
from .body.spec import BodyError, load_body
from .config import Config, ZenohConfig
from .credential import Seal, envelope_seal, source_rules, zenoh_settings
from .messages import (
    Envelope,
    ErrorEvent,
    MessageError,
    Payload,
    Reply,
    Request,
    decode,
    encode_payload,
    expect_joints,
)

_BLOCK = zenoh.CongestionControl.BLOCK
_PRIORITY = {"real_time": zenoh.Priority.REAL_TIME, "interactive_high": zenoh.Priority.INTERACTIVE_HIGH,
             "data_high": zenoh.Priority.DATA_HIGH, "data": zenoh.Priority.DATA}

__all__ = [
    "zenoh_config",
    "open_session",
    "Incoming",
    "BadMessage",
    "QueryIn",
    "ReplyIn",
    "Blackboard",
    "QueryFailed",
    "NotDeclared",
    "Inbox",
    "Dropped",
    "Want",
    "DemandChange",
    "SourceCheck",
]

log = logging.getLogger("isac.blackboard")


def zenoh_config(zc: ZenohConfig, *, role: str, connect: list[str] | None = None,
                 settings: dict[str, Any] | None = None) -> zenoh.Config:
    """A ``zenoh.Config`` for the group's router (``role='router'``) or an agent/CLI client.

    Clients connect to the router only (mode client): traffic between agents goes through the router
    inside the group, and multicast scouting is off unless configured, so nothing leaves loopback by default.
    ``settings`` (json5 path -> value) are inserted last: the group credential's authentication and access
    control (:func:`isac_arch.credential.zenoh_settings`), which need the whole config: :func:`open_session`
    passes them, a bare ``zenoh_config`` in mode 'group' has none.
    """
    c = zenoh.Config()
    c.insert_json5("mode", json.dumps("router" if role == "router" else "client"))
    c.insert_json5("scouting/multicast/enabled", json.dumps(bool(zc.multicast_scouting)))
    c.insert_json5("transport/shared_memory/enabled", json.dumps(bool(zc.shared_memory)))
    if role == "router":
        c.insert_json5("listen/endpoints", json.dumps(zc.listen))
        if zc.connect:
            c.insert_json5("connect/endpoints", json.dumps(zc.connect))
    else:
        eps = connect if connect is not None else (zc.connect if zc.mode == "connect" else zc.listen)
        c.insert_json5("connect/endpoints", json.dumps(eps))
        # a client that cannot reach the router keeps retrying instead of failing at open
        c.insert_json5("connect/timeout_ms", json.dumps(-1 if role == "agent" else 5000))
    if zc.auth.mode == "usrpwd":
        if role == "router":
            if not zc.auth.dictionary_file:
                raise ValueError("zenoh.auth.mode 'usrpwd' needs zenoh.auth.dictionary_file on the router")
            c.insert_json5(
                "transport/auth/usrpwd",
                json.dumps({"user": zc.auth.user, "password": zc.auth.password,
                            "dictionary_file": zc.auth.dictionary_file}),
            )
        else:
            c.insert_json5("transport/auth/usrpwd",
                           json.dumps({"user": zc.auth.user, "password": zc.auth.password}))
    if zc.tls.enabled and not (settings or {}).get("transport/link/tls"):
        # the files the config names (tls/ endpoints get the group's own through ``settings`` otherwise)
        tls: dict[str, Any] = {"root_ca_certificate": zc.tls.root_ca_certificate,
                               "verify_name_on_connect": zc.tls.verify_name}
        if role == "router":
            tls.update(listen_certificate=zc.tls.listen_certificate,
                       listen_private_key=zc.tls.listen_private_key)
        c.insert_json5("transport/link/tls", json.dumps(tls))
    if role == "router":
        # a router counts a link lost when the other end is silent this long (Zenoh's default is 10 s): a cut
        # link between two hosts' routers is then a fault within seconds, and its agents' tokens go with it
        c.insert_json5("transport/link/tx/lease", json.dumps(int(zc.link_lease_s * 1000)))
        c.insert_json5("transport/link/tx/keep_alive", json.dumps(4))
        # a link to another host's router is tried again and again, never given up: it comes back by itself
        c.insert_json5("connect/timeout_ms", json.dumps(-1))
        c.insert_json5("connect/exit_on_failure", json.dumps(False))
        c.insert_json5("connect/retry", json.dumps({"period_init_ms": 250, "period_max_ms": 1000,
                                                    "period_increase_factor": 2.0}))
    for path, value in (settings or {}).items():
        c.insert_json5(path, json.dumps(value))
    return c


def open_session(cfg: Config, *, role: str = "client", connect: list[str] | None = None) -> zenoh.Session:
    """A session of the group: the router, an agent or a client, with the group credential when in use.

    Raises :class:`~isac_arch.credential.CredentialError` when the credential is missing or unreadable.
    """
    zc = cfg.zenoh
    if role == "router":
        endpoints = [*zc.listen, *zc.connect]
    else:
        endpoints = connect if connect is not None else (zc.connect if zc.mode == "connect" else zc.listen)
    settings = zenoh_settings(cfg, role=role, endpoints=endpoints)
    if role == "router":
        settings = {**settings, **_router_limits(cfg)}
    return zenoh.open(zenoh_config(cfg.zenoh, role=role, connect=connect, settings=settings))


def _router_limits(cfg: Config) -> dict[str, Any]:
    # the arm takes a setpoint or a control per control step: the router forwards at most ten per step of each
    # key, so a flood on them (a compromised or runaway client) never reaches the arm's process beyond that
    # (it still costs the router its reading). The price: a message that comes within a tenth of a control
    # step after another on the same key is dropped (two controls sent back to back by one script, say), which
    # nothing of the group does. Not percept/force: a force percept is never dropped for coming soon after
    # another (the actuator's inbox keeps each source's newest instead).
    hz = 500.0
    act = cfg.agents.get("actuator")
    if act is not None and act.rate_hz:
        hz = float(act.rate_hz)
    rules = [{"key_expr": K.pattern(cfg.robot, "cmd.actuator"), "freq": 10.0 * hz},
             {"key_expr": K.pattern(cfg.robot, "cmd.control"), "freq": 10.0 * hz}]
    return {"downsampling": [{"id": "arm_commands", "flows": ["egress"], "messages": ["put"], "rules": rules}]}


@dataclass
class Incoming:
    """A decoded, validated message from a subscription."""

    key: str
    env: Envelope
    payload: Payload
    #: ``time.monotonic()`` when the sample reached this process (the subscriber's callback), so a handler
    #: can tell how long the message waited in its inbox
    received: float = 0.0


@dataclass
class BadMessage:
    """A sample that failed to decode; the agent reports it and carries on."""

    key: str
    error: MessageError


@dataclass
class QueryIn:
    """A query to one of our queryables, decoded (``request`` is None when the query had no payload)."""

    key: str
    parameters: str
    request: Request | None
    error: MessageError | None
    query: zenoh.Query


@dataclass
class ReplyIn:
    """The answer to a request sent with :meth:`Blackboard.request_async`: its reply, or why none came."""

    token: int
    key: str
    reply: Reply | None
    error: str | None = None


class QueryFailed(RuntimeError):
    pass


class NotDeclared(PermissionError):
    """An agent published to, or queried, a key it did not declare in ``writes``."""


@dataclass
class Dropped:
    """Messages an inbox refused on ``key`` since the last report (its bound was reached: a burst, a flood)."""

    key: str
    count: int
    limit: int


@dataclass
class DemandChange:
    """A demand token for an on-demand stream came or went (:meth:`Blackboard.watch_demand`).

    It arrives in the inbox like a message (the agent framework hands it to ``on_message``: it has the ``key``
    and ``payload`` a message has, its payload being itself); ``who`` is the consumer the token names.
    """

    key: str
    stream: str
    who: str
    present: bool

    @property
    def payload(self) -> "DemandChange":
        return self


class Want:
    """A consumer's demand for an on-demand stream (:meth:`Blackboard.want`): held until :meth:`release`.

    Usable as a context manager. Releasing twice is harmless; closing the blackboard releases it too.
    """

    def __init__(self, bb: "Blackboard", stream: str):
        self._bb = bb
        self.stream = stream
        self.released = False

    def release(self) -> None:
        if not self.released:
            self.released = True
            self._bb._unwant(self.stream)

    def __enter__(self) -> "Want":
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


#: how long after a subscription changes its delivery (polled <-> callback) a sample that both deliveries
#: took is recognised (by its bytes) and handed over once
_HANDOVER_S = 0.25


class _Sub:
    """One subscription of a :class:`Blackboard`, which can be paused, resumed and switched between a
    callback into the inbox and Zenoh's ring buffer (polled)."""

    def __init__(self, bb: "Blackboard", keyexpr: str, target: Any, policy: str, polled: bool, capacity: int):
        self.bb = bb
        self.keyexpr = keyexpr
        self.target = target
        self.policy = policy
        self.polled = polled
        self.capacity = capacity
        self.zsub: Any = None  # the declared Zenoh subscriber (None while paused)
        self._handover_until = 0.0
        self._seen: deque[bytes] = deque(maxlen=2048)
        self._seen_set: set[bytes] = set()
        self._lock = threading.Lock()

    def declare(self, polled: bool) -> Any:
        if polled:
            return self.bb.session.declare_subscriber(self.keyexpr, zenoh.handlers.RingChannel(self.capacity))
        return self.bb.session.declare_subscriber(self.keyexpr, self._on_sample)

    def fresh(self, raw: bytes) -> bool:
        """False for a sample already handed over during a change of delivery (both deliveries took it)."""
        if not self._handover_until:
            return True
        with self._lock:
            if time.monotonic() > self._handover_until:
                self._handover_until = 0.0
                self._seen.clear()
                self._seen_set.clear()
                return True
            if raw in self._seen_set:
                return False
            if len(self._seen) == self._seen.maxlen:
                self._seen_set.discard(self._seen[0])
            self._seen.append(raw)
            self._seen_set.add(raw)
            return True

    def _on_sample(self, sample: zenoh.Sample) -> None:
        # Zenoh's thread: never block or call Zenoh here; hand the bytes over (decoded when taken out)
        raw = sample.payload.to_bytes()
        if not self.fresh(raw):
            return
        q = self.target
        if isinstance(q, Inbox):
            key = str(sample.key_expr)
            q.offer(key, raw, self.policy, tag=_tag(sample, q, key))
        else:
            q.put(_decoded(str(sample.key_expr), raw, time.monotonic(), None, ""))

    def handover(self) -> None:
        with self._lock:
            self._handover_until = time.monotonic() + _HANDOVER_S

    def undeclare(self) -> None:
        z, self.zsub = self.zsub, None
        if z is not None:
            try:
                z.undeclare()
            except Exception:  # already gone with the session
                pass


class Inbox:
    """An agent's intake: bounded, so no sender can grow it or starve the loop that reads it.

    Samples and queries arrive from Zenoh's threads as raw bytes and are decoded when taken out, on the agent's
    own thread: a flood costs the callback a dictionary update, not a decode, and what is never taken out is
    never decoded. Each key has one of two policies (its reader chooses, see ``Agent.latest``):

    - ``queue``: every message waits, in arrival order, up to ``limit`` per key and ``max_bytes`` in all;
      beyond that the newest is refused and counted, and one :class:`Dropped` item per key and second says how
      many were refused (so the log and ``error/<agent>`` get one line per burst, not one per message);
    - ``latest``: a stream of samples: only the newest waits; an older one not yet taken is superseded.
    - ``latest_by_source``: the same, per sending source (read from the frame's header without decoding it;
      at most ``max_sources`` a key, the rest share one slot): one source's flood cannot supersede another's
      sample, so an over-limit force percept is seen even while someone floods the key.

    Replies to this agent's own requests are always taken (it bounds them itself: one per request).
    The interface is the part of ``queue.Queue`` the loop, tests and CLI use: ``get``, ``get_nowait``, ``put``.
    """

    def __init__(self, *, limit: int = 1024, max_bytes: int = 64 << 20, report_every_s: float = 1.0,
                 max_sources: int = 16):
        self.limit = limit
        self.max_sources = max_sources
        self._sources: dict[str, set[bytes]] = {}
        self.max_bytes = max_bytes
        self.report_every_s = report_every_s
        self._q: "queue.SimpleQueue[Any]" = queue.SimpleQueue()
        self._lock = threading.Lock()
        self._latest: dict[str, tuple[bytes, float]] = {}
        self._pending: dict[str, int] = {}
        self._bytes = 0
        self._dropped: dict[str, int] = {}
        self._reported: dict[str, float] = {}
        self._policy: dict[str, str] = {}
        #: messages refused since start, per key (for ``state`` ops and the chaos benchmark)
        self.refused: dict[str, int] = {}
        #: what holds each envelope's claimed source to its login (an agent's inbox: :class:`SourceCheck`);
        #: None: every source is taken as it is written
        self.vet: "SourceCheck | None" = None

    def policy(self, keyexpr: str, policy: str) -> None:
        if policy not in ("queue", "latest", "latest_by_source"):
            raise ValueError(f"inbox policy must be 'queue', 'latest' or 'latest_by_source', got {policy!r}")
        self._policy[keyexpr] = policy

    # -- from Zenoh's threads: never block, never decode ---------------------------------------------
    def offer(self, key: str, raw: bytes, policy: str, query: Any = None, parameters: str = "",
              received: float | None = None, tag: bytes | None = None) -> None:
        now = time.monotonic() if received is None else received
        with self._lock:
            if policy == "latest_by_source":
                src = _source_of(raw)
                seen = self._sources.setdefault(key, set())
                if src not in seen:
                    if len(seen) >= self.max_sources:
                        src = b"?"
                    seen.add(src)
                policy, key = "latest", f"{key}\x00{src.decode('utf-8', 'replace')}"
            if policy == "latest":
                fresh = key not in self._latest
                self._latest[key] = (raw, now, tag)
                if fresh:
                    self._q.put(_Latest(key))
                return
            n = self._pending.get(key, 0)
            if n >= self.limit or self._bytes + len(raw) > self.max_bytes:
                self.refused[key] = self.refused.get(key, 0) + 1
                self._dropped[key] = self._dropped.get(key, 0) + 1
                if now - self._reported.get(key, -1e9) >= self.report_every_s:
                    self._reported[key] = now
                    self._q.put(_Report(key))
                return  # a refused query is dropped here: its sender is told no answer came
            self._pending[key] = n + 1
            self._bytes += len(raw)
        self._q.put(_Raw(key, raw, now, query, parameters, tag))

    def put(self, item: Any) -> None:
        self._q.put(item)

    # -- on the agent's thread -----------------------------------------------------------------------
    def get(self, block: bool = True, timeout: float | None = None) -> Any:
        while True:
            item = self._q.get(block, timeout)
            out = self._take(item)
            if out is not None:
                return out

    def get_nowait(self) -> Any:
        return self.get(False)

    def qsize(self) -> int:
        return self._q.qsize()

    def _take(self, item: Any) -> Any:
        if isinstance(item, _Raw):
            with self._lock:
                self._pending[item.key] -= 1
                self._bytes -= len(item.raw)
            out = _decoded(item.key, item.raw, item.received, item.query, item.parameters)
            return out if self.vet is None or self.vet.takes(out, item.raw, item.tag) else None
        if isinstance(item, _Latest):
            with self._lock:
                raw, received, tag = self._latest.pop(item.key)
            out = _decoded(item.key.partition("\x00")[0], raw, received, None, "")
            return out if self.vet is None or self.vet.takes(out, raw, tag) else None
        if isinstance(item, _Report):
            with self._lock:
                n = self._dropped.pop(item.key, 0)
            return Dropped(item.key, n, self.limit) if n else None
        return item


@dataclass
class _Raw:
    key: str
    raw: bytes
    received: float
    query: Any
    parameters: str
    tag: bytes | None = None


@dataclass
class _Latest:
    key: str


@dataclass
class _Report:
    key: str


def _tag(sample: zenoh.Sample, inbox: Inbox, key: str) -> bytes | None:
    # the seal a vetting inbox checks, read only on a sealed key (not on the control loop's 500 Hz keys)
    if inbox.vet is None or not inbox.vet.seal.covers(key):
        return None
    att = sample.attachment
    return None if att is None else att.to_bytes()


def _source_of(raw: bytes) -> bytes:
    # the sender's name as the frame states it, without decoding the frame (the callback's budget)
    if raw[:2] == b"\x00\x01" and len(raw) > 5:
        return raw[5:5 + raw[4]]
    i = raw.find(b'"source"', 0, 256)
    if i >= 0:
        j = raw.find(b'"', i + 8, i + 24)
        k = raw.find(b'"', j + 1, j + 66) if j >= 0 else -1
        if k > j >= 0:
            return raw[j + 1:k]
    return b"?"


def _decoded(key: str, raw: bytes, received: float, query: Any, parameters: str) -> Any:
    if query is not None:
        req, err = None, None
        if raw:
            try:
                _, p = decode(raw)
                if isinstance(p, Request):
                    req = p
                else:
                    err = MessageError(f"a query payload must be a request, got {type(p).kind}", raw)
            except MessageError as e:
                err = e
        return QueryIn(key, parameters, req, err, query)
    try:
        env, p = decode(raw)
    except MessageError as e:
        return BadMessage(key, e)
    return Incoming(key, env, p, received)


class SourceCheck:
    """What an agent's inbox holds an envelope's ``source`` to: the router's access control proves which logins
    may have published on a key, the group's seal (:class:`~isac_arch.credential.Seal`) that the publisher is one
    of the group's own logins, not the operator's or the observer's.

    An envelope that claims the name of one of the group's agents, or ``supervisor``, is taken only when its key
    is one that agent's declaration lets it publish (its ``writes``, its ``error/<name>``) and, on a key the
    operator's login may publish too (:meth:`Seal.covers`), it is sealed and newer (its envelope's ``t``, then
    ``seq``) than the last one taken from that source on that key, so that a sealed frame published again
    verbatim (by the operator's login, which reads the key and may publish there) is not: any other is dropped,
    and said in the log once per key, claimed source and reason. An envelope whose source names no one of the
    group (``cli``, ``test``, ...) claims no agent's identity: it is taken as the router let it through.
    Queries are not vetted (what a request asks is its own; its source is not acted on).

    Parameters
    ----------
    robot : str
        The namespace, ``isac/<robot>/...``.
    seal : Seal
        The group's seal.
    speakers : dict of str to list of str or None
        Each name of the group -> the key expressions it publishes on (None: any key), as
        :func:`isac_arch.credential.speakers` makes them.
    """

    def __init__(self, robot: str, seal: Seal, speakers: dict[str, list[str] | None]):
        self.seal = seal
        self._may: dict[str, list[zenoh.KeyExpr] | None] = {
            name: None if keys is None else [zenoh.KeyExpr(k) for k in keys] +
            [zenoh.KeyExpr(K.key(robot, "error", agent=name))] for name, keys in speakers.items()}
        self._key_ok: dict[tuple[str, str], bool] = {}
        #: the newest (t, seq) taken of each sealed claim, per key and source: a sealed frame published again
        #: (captured by a login that may publish on the key, the operator's) is not newer, and is dropped
        self._newest: dict[tuple[str, str], tuple[float, int]] = {}
        self._said: set[tuple[str, str, str]] = set()
        #: envelopes dropped since start, per claimed source
        self.refused: dict[str, int] = {}

    @classmethod
    def from_env(cls, robot: str) -> "SourceCheck | None":
        """The check an agent's process was given by its supervisor (``$ISAC_SOURCES``), None without one."""
        rules = source_rules()
        return None if rules is None else cls(robot, *rules)

    def takes(self, item: Any, raw: bytes, tag: bytes | None) -> bool:
        """Whether ``item`` (decoded from ``raw``, its seal ``tag``) is taken; a refused one is counted and said."""
        if not isinstance(item, Incoming):
            return True
        src = item.env.source
        if src not in self._may:
            return True
        ok = self._key_ok.get((item.key, src))
        if ok is None:
            pats = self._may[src]
            ke = zenoh.KeyExpr(item.key)
            ok = pats is None or any(p.includes(ke) for p in pats)
            if len(self._key_ok) >= 4096:  # event/<name>: names are the senders' choice
                self._key_ok.clear()
            self._key_ok[(item.key, src)] = ok
        covered = self.seal.covers(item.key)
        sealed = not covered or self.seal.valid(item.key, raw, tag)
        newer = True
        if ok and sealed and covered:
            stamp, last = (item.env.t, item.env.seq), self._newest.get((item.key, src))
            newer = last is None or stamp > last
            if newer:
                self._newest[(item.key, src)] = stamp
        if ok and sealed and newer:
            return True
        self.refused[src] = self.refused.get(src, 0) + 1
        code = "undeclared" if not ok else "unsealed" if not sealed else "again"
        if (item.key, src, code) not in self._said and len(self._said) < 1024:
            self._said.add((item.key, src, code))
            why = (f"{src} does not publish {item.key} (not in its declaration)" if code == "undeclared" else
                   "it is not sealed by the group: it comes from a login that is not the group's (the operator's?)"
                   if code == "unsealed" else
                   "it is sealed but not newer than the last one taken: a sealed frame sent again")
            log.warning("dropped an envelope on %s claiming source %r: %s (said once per key, source and reason)",
                        item.key, src, why)
        return False


def expect_group_joints(cfg: Config) -> None:
    """Joint vectors decoded in this process must have as many values as the group's body has joints (its
    declaration is read, not its model); a body not installed here leaves the count free (the agent that drives
    the arm refuses a wrong one still)."""
    try:
        expect_joints(load_body(cfg.body).n_joints)
    except BodyError:
        expect_joints(None)


class Blackboard:
    """One agent's (or one CLI's) connection to the blackboard.

    Parameters
    ----------
    session : zenoh.Session
        Owned by this object from now on: :meth:`close` closes it.
    robot : str
        The namespace, ``isac/<robot>/...``.
    source : str
        The agent's name, written into every envelope it sends.
    """

    def __init__(self, session: zenoh.Session, *, robot: str, source: str):
        self.session = session
        self.robot = robot
        self.source = source
        self._seq = itertools.count()
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._decls: list[Any] = []
        self._lock = threading.Lock()
        #: where subscriptions, queries and replies arrive (bounded per key: see :class:`Inbox`)
        self.inbox = Inbox()
        self._subs: list[_Sub] = []
        self._polling = False  # whether a live subscription is polled (the loop asks every iteration)
        self._wants: dict[str, list[Any]] = {}  # stream -> [its liveliness token, how many Want hold it]
        self._closed = False
        self._tokens = itertools.count(1)
        #: set by :meth:`restrict` (agents): key expressions this connection may publish to and query
        self._may: list[zenoh.KeyExpr] | None = None
        self._allowed: dict[str, bool] = {}
        #: agents never block: a synchronous :meth:`request` from an agent's process is refused
        self.forbid_blocking = False
        #: the group's seal, put on every publication (:class:`~isac_arch.credential.Seal`): set for the group's
        #: own logins (:meth:`connect`; the supervisor sets its own), None for the operator's and the observer's
        self.seal: Seal | None = None

    # -- construction --------------------------------------------------------------------------------
    @classmethod
    def connect(cls, cfg: Config, *, source: str, role: str = "client",
                connect: list[str] | None = None) -> "Blackboard":
        expect_group_joints(cfg)
        seal = envelope_seal(cfg, role=role)
        bb = cls(open_session(cfg, role=role, connect=connect), robot=cfg.robot, source=source)
        bb.seal = seal
        if role == "agent":
            bb.inbox.vet = SourceCheck.from_env(cfg.robot)
        return bb

    def __enter__(self) -> "Blackboard":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        for sub in reversed(self._subs):
            sub.undeclare()
        for tok, _ in self._wants.values():
            try:
                tok.undeclare()
            except Exception:
                pass
        self._wants.clear()
        for d in reversed(self._decls):
            try:
                d.undeclare()
            except Exception:  # already gone with the session
                pass
        for p in self._pubs.values():
            try:
                p.undeclare()
            except Exception:
                pass
        self.session.close()

    # -- keys ----------------------------------------------------------------------------------------
    def key(self, key_name: str, /, **parts: str) -> str:
        return K.key(self.robot, key_name, **parts)

    def pattern(self, name: str) -> str:
        return K.pattern(self.robot, name)

    def restrict(self, key_names: list[str], events: Sequence[str] | None = None) -> None:
        """Allow publications and queries only on the keys of ``key_names`` (names of :mod:`isac_arch.keys`),
        ``event`` only on the events named in ``events`` when it is given.

        The agent framework calls it with the agent's ``writes`` and ``events`` declarations (its own
        ``error/<name>`` is always allowed), so a declaration is a promise the blackboard keeps: anything else
        raises :class:`NotDeclared`.
        """
        pats = [p for n in key_names for p in (
            [self.key("event", name=e) for e in events] if n == "event" and events is not None
            else [self.pattern(n)])] + [self.key("error", agent=self.source)]
        self._may = [zenoh.KeyExpr(p) for p in pats]
        self._allowed = {}

    def _check_may(self, key: str) -> None:
        if self._may is None:
            return
        ok = self._allowed.get(key)
        if ok is None:
            ke = zenoh.KeyExpr(key)
            ok = self._allowed[key] = any(p.includes(ke) for p in self._may)
        if not ok:
            raise NotDeclared(f"{self.source} may not send to {key}: the key is not in its `writes` (or `events`) "
                              f"declaration "
                              f"({', '.join(str(p) for p in self._may)})")

    # -- publishing ----------------------------------------------------------------------------------
    def publish(self, key: str, payload: Payload) -> None:
        """Publish a validated payload on ``key`` (its envelope: this connection's source, the next seq, now)."""
        self.put_raw(key, encode_payload(payload, source=self.source, robot=self.robot, seq=next(self._seq)))

    def put_raw(self, key: str, data: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            self._check_may(key)
            with self._lock:
                pub = self._pubs.get(key)
                if pub is None:
                    spec = K.match(key)
                    prio = _PRIORITY[spec.priority if spec is not None else "data"]
                    pub = self.session.declare_publisher(key, congestion_control=_BLOCK, priority=prio)
                    self._pubs[key] = pub
        if self.seal is not None and self.seal.covers(key):
            pub.put(data, attachment=self.seal.tag(key, data))
        else:
            pub.put(data)

    def error(self, code: str, message: str, *, key: str | None = None, raw: bytes | str | None = None,
              request_id: str | None = None) -> None:
        """Report an error on ``error/<source>`` and in the log; never raises."""
        log.warning("%s: %s: %s%s", self.source, code, message, f" (on {key})" if key else "")
        raw_s = raw.decode("utf-8", "replace") if isinstance(raw, bytes) else raw
        try:
            self.publish(self.key("error", agent=self.source),
                         ErrorEvent(code=code, message=message, key=key,
                                    raw=raw_s[:500] if raw_s else None, request_id=request_id))
        except Exception as exc:  # the session is gone: the log line is all we can do
            log.error("could not publish error event: %s", exc)

    # -- subscribing ---------------------------------------------------------------------------------
    def subscribe(self, keyexpr: str, inbox: "Inbox | queue.Queue | None" = None, *,
                  policy: str = "queue") -> None:
        """Deliver every sample on ``keyexpr``, decoded, to ``inbox`` (default: :attr:`inbox`).

        ``policy`` is the :class:`Inbox` policy of the key (``queue`` or ``latest``); a plain ``queue.Queue``
        (tests, CLI) gets every sample, decoded in the callback. The subscription can be paused
        (:meth:`pause`) and switched to a polled one (:meth:`set_polled`).
        """
        q = self.inbox if inbox is None else inbox
        if isinstance(q, Inbox):
            q.policy(keyexpr, policy)
        sub = _Sub(self, keyexpr, q, policy, polled=False, capacity=256)
        sub.zsub = sub.declare(False)
        self._subs.append(sub)

    def subscribe_polled(self, keyexpr: str, capacity: int = 256) -> None:
        """Keep the newest ``capacity`` samples of ``keyexpr`` in Zenoh's own ring buffer, taken into the inbox
        by :meth:`poll`. No Python runs per arriving sample: a flood costs the process nothing beyond what it
        takes out (the oldest samples beyond the ring's capacity are dropped by Zenoh, uncounted). A sample
        taken out is stamped ``received`` at the router's timestamp of it, so its wait in the ring counts."""
        sub = _Sub(self, keyexpr, self.inbox, "queue", polled=True, capacity=capacity)
        sub.zsub = sub.declare(True)
        self._subs.append(sub)
        self._recount()

    def _recount(self) -> None:
        self._polling = any(s.polled and s.zsub is not None for s in self._subs)

    def _subs_on(self, keyexpr: str) -> list[_Sub]:
        subs = [s for s in self._subs if s.keyexpr == keyexpr]
        if not subs:
            raise KeyError(f"{self.source} has no subscription on {keyexpr!r}: subscribed are "
                           f"{sorted({s.keyexpr for s in self._subs})}")
        return subs

    def pause(self, keyexpr: str) -> None:
        """Stop taking samples on ``keyexpr`` (the subscriptions made on exactly that key expression): the
        Zenoh subscriber is undeclared, so the router forwards nothing of it to this session until
        :meth:`resume`. Samples already in the inbox stay there."""
        for sub in self._subs_on(keyexpr):
            sub.undeclare()
        self._recount()

    def resume(self, keyexpr: str) -> None:
        """Take samples on ``keyexpr`` again (a paused subscription is declared anew; a live one is left)."""
        for sub in self._subs_on(keyexpr):
            if sub.zsub is None:
                sub.zsub = sub.declare(sub.polled)
        self._recount()

    def paused(self, keyexpr: str) -> bool:
        """Whether every subscription on ``keyexpr`` is paused."""
        return all(sub.zsub is None for sub in self._subs_on(keyexpr))

    def set_polled(self, keyexpr: str, polled: bool) -> None:
        """Switch the subscriptions on ``keyexpr`` into the inbox between polled (Zenoh's ring buffer, taken by
        :meth:`poll`: a flood costs nothing, but nothing wakes the loop) and callback (each sample wakes it).

        No sample is lost in the change: the new delivery is declared before the old one goes (the ring is
        emptied into the inbox first), and a sample both took in the overlap is handed over once.
        """
        for sub in self._subs_on(keyexpr):
            if sub.polled == polled:
                continue
            if not isinstance(sub.target, Inbox):
                raise ValueError(f"only a subscription into an Inbox can be polled ({keyexpr})")
            old = sub.zsub
            sub.polled = polled
            if old is None:  # paused: it is declared in its new mode on resume
                continue
            sub.handover()
            sub.zsub = sub.declare(polled)
            if not polled:  # the ring's samples go to the inbox before the ring does
                self._drain(sub, old, 1 << 30)
            try:
                old.undeclare()
            except Exception:
                pass
        self._recount()

    @property
    def polls(self) -> bool:
        """Whether any subscription is polled (:meth:`subscribe_polled`)."""
        return self._polling

    def poll(self, max_items: int) -> int:
        """Move at most ``max_items`` samples from the polled subscriptions into the inbox; how many moved."""
        n = 0
        for sub in self._subs:
            if sub.polled and sub.zsub is not None and n < max_items:
                n += self._drain(sub, sub.zsub, max_items - n)
        return n

    def _drain(self, sub: _Sub, ring: Any, max_items: int) -> int:
        n = 0
        mono, wall = time.monotonic(), time.time()
        while n < max_items:
            s = ring.try_recv()
            if s is None:
                break
            raw = s.payload.to_bytes()
            if not sub.fresh(raw):
                continue
            # a sample waited in the ring since it arrived: it is stamped with the router's timestamp (its
            # arrival there, a little before its arrival here), so the wait is counted, never hidden
            ts = s.timestamp
            received = None if ts is None else mono - max(0.0, wall - ts.get_time().timestamp())
            key = str(s.key_expr)
            self.inbox.offer(key, raw, "queue", received=received, tag=_tag(s, self.inbox, key))
            n += 1
        return n

    # -- demand for on-demand streams ----------------------------------------------------------------
    def want(self, key_name: str) -> Want:
        """Say that this connection consumes the on-demand stream ``key_name`` (e.g. ``"sensor.joint_state"``)
        and wants it at its full rate, until the returned handle's ``release()`` (or :meth:`close`).

        A Zenoh liveliness token ``isac/<robot>/demand/<key_name>/<who>`` (``who``: an agent's name, else this
        connection's source and a random suffix); the stream's publisher counts the tokens. Several ``want``
        of one stream share one token.
        """
        spec = K.spec(key_name)
        if not spec.on_demand:
            raise ValueError(f"{key_name!r} is not an on-demand stream: expected one of "
                             f"{[k.name for k in K.KEYS if k.on_demand]}")
        with self._lock:
            held = self._wants.get(key_name)
            if held is None:
                who = self.source if self._may is not None else f"{self.source}-{uuid.uuid4().hex[:8]}"
                tok = self.session.liveliness().declare_token(self.key("demand", stream=key_name, who=who))
                held = self._wants[key_name] = [tok, 0]
            held[1] += 1
        return Want(self, key_name)

    def _unwant(self, stream: str) -> None:
        with self._lock:
            held = self._wants.get(stream)
            if held is None:
                return
            held[1] -= 1
            if held[1] > 0:
                return
            del self._wants[stream]
        try:
            held[0].undeclare()
        except Exception:  # the session is closing
            pass

    def wanted(self) -> list[str]:
        """The streams this connection holds a demand for."""
        return sorted(self._wants)

    def watch_demand(self, key_name: str, inbox: "Inbox | queue.Queue | None" = None) -> None:
        """Deliver a :class:`DemandChange` to ``inbox`` (default :attr:`inbox`) whenever a demand token for the
        stream ``key_name`` comes or goes, those already up first (for the stream's publisher)."""
        q = self.inbox if inbox is None else inbox
        prefix = self.key("demand", stream=key_name, who="")

        def on_token(sample: zenoh.Sample) -> None:
            # Zenoh's thread: hand the change over, nothing else
            key = str(sample.key_expr)
            q.put(DemandChange(key, key_name, key[len(prefix):], sample.kind == zenoh.SampleKind.PUT))

        self._decls.append(self.session.liveliness().declare_subscriber(
            self.key("demand", stream=key_name, who="*"), on_token, history=True))

    def serve(self, keyexpr: str, inbox: "Inbox | None" = None) -> None:
        """Declare a queryable on ``keyexpr``; queries arrive in the inbox as :class:`QueryIn` (bounded: a
        query beyond the bound is dropped, and its sender told that no answer came)."""
        q = self.inbox if inbox is None else inbox

        def on_query(query: zenoh.Query) -> None:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            q.offer(str(query.key_expr), raw, "queue", query=query, parameters=str(query.parameters))

        self._decls.append(self.session.declare_queryable(keyexpr, on_query))

    def reply(self, qin: QueryIn, reply: Reply) -> None:
        try:
            qin.query.reply(qin.key, encode_payload(reply, source=self.source, robot=self.robot, seq=next(self._seq)),
                            congestion_control=_BLOCK)
        finally:
            qin.query.drop()

    def alive_token(self, agent: str) -> None:
        self._decls.append(self.session.liveliness().declare_token(self.key("alive", agent=agent)))

    # -- querying ------------------------------------------------------------------------------------
    def request(self, keyexpr: str, op: str, args: dict[str, Any] | None = None, *,
                arrays: dict[str, Any] | None = None, timeout: float = 5.0) -> Reply:
        """Send a request to a queryable and return its (first) reply; raise :class:`QueryFailed`.

        It waits for the reply: for the CLI, tests and benchmarks. Agents use :meth:`request_async` (through
        ``Agent.call``), and this raises in an agent's process.
        """
        from .messages import NdArray

        if self.forbid_blocking:
            raise RuntimeError(f"{self.source}: agents never block; `yield self.call(...)` instead of "
                               f"Blackboard.request({keyexpr!r}, {op!r})")
        self._check_may(keyexpr)
        req = Request(op=op, args=args or {},
                      arrays={k: NdArray.from_numpy(v) for k, v in (arrays or {}).items()})
        payload = encode_payload(req, source=self.source, robot=self.robot, seq=next(self._seq))
        replies = self.session.get(keyexpr, payload=payload, timeout=timeout)
        for r in replies:
            if r.ok is None:
                raise QueryFailed(f"{keyexpr}: {r.err.payload.to_string()}")
            try:
                _, p = decode(r.ok.payload.to_bytes())
            except MessageError as e:
                raise QueryFailed(f"{keyexpr}: bad reply: {e}") from e
            if not isinstance(p, Reply):
                raise QueryFailed(f"{keyexpr}: expected a reply, got {type(p).kind}")
            return p
        raise QueryFailed(f"no answer on {keyexpr} within {timeout} s: is the agent that serves it running?")

    def request_async(self, keyexpr: str, op: str, args: dict[str, Any] | None = None, *,
                      arrays: dict[str, Any] | None = None, timeout: float = 5.0,
                      inbox: "queue.Queue | None" = None) -> int:
        """Send a request and return at once: its answer arrives in ``inbox`` (default :attr:`inbox`) as one
        :class:`ReplyIn` carrying the returned token, with the first reply or, when none came within
        ``timeout``, the reason. Exactly one ``ReplyIn`` per request, whatever happens."""
        from .messages import NdArray

        self._check_may(keyexpr)
        q = self.inbox if inbox is None else inbox
        token = next(self._tokens)
        req = Request(op=op, args=args or {},
                      arrays={k: NdArray.from_numpy(v) for k, v in (arrays or {}).items()})
        payload = encode_payload(req, source=self.source, robot=self.robot, seq=next(self._seq))
        answered = threading.Event()

        def on_reply(r: zenoh.Reply) -> None:
            # Zenoh's thread: decode and hand over, nothing else
            if answered.is_set():
                return
            answered.set()
            if r.ok is None:
                q.put(ReplyIn(token, keyexpr, None, f"{keyexpr}: {r.err.payload.to_string()}"))
                return
            try:
                _, p = decode(r.ok.payload.to_bytes())
            except MessageError as e:
                q.put(ReplyIn(token, keyexpr, None, f"{keyexpr}: bad reply: {e}"))
                return
            if isinstance(p, Reply):
                q.put(ReplyIn(token, keyexpr, p))
            else:
                q.put(ReplyIn(token, keyexpr, None, f"{keyexpr}: expected a reply, got {type(p).kind}"))

        def on_done() -> None:
            if not answered.is_set():
                answered.set()
                q.put(ReplyIn(token, keyexpr, None, f"no answer on {keyexpr} within {timeout} s: is the agent "
                                                    "that serves it running?"))

        self.session.get(keyexpr, payload=payload, timeout=timeout,
                         handler=zenoh.handlers.Callback(on_reply, drop=on_done))
        return token

    def request_all(self, keyexpr: str, op: str, args: dict[str, Any] | None = None, *,
                    timeout: float = 3.0) -> list[Reply]:
        """Send a request to every queryable on ``keyexpr`` and return all their replies (none: ``[]``).

        For keys several processes answer, such as ``group.query`` when supervisors on several hosts share a
        router: Zenoh's default query goes to the best-matching queryable and consolidates replies by key,
        which would keep one of them.
        """
        req = Request(op=op, args=args or {})
        payload = encode_payload(req, source=self.source, robot=self.robot, seq=next(self._seq))
        replies = self.session.get(keyexpr, payload=payload, timeout=timeout,
                                   target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE)
        out = []
        for r in replies:
            if r.ok is None:
                continue
            try:
                _, p = decode(r.ok.payload.to_bytes())
            except MessageError as e:
                log.warning("%s: bad reply ignored: %s", keyexpr, e)
                continue
            if isinstance(p, Reply):
                out.append(p)
        return out

    def alive(self, timeout: float = 1.0) -> set[str]:
        """Names of the agents whose liveliness tokens are up."""
        prefix = self.key("alive", agent="")
        out = set()
        for r in self.session.liveliness().get(self.pattern("alive"), timeout=timeout):
            if r.ok is not None:
                out.add(str(r.ok.key_expr)[len(prefix):])
        return out

    # -- waiting (tests, CLI) ------------------------------------------------------------------------
    def wait_for(self, predicate: Callable[[Incoming], bool], timeout: float,
                 inbox: "queue.Queue | None" = None) -> Incoming:
        q = self.inbox if inbox is None else inbox
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no matching message within {timeout} s")
            try:
                item = q.get(timeout=left)
            except queue.Empty:
                continue
            if isinstance(item, Incoming) and predicate(item):
                return item

    def drain(self, inbox: "queue.Queue | None" = None) -> Iterator[Any]:
        q = self.inbox if inbox is None else inbox
        while True:
            try:
                yield q.get_nowait()
            except queue.Empty:
                return
