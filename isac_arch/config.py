"""Configuration: ``config/default.toml`` read into pydantic models, with environment overrides.

A bad file is refused with the offending key, what was expected and what came. Environment variables
``ISAC__A__B=value`` override key ``a.b`` (the value is parsed as TOML if it parses, else kept as a string),
e.g. ``ISAC__ROBOT=isac2`` or ``ISAC__ZENOH__LISTEN='["tcp/127.0.0.1:7500"]'``.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, field_validator, model_validator

from .params import ConfigError, check_agents  # ConfigError is defined there, below this module

__all__ = [
    "ConfigError",
    "AgentConfig",
    "PriorityConfig",
    "ZenohConfig",
    "Config",
    "DEFAULT_CONFIG",
    "load_config",
    "origin_of",
    "with_port",
]

#: The embedded defaults, shipped inside the package so a user's clone needs nothing else.
DEFAULT_CONFIG = Path(__file__).with_name("default.toml")


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PriorityConfig(_Strict):
    """What an agent's loop thread asks of the OS scheduler when it starts, as ros2_control's controller_manager
    does for its control loop: SCHED_FIFO at ``fifo``, else (not set, or refused) the nice value ``nice``. Asking
    needs root, CAP_SYS_NICE or RLIMIT_RTPRIO / RLIMIT_NICE; when refused, one log line, and the agent runs on at
    the priority it had."""

    fifo: int | None = Field(None, ge=1, le=99, description="SCHED_FIFO at this real-time priority (1-99)")
    nice: int | None = Field(None, ge=-20, le=19, description="this nice value (when fifo is not set or refused)")


class AgentConfig(_Strict):
    """One agent of the group: where its class lives, how it is supervised, its own parameters."""

    module: str = Field(description="'package.module:Class' of the agent")
    enabled: bool = True
    restart: Literal["never", "on-failure", "always"] = "on-failure"
    max_restarts: int = Field(10, ge=0, description="restarts allowed within restart_window_s; then it stays failed")
    # as systemd's StartLimitIntervalSec: only the restarts of the last window count, so crashes spread over
    # hours never exhaust the budget, and a crash loop still ends
    restart_window_s: float = Field(60.0, gt=0, allow_inf_nan=False)
    rate_hz: float | None = Field(None, gt=0)
    host: str = Field("local", description="which host runs it; `isac up --host NAME` starts only those")
    #: the process it runs in: agents of one ``process`` name share one spawned process, each in its own thread
    #: with its own session, loop and liveliness token (default: a process of its own, named as the agent)
    process: str | None = Field(None, pattern=r"^[A-Za-z0-9_\-]+$", max_length=64)
    params: dict[str, Any] = Field(default_factory=dict)
    #: what its loop thread asks of the OS scheduler (None: nothing asked)
    priority: PriorityConfig | None = None

    @field_validator("module")
    @classmethod
    def _module(cls, v: str) -> str:
        if ":" not in v:
            raise ValueError(f"expected 'package.module:Class', got {v!r}")
        return v


class AuthConfig(_Strict):
    """Who may talk to the group's router: see docs/configuration.md and :mod:`isac_arch.credential`."""

    mode: Literal["group", "usrpwd", "off"] = Field(
        "group", description="'group': the credential `isac up` generates, with access control; 'usrpwd': the "
                             "user/password/dictionary_file below, for everyone; 'off': anyone who reaches the router")
    #: in 'usrpwd' mode what every client presents; in 'group' mode, when set, what this client presents
    #: (the supervisor sets them for each agent it spawns), else the CLI's user of the credential file
    user: str = ""
    password: str = ""
    dictionary_file: str = ""
    credential_file: str = Field("", description="the group credential; default <paths.data_dir>/credential.json")

    @model_validator(mode="before")
    @classmethod
    def _enabled(cls, data: Any) -> Any:
        # `enabled = true` asked for usrpwd before `mode` existed; `enabled = false` was the old default and so
        # says nothing about wanting auth off: it leaves the default (only `mode = "off"` turns auth off)
        if isinstance(data, dict) and "enabled" in data:
            data = dict(data)
            enabled = data.pop("enabled")
            if not isinstance(enabled, bool):
                raise ValueError(f"enabled must be true or false, got {enabled!r}")
            if enabled:
                if data.get("mode", "usrpwd") != "usrpwd":
                    raise ValueError(f"enabled = true means mode 'usrpwd', but mode is {data['mode']!r}")
                data["mode"] = "usrpwd"
        return data

    @property
    def enabled(self) -> bool:
        return self.mode != "off"


class TlsConfig(_Strict):
    """TLS on the links: every ``tls/`` endpoint uses it, with the group's own certificates (made by `isac up`,
    :func:`isac_arch.credential.ensure_tls`) unless these files are named. See docs/multi-host.md."""

    #: true: write these files into Zenoh's settings even without a tls/ endpoint (the old meaning)
    enabled: bool = False
    root_ca_certificate: str = ""
    listen_certificate: str = ""
    listen_private_key: str = ""
    connect_certificate: str = ""
    connect_private_key: str = ""
    #: check that the router's certificate names the address connected to (the group's own certificate names
    #: loopback, the host's name and the listen addresses it was made with; off: any certificate of the group's
    #: CA, which only the group's host holds the key of)
    verify_name: bool = False


class ZenohConfig(_Strict):
    mode: Literal["router", "connect"] = Field(
        "router", description="'router': the group runs its own router; 'connect': join `connect` endpoints"
    )
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    connect: list[str] = Field(default_factory=list)
    multicast_scouting: bool = False
    auth: AuthConfig = Field(default_factory=AuthConfig)
    #: with auth off, `isac up` refuses to listen beyond loopback unless this says it is meant
    allow_insecure: bool = False
    tls: TlsConfig = Field(default_factory=TlsConfig)
    #: a router counts a link (to another host's router, or a client) lost after this long without a word
    #: from its other end: then the agents behind it are gone (their liveliness tokens), and waiting on them ends
    link_lease_s: float = Field(3.0, ge=0.5, le=60.0, allow_inf_nan=False)
    #: Zenoh's shared-memory transport between the processes of one host (its default is on: every session
    #: then maps a 16 MB pool once it sends a message over 3 kB, and the router maps every sender's)
    shared_memory: bool = False


class SupervisorConfig(_Strict):
    backoff_initial_s: float = Field(0.2, gt=0)
    backoff_max_s: float = Field(5.0, gt=0)
    stable_after_s: float = Field(30.0, gt=0, description="an agent up this long has its backoff reset")
    stop_timeout_s: float = Field(5.0, gt=0)
    #: a starting process whose agents report no new start-up phase (spawned, imported, connected, ready) for
    #: this long is stalled: the supervisor kills it (a failure, restarted per its policy) and `isac up --detach`
    #: stops the group naming the agent and its phase. `isac up --timeout N` sets it for one start.
    start_stall_s: float = Field(60.0, gt=0, le=3600, allow_inf_nan=False)
    #: replaced by start_stall_s; never read (still accepted, so an older config file loads)
    start_timeout_s: float | None = Field(None, gt=0)
    #: fork the processes of agents that declare ``shared_imports`` from one server that has imported those
    #: libraries once, so that they share that memory (``isac_arch._preload``); off: every process a fresh interpreter
    fork_server: bool = True
    #: what the fork server imports before it forks: the framework alone (NumPy, pydantic, Zenoh's binding, the agent
    #: loop), or also every library the agents declare as ``shared_imports`` (their memory shared after work, but
    #: mapped by every process from the start). Measured alone on 2 cores, ``isac bench footprint --taught 100``:
    #: framework 180 MB at rest, 473 MB after 100 models, ready 1.75 s; shared 272 MB, 408 MB, 2.87 s (both with
    #: MALLOC_ARENA_MAX=2; the default without it 184 MB, 489 MB, 1.84 s)
    fork_server_preload: Literal["framework", "shared"] = "framework"


class PathsConfig(_Strict):
    data_dir: str = "./isac-data"
    #: empty: ``<data_dir>/ltm.sqlite``, so moving the data dir moves the memory with it
    ltm: str = ""

    @model_validator(mode="after")
    def _under_data_dir(self) -> "PathsConfig":
        if not self.ltm:
            self.ltm = str(Path(self.data_dir) / "ltm.sqlite")
        return self


class Config(_Strict):
    robot: str = Field("isac", pattern=r"^[A-Za-z0-9_\-]+$")
    #: the body the group drives: an ``isac_arch.bodies`` entry point (``isac bodies`` lists them)
    body: str = Field("isac", pattern=r"^[A-Za-z0-9_\-]+$")
    log_level: Literal["DEBUG", "INFO", "WARNING", "ERROR"] = "INFO"
    zenoh: ZenohConfig = Field(default_factory=ZenohConfig)
    supervisor: SupervisorConfig = Field(default_factory=SupervisorConfig)
    paths: PathsConfig = Field(default_factory=PathsConfig)
    agents: dict[str, AgentConfig] = Field(default_factory=dict)
    lexicon: dict[str, dict[str, list[str]]] = Field(default_factory=dict)
    #: free-form sections for skills and the simulation, read by whoever owns them
    skills: dict[str, dict[str, Any]] = Field(default_factory=dict)
    source: str | None = None
    #: dotted key -> where its value came from, when not the file (``environment ISAC__...``, ``--port 7911``)
    _origins: dict[str, str] = PrivateAttr(default_factory=dict)

    def origin(self, dotted: str) -> str:
        """Where the value of ``dotted`` came from: the flag, the environment variable, or the file."""
        return origin_of(dotted, self._origins, self.source or "the defaults")

    def enabled_agents(self, host: str | None = None) -> dict[str, AgentConfig]:
        return {
            n: a for n, a in self.agents.items() if a.enabled and (host is None or a.host in (host, "any"))
        }

    def processes(self, host: str | None = None) -> dict[str, list[str]]:
        """Process name -> the enabled agents it runs, in the config's order (a process is placed where its
        first agent is): an agent without ``process`` runs in its own, named as the agent."""
        out: dict[str, list[str]] = {}
        for n, a in self.enabled_agents(host).items():
            out.setdefault(a.process or n, []).append(n)
        return out

    @model_validator(mode="after")
    def _processes(self) -> "Config":
        # a process named as an agent runs that agent: its log file is the agent's, and `isac restart` names it
        for n, a in self.agents.items():
            p = a.process
            if p is not None and p != n and p in self.agents and (self.agents[p].process or p) != p:
                raise ValueError(f"agents.{n}.process: {p!r} is the name of agent {p!r}, which runs in process "
                                 f"{self.agents[p].process!r}: name the shared process otherwise")
        return self

    def data_path(self, *parts: str) -> Path:
        return Path(self.paths.data_dir).joinpath(*parts)


def _set_path(d: dict[str, Any], path: list[str], value: Any) -> None:
    for p in path[:-1]:
        d = d.setdefault(p, {})
        if not isinstance(d, dict):
            raise ConfigError(f"environment override {'.'.join(path)}: {p} is not a table")
    d[path[-1]] = value


def _parse_env_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        return raw


def apply_env(data: dict[str, Any], environ: dict[str, str] | None = None,
              origins: dict[str, str] | None = None) -> dict[str, Any]:
    """Apply ``ISAC__A__B=value`` overrides to ``data``; ``origins`` (dotted key -> where its value came from)
    gets the variable's name for each key it sets."""
    environ = os.environ if environ is None else environ
    for name, raw in sorted(environ.items()):
        if name.startswith("ISAC__"):
            path = [p.lower() for p in name[len("ISAC__"):].split("__") if p]
            if path:
                _set_path(data, path, _parse_env_value(raw))
                if origins is not None:
                    origins[".".join(path)] = f"environment {name}"
    return data


def with_port(endpoints: list[str], port: int) -> list[str]:
    """``endpoints`` with their port replaced (``tcp/127.0.0.1:7447`` -> ``tcp/127.0.0.1:PORT``)."""
    out = []
    for ep in endpoints:
        head, sep, tail = ep.rpartition(":")
        out.append(f"{head}:{port}" + (tail[tail.index("#"):] if "#" in tail else "") if sep else ep)
    return out


def origin_of(loc: str, origins: dict[str, str], default: str) -> str:
    """Where the value at dotted key ``loc`` came from: the most specific override that set it or a table
    holding it, else ``default`` (the file)."""
    best = ""
    for k in origins:
        if (loc == k or loc.startswith(k + ".") or k.startswith(loc + ".")) and len(k) > len(best):
            best = k
    return origins[best] if best else default


def _format_errors(exc: ValidationError, source: str, origins: dict[str, str] | None = None) -> str:
    rows = []
    for e in exc.errors():
        loc = ".".join(str(x) for x in e["loc"])
        got = e.get("input")
        got_s = repr(got) if not isinstance(got, dict) else "a table"
        if not loc:  # a check across keys (the model's own): its message names them
            msg = e["msg"].removeprefix("Value error, ")
            rows.append((origin_of(msg.split(":", 1)[0], origins or {}, source), msg))
            continue
        rows.append((origin_of(loc, origins or {}, source), f"{loc}: {e['msg']} (got {got_s})"))
    where = dict.fromkeys(o for o, _ in rows)
    if len(rows) == 1:  # the usual case: one bad value, in one line with where it came from
        return f"{rows[0][0]}: invalid configuration: {rows[0][1]}"
    if len(where) == 1:
        return "\n".join([f"{next(iter(where))}: invalid configuration"] + [f"  {r}" for _, r in rows])
    return "\n".join(["invalid configuration"] + [f"  {r} (from {o})" for o, r in rows])


def load_config(path: str | Path | None = None, *, environ: dict[str, str] | None = None,
                port: int | None = None, robot: str | None = None, body: str | None = None) -> Config:
    """Read a TOML file (default: ``$ISAC_CONFIG``, else the embedded ``default.toml``), apply the ``ISAC__``
    environment overrides, then ``port``, ``robot`` and ``body`` (the CLI's ``--port``, ``--robot``, ``--body``: a flag beats the
    environment, the environment beats the file), and validate. An error names where the bad value came from:
    the file, the environment variable, or the flag."""
    environ = os.environ if environ is None else environ
    p = Path(path) if path is not None else Path(environ.get("ISAC_CONFIG", DEFAULT_CONFIG))
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read config file {p}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    origins: dict[str, str] = {}
    data = apply_env(data, environ, origins)
    if port is not None:
        zc = data.setdefault("zenoh", {})
        if not isinstance(zc, dict):
            raise ConfigError(f"--port {port}: zenoh is not a table in {p}")
        zc["listen"] = with_port(list(zc.get("listen") or ["tcp/127.0.0.1:7447"]), port)
        origins["zenoh.listen"] = f"--port {port}"
        if zc.get("mode") == "connect" and zc.get("connect"):
            zc["connect"] = with_port(list(zc["connect"]), port)
            origins["zenoh.connect"] = f"--port {port}"
    if robot is not None:
        data["robot"] = robot
        origins["robot"] = f"--robot {robot}"
    if body is not None:
        data["body"] = body
        origins["body"] = f"--body {body}"
    data["source"] = str(p)
    try:
        cfg = Config.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_errors(exc, str(p), origins)) from None
    try:
        check_agents(cfg)  # the core agents' params (a skill's agent is checked by the group, which loads it)
    except ConfigError as exc:
        msg = str(exc)
        raise ConfigError(f"{origin_of(msg.split(':', 1)[0], origins, str(p))}: {msg}") from None
    cfg._origins = origins
    return cfg
