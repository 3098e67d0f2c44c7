"""The parameters each agent reads (``[agents.<name>.params]``), declared as pydantic models.

An agent reads its parameters from ``self.params`` when it starts, in its own process: a typo there, or a
safety limit no arm could mean, would only show as a crash loop of that process. So the group checks every
agent's parameters against its model before it spawns anything, and ``load_config`` does it already for the
core agents (their models live here, so the check needs no agent class imported, nor MuJoCo).

An agent of a skill declares its own model the same way, as a class attribute::

    class MyParams(AgentParams):
        gain: float = Field(1.0, gt=0)

    class MyAgent(Agent):
        params_model = MyParams

An agent that declares no model (and is not a core agent) has its parameters unchecked, as before.
"""

from __future__ import annotations

import multiprocessing as mp
import traceback
from typing import TYPE_CHECKING, Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .agent_class import declaration, described, import_agent_class, register_described

if TYPE_CHECKING:
    from .config import AgentConfig, Config

__all__ = ["AgentParams", "SafetyParams", "CORE_PARAMS", "params_model", "check_params", "check_agents",
           "describe_agents", "ConfigError"]


class ConfigError(ValueError):
    """A value of the configuration refused (import it from :mod:`isac_arch.config`, which checks these
    parameters when it loads a file: it is defined here, where the first of them is raised)."""


class AgentParams(BaseModel):
    """Base of an agent's parameter model: no unknown parameter, no coercion (``"0.1"`` is not a number)."""

    model_config = ConfigDict(extra="forbid", strict=True)


def _real(default: float, *, gt: float | None = None, ge: float | None = None, le: float | None = None) -> Any:
    return Field(default, gt=gt, ge=ge, le=le, allow_inf_nan=False)


Hz = Annotated[float, Field(gt=0, le=100_000, allow_inf_nan=False)]
Seconds = Annotated[float, Field(gt=0, le=86_400, allow_inf_nan=False)]


class SafetyParams(AgentParams):
    """The reactive loop's limits, within what the arm can physically mean.

    The arm's joint torques are at most 60 N m on a ~0.5 m lever, so it cannot press much beyond 100 N:
    a contact limit above 200 N, or a wrist limit above 1,000 N, would never trigger and is a mistake; a
    margin of more than 0.5 rad would stop the arm across most of its range."""

    force_limit_n: float = _real(15.0, gt=0, le=200.0)
    wrench_limit_n: float = _real(60.0, gt=0, le=1000.0)
    joint_margin_rad: float = _real(0.02, ge=0, le=0.5)


class ActuatorParams(AgentParams):
    pacing: Literal["realtime", "fast"] = "realtime"
    idle_hz: Hz = 50.0
    teach_slice_s: Seconds = 0.02
    setpoint_timeout_s: Seconds = 0.05  # no setpoint for this long (simulation time): the arm holds where it is
    # realtime pacing: every control step the latest setpoint is carried along the execution's open-loop
    # trajectory (its reference) to now; setpoints later than follow_after_s count as a stall, and along the
    # reference the arm holds only when none came for stall_hold_s (simulation time)
    follow_after_s: Seconds = 0.006
    stall_hold_s: Seconds = 0.5
    # fast pacing: the steps wait for the setpoints; a setpoint late by this much (wall) means they stopped
    fast_setpoint_timeout_s: Seconds = 2.0
    # fast pacing: an arm let go while moving settles at full physics speed (at most this simulation time),
    # not at idle_hz; below settle_qd_rad_s on every joint it is at rest
    settle_max_s: float = _real(1.0, ge=0, le=60.0)
    settle_qd_rad_s: float = _real(1e-3, gt=0, le=1.0)
    # while nobody demands the sensor streams (Blackboard.want) they go out at rest_publish_hz, and a resting arm
    # (realtime pacing) steps its physics in one batch that often; full rate for rest_after_s (wall) after a
    # command and demo_tail_s (simulation) past a demonstration's end
    rest_publish_hz: Hz = 5.0
    rest_after_s: float = _real(0.5, ge=0, le=60.0)
    demo_tail_s: float = _real(0.05, ge=0, le=10.0)
    # realtime pacing: control steps a late loop runs to catch up with the wall clock, per tick, and the largest
    # lag it catches up (beyond it the clock runs on from now)
    catch_up_steps: int = Field(1, ge=0, le=100)
    catch_up_max_s: float = _real(0.1, ge=0, le=10.0)
    safety: SafetyParams = Field(default_factory=SafetyParams)
    observers: dict[str, dict[str, Any]] = Field(default_factory=dict)  # each observer's own config
    teachers: dict[str, dict[str, Any]] = Field(default_factory=dict)  # each teacher's own config
    #: one per joint of the body; None: the body's declared limits (BodySpec.tau_limit_nm)
    tau_limit_nm: Annotated[list[Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]],
                            Field(min_length=1, max_length=32)] | None = None


class TrackerParams(AgentParams):
    damping: float = _real(1e-3, ge=0, le=1.0)
    nullspace_gain: float = _real(0.5, ge=0, le=100.0)
    feedforward: bool = True
    #: one per joint of the body; None: the damping its MJCF gives the joints
    joint_damping: Annotated[list[Annotated[float, Field(ge=0, le=100, allow_inf_nan=False)]],
                             Field(min_length=1, max_length=32)] | None = None
    ik_iterations: int = Field(3, ge=1, le=100)


class RoutineParams(AgentParams):
    control_hz: Hz = 500.0
    settle_s: Seconds = 0.1
    max_clock_step_s: Seconds = 1.0  # a larger leap of the sensed clock during an execution drops the plan
    tracker: TrackerParams = Field(default_factory=TrackerParams)


class EncoderParams(AgentParams):
    sample_hz: Hz = 100.0
    control_hz: Hz = 500.0
    buffer_s: Seconds = 120.0
    settle_s: Seconds = 2.0


class ExecutiveParams(AgentParams):
    ltm_timeout_s: Seconds = 20.0
    execution_slack_s: Seconds = 30.0


class RehearsalParams(AgentParams):
    control_hz: Hz = 500.0
    safety: SafetyParams = Field(default_factory=SafetyParams)
    observers: dict[str, dict[str, Any]] = Field(default_factory=dict)


class LtmParams(AgentParams):
    synchronous: Literal["FULL", "NORMAL"] = "FULL"
    timeout_s: Seconds = 10.0
    #: a file up to this size is checked whole when the agent opens it (PRAGMA quick_check); a larger one is
    #: checked but for its arrays' blocks, a damaged array found by the read that lands on it
    full_check_max_mb: float = Field(256.0, ge=0, le=1e7)


Vec3 = Annotated[list[Annotated[float, Field(allow_inf_nan=False)]], Field(min_length=3, max_length=3)]
Salience = Annotated[float, Field(gt=0, le=1000, allow_inf_nan=False)]


class StmParams(AgentParams):
    # the sphere's own (SensoryEgoSphere checks their finer rules), then the agent's
    frequency: int = Field(2, ge=0, le=8)
    half_life_s: Seconds = 30.0
    forget_below: float = _real(0.05, ge=0, le=1.0)
    capacity: int = Field(1024, ge=1, le=1_000_000)
    per_node: int = Field(32, ge=1, le=1_000_000)
    default_direction: Vec3 = Field(default_factory=lambda: [1.0, 0.0, 0.0])
    proprio_rate_hz: Hz = 2.0
    proprio_salience: Salience = 0.2
    contact_salience: Salience = 0.6
    command_salience: Salience = 1.0
    body_direction: Vec3 = Field(default_factory=lambda: [0.0, 0.0, -1.0])


class WmsParams(AgentParams):
    capacity: int = Field(7, ge=1, le=10_000)


class NoParams(AgentParams):
    pass


class GoalParams(AgentParams):
    confirm_below: float = _real(0.975, ge=0, le=1.0)  # 0: never ask; 1: ask about every spoken command
    confirm_timeout_s: Seconds = 20.0
    max_questions: int = Field(3, ge=1, le=20)  # about one command, the runners-up included


class SpeechParams(AgentParams):
    threshold_db: float = _real(3.0, gt=0, le=40.0)
    hangover_s: Seconds = 0.5
    preroll_s: Seconds = 0.3
    min_speech_s: Seconds = 0.2
    max_utterance_s: Seconds = 15.0
    stream_timeout_s: Seconds = 30.0
    max_streams: int = Field(8, ge=1, le=1000)
    #: "when_deciding": the second listener only where its agreement could lift the confidence over the goal
    #: agent's confirm_below; "always" (isac bench speech --fit: every feature measured)
    second_listener: Literal["when_deciding", "always"] = "when_deciding"
    #: word -> its phones in the CMU dictionary's set (e.g. isac = "AY Z AH K")
    pronunciations: dict[str, Annotated[str, Field(min_length=1, max_length=200)]] = Field(default_factory=dict)


#: The core agents' models, by the ``module`` of their config (no import of the agent needed).
CORE_PARAMS: dict[str, type[AgentParams]] = {
    "isac_arch.agents.actuator:ActuatorAgent": ActuatorParams,
    "isac_arch.loops.routine:RoutineLoopAgent": RoutineParams,
    "isac_arch.agents.perception:EncoderAgent": EncoderParams,
    "isac_arch.agents.executive:CentralExecutiveAgent": ExecutiveParams,
    "isac_arch.agents.rehearsal:InternalRehearsalAgent": RehearsalParams,
    "isac_arch.agents.ltm:LongTermMemoryAgent": LtmParams,
    "isac_arch.agents.stm:ShortTermMemoryAgent": StmParams,
    "isac_arch.agents.wms:WorkingMemoryAgent": WmsParams,
    "isac_arch.agents.goal:GoalAgent": GoalParams,
    "isac_arch.agents.speech:SpeechAgent": SpeechParams,
}


def params_model(module: str, cls: type | None = None) -> type[BaseModel] | None:
    """The model an agent's parameters are checked against: the class's own ``params_model`` if it
    declares one, else the core agent's of that module, else None (unchecked)."""
    declared = getattr(cls, "params_model", None) if cls is not None else None
    return declared if declared is not None else CORE_PARAMS.get(module)


def _fields(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    # the known parameters at the place of an unknown one, to name them in the error
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        ann = getattr(field, "annotation", None) if field is not None else None
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return sorted(model.model_fields)


def check_params(name: str, acfg: AgentConfig, cls: type | None = None) -> None:
    """Refuse ``acfg.params`` with a one-line :class:`ConfigError` unless its model takes them."""
    model = params_model(acfg.module, cls)
    if model is None:
        return
    try:
        model.model_validate(acfg.params)
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = tuple(e["loc"])
        where = ".".join(["agents", name, "params", *map(str, loc)])
        if e["type"] == "extra_forbidden":
            known = _fields(model, loc)
            owner = name if len(loc) == 1 else str(loc[-2])
            raise ConfigError(f"{where}: unknown parameter {loc[-1]!r}; {owner} knows "
                              f"{', '.join(known) if known else 'no parameters'}") from None
        got = e.get("input")
        raise ConfigError(f"{where}: {e['msg']} (got {'a table' if isinstance(got, dict) else repr(got)})") from None


def check_agents(cfg: Config, *, host: str | None = None, load: bool = False) -> None:
    """Check the parameters of every enabled agent. ``load``: import each class, so an agent of a skill that
    declares its own ``params_model`` is checked too (the group does, before it spawns any)."""
    for name, acfg in cfg.enabled_agents(host).items():
        cls = None
        if load:
            cls = import_agent_class(acfg.module)
        check_params(name, acfg, cls)


def _describe(cfg: Config, host: str | None) -> dict[str, Any]:
    # in the child: import each class, check its parameters against its model, say what it declares
    out: dict[str, Any] = {}
    for name, acfg in cfg.enabled_agents(host).items():
        cls = import_agent_class(acfg.module)
        check_params(name, acfg, cls)
        out[acfg.module] = declaration(cls)
    return out


def _describe_child(conn: Any, cfg: Config, host: str | None) -> None:
    try:
        conn.send(("ok", _describe(cfg, host)))
    except BaseException as exc:  # the refusal goes back as it is: a one-line error in the parent
        conn.send(("error", type(exc).__name__, str(exc), traceback.format_exc(limit=3)))
    finally:
        conn.close()


_ERRORS = {"ImportError": ImportError, "ModuleNotFoundError": ImportError, "TypeError": TypeError}


def describe_agents(cfg: Config, host: str | None = None) -> dict[str, type]:
    """:func:`check_agents` with ``load``, in a child process, and each class's declarations registered here.

    Every enabled agent's class is imported and its parameters checked (a skill's ``params_model`` too), with
    the same one-line :class:`ConfigError`, ``ImportError`` or ``TypeError``, raised here; this process imports
    no agent module (the supervisor carries nothing its agents carry: MuJoCo, Pinocchio, SciPy...). Returns
    module -> its described class (:func:`isac_arch.agent_class.described`), which
    :func:`isac_arch.agent_class.load_agent_class` answers from now on (the router's access control reads it).
    The child is forked where the platform forks (nothing to start: it has what is imported already), else
    spawned.
    """
    ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
    recv, send = ctx.Pipe(duplex=False)
    proc = ctx.Process(target=_describe_child, args=(send, cfg, host), name="isac-describe", daemon=True)
    proc.start()
    send.close()
    try:
        msg = recv.recv()
    except EOFError:
        proc.join()
        raise RuntimeError(f"the process that checks the agents' classes ended with {proc.exitcode} "
                           "before it answered") from None
    finally:
        recv.close()
    proc.join()
    if msg[0] == "error":
        _, kind, text, _tb = msg
        if kind == "ConfigError":
            raise ConfigError(text)
        raise _ERRORS.get(kind, RuntimeError)(text if kind in _ERRORS else f"{kind}: {text}")
    out = {module: described(module, decl) for module, decl in msg[1].items()}
    register_described(out)
    return out
