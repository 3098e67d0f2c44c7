"""Every message on the blackboard, in one place.

A message is an :class:`Envelope` (kind, schema version, source agent, robot, time, sequence number) around
a payload whose type is chosen by ``kind``. ``decode`` validates both; anything that does not validate
raises :class:`MessageError`, which the receiving agent turns into an error event (it never crashes on it).

Arrays travel as :class:`NdArray`: the ``.npy`` bytes, base64-encoded, so they round-trip bit-identically.
"""

from __future__ import annotations

import base64
import io
import json
import math
import struct
import time
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from typing import Union

from pydantic import (
    AfterValidator, BaseModel, ConfigDict, Field, SerializeAsAny, Strict, TypeAdapter, ValidationError, create_model,
    model_validator)

__all__ = [
    "SCHEMA_VERSION",
    "MAX_JOINTS",
    "expect_joints",
    "MessageError",
    "NdArray",
    "Payload",
    "JointState",
    "ForceState",
    "TextCommand",
    "SpokenCommand",
    "AudioChunk",
    "Event",
    "ErrorEvent",
    "Setpoint",
    "Control",
    "Request",
    "Reply",
    "MarkRun",
    "Marks",
    "PlanPath",
    "LatentTrack",
    "PlanLatent",
    "ExecutiveState",
    "Envelope",
    "PAYLOADS",
    "EVENTS",
    "OpArgs",
    "payload_kind",
    "payload_from",
    "MAX_ARRAY_BYTES",
    "encode",
    "decode",
    "encode_payload",
    "json_safe",
    "make",
]

#: Version of the envelope and payload schemas; bumped on any incompatible change.
SCHEMA_VERSION = 1
#: The most joints a joint vector on the wire may have; how many it has is the body's (``BodySpec.n_joints``),
#: and every agent that takes one checks it against its body.
MAX_JOINTS = 32

#: The stated bounds of a message's parts: what a sender may not exceed (a hostile or broken one is refused at
#: decode, before anything allocates for it). An array is at most MAX_ARRAY_BYTES of .npy data.
MAX_ARRAY_BYTES = 64 * 1024 * 1024
MAX_ARRAYS = 256
MAX_ID = 200
MAX_NAME = 100
MAX_TEXT = 2000
MAX_MESSAGE = 100_000
MAX_ITEMS = 10_000

# Strict: a number is a number (an int is fine for a float), never a bool or a string that looks like one, so
# ``q: [true, ...]`` or ``"0.1"`` is refused instead of becoming 1.0 or 0.1; JSON and Python input alike.
FiniteFloat = Annotated[float, Strict(), Field(allow_inf_nan=False)]
StrictBool = Annotated[bool, Strict()]
Id = Annotated[str, Strict(), Field(max_length=MAX_ID)]
Name = Annotated[str, Strict(), Field(min_length=1, max_length=MAX_NAME)]
Args = Annotated[dict[str, Any], Field(max_length=MAX_ITEMS)]


class MessageError(ValueError):
    """A message that could not be decoded or validated; ``reason`` says why, ``raw`` what came."""

    def __init__(self, reason: str, raw: bytes | str | None = None):
        super().__init__(reason)
        self.reason = reason
        self.raw = raw


class NdArray(BaseModel):
    """A numpy array carried losslessly as base64 ``.npy`` bytes."""

    model_config = ConfigDict(frozen=True)
    npy_b64: Annotated[str, Strict(), Field(max_length=4 * -(-MAX_ARRAY_BYTES // 3))]

    @classmethod
    def from_numpy(cls, a: np.ndarray) -> "NdArray":
        a = np.asarray(a)
        if a.dtype.hasobject:
            raise MessageError(f"array of dtype {a.dtype} cannot travel: expected a numeric or bool dtype")
        if a.nbytes > MAX_ARRAY_BYTES - 1024:  # the .npy header is at most a few hundred bytes
            raise MessageError(f"array of {a.nbytes} bytes cannot travel: at most {MAX_ARRAY_BYTES} bytes")
        buf = io.BytesIO()
        np.save(buf, a, allow_pickle=False)
        return cls(npy_b64=base64.b64encode(buf.getvalue()).decode("ascii"))

    def to_numpy(self) -> np.ndarray:
        try:
            return np.load(io.BytesIO(base64.b64decode(self.npy_b64)), allow_pickle=False)
        except Exception as exc:  # corrupt base64 or npy header
            raise MessageError(f"array payload is not valid base64 .npy data: {exc}") from exc


class Payload(BaseModel):
    """Base of every payload: unknown fields are refused so typos are caught at the sender."""

    model_config = ConfigDict(extra="forbid")
    kind: ClassVar[str]


#: how many joints a joint vector must have in this process (the body's, set by :func:`expect_joints` when the
#: process joins its group); None: any count from 1 to MAX_JOINTS
_EXPECTED_JOINTS: list[int | None] = [None]


def expect_joints(n: int | None) -> None:
    """Make every joint vector decoded in this process have ``n`` values (the group's body's joint count)."""
    if n is not None and not 1 <= int(n) <= MAX_JOINTS:
        raise ValueError(f"a body has 1 to {MAX_JOINTS} joints, not {n}")
    _EXPECTED_JOINTS[0] = None if n is None else int(n)


def _body_joint_count(v: list[float]) -> list[float]:
    n = _EXPECTED_JOINTS[0]
    if n is not None and len(v) != n:
        raise ValueError(f"{len(v)} joint values, the group's body has {n} joints")
    return v


#: finite joint values, one per joint of the body: NaN/inf, more than MAX_JOINTS or (once the process knows its
#: body, :func:`expect_joints`) another count than the body's is refused at decode
JointValues = Annotated[list[FiniteFloat], Field(min_length=1, max_length=MAX_JOINTS), AfterValidator(_body_joint_count)]


class JointState(Payload):
    """Encoder percept: the joint angles (rad) and the time they were sampled (s, simulation clock)."""

    kind: ClassVar[str] = "joint_state"
    q: JointValues
    t_sim: FiniteFloat
    qd: JointValues | None = None


class ForceState(Payload):
    """Force/contact percept: the wrist force-torque sensor and the tool tip's contact with the work surface."""

    kind: ClassVar[str] = "force"
    force: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
    torque: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]
    contact: StrictBool
    contact_force: FiniteFloat = 0.0
    t_sim: FiniteFloat


class TextCommand(Payload):
    """A typed or spoken command, as the text perceptual agent hears it."""

    kind: ClassVar[str] = "text_command"
    text: Annotated[str, Strict(), Field(min_length=1, max_length=MAX_TEXT)]
    direction: Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)] | None = None
    request_id: Id | None = None


class Heard(BaseModel):
    """One hypothesis of a speech recogniser: the text it would stand for and its score (log, per frame)."""

    model_config = ConfigDict(extra="forbid")
    text: Annotated[str, Strict(), Field(max_length=MAX_TEXT)]
    score: FiniteFloat = 0.0


class SpokenCommand(TextCommand):
    """A command the speech perceptual agent heard: the same percept as a typed one (a ``TextCommand``, so
    every reader of ``percept.text`` takes it), with how sure the recogniser is and what else it might have
    been. The goal agent asks before it acts on one it is not sure of (docs/speech.md)."""

    kind: ClassVar[str] = "spoken_command"
    #: the recogniser's estimate of P(this text is what was said), calibrated on held-out synthetic speech
    confidence: Annotated[float, Strict(), Field(ge=0.0, le=1.0, allow_inf_nan=False)]
    #: the runners-up, best first (the first is not ``text``)
    alternatives: Annotated[list[Heard], Field(max_length=16)] = Field(default_factory=list)
    #: the recogniser's own words (before numbers were written as numerals), for the log
    words: Annotated[str, Strict(), Field(max_length=MAX_TEXT)] = ""
    utterance: Id | None = None
    #: seconds of speech, and the wall time (s since the epoch) its end was detected
    duration_s: FiniteFloat = 0.0
    t_end: FiniteFloat | None = None
    #: where in its stream (s from the stream's first sample) the utterance's end was detected
    stream_s: FiniteFloat | None = None


class AudioChunk(Payload):
    """A piece of a sound stream (``percept.audio``): mono 16-bit PCM at ``rate`` Hz, in order by ``seq``
    within its ``stream``; ``end`` closes the stream (its last utterance is decoded then)."""

    kind: ClassVar[str] = "audio_chunk"
    stream: Annotated[str, Strict(), Field(min_length=1, max_length=MAX_ID)]
    seq: Annotated[int, Strict(), Field(ge=0)]
    rate: Annotated[int, Strict(), Field(ge=8000, le=48000)] = 16000
    samples: NdArray
    end: StrictBool = False
    request_id: Id | None = None


class Event(Payload):
    """Something that happened: ``name`` (e.g. ``estop``, ``episode_stored``) and its data.

    The data of every event the core publishes is typed: :data:`EVENTS` maps its name to a model, and an
    event whose data does not validate is refused where it is made and where it is received. Other names
    (a skill's own events) carry free data; an agent that reads one warns once.
    """

    kind: ClassVar[str] = "event"
    name: Name
    data: Args = Field(default_factory=dict)
    request_id: Id | None = None

    @model_validator(mode="after")
    def _typed_data(self) -> "Event":
        model = EVENTS.get(self.name)
        if model is not None:
            try:
                model.model_validate(self.data)
            except ValidationError as exc:
                what = "; ".join(f"{'.'.join(map(str, e['loc'])) or '<data>'}: {e['msg']}" for e in exc.errors()[:4])
                raise ValueError(f"the data of a {self.name!r} event: {what}") from None
        return self


class ErrorEvent(Payload):
    """An error an agent met and survived: what, where it came from, and what to do."""

    kind: ClassVar[str] = "error"
    code: Name
    message: Annotated[str, Strict(), Field(max_length=MAX_MESSAGE)]
    key: Annotated[str, Strict(), Field(max_length=MAX_TEXT)] | None = None
    raw: Annotated[str, Strict(), Field(max_length=MAX_MESSAGE)] | None = None
    request_id: Id | None = None


class Setpoint(Payload):
    """A joint setpoint for the actuator: position (rad), and optional velocity (rad/s) and torque (N m)
    feed-forward, which the servos add to their PD law."""

    kind: ClassVar[str] = "setpoint"
    q: JointValues
    qd: JointValues | None = None
    tau: JointValues | None = None
    t_plan: FiniteFloat | None = None
    #: the simulation time of the sensed sample it was computed from: how late it is when it arrives
    t_sim: FiniteFloat | None = None
    request_id: Id | None = None


class Control(Payload):
    """A command to an agent that is not a setpoint: reset after an emergency stop, home, stop."""

    kind: ClassVar[str] = "control"
    command: Name
    args: Args = Field(default_factory=dict)
    request_id: Id | None = None


class Request(Payload):
    """The body of a query to a queryable (LTM, STM, WMS, group, skills): an operation and its arguments."""

    kind: ClassVar[str] = "request"
    op: Name
    args: Args = Field(default_factory=dict)
    arrays: Annotated[dict[str, NdArray], Field(max_length=MAX_ARRAYS)] = Field(default_factory=dict)


class Reply(Payload):
    """A queryable's answer: ``ok`` with data (and arrays), or not ok with an error message."""

    kind: ClassVar[str] = "reply"
    ok: StrictBool
    data: Any = None
    arrays: Annotated[dict[str, NdArray], Field(max_length=MAX_ARRAYS)] = Field(default_factory=dict)
    error: Annotated[str, Strict(), Field(max_length=MAX_MESSAGE)] | None = None


# -- the data of the core's events (validated by Event) -----------------------------------------------------
class _Data(BaseModel):
    # known fields are typed; more are allowed (an event grows without breaking older readers)
    model_config = ConfigDict(extra="allow", strict=True)


Number = FiniteFloat


class EstopData(_Data):
    reason: str
    source: str
    q: JointValues
    t_sim: Number
    step: int
    latency_s: Number | None = None
    steps_since_percept: int | None = None


class ResetData(_Data):
    was: str | None = None


class ArmHeldData(_Data):
    """No setpoint came for too long during a trajectory: the arm holds where it is, no feed-forward."""

    reason: str
    t_sim: Number


class AgentExitedData(_Data):
    """From the supervisor, when an agent's process ended (it is restarted per its policy: ``state``)."""

    agent: str
    exit_code: int | None = None
    serves: list[str] = Field(default_factory=list)
    state: str = ""


class TeachStartedData(_Data):
    id: str
    teacher: str
    skill: str
    item: str
    t_sim: Number
    #: who is teaching (``isac teach --by NAME``); None: a spoken or unnamed teaching
    person: str | None = None


class TeachFinishedData(_Data):
    id: str
    ok: bool
    teacher: str | None = None
    item: str | None = None
    skill: str | None = None
    episode_kind: str | None = None
    meta: dict[str, Any] = Field(default_factory=dict)
    t_sim_from: Number | None = None
    t_sim_to: Number | None = None
    error: str | None = None
    person: str | None = None


class EpisodeStoredData(_Data):
    id: str
    kind: str
    n_samples: int | None = None


class ModelLearnedData(_Data):
    model: str
    label: str
    episode: str | None = None
    skill: str | None = None
    confidence: Number | None = None


class LabelNeededData(_Data):
    episode: str | None = None
    model: str | None = None
    skill: str | None = None
    reason: str | None = None
    text: str | None = None


class GoalData(_Data):
    command: str
    goals: list[dict[str, Any]]
    direction: list[Number] | None = None


class ConfirmData(_Data):
    """The goal agent asks before acting on a command it may have misheard (``event/confirm``)."""

    question: str
    command: str
    goals: list[dict[str, Any]]
    confidence: Number | None = None
    timeout_s: Number
    reason: str = ""


class HeardData(_Data):
    """The speech agent heard an utterance (``event/heard``): what, how sure, or why nothing."""

    ok: bool
    text: str = ""
    confidence: Number | None = None
    duration_s: Number | None = None
    reason: str = ""


class ResponseData(_Data):
    ok: bool
    text: str
    command: str | None = None
    results: list[dict[str, Any]] = Field(default_factory=list)


class ExecutionDoneData(_Data):
    ok: bool
    reason: str = ""
    tracking_rms_mm: Number | None = None
    duration_s: Number | None = None
    t_sim_from: Number | None = None
    t_sim_to: Number | None = None


class LabelChangedData(_Data):
    id: str
    label: str
    kind: str | None = None
    skill: str | None = None
    old_label: str | None = None


#: event name -> the model of its data (``event/<name>``)
EVENTS: dict[str, type[BaseModel]] = {
    "estop": EstopData, "reset": ResetData, "arm_held": ArmHeldData, "teach_started": TeachStartedData,
    "teach_finished": TeachFinishedData,
    "episode_stored": EpisodeStoredData, "model_learned": ModelLearnedData, "label_needed": LabelNeededData,
    "goal": GoalData, "response": ResponseData, "execution_done": ExecutionDoneData,
    "label_changed": LabelChangedData, "agent_exited": AgentExitedData, "confirm": ConfirmData,
    "heard": HeardData,
}


# -- the arguments of query operations (validated by the agent before the op runs) -------------------------
class OpArgs(BaseModel):
    """Base of an operation's arguments: no unknown argument, no coercion (a string is not a number)."""

    model_config = ConfigDict(extra="forbid", strict=True)


class NoArgs(OpArgs):
    pass


class TeachArgs(OpArgs):
    item: Annotated[str, Field(min_length=1, max_length=200)]
    teacher: str | None = None
    #: who is teaching (the CLI checks the name: :func:`isac_arch.cli.arm.check_person`); stored with the episode
    person: Annotated[str, Field(min_length=1, max_length=64)] | None = None
    id: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    args: dict[str, Any] = Field(default_factory=dict)


class ObserveArgs(OpArgs):
    observer: Annotated[str, Field(min_length=1, max_length=100)]
    op: Annotated[str, Field(min_length=1, max_length=100)] = "read"
    args: dict[str, Any] = Field(default_factory=dict)


class RenderArgs(OpArgs):
    #: one of the body's cameras (``BodySpec.cameras``); None: its first
    camera: Annotated[str, Field(min_length=1, max_length=100)] | None = None


class ExecuteArgs(OpArgs):
    id: str = ""
    q0: JointValues | None = None
    wms_key: str | None = None


class ReferenceArgs(OpArgs):
    """An execution's plan as an open-loop joint trajectory (arrays ``t``, ``q``, ``qd``, ``tau``)."""

    id: Annotated[str, Field(max_length=200)]


class RehearseArgs(OpArgs):
    q0: JointValues
    observers: list[str] = Field(default_factory=list)


class LearnArgs(OpArgs):
    episode: Annotated[str, Field(min_length=1, max_length=200)]


class AlternativesArgs(OpArgs):
    utterance: Annotated[str, Field(min_length=1, max_length=MAX_ID)]
    #: texts already offered (and refused): hypotheses of the same meaning are not offered again
    known: Annotated[list[Annotated[str, Field(max_length=MAX_TEXT)]], Field(max_length=64)] = Field(default_factory=list)


class ParseArgs(OpArgs):
    text: Annotated[str, Field(max_length=2000)] = ""



# -- what a viewer needs, published at a low rate (``isac view``; recordings hold it) ------------------------
#: a point on a work surface, mm in the surface's frame (x right, y up)
SurfacePoint = Annotated[list[FiniteFloat], Field(min_length=2, max_length=2)]
#: a point in the world, m
WorldPoint = Annotated[list[FiniteFloat], Field(min_length=3, max_length=3)]


class MarkRun(BaseModel):
    """Points added to one run of marks (one continuous trace of the tool on the surface) since the last
    :class:`Marks`: run ``index`` of the layer, its points from ``start`` on."""

    model_config = ConfigDict(extra="forbid")
    index: Annotated[int, Strict(), Field(ge=0, le=MAX_ITEMS)]
    start: Annotated[int, Strict(), Field(ge=0)]
    points: Annotated[list[SurfacePoint], Field(max_length=MAX_ITEMS)]


class Marks(Payload):
    """What an observer of the actuator saw the tool leave on the work surface since its last ``Marks``: new
    runs and the new points of runs under way, surface mm. ``generation`` counts the clears of the layer (a
    viewer that sees it change starts the layer afresh); ``t_sim`` is when the newest point was seen,
    ``t_seen`` its wall-clock time (s since the epoch) in the actuator."""

    kind: ClassVar[str] = "marks"
    observer: Name
    layer: Name
    generation: Annotated[int, Strict(), Field(ge=0)]
    runs: Annotated[list[MarkRun], Field(max_length=MAX_ITEMS)]
    t_sim: FiniteFloat
    t_seen: FiniteFloat


class PlanPath(Payload):
    """The tool's path of the plan handed to the routine loop (world m, on the plan's clock ``t`` from its
    start, ``contact`` where the tool is to touch the surface), decimated for a viewer."""

    kind: ClassVar[str] = "plan_path"
    id: Id
    words: Annotated[str, Strict(), Field(max_length=MAX_TEXT)] = ""
    request_id: Id | None = None
    t: Annotated[list[FiniteFloat], Field(max_length=MAX_ITEMS)]
    tip: Annotated[list[WorldPoint], Field(max_length=MAX_ITEMS)]
    contact: Annotated[list[StrictBool], Field(max_length=MAX_ITEMS)]


class LatentTrack(BaseModel):
    """One trajectory of a plan in its motion model's latent space: ``z`` (K, d) at ``t`` (K,) s on the plan's
    clock (from its start), decimated for a viewer; ``name`` says what part of the plan it makes."""

    model_config = ConfigDict(extra="forbid")
    name: Name
    t: Annotated[list[FiniteFloat], Field(max_length=MAX_ITEMS)]
    z: Annotated[list[Annotated[list[FiniteFloat], Field(min_length=1, max_length=16)]], Field(max_length=MAX_ITEMS)]

    @model_validator(mode="after")
    def _same_length(self) -> "LatentTrack":
        if len(self.t) != len(self.z):
            raise ValueError(f"a latent track has {len(self.t)} times and {len(self.z)} points")
        return self


class PlanLatent(Payload):
    """The latent trajectories of the motion model behind a plan handed to the routine loop (those its skill
    gave: :attr:`isac_arch.skills.Plan.latent`), once per plan (``isac view``)."""

    kind: ClassVar[str] = "plan_latent"
    id: Id
    words: Annotated[str, Strict(), Field(max_length=MAX_TEXT)] = ""
    request_id: Id | None = None
    tracks: Annotated[list[LatentTrack], Field(max_length=64)]


class ExecutiveState(Payload):
    """The central executive's state, said at each change (:data:`isac_arch.agents.executive.STATES`)."""

    kind: ClassVar[str] = "executive_state"
    state: Name
    command: Annotated[str, Strict(), Field(max_length=MAX_TEXT)] | None = None
    request_id: Id | None = None
    goal: Annotated[int, Strict(), Field(ge=0)] = 0
    goals: Annotated[int, Strict(), Field(ge=0)] = 0
    queued: Annotated[int, Strict(), Field(ge=0)] = 0

PAYLOADS: dict[str, type[Payload]] = {
    p.kind: p for p in (JointState, ForceState, TextCommand, SpokenCommand, AudioChunk, Event, ErrorEvent, Setpoint,
                        Control, Request, Reply, Marks, PlanPath, PlanLatent, ExecutiveState)
}


def payload_kind(p: Payload) -> str:
    return type(p).kind


class Envelope(BaseModel):
    """The versioned header around every payload; ``payload`` is the typed model chosen by ``kind``."""

    model_config = ConfigDict(extra="forbid")
    kind: str
    v: int = SCHEMA_VERSION
    source: Annotated[str, Strict(), Field(min_length=1, max_length=255)]
    robot: Annotated[str, Strict(), Field(min_length=1, max_length=255)]
    t: FiniteFloat
    seq: Annotated[int, Strict(), Field(ge=0)]
    payload: SerializeAsAny[Payload]


def _typed_envelope(pcls: type[Payload]) -> type[BaseModel]:
    # one envelope model per kind, so a whole message validates in one pass of pydantic-core
    return create_model(
        f"Envelope_{pcls.kind}",
        __config__=ConfigDict(extra="forbid"),
        kind=(Literal[pcls.kind], ...),  # type: ignore[valid-type]
        v=(Literal[SCHEMA_VERSION], ...),  # type: ignore[valid-type]
        source=(Annotated[str, Strict(), Field(min_length=1, max_length=255)], ...),
        robot=(Annotated[str, Strict(), Field(min_length=1, max_length=255)], ...),
        t=(FiniteFloat, ...),
        seq=(Annotated[int, Strict(), Field(ge=0)], ...),
        payload=(pcls, ...),
    )


_TYPED: dict[str, type[BaseModel]] = {k: _typed_envelope(p) for k, p in PAYLOADS.items()}
_WIRE = TypeAdapter(Annotated[Union[tuple(_TYPED.values())], Field(discriminator="kind")])


# -- the binary form of the sensor streams ---------------------------------------------------------------
# Joint and force samples are most of the traffic (500 Hz each), and their JSON costs more to write and to
# validate than zenoh takes to move them. They travel as fixed-layout little-endian frames instead; ``decode``
# checks every rule their models state (1..MAX_JOINTS finite joints, three-vectors, a bool, a known version), so
# a frame is exactly as strict as the JSON, which ``decode`` still accepts for them (a hand-written percept).
#   b"\0\1" | kind u8 | v u8 | len u8, source | len u8, robot | seq u64 | t f64 | body
# The frames' layout has a version of its own (the JSON's is SCHEMA_VERSION): 2 since a joint frame says how many
# joints it carries (the body's: 6 on the ISAC arm, 7 on a redundant one); 1 had six, always.
BINARY_VERSION = 2
_BIN_MAGIC = b"\x00\x01"
_BIN_TAIL = struct.Struct("<Qd")
_JOINT_HEAD = struct.Struct("<BB")  # has-qd flag, n joints; then q[n], t_sim, and qd[n] if the flag is set
_JOINT_VALUES: dict[int, struct.Struct] = {}  # how many f64 -> its struct, made once per count
_FORCE_BODY = struct.Struct("<B8d")  # contact, force[3], torque[3], contact_force, t_sim
_BIN_CODES = {"joint_state": 1, "force": 2}
_BIN_KINDS = {v: k for k, v in _BIN_CODES.items()}
_BIN_HEADS: dict[tuple[str, str, str], bytes] = {}
_isfinite = math.isfinite
_new = object.__new__
_setattr = object.__setattr__
_set_fields_set = BaseModel.__dict__["__pydantic_fields_set__"].__set__
_set_extra = BaseModel.__dict__["__pydantic_extra__"].__set__
_set_private = BaseModel.__dict__["__pydantic_private__"].__set__


def _encode_binary(payload: Payload, kind: str, source: str, robot: str, seq: int, t: float) -> bytes:
    head = _BIN_HEADS.get((kind, source, robot))
    if head is None:
        s, r = source.encode(), robot.encode()
        if not (0 < len(s) < 256 and 0 < len(r) < 256):
            raise MessageError(f"source and robot must be 1-255 bytes, got {len(s)} and {len(r)}")
        head = _BIN_HEADS[kind, source, robot] = (
            _BIN_MAGIC + bytes((_BIN_CODES[kind], BINARY_VERSION, len(s))) + s + bytes((len(r),)) + r)
    tail = _BIN_TAIL.pack(int(seq), t)
    if kind == "joint_state":
        q, qd = payload.q, payload.qd  # type: ignore[attr-defined]
        n = len(q)
        if qd is None:
            return head + tail + _JOINT_HEAD.pack(0, n) + _values(n + 1).pack(*q, payload.t_sim)  # type: ignore
        if len(qd) != n:
            raise MessageError(f"invalid joint_state message: q has {n} values and qd {len(qd)}")
        return head + tail + _JOINT_HEAD.pack(1, n) + _values(2 * n + 1).pack(*q, payload.t_sim, *qd)  # type: ignore
    p = payload
    return head + tail + _FORCE_BODY.pack(p.contact, *p.force, *p.torque, p.contact_force, p.t_sim)  # type: ignore


def _values(n: int) -> struct.Struct:
    st = _JOINT_VALUES.get(n)
    if st is None:
        st = _JOINT_VALUES[n] = struct.Struct(f"<{n}d")
    return st


_FORCE_FRAME = struct.Struct("<QdB8d")
_HEADS_SEEN: dict[bytes, tuple[str, str, str]] = {}  # a frame head -> kind, source, robot (a few per group)


def _decode_binary(raw: bytes) -> tuple[Any, Any]:
    n = len(raw)
    try:
        i = 5 + raw[4]
        j = i + 1 + raw[i]
    except IndexError:
        raise MessageError("binary frame too short for its header", raw) from None
    head = raw[:j]
    known = _HEADS_SEEN.get(head)
    if known is None:
        known = _frame_head(head, raw, i, j)
    kind, source, robot = known
    if kind == "joint_state":
        k = j + _BIN_TAIL.size + _JOINT_HEAD.size
        if n < k:
            raise MessageError("invalid joint_state message: frame size or flag does not match its layout", raw)
        seq, t = _BIN_TAIL.unpack_from(raw, j)
        flag, nj = _JOINT_HEAD.unpack_from(raw, j + _BIN_TAIL.size)
        count = nj + 1 + (nj if flag == 1 else 0)
        if flag > 1 or not 1 <= nj <= MAX_JOINTS or n != k + 8 * count:
            raise MessageError("invalid joint_state message: frame size or flag does not match its layout "
                               f"(1-{MAX_JOINTS} joints)", raw)
        if _EXPECTED_JOINTS[0] is not None and nj != _EXPECTED_JOINTS[0]:
            raise MessageError(f"invalid joint_state message: q: {nj} joint values, the group's body has "
                               f"{_EXPECTED_JOINTS[0]} joints", raw)
        v = _values(count).unpack_from(raw, k)
        fields = {"q": list(v[:nj]), "t_sim": v[nj], "qd": list(v[nj + 1:]) if flag else None}
    else:
        if n != j + _FORCE_FRAME.size:
            raise MessageError("invalid force message: frame size does not match its layout", raw)
        seq, t, contact, *v = _FORCE_FRAME.unpack_from(raw, j)
        if contact > 1:
            raise MessageError("invalid force message: contact is neither 0 nor 1", raw)
        fields = {"force": v[:3], "torque": v[3:6], "contact": contact == 1, "contact_force": v[6], "t_sim": v[7]}
    if not _isfinite(t) or not all(map(_isfinite, v)):
        raise MessageError(f"invalid {kind} message: a value is NaN or infinite", raw)
    # the models' instances from the values just checked, as model_construct makes them minus the defaults and
    # field-set bookkeeping it repeats per call (3.3 us against 0.6 us a model, on the sensor hot path)
    payload = _new(PAYLOADS[kind])
    _setattr(payload, "__dict__", fields)
    _set_fields_set(payload, set(fields))
    _set_extra(payload, None)
    _set_private(payload, None)
    env = _new(_TYPED[kind])
    _setattr(env, "__dict__", {"kind": kind, "v": SCHEMA_VERSION, "source": source, "robot": robot, "t": t,
                               "seq": seq, "payload": payload})
    _set_fields_set(env, set(_ENV_FIELDS))
    _set_extra(env, None)
    _set_private(env, None)
    return env, payload


_ENV_FIELDS = frozenset(("kind", "v", "source", "robot", "t", "seq", "payload"))


def _frame_head(head: bytes, raw: bytes, i: int, j: int) -> tuple[str, str, str]:
    if len(head) < j:
        raise MessageError("binary frame too short for its header", raw)
    kind = _BIN_KINDS.get(head[2])
    if kind is None:
        raise MessageError(f"unknown binary message kind code {head[2]}: expected one of {sorted(_BIN_KINDS)}", raw)
    if head[3] != BINARY_VERSION:
        raise MessageError(f"invalid {kind} message: v: schema version {head[3]} of the binary frame is not "
                           f"supported: expected v={BINARY_VERSION}", raw)
    try:
        source, robot = head[5:i].decode(), head[i + 1:j].decode()
    except UnicodeDecodeError as exc:
        raise MessageError(f"invalid {kind} message: source or robot is not UTF-8 ({exc.reason})", raw) from exc
    if not source or not robot:
        raise MessageError(f"invalid {kind} message: empty source or robot", raw)
    if len(_HEADS_SEEN) < 1024:  # bounded: a sender forging many sources costs a parse, not memory
        _HEADS_SEEN[head] = (kind, source, robot)
    return kind, source, robot


def json_safe(x: Any) -> Any:
    """``x`` with numpy scalars and arrays made plain, and NaN/inf made ``None``: what strict JSON (an LTM
    entry's meta, a report) can carry."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return json_safe(x.item())
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def make(payload: Payload, *, source: str, robot: str, seq: int, t: float | None = None) -> Envelope:
    return Envelope.model_construct(kind=payload_kind(payload), v=SCHEMA_VERSION, source=source, robot=robot,
                                    t=time.time() if t is None else t, seq=seq, payload=payload)


def encode(env: Envelope) -> bytes:
    return encode_payload(env.payload, source=env.source, robot=env.robot, seq=env.seq, t=env.t)


_HEADS: dict[tuple[str, str, str], bytes] = {}


def encode_payload(payload: Payload, *, source: str, robot: str, seq: int, t: float | None = None) -> bytes:
    """The wire form of a message. The payload is a validated model already, so the header is written
    directly rather than re-validated: this is the hot path of every publish (the constant part of the
    header is made once per kind, source and robot)."""
    kind = type(payload).kind
    t = time.time() if t is None else t
    if kind in _BIN_CODES:
        return _encode_binary(payload, kind, source, robot, seq, t)
    head = _HEADS.get((kind, source, robot))
    if head is None:
        head = _HEADS[kind, source, robot] = (f'{{"kind":"{kind}","v":{SCHEMA_VERSION},"source":{json.dumps(source)},'
                                              f'"robot":{json.dumps(robot)},').encode()
    return b"%s\"t\":%r,\"seq\":%d,\"payload\":%s}" % (head, t, int(seq),
                                                          payload.__pydantic_serializer__.to_json(payload))


def decode(raw: bytes | str) -> tuple[Envelope, Payload]:
    """Parse and validate a message; raise :class:`MessageError` saying what was wrong.

    The envelope returned is the validated model of its kind (fields ``kind``, ``v``, ``source``, ``robot``,
    ``t``, ``seq``, ``payload``, as :class:`Envelope`): validation is one pass of pydantic-core, and nothing
    is copied after it. Sensor samples may come as binary frames (see ``_encode_binary``), checked as strictly.
    """
    if isinstance(raw, bytes) and raw[:2] == _BIN_MAGIC:
        return _decode_binary(raw)
    try:
        typed = _WIRE.validate_json(raw)
    except ValidationError as exc:
        raise MessageError(_explain(exc, raw), raw) from exc
    return typed, typed.payload


def payload_from(kind: str, obj: Any) -> Payload:
    """The payload of ``kind`` from Python data (a dict), as strictly as ``decode`` takes JSON: a bool or a
    numeric string is not a number; raises :class:`MessageError` with one line saying what was wrong."""
    pcls = PAYLOADS.get(kind)
    if pcls is None:
        raise MessageError(f"unknown message kind {kind!r}: expected one of {sorted(PAYLOADS)}")
    try:
        return pcls.model_validate(obj)
    except ValidationError as exc:
        parts = []
        for e in exc.errors()[:5]:
            loc = ".".join(str(x) for x in e["loc"]) or "<payload>"
            got = f" (got {e.get('input')!r:.40})" if e.get("type", "").endswith(("_type", "_parsing")) else ""
            parts.append(f"{loc}: missing" if e.get("type") == "missing" else f"{loc}: {e['msg']}{got}")
        raise MessageError(f"invalid {kind} payload: " + "; ".join(parts), None) from None


def _explain(exc: ValidationError, raw: bytes | str) -> str:
    errs = exc.errors()
    first = errs[0] if errs else {}
    if first.get("type") == "json_invalid":
        return f"not JSON: {first.get('msg')}"
    if first.get("type") == "union_tag_invalid" or first.get("type") == "union_tag_not_found":
        try:
            obj = json.loads(raw)
            kind = obj.get("kind") if isinstance(obj, dict) else None
        except ValueError:
            kind = None
        return f"unknown message kind {kind!r}: expected one of {sorted(PAYLOADS)}"
    if not first.get("loc"):
        return f"expected a JSON object (an envelope), got {first.get('input')!r:.40}"
    kind = first["loc"][0]
    parts = []
    for e in errs[:5]:
        loc = ".".join(str(x) for x in e["loc"][1:]) or "<envelope>"
        if e.get("type") == "missing":
            parts.append(f"{loc}: missing")
            continue
        if loc == "v":
            parts.append(f"schema version {e.get('input')!r} is not supported: expected v={SCHEMA_VERSION}")
        else:
            # a wrong type says what came: "q.0: Input should be a valid number (got True)"
            got = f" (got {e.get('input')!r:.40})" if e.get("type", "").endswith(("_type", "_parsing")) else ""
            parts.append(f"{loc}: {e['msg']}{got}")
    return f"invalid {kind} message: " + "; ".join(parts)
