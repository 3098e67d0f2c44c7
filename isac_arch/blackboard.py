"""The blackboard: a thin, validated layer over one Zenoh session.

Rules it enforces (from zenoh-python's issue tracker): a Zenoh callback never blocks and never calls Zenoh;
it hands the sample to a queue. Sessions are closed explicitly (:meth:`Blackboard.close`, or ``with``): an
open session can hang interpreter exit.

Every publication and reply is sent with congestion control BLOCK. Zenoh's default for a put is DROP: when
a link's queue stays full for about a millisecond (a burst of 500 Hz sensor samples on a loaded 2-core
machine is enough), the message is silently lost: a lost ``teach_finished`` is a demonstration never
stored, a lost ``response`` a teacher left waiting. Nothing on the blackboard may be lost silently, so a fast
publisher waits for a slow subscriber instead. Order is kept per key only (see ``docs/architecture.md``).
"""

from __future__ import annotations

import itertools
import json
import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import zenoh

from . import keys as K
from .config import Config, ZenohConfig
from .messages import (
    Envelope,
    ErrorEvent,
    MessageError,
    Payload,
    Reply,
    Request,
    decode,
    encode_payload,
)

_BLOCK = zenoh.CongestionControl.BLOCK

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
    if zc.tls.enabled:
        tls: dict[str, Any] = {"root_ca_certificate": zc.tls.root_ca_certificate}
        if role == "router":
            tls.update(listen_certificate=zc.tls.listen_certificate,
                       listen_private_key=zc.tls.listen_private_key)
        c.insert_json5("transport/link/tls", json.dumps(tls))
    for path, value in (settings or {}).items():
        c.insert_json5(path, json.dumps(value))
    return c


def open_session(cfg: Config, *, role: str = "client", connect: list[str] | None = None) -> zenoh.Session:
    """A session of the group: the router, an agent or a client, with the group credential when in use.

    Raises :class:`~isac_arch.credential.CredentialError` when the credential is missing or unreadable.
    """
    from .credential import zenoh_settings  # the credential builds the ACL from the agents, which import us

    return zenoh.open(zenoh_config(cfg.zenoh, role=role, connect=connect,
                                   settings=zenoh_settings(cfg, role=role)))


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
        self.inbox: "queue.Queue[Incoming | BadMessage | QueryIn | ReplyIn]" = queue.Queue()
        self._closed = False
        self._tokens = itertools.count(1)
        #: set by :meth:`restrict` (agents): key expressions this connection may publish to and query
        self._may: list[zenoh.KeyExpr] | None = None
        self._allowed: dict[str, bool] = {}
        #: agents never block: a synchronous :meth:`request` from an agent's process is refused
        self.forbid_blocking = False

    # -- construction --------------------------------------------------------------------------------
    @classmethod
    def connect(cls, cfg: Config, *, source: str, role: str = "client",
                connect: list[str] | None = None) -> "Blackboard":
        return cls(open_session(cfg, role=role, connect=connect), robot=cfg.robot, source=source)

    def __enter__(self) -> "Blackboard":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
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

    def restrict(self, key_names: list[str]) -> None:
        """Allow publications and queries only on the keys of ``key_names`` (names of :mod:`isac_arch.keys`).

        The agent framework calls it with the agent's ``writes`` declaration (its own ``error/<name>`` is always
        allowed), so a declaration is a promise the blackboard keeps: anything else raises :class:`NotDeclared`.
        """
        pats = [self.pattern(n) for n in key_names] + [self.key("error", agent=self.source)]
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
            raise NotDeclared(f"{self.source} may not send to {key}: the key is not in its `writes` declaration "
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
                    pub = self.session.declare_publisher(key, congestion_control=_BLOCK)
                    self._pubs[key] = pub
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
    def subscribe(self, keyexpr: str, inbox: "queue.Queue | None" = None) -> None:
        """Deliver every sample on ``keyexpr``, decoded, to ``inbox`` (default: :attr:`inbox`)."""
        q = self.inbox if inbox is None else inbox

        def on_sample(sample: zenoh.Sample) -> None:
            # never block or call Zenoh here: decode (pure Python) and hand over
            k = str(sample.key_expr)
            raw = sample.payload.to_bytes()
            try:
                env, p = decode(raw)
            except MessageError as e:
                q.put(BadMessage(k, e))
                return
            q.put(Incoming(k, env, p, time.monotonic()))

        self._decls.append(self.session.declare_subscriber(keyexpr, on_sample))

    def serve(self, keyexpr: str, inbox: "queue.Queue | None" = None) -> None:
        """Declare a queryable on ``keyexpr``; queries arrive in the inbox as :class:`QueryIn`."""
        q = self.inbox if inbox is None else inbox

        def on_query(query: zenoh.Query) -> None:
            req, err = None, None
            if query.payload is not None:
                raw = query.payload.to_bytes()
                try:
                    _, p = decode(raw)
                    if isinstance(p, Request):
                        req = p
                    else:
                        err = MessageError(f"a query payload must be a request, got {type(p).kind}", raw)
                except MessageError as e:
                    err = e
            q.put(QueryIn(str(query.key_expr), str(query.parameters), req, err, query))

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
