"""The group credential: who may talk to the group's router, and what each may do there.

The first ``isac up`` writes ``<data_dir>/credential.json`` (mode 0600, never overwritten): two random
secrets. Every Zenoh user's password is derived from one of them (HMAC-SHA256 of the user name), so the file
never changes when agents are added and a spawned agent is given its own password only, not the secrets.

The router admits the users of a dictionary file it writes beside the credential (Zenoh ``usrpwd``) and
filters every message with Zenoh access control, default deny:

- ``isac-agent-<name>``, one per configured agent: exactly what the agent class declares (publish and query
  its ``writes``, subscribe to its ``reads``, its ``cmd/control/<name>`` and ``event/agent_exited``, serve
  its ``serves``, its ``alive/<name>`` token, a ``demand/<stream>/<name>`` token for an on-demand stream it
  reads, and watch the demand tokens of an on-demand stream it writes). The router itself refuses anything
  else, whatever the agent's code does.
- ``isac-cli``: what the CLI verbs do: publish the percepts an operator gives (:data:`OPERATOR_KEYS`: a
  command typed or spoken, a force percept that stops the arm), subscribe to anything of the robot, query the
  queryables of the key table, watch liveliness, and demand an on-demand stream at full rate (``isac watch``,
  ``isac record``: a ``demand/<stream>/<who>`` token). It cannot publish the keys agents own (the encoder's
  ``percept/joint_state``, setpoints, sensor samples, events), serve a queryable, or hold any other liveliness
  token (an agent's ``alive/<name>``).
- ``isac-observer``: reads: subscribes to every key of the robot, watches liveliness, holds a demand token
  (``isac watch``, ``isac topics``, ``isac record`` on another host); publishes nothing, queries no agent.
- ``isac-group``: everything under ``isac/<robot>/``: the group's own identity, for a supervisor that joins
  from another host (``isac up --connect``) and for the test harness. Whoever holds the file can take any
  agent's identity anyway: the file is the trust boundary, the subjects are least privilege.

The supervisor's own session is the router: Zenoh applies access control to remote sessions only.

An envelope's ``source`` is bound to its login (:class:`Seal`, :func:`speakers`): Zenoh's access control
reads keys, not payloads, so it proves which logins may have published on a key, not who the envelope says it
is from. The keys the operator's login may publish are a short list (:data:`OPERATOR_KEYS`); on them every
publication of the group's own logins (the supervisor, its agents, the group's user) carries a seal in its
Zenoh attachment: a keyed BLAKE2b of the key and the frame, under a key derived from the group secret, which
the operator's and the observer's logins never hold. A receiving agent takes an envelope that claims the name
of one of the group's agents (or ``supervisor``) only when its key is one that agent declares it writes and,
on those keys, it is sealed and newer than the last one taken (a sealed frame sent again is not); any other is
dropped (logged once per key, claimed source and reason).

TLS (:func:`ensure_tls`): a router that listens on a ``tls/`` endpoint uses the group's own certificate
authority, made by the first such ``isac up`` beside the credential (``tls-ca.pem``, its key ``tls-ca.key``
never leaves the host), a router certificate it signs (``tls-router.pem``/``.key``, for server use only) and one
host certificate (``tls-host.pem``/``.key``, for client use only), which every session that connects over TLS
presents: the router asks for it (mutual TLS), so a client without it gets no link at all, before any
password. Clients trust the group's CA alone (pinned); the router's name is not checked by default
(``zenoh.tls.verify_name``), as the addresses a host is reached at are not known when the certificate is made.
:func:`export_login` writes what another host needs (a credential and the host certificate) to one file.
"""

from __future__ import annotations

import datetime
import hashlib
import hmac
import ipaddress
import json
import logging
import os
import secrets
import socket
import stat
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from . import keys as K
from .agent_class import load_agent_class
from .config import Config

__all__ = [
    "CLI_USER",
    "GROUP_USER",
    "OBSERVER_USER",
    "LOGINS",
    "Credential",
    "Login",
    "TlsFiles",
    "tls_files",
    "ensure_tls",
    "tls_settings",
    "uses_tls",
    "export_login",
    "import_login",
    "CredentialError",
    "agent_user",
    "credential_path",
    "is_protected",
    "ensure_credential",
    "load_credential",
    "check_exposure",
    "prepare",
    "as_user",
    "for_agent",
    "zenoh_settings",
    "access_control",
    "OPERATOR_KEYS",
    "SOURCES_ENV",
    "SUPERVISOR",
    "Seal",
    "speakers",
    "sources_env",
    "envelope_seal",
    "source_rules",
]

log = logging.getLogger("isac.credential")

CLI_USER = "isac-cli"
GROUP_USER = "isac-group"
OBSERVER_USER = "isac-observer"
#: the logins a credential file can hold: the group's own (every key; the file with both secrets), the
#: operator's (the CLI's verbs: teach, say, memory, stop) and the observer's (reads keys, moves nothing)
LOGINS = {"group": GROUP_USER, "operator": CLI_USER, "observer": OBSERVER_USER}
#: the keys the operator's login may publish: what a person gives the robot (a command typed or spoken, its
#: sound; a force percept, which stops the arm when over the limit: `isac inject`), never a key an agent's work
#: takes as the body's own (the encoder's joint states, setpoints, sensor samples, events)
OPERATOR_KEYS = ("percept.text", "percept.audio", "percept.force")
#: the name the supervisor's own envelopes carry (its session is the router's)
SUPERVISOR = "supervisor"
#: the event only the supervisor publishes (an agent's process ended): no agent's login may
_SUPERVISOR_EVENT = "agent_exited"
#: set by the supervisor for its agents: the group's seal key and who may speak on which keys (:func:`sources_env`)
SOURCES_ENV = "ISAC_SOURCES"

_ALL = ["put", "delete", "declare_subscriber", "query", "reply", "declare_queryable", "liveliness_token",
        "declare_liveliness_subscriber", "liveliness_query"]


# A publisher hears of the subscribers it may reach from the router, and sends nothing when it knows of none;
# a rule allows a declaration only when it includes the declared key expression (a subscriber on `isac/**`,
# say), so these go to everyone: who listens, not what is said.
_DECLARATIONS = ("egress", ["declare_subscriber", "declare_queryable"], ["**"])


def agent_user(name: str) -> str:
    return f"isac-agent-{name}"


class CredentialError(RuntimeError):
    """The credential is missing, unreadable or unsafe, or the config exposes an open router (one line)."""


class Credential(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    version: Literal[1] = 1
    #: the agents' and the group's passwords derive from it
    group_secret: str
    #: the CLI's: kept apart so that a CLI password never opens an agent's identity
    cli_secret: str

    def password(self, user: str) -> str:
        secret = self.cli_secret if user in (CLI_USER, OBSERVER_USER) else self.group_secret
        return hmac.new(secret.encode(), user.encode(), hashlib.sha256).hexdigest()

    @property
    def default_user(self) -> str:
        """Who a CLI verb presents with this file: the operator (the CLI's user)."""
        return CLI_USER

    def seal_key(self) -> bytes:
        """The key of the group's envelope seal (:class:`Seal`): from the group secret, which the operator's and
        the observer's passwords do not derive from."""
        return hmac.new(self.group_secret.encode(), b"isac envelope seal", hashlib.sha256).digest()


class Login(BaseModel):
    """One login's credential file (``isac export --login operator|observer``): its user and password
    only, no secret: the holder can be that login and nothing else."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    version: Literal[1] = 1
    kind: Literal["login"] = "login"
    login: Literal["operator", "observer"]
    user: str
    secret: str = Field(alias="password")

    def password(self, user: str) -> str:
        if user != self.user:
            raise CredentialError(f"this host holds the {self.login}'s login only ({self.user}), not {user}'s: "
                                  "export the group's credential for a host that runs agents")
        return self.secret

    @property
    def default_user(self) -> str:
        return self.user


def credential_path(cfg: Config) -> Path:
    f = cfg.zenoh.auth.credential_file
    return Path(f) if f else cfg.data_path("credential.json")


def _dictionary_path(cfg: Config) -> Path:
    return credential_path(cfg).with_name(f"zenoh-users-{cfg.robot}.txt")


def is_protected(path: Path) -> bool:
    """A file of this module's, which no request from the network may overwrite (``ObserverContext.path``)."""
    return path.name == "credential.json" or (path.name.startswith("zenoh-users-") and path.suffix == ".txt") or (
        path.name.startswith("tls-") and path.suffix in (".pem", ".key"))


def _write_private(path: Path, text: str, *, replace: bool) -> None:
    """Write ``text`` to ``path``, mode 0600 from its first byte; atomically (a reader sees all or nothing).

    Without ``replace`` an existing file is kept: two ``isac up`` racing both end with the first one's file.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")  # mkstemp creates it 0600
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if replace:
            os.replace(tmp, path)
            tmp = ""
        else:
            try:
                os.link(tmp, path)  # fails if present, where a rename would overwrite
            except FileExistsError:
                pass
    finally:
        if tmp:
            os.unlink(tmp)


def ensure_credential(cfg: Config) -> Credential:
    """The group credential, created if it does not exist yet."""
    path = credential_path(cfg)
    if not path.exists():
        cred = Credential(group_secret=secrets.token_urlsafe(32), cli_secret=secrets.token_urlsafe(32))
        try:
            _write_private(path, cred.model_dump_json(indent=1) + "\n", replace=False)
        except OSError as exc:
            raise CredentialError(f"cannot write the group credential {path}: {exc.strerror or exc}") from None
        log.info("wrote a new group credential to %s", path)
    return load_credential(cfg)


def load_credential(cfg: Config) -> "Credential | Login":
    path = credential_path(cfg)
    try:
        st = path.stat()
        text = path.read_text()
    except FileNotFoundError:
        raise CredentialError(
            f"no group credential at {path}: `isac up` writes it on the group's host; run this with the group's "
            f"config (--config) where the group runs, or copy that file here (mode 0600)") from None
    except OSError as exc:
        raise CredentialError(f"cannot read the group credential {path}: {exc.strerror or exc}") from None
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        # as ssh does with a private key: a secret others can read is no longer one
        raise CredentialError(f"the group credential {path} is accessible by other users "
                              f"(mode {stat.S_IMODE(st.st_mode):04o}): chmod 600 {path}")
    try:
        data = json.loads(text)
        if isinstance(data, dict) and data.get("kind") == "login":
            return Login.model_validate(data)  # type: ignore[return-value]
        return Credential.model_validate(data)
    except (ValidationError, ValueError):
        raise CredentialError(f"{path} is not an isac group credential (delete it and run `isac up` "
                              "to make a new one; every client then needs the new file)") from None


def _group_credential(cfg: Config) -> Credential:
    cred = load_credential(cfg)
    if not isinstance(cred, Credential):
        raise CredentialError(f"{credential_path(cfg)} is the {cred.login}'s login, not the group's credential: a "
                              "host that runs agents or a router needs the group's (isac export --login group)")
    return cred


def _is_local(endpoint: str) -> bool:
    proto, _, addr = endpoint.partition("/")
    if proto.startswith("unixsock") or proto == "unixpipe":
        return True
    host = addr.split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name: it may resolve to anything
        return False


def check_exposure(cfg: Config, connect: list[str] | None = None) -> None:
    """Refuse a router that anyone beyond this host could use, or a link beyond it in the clear, unless the
    config says it is meant (``zenoh.allow_insecure``)."""
    zc = cfg.zenoh
    if zc.allow_insecure:
        return
    wide = [ep for ep in zc.listen if not _is_local(ep)]
    if wide and zc.auth.mode == "off":
        raise CredentialError(
            f"zenoh.listen {', '.join(wide)} reaches beyond this host and zenoh.auth.mode is 'off': anyone there "
            "could move the arm; use authentication (the default), or set zenoh.allow_insecure = true")
    clear = [ep for ep in [*wide, *(ep for ep in (connect or []) if not _is_local(ep))]
             if not ep.startswith("tls/")]
    if clear:
        ep = clear[0]
        raise CredentialError(
            f"{ep} reaches beyond this host in the clear: anyone on the network could read every key and password "
            f"exchange; use tls/{ep.partition('/')[2]} (the group's certificates are made by `isac up`), or set "
            "zenoh.allow_insecure = true")


def prepare(cfg: Config, *, router: bool, connect: list[str] | None = None) -> Config:
    """What the supervisor calls before its session opens: the config it (and its agents) then use.

    With ``router`` the router's user dictionary is written, and the credential created first if missing
    unless the router joins another host's (``connect``: ``isac up --connect``), which needs that host's
    credential file here. TLS files are made (or must be here) when an endpoint is ``tls/``.
    """
    if router:
        check_exposure(cfg, connect)
    if cfg.zenoh.auth.mode == "group":
        cred = ensure_credential(cfg) if router and not connect else _group_credential(cfg)
        if router:
            users = [CLI_USER, OBSERVER_USER, GROUP_USER, *(agent_user(n) for n in cfg.enabled_agents())]
            try:
                _write_private(_dictionary_path(cfg), "".join(f"{u}:{cred.password(u)}\n" for u in users),
                               replace=True)
            except OSError as exc:
                raise CredentialError(f"cannot write {_dictionary_path(cfg)}: {exc.strerror or exc}") from None
        cfg = as_user(cfg, GROUP_USER, cred)
    if router and not connect and uses_tls(cfg.zenoh.listen):
        ensure_tls(cfg, router=True)
    if uses_tls(connect or []):
        ensure_tls(cfg, router=False)
    return cfg


def as_user(cfg: Config, user: str, cred: "Credential | Login | None" = None) -> Config:
    """``cfg`` whose sessions present ``user`` of the group credential (unchanged unless mode is 'group')."""
    if cfg.zenoh.auth.mode != "group":
        return cfg
    cred = cred or load_credential(cfg)
    auth = cfg.zenoh.auth.model_copy(update={"user": user, "password": cred.password(user)})
    return cfg.model_copy(update={"zenoh": cfg.zenoh.model_copy(update={"auth": auth})})


def for_agent(cfg: Config, name: str) -> Config:
    """The config a spawned agent gets: its own user and password, derived (the secrets stay here)."""
    return as_user(cfg, agent_user(name))


def zenoh_settings(cfg: Config, *, role: str, endpoints: list[str] | None = None) -> dict[str, Any]:
    """Zenoh settings (json5 path -> value) for a session of this group: in 'group' mode its authentication
    (and the router's access control), and TLS when one of ``endpoints`` (what it listens on or connects to)
    is ``tls/``."""
    auth = cfg.zenoh.auth
    out: dict[str, Any] = {}
    if endpoints and uses_tls(endpoints):
        out["transport/link/tls"] = tls_settings(cfg, listening=role == "router" and uses_tls(cfg.zenoh.listen))
    if auth.mode != "group":
        return out
    if role == "router":
        dictionary = _dictionary_path(cfg)
        if not dictionary.exists():
            raise CredentialError(f"no {dictionary}: the router's users are written by `isac up` "
                                  "(isac_arch.credential.prepare)")
        return {**out, "transport/auth/usrpwd": {"user": auth.user or GROUP_USER, "password": auth.password,
                                                 "dictionary_file": str(dictionary)},
                "access_control": access_control(cfg, upstream=cfg.zenoh.connect)}
    if auth.user:
        return {**out, "transport/auth/usrpwd": {"user": auth.user, "password": auth.password}}
    cred = load_credential(cfg)
    user = cred.default_user
    return {**out, "transport/auth/usrpwd": {"user": user, "password": cred.password(user)}}


def access_control(cfg: Config, *, upstream: list[str] | None = None) -> dict[str, Any]:
    """The router's Zenoh ``access_control``: default deny, one subject per user (see the module docstring).

    Flows are the router's: ``ingress`` is what a session sends it, ``egress`` what it forwards to a session.
    ``upstream``: the endpoints of another host's router this one connects to (``isac up --connect``). A router
    learns no user name of a router it connects to, so that link is matched by its protocol (``tls``): this
    router listens on a Unix socket only, so no other session comes by it. The other router checked this one's
    certificate and password; it holds each of its own clients to their users' rules, as this one does here.
    """
    root = f"{K.ROOT}/{cfg.robot}"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def subject(sid: str, user: str | None, grants: list[tuple[str, list[str], list[str]]],
                match: dict[str, Any] | None = None, denials: list[tuple[str, list[str], list[str]]] = ()) -> None:
        ids = []
        # Zenoh decides an explicit deny over an explicit allow over the default (docs: access control)
        for i, (permission, (flow, messages, key_exprs)) in enumerate(
                [*(("allow", g) for g in grants), *(("deny", d) for d in denials)]):
            if not key_exprs:
                continue
            rid = f"{sid}-{i}"
            rules.append({"id": rid, "permission": permission, "flows": [flow], "messages": messages,
                          "key_exprs": sorted(set(key_exprs))})
            ids.append(rid)
        subjects.append({"id": sid, **(match or {"usernames": [user]})})
        policies.append({"rules": ids, "subjects": [sid]})

    everything = [("ingress", _ALL, [f"{root}/**"]), ("egress", _ALL, [f"{root}/**"]), _DECLARATIONS]
    subject("group", GROUP_USER, everything)
    if upstream:
        subject("upstream", None, everything,
                {"link_protocols": sorted({ep.partition("/")[0] for ep in upstream})})

    queries = [K.pattern(cfg.robot, k.name) for k in K.KEYS if k.style == "query"]
    alive = K.pattern(cfg.robot, "alive")
    demand = [K.key(cfg.robot, "demand", stream=k.name, who="*") for k in K.KEYS if k.on_demand]
    subject("cli", CLI_USER, [
        ("ingress", ["put"], [K.pattern(cfg.robot, k) for k in OPERATOR_KEYS]),
        _DECLARATIONS,
        ("ingress", ["declare_subscriber"], [f"{root}/**"]),
        ("egress", ["put", "delete"], [f"{root}/**"]),
        ("ingress", ["query"], queries),
        ("egress", ["reply"], queries),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive]),
        ("egress", ["liveliness_token"], [alive]),
        ("ingress", ["liveliness_token"], demand),
    ])

    # the observer: reads every key and who is alive, and may ask for a stream at its full rate (a demand
    # token: a recorder's, which moves nothing); it publishes nothing, queries no agent, changes no memory
    subject("observer", OBSERVER_USER, [
        _DECLARATIONS,
        ("ingress", ["declare_subscriber"], [f"{root}/**"]),
        ("egress", ["put", "delete"], [f"{root}/**"]),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive]),
        ("egress", ["liveliness_token"], [alive]),
        ("ingress", ["liveliness_token"], demand),
    ])

    # the supervisor's own event: an agent's login that said it would pose as the supervisor to every agent
    not_theirs = [("ingress", ["put", "delete"], [K.key(cfg.robot, "event", name=_SUPERVISOR_EVENT)])]
    for name, cls in _agent_classes(cfg).items():
        if cls is None:
            subject(f"agent-{name}", agent_user(name), everything, denials=not_theirs)
            continue
        # its own error key only: a declared "error" is error/<its name>, never another agent's
        pub = [*_published(cfg.robot, cls), K.key(cfg.robot, "error", agent=name)]
        ask = [K.pattern(cfg.robot, k) for k in cls.writes if K.spec(k).style == "query"]
        reads = [K.pattern(cfg.robot, k) for k in cls.reads if K.spec(k).style == "pub/sub"]
        reads.append(K.key(cfg.robot, "cmd.control", agent=name))
        reads.append(K.key(cfg.robot, "event", name="agent_exited"))  # the framework's, for every agent
        serves = [K.pattern(cfg.robot, k) for k in cls.serves]
        # demand tokens: its own for a stream it reads; watching them for a stream it writes
        wants = [K.key(cfg.robot, "demand", stream=k, who=name) for k in cls.reads if K.spec(k).on_demand]
        demanded = [K.key(cfg.robot, "demand", stream=k, who="*") for k in cls.writes if K.spec(k).on_demand]
        subject(f"agent-{name}", agent_user(name), [
            ("ingress", ["put", "delete"], pub),
            _DECLARATIONS,
            ("ingress", ["query"], ask),
            ("egress", ["reply"], ask),
            ("ingress", ["declare_subscriber"], reads),
            ("egress", ["put", "delete"], reads),
            ("ingress", ["declare_queryable", "reply"], serves),
            ("egress", ["query"], serves),
            ("ingress", ["liveliness_token"], [K.key(cfg.robot, "alive", agent=name), *wants]),
            ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], demanded),
            ("egress", ["liveliness_token"], demanded),
        ], denials=not_theirs)
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def _agent_classes(cfg: Config) -> dict[str, Any]:
    """Every enabled agent's class (its declarations), None for one whose module cannot be loaded here (an agent
    of another host whose module is not installed here: it gets the robot's keys, and may speak on any)."""
    out: dict[str, Any] = {}
    for name, acfg in cfg.enabled_agents().items():
        try:
            out[name] = load_agent_class(acfg.module)
        except (ImportError, TypeError) as exc:
            log.warning("agent %s (%s) cannot be loaded here (%s): its access is not narrowed to its "
                        "declarations", name, acfg.module, exc)
            out[name] = None
    return out


def _published(robot: str, cls: Any) -> list[str]:
    """The key expressions of the pub/sub keys an agent of ``cls`` publishes, but its ``error/<name>``: its
    declared ``writes`` without ``"error"`` (never another agent's), a declared ``"event"`` narrowed to the events
    it names (:attr:`~isac_arch.agent_class.AgentBase.events`)."""
    out: list[str] = []
    events = getattr(cls, "events", None)
    for k in cls.writes:
        if K.spec(k).style != "pub/sub" or k == "error":
            continue
        if k == "event" and events is not None:
            out += [K.key(robot, "event", name=e) for e in events]
        else:
            out.append(K.pattern(robot, k))
    return out


# -- an envelope's source, bound to its login ----------------------------------------------------------------
class Seal:
    """The group's seal on an envelope: a keyed BLAKE2b (128 bits) of the frame, under a key of its own for each
    Zenoh key (derived from the group's seal key), so a sealed frame cannot pass for one of another key.

    Made and checked by the group's own logins; the operator's and the observer's hold no seal key. Only the keys
    the operator's login may publish too (:data:`OPERATOR_KEYS`) are sealed (:meth:`covers`): on every other key
    the router admits none but the group's own logins, which all hold the seal key, so a seal there would prove
    nothing the key does not (and the control loop's 500 Hz keys carry none).
    """

    __slots__ = ("_key", "_per_key", "_covered")

    def __init__(self, key: bytes, robot: str):
        self._key = key
        self._per_key: dict[str, bytes] = {}
        self._covered = frozenset(K.key(robot, k) for k in OPERATOR_KEYS)

    def covers(self, keyexpr: str) -> bool:
        """Whether a publication on ``keyexpr`` is sealed (a key the operator's login may publish too)."""
        return keyexpr in self._covered

    def _key_for(self, keyexpr: str) -> bytes:
        k = self._per_key.get(keyexpr)
        if k is None:
            if len(self._per_key) >= 4096:  # event/<name> names are the senders' choice: keep it bounded
                self._per_key.clear()
            k = self._per_key[keyexpr] = hashlib.blake2b(keyexpr.encode(), key=self._key, digest_size=32).digest()
        return k

    def tag(self, keyexpr: str, frame: bytes) -> bytes:
        return hashlib.blake2b(frame, key=self._key_for(keyexpr), digest_size=16).digest()

    def valid(self, keyexpr: str, frame: bytes, tag: bytes | None) -> bool:
        return tag is not None and hmac.compare_digest(self.tag(keyexpr, frame), tag)


def speakers(cfg: Config) -> dict[str, list[str] | None]:
    """Who may speak for whom: each enabled agent's name -> the key expressions of the pub/sub keys its class
    declares it writes (the router's access control lets its login publish there and nowhere else; None: its
    class cannot be loaded here, any key), and the supervisor's (its ``event/agent_exited``, which no agent's
    login may publish). An envelope claiming one of these names is one of the group's; each also speaks on its
    own ``error/<name>``."""
    out: dict[str, list[str] | None] = {SUPERVISOR: [K.key(cfg.robot, "event", name=_SUPERVISOR_EVENT)]}
    for name, cls in _agent_classes(cfg).items():
        out[name] = None if cls is None else _published(cfg.robot, cls)  # SourceCheck adds its error/<name>
    return out


def sources_env(cfg: Config) -> str:
    """What the supervisor gives its agents in ``$ISAC_SOURCES`` (JSON): the group's seal key and
    :func:`speakers`. Empty unless the group's credential is in use (``zenoh.auth.mode`` 'group'): without the
    router's access control a key proves nothing."""
    if cfg.zenoh.auth.mode != "group":
        return ""
    return json.dumps({"seal": _group_credential(cfg).seal_key().hex(), "robot": cfg.robot,
                       "speakers": speakers(cfg)})


def source_rules(environ: Mapping[str, str] | None = None) -> tuple[Seal, dict[str, list[str] | None]] | None:
    """The seal and the speakers an agent's process was given (``$ISAC_SOURCES``), None when it was given none."""
    raw = (os.environ if environ is None else environ).get(SOURCES_ENV)
    if not raw:
        return None
    data = json.loads(raw)
    return Seal(bytes.fromhex(data["seal"]), data["robot"]), data["speakers"]


def envelope_seal(cfg: Config, *, role: str) -> Seal | None:
    """The seal a session of ``cfg`` puts on what it publishes: an agent's, given by its supervisor
    (``$ISAC_SOURCES``); a client's presenting the group's own user (the harness, ``isac replay``), from the
    group credential; None for the operator's and the observer's logins, and without the group credential."""
    if cfg.zenoh.auth.mode != "group":
        return None
    if role == "agent":
        rules = source_rules()
        return rules[0] if rules else None
    if cfg.zenoh.auth.user != GROUP_USER:
        return None
    cred = load_credential(cfg)
    return Seal(cred.seal_key(), cfg.robot) if isinstance(cred, Credential) else None


# -- TLS: the group's own certificate authority ------------------------------------------------------------
#: how long the group's certificates are valid (a private CA of one group: renewed by deleting the files)
_TLS_DAYS = 3650


@dataclass(frozen=True)
class TlsFiles:
    """The group's TLS files, beside its credential (every one mode 0600; ``ca_key`` only where it was made)."""

    ca: Path
    ca_key: Path
    router: Path
    router_key: Path
    host: Path
    host_key: Path


def tls_files(cfg: Config) -> TlsFiles:
    d = credential_path(cfg).parent
    return TlsFiles(*(d / f"tls-{n}" for n in ("ca.pem", "ca.key", "router.pem", "router.key", "host.pem",
                                              "host.key")))


def uses_tls(endpoints: list[str]) -> bool:
    return any(ep.startswith("tls/") for ep in endpoints)


def _names(cfg: Config) -> tuple[list[str], list[Any]]:
    """The router certificate's names: this host's, loopback's, and every address it is told to listen on."""
    dns, ips = ["localhost", socket.gethostname()], [ipaddress.ip_address("127.0.0.1")]
    for ep in cfg.zenoh.listen:
        host = ep.partition("/")[2].split("#", 1)[0].rsplit(":", 1)[0].strip("[]")
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            if host:
                dns.append(host)
            continue
        if not ip.is_unspecified:
            ips.append(ip)
    return sorted(set(dns)), sorted(set(ips), key=str)


def ensure_tls(cfg: Config, *, router: bool) -> TlsFiles:
    """The group's TLS files; with ``router`` those missing are made (a CA first, here only), else they must be
    here (imported: ``isac import``). Raises :class:`CredentialError` in one line."""
    f = tls_files(cfg)
    if not router or f.router.exists():
        missing = [p for p in (f.ca, f.host, f.host_key) + ((f.router, f.router_key) if router else ()) if
                   not p.exists()]
        if missing:
            raise CredentialError(
                f"no TLS host certificate at {missing[0]}: a tls/ link needs the group's; on the group's host run "
                "`isac export FILE`, then `isac import FILE` here")
        return f
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    def pem_key(key: Any) -> str:
        return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                                 serialization.NoEncryption()).decode()

    def name(cn: str) -> Any:
        return x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, f"isac {cfg.robot}"),
                          x509.NameAttribute(NameOID.COMMON_NAME, cn)])

    now = datetime.datetime.now(datetime.timezone.utc) - datetime.timedelta(minutes=5)
    try:
        if not f.ca.exists():
            if f.host.exists():
                raise CredentialError(f"{f.host} is another host's certificate (imported) and no CA is here: a "
                                      "router that listens on tls/ runs on the group's host")
            key = ec.generate_private_key(ec.SECP256R1())
            _write_private(f.ca_key, pem_key(key), replace=False)  # two racing: the first one's key
            key = serialization.load_pem_private_key(f.ca_key.read_bytes(), None)
            ca = (x509.CertificateBuilder().subject_name(name(f"isac {cfg.robot} group CA"))
                  .issuer_name(name(f"isac {cfg.robot} group CA")).public_key(key.public_key())
                  .serial_number(x509.random_serial_number()).not_valid_before(now)
                  .not_valid_after(now + datetime.timedelta(days=_TLS_DAYS))
                  .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                  .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                               content_commitment=False, key_encipherment=False,
                                               data_encipherment=False, key_agreement=False, encipher_only=False,
                                               decipher_only=False), critical=True)
                  .sign(key, hashes.SHA256()))
            _write_private(f.ca, ca.public_bytes(serialization.Encoding.PEM).decode(), replace=False)
        if not f.ca_key.exists():
            raise CredentialError(f"no {f.ca_key}: the group's CA key is on the host that made {f.ca}; a router "
                                  "that listens on tls/ runs there")
        ca_key = serialization.load_pem_private_key(f.ca_key.read_bytes(), None)
        ca = x509.load_pem_x509_certificate(f.ca.read_bytes())

        def issue(cn: str, usage: Any, sans: list[Any]) -> tuple[str, str]:
            key = ec.generate_private_key(ec.SECP256R1())
            b = (x509.CertificateBuilder().subject_name(name(cn)).issuer_name(ca.subject)
                 .public_key(key.public_key()).serial_number(x509.random_serial_number()).not_valid_before(now)
                 .not_valid_after(now + datetime.timedelta(days=_TLS_DAYS))
                 .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                 .add_extension(x509.ExtendedKeyUsage([usage]), critical=False))
            if sans:
                b = b.add_extension(x509.SubjectAlternativeName(sans), critical=False)
            cert = b.sign(ca_key, hashes.SHA256())
            return cert.public_bytes(serialization.Encoding.PEM).decode(), pem_key(key)

        dns, ips = _names(cfg)
        # a certificate for serving only, one for connecting only: the host certificate every other host
        # holds can never pass for the router
        cert, key = issue(f"isac {cfg.robot} router", ExtendedKeyUsageOID.SERVER_AUTH,
                          [x509.DNSName(d) for d in dns] + [x509.IPAddress(i) for i in ips])
        _write_private(f.router_key, key, replace=True)
        _write_private(f.router, cert, replace=True)
        if not f.host.exists():
            cert, key = issue(f"isac {cfg.robot} host", ExtendedKeyUsageOID.CLIENT_AUTH, [])
            _write_private(f.host_key, key, replace=True)
            _write_private(f.host, cert, replace=True)
    except OSError as exc:
        raise CredentialError(f"cannot write the group's TLS files in {f.ca.parent}: {exc.strerror or exc}") from None
    log.info("made the group's TLS certificates in %s", f.ca.parent)
    return f


def tls_settings(cfg: Config, *, listening: bool) -> dict[str, Any]:
    """Zenoh's ``transport/link/tls`` for a session with ``tls/`` endpoints: the group's files (or those the
    config names, ``zenoh.tls``), mutual TLS when ``listening``."""
    tc = cfg.zenoh.tls
    f = ensure_tls(cfg, router=listening)
    out: dict[str, Any] = {"root_ca_certificate": tc.root_ca_certificate or str(f.ca),
                           "connect_certificate": tc.connect_certificate or str(f.host),
                           "connect_private_key": tc.connect_private_key or str(f.host_key),
                           "verify_name_on_connect": tc.verify_name,
                           # both ends: a client presents its certificate only when it is on
                           "enable_mtls": True}
    if listening:
        out.update(listen_certificate=tc.listen_certificate or str(f.router),
                   listen_private_key=tc.listen_private_key or str(f.router_key))
    return out


# -- another host's files: one file to carry ----------------------------------------------------------------
def export_login(cfg: Config, login: str) -> str:
    """What another host needs, as one JSON text (keep it private): the group's credential (``login`` 'group':
    a host that runs agents) or one login's, and the group's host certificate with the CA's certificate."""
    if login not in LOGINS:
        raise CredentialError(f"no login {login!r}: expected one of {', '.join(LOGINS)}")
    cred = _group_credential(cfg)
    if login == "group":
        body: dict[str, Any] = json.loads(cred.model_dump_json())
    else:
        user = LOGINS[login]
        body = {"version": 1, "kind": "login", "login": login, "user": user, "password": cred.password(user)}
    f = tls_files(cfg)
    # the group's host makes its certificates now if it has none yet; a host that imported them passes them on
    f = ensure_tls(cfg, router=not (f.host.exists() and not f.ca_key.exists()))
    tls = {"ca": f.ca.read_text(), "host": f.host.read_text(), "host_key": f.host_key.read_text()}
    return json.dumps({"kind": "isac-login", "version": 1, "robot": cfg.robot, "login": login,
                       "credential": body, "tls": tls}, indent=1) + "\n"


def import_login(cfg: Config, text: str, *, replace: bool = False) -> list[Path]:
    """Write an exported login (:func:`export_login`) into this host's data dir; the files written."""
    try:
        data = json.loads(text)
        if data.get("kind") != "isac-login":
            raise ValueError
        body = data["credential"]
        (Login if body.get("kind") == "login" else Credential).model_validate(body)
    except (ValueError, KeyError, TypeError, AttributeError, ValidationError):
        raise CredentialError("not a file of `isac export` (expected its JSON with a credential)") from None
    if data.get("robot") != cfg.robot:
        raise CredentialError(f"the login is robot {data.get('robot')!r}'s, this config's robot is {cfg.robot!r}: "
                              "give --robot or the group's config")
    path = credential_path(cfg)
    if path.exists() and not replace:
        raise CredentialError(f"{path} exists: it is kept (give --replace to overwrite it with this login)")
    f = tls_files(cfg)
    written = [path]
    try:
        _write_private(path, json.dumps(body, indent=1) + "\n", replace=True)
        tls = data.get("tls") or {}
        for p, k in ((f.ca, "ca"), (f.host, "host"), (f.host_key, "host_key")):
            if tls.get(k):
                _write_private(p, tls[k], replace=True)
                written.append(p)
    except OSError as exc:
        raise CredentialError(f"cannot write {path.parent}: {exc.strerror or exc}") from None
    return written
