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
- ``isac-cli``: what the CLI verbs do: publish percepts, subscribe to anything of the robot, query the
  queryables of the key table, watch liveliness, and demand an on-demand stream at full rate (``isac watch``,
  ``isac record``: a ``demand/<stream>/<who>`` token). It cannot publish setpoints or sensor samples, serve a
  queryable, or hold any other liveliness token (an agent's ``alive/<name>``).
- ``isac-group``: everything under ``isac/<robot>/``: the group's own identity, for a supervisor that joins
  from another host (``isac up --connect``) and for the test harness. Whoever holds the file can take any
  agent's identity anyway: the file is the trust boundary, the subjects are least privilege.

The supervisor's own session is the router: Zenoh applies access control to remote sessions only.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import logging
import os
import secrets
import stat
import tempfile
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, ValidationError

from . import keys as K
from .agent_class import load_agent_class
from .config import Config

__all__ = [
    "CLI_USER",
    "GROUP_USER",
    "Credential",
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
]

log = logging.getLogger("isac.credential")

CLI_USER = "isac-cli"
GROUP_USER = "isac-group"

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
        secret = self.cli_secret if user == CLI_USER else self.group_secret
        return hmac.new(secret.encode(), user.encode(), hashlib.sha256).hexdigest()


def credential_path(cfg: Config) -> Path:
    f = cfg.zenoh.auth.credential_file
    return Path(f) if f else cfg.data_path("credential.json")


def _dictionary_path(cfg: Config) -> Path:
    return credential_path(cfg).with_name(f"zenoh-users-{cfg.robot}.txt")


def is_protected(path: Path) -> bool:
    """A file of this module's, which no request from the network may overwrite (``ObserverContext.path``)."""
    return path.name == "credential.json" or (path.name.startswith("zenoh-users-") and path.suffix == ".txt")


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


def load_credential(cfg: Config) -> Credential:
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
        return Credential.model_validate_json(text)
    except ValidationError:
        raise CredentialError(f"{path} is not an isac group credential (delete it and run `isac up` "
                              "to make a new one; every client then needs the new file)") from None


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


def check_exposure(cfg: Config) -> None:
    """Refuse a router that anyone beyond this host could use, unless the config says it is meant."""
    zc = cfg.zenoh
    if zc.auth.mode != "off" or zc.allow_insecure:
        return
    wide = [ep for ep in zc.listen if not _is_local(ep)]
    if wide:
        raise CredentialError(
            f"zenoh.listen {', '.join(wide)} reaches beyond this host and zenoh.auth.mode is 'off': anyone there "
            "could move the arm; use authentication (the default), or set zenoh.allow_insecure = true")


def prepare(cfg: Config, *, router: bool) -> Config:
    """What the supervisor calls before its session opens: the config it (and its agents) then use.

    With ``router`` the credential is created if missing and the router's user dictionary written; joining
    another host's router (``isac up --connect``) needs that host's credential file here.
    """
    if router:
        check_exposure(cfg)
    if cfg.zenoh.auth.mode != "group":
        return cfg
    cred = ensure_credential(cfg) if router else load_credential(cfg)
    if router:
        users = [CLI_USER, GROUP_USER, *(agent_user(n) for n in cfg.enabled_agents())]
        try:
            _write_private(_dictionary_path(cfg), "".join(f"{u}:{cred.password(u)}\n" for u in users),
                           replace=True)
        except OSError as exc:
            raise CredentialError(f"cannot write {_dictionary_path(cfg)}: {exc.strerror or exc}") from None
    return as_user(cfg, GROUP_USER, cred)


def as_user(cfg: Config, user: str, cred: Credential | None = None) -> Config:
    """``cfg`` whose sessions present ``user`` of the group credential (unchanged unless mode is 'group')."""
    if cfg.zenoh.auth.mode != "group":
        return cfg
    cred = cred or load_credential(cfg)
    auth = cfg.zenoh.auth.model_copy(update={"user": user, "password": cred.password(user)})
    return cfg.model_copy(update={"zenoh": cfg.zenoh.model_copy(update={"auth": auth})})


def for_agent(cfg: Config, name: str) -> Config:
    """The config a spawned agent gets: its own user and password, derived (the secrets stay here)."""
    return as_user(cfg, agent_user(name))


def zenoh_settings(cfg: Config, *, role: str) -> dict[str, Any]:
    """Zenoh settings (json5 path -> value) for a session of this group in 'group' mode; else none."""
    auth = cfg.zenoh.auth
    if auth.mode != "group":
        return {}
    if role == "router":
        dictionary = _dictionary_path(cfg)
        if not dictionary.exists():
            raise CredentialError(f"no {dictionary}: the router's users are written by `isac up` "
                                  "(isac_arch.credential.prepare)")
        return {"transport/auth/usrpwd": {"user": auth.user or GROUP_USER, "password": auth.password,
                                          "dictionary_file": str(dictionary)},
                "access_control": access_control(cfg)}
    if auth.user:
        return {"transport/auth/usrpwd": {"user": auth.user, "password": auth.password}}
    cred = load_credential(cfg)
    return {"transport/auth/usrpwd": {"user": CLI_USER, "password": cred.password(CLI_USER)}}


def access_control(cfg: Config) -> dict[str, Any]:
    """The router's Zenoh ``access_control``: default deny, one subject per user (see the module docstring).

    Flows are the router's: ``ingress`` is what a session sends it, ``egress`` what it forwards to a session.
    """
    root = f"{K.ROOT}/{cfg.robot}"
    rules: list[dict[str, Any]] = []
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def subject(sid: str, user: str, grants: list[tuple[str, list[str], list[str]]]) -> None:
        ids = []
        for i, (flow, messages, key_exprs) in enumerate(grants):
            if not key_exprs:
                continue
            rid = f"{sid}-{i}"
            rules.append({"id": rid, "permission": "allow", "flows": [flow], "messages": messages,
                          "key_exprs": sorted(set(key_exprs))})
            ids.append(rid)
        subjects.append({"id": sid, "usernames": [user]})
        policies.append({"rules": ids, "subjects": [sid]})

    everything = [("ingress", _ALL, [f"{root}/**"]), ("egress", _ALL, [f"{root}/**"]), _DECLARATIONS]
    subject("group", GROUP_USER, everything)

    queries = [K.pattern(cfg.robot, k.name) for k in K.KEYS if k.style == "query"]
    alive = K.pattern(cfg.robot, "alive")
    percepts = f"{root}/percept/**"
    demand = [K.key(cfg.robot, "demand", stream=k.name, who="*") for k in K.KEYS if k.on_demand]
    subject("cli", CLI_USER, [
        ("ingress", ["put"], [percepts]),
        _DECLARATIONS,
        ("ingress", ["declare_subscriber"], [f"{root}/**"]),
        ("egress", ["put", "delete"], [f"{root}/**"]),
        ("ingress", ["query"], queries),
        ("egress", ["reply"], queries),
        ("ingress", ["declare_liveliness_subscriber", "liveliness_query"], [alive]),
        ("egress", ["liveliness_token"], [alive]),
        ("ingress", ["liveliness_token"], demand),
    ])

    for name, acfg in cfg.enabled_agents().items():
        try:
            cls = load_agent_class(acfg.module)
        except (ImportError, TypeError) as exc:
            # an agent of another host whose module is not installed here: it gets the robot's keys
            log.warning("agent %s (%s) cannot be loaded here (%s): its access is not narrowed to its "
                        "declarations", name, acfg.module, exc)
            subject(f"agent-{name}", agent_user(name), everything)
            continue
        pub = [K.pattern(cfg.robot, k) for k in cls.writes if K.spec(k).style == "pub/sub"]
        pub.append(K.key(cfg.robot, "error", agent=name))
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
        ])
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
