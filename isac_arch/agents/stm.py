"""Short-term memory agent: the Sensory EgoSphere (SES) of recent percepts.

Every percept the agent reads is registered on a :class:`~isac_arch.memory.SensoryEgoSphere`:

* ``percept.text``: a command, salience ``command_salience`` (high: a command is what the robot must act
  on), at the node of its ``direction`` if it has one, else at the default node. Each is announced on
  ``stm.registered``.
* ``percept.joint_state`` and ``percept.force``: proprioception arrives at the control rate (100 Hz). Posted
  one for one it would flood the sphere (1,024 records are ten seconds of joint states) and evict the few
  commands that matter, so it is *decimated*: at most ``proprio_rate_hz`` registrations per second per kind,
  with low salience ``proprio_salience``, at the node of ``body_direction`` (down, where the arm is, so it
  never competes with commands for room at the default node). Decimated registrations are not announced:
  at a few per second they are a trace, not news. A change of the tool's contact is news: it is registered at
  once, salience ``contact_salience``, and announced.

Times are wall-clock Unix seconds (``time.time()``), so a client on another process can ask for
``t_from``/``t_to`` windows in its own clock. ``tick`` forgets what decayed below ``forget_below``.

Serves ``stm.query``:

=======  ========================================================================  ===============================
op       args                                                                      reply
=======  ========================================================================  ===============================
query    direction (3 floats) or azimuth/elevation (rad), neighbours (k-ring),     ``{now, node, records}``, most
         t_from, t_to, kind, limit                                                 salient first
nodes    -                                                                         ``{n_nodes, default_node,
                                                                                   body_node, nodes}``
stats    -                                                                         counts, parameters
=======  ========================================================================  ===============================
"""

from __future__ import annotations

import time
from collections import Counter
from typing import Any, ClassVar

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming
from ..memory._common import Interval
from ..memory.ses import PerceptRecord, SensoryEgoSphere, direction_from_azel
from ..messages import Event, ForceState, JointState, Reply, TextCommand
from ._args import INT_GE0, OPT_REAL, OPT_TEXT, VEC3, Arg, ArgError, check_args

__all__ = ["ShortTermMemoryAgent"]

#: Parameters of the sphere (passed to SensoryEgoSphere, which checks them) and their defaults.
SES_PARAMS: dict[str, Any] = {
    "frequency": 2,
    "half_life_s": 30.0,
    "forget_below": 0.05,
    "capacity": 1024,
    "per_node": 32,
    "default_direction": [1.0, 0.0, 0.0],
}
#: The agent's own parameters, their defaults and allowed ranges (declared as data).
AGENT_PARAMS: dict[str, tuple[Any, Interval | None]] = {
    "proprio_rate_hz": (2.0, Interval("real", 0.0, None, closed="right")),
    "proprio_salience": (0.2, Interval("real", 0.0, None, closed="right")),
    "contact_salience": (0.6, Interval("real", 0.0, None, closed="right")),
    "command_salience": (1.0, Interval("real", 0.0, None, closed="right")),
    "body_direction": ([0.0, 0.0, -1.0], None),
}

OPS = {
    "query": {
        "direction": VEC3,
        "azimuth": OPT_REAL,
        "elevation": OPT_REAL,
        "neighbours": INT_GE0.with_(default=0),
        "t_from": OPT_REAL,
        "t_to": OPT_REAL,
        "kind": OPT_TEXT,
        "limit": INT_GE0,
    },
    "nodes": {},
    "stats": {},
}


class ShortTermMemoryAgent(Agent):
    role = "short-term memory: Sensory EgoSphere of recent percepts"
    reads = ("percept.joint_state", "percept.force", "percept.text")
    writes = ("stm.registered", "error")
    serves = ("stm.query",)
    #: the arguments of every operation, as the agent checks them (``isac call stm --list`` shows them)
    arg_table: ClassVar[dict[str, dict[str, Arg]]] = OPS
    default_rate_hz = 2.0

    ses: SensoryEgoSphere

    def setup(self) -> None:
        unknown = sorted(set(self.params) - set(SES_PARAMS) - set(AGENT_PARAMS))
        if unknown:
            raise ValueError(f"agents.{self.name}.params: unknown parameter {unknown[0]!r}; expected some of "
                             f"{sorted({*SES_PARAMS, *AGENT_PARAMS})}.")
        p: dict[str, Any] = {}
        for name, (default, interval) in AGENT_PARAMS.items():
            value = self.params.get(name, default)
            if interval is not None and not interval.accepts(value):
                raise ValueError(f"agents.{self.name}.params.{name} must be {interval}; got {value!r}.")
            p[name] = value
        self.p = p
        self.ses = SensoryEgoSphere(**{k: self.params.get(k, v) for k, v in SES_PARAMS.items()}, clock=time.time)
        self.body_node = self.ses.nearest_node(p["body_direction"])
        self._period = 1.0 / float(p["proprio_rate_hz"])
        self._last: dict[str, float] = {}
        self._contact: bool | None = None
        self.counts: Counter[str] = Counter()  # registered.<kind>, decimated.<kind>, forgotten

    # ------------------------------------------------------------------ percepts
    def on_message(self, msg: Incoming) -> None:
        payload = msg.payload
        now = time.time()
        if isinstance(payload, TextCommand):
            data = {"text": payload.text, "request_id": payload.request_id, "source": msg.env.source}
            try:
                rec = self.ses.register("text_command", data, direction=payload.direction,
                                        salience=float(self.p["command_salience"]), t=now)
            except ValueError as exc:  # e.g. direction [0, 0, 0]: the command was still heard
                self.bb.error("bad_direction", f"{exc} The command is registered at the default node.",
                              key=msg.key, request_id=payload.request_id)
                rec = self.ses.register("text_command", data, salience=float(self.p["command_salience"]), t=now)
            self._announce(rec, payload.request_id)
        elif isinstance(payload, JointState):
            self._proprio("joint_state", {"q": payload.q, "t_sim": payload.t_sim}, now)
        elif isinstance(payload, ForceState):
            data = {"force": payload.force, "torque": payload.torque, "contact": payload.contact,
                    "contact_force": payload.contact_force, "t_sim": payload.t_sim}
            changed = self._contact is not None and payload.contact != self._contact
            self._contact = payload.contact
            if changed:
                rec = self.ses.register("force", data, direction=self.p["body_direction"],
                                        salience=float(self.p["contact_salience"]), t=now)
                self._last["force"] = now
                self.counts["registered.force"] += 1
                self._announce(rec, None)
            else:
                self._proprio("force", data, now)
        else:
            self.bb.error("unexpected_message", f"{msg.key}: {msg.env.kind} is not a percept the STM reads",
                          key=msg.key)

    def _proprio(self, kind: str, data: dict[str, Any], now: float) -> None:
        # Decimation (see the module docstring): keep one sample per period, drop the rest.
        if now - self._last.get(kind, -np.inf) < self._period:
            self.counts[f"decimated.{kind}"] += 1
            return
        self._last[kind] = now
        self.ses.register(kind, data, direction=self.p["body_direction"],
                          salience=float(self.p["proprio_salience"]), t=now)
        self.counts[f"registered.{kind}"] += 1

    def _announce(self, rec: PerceptRecord, request_id: str | None) -> None:
        if rec.kind == "text_command":
            self.counts["registered.text_command"] += 1
        self.bb.publish(self.bb.key("stm.registered"),
                        Event(name="registered", data=rec.to_dict(rec.t), request_id=request_id))

    def tick(self, now: float) -> None:
        # `now` is the loop's monotonic clock; the sphere runs on wall time (see the module docstring).
        self.counts["forgotten"] += len(self.ses.decay(time.time()))

    # ------------------------------------------------------------------ queries
    def op_query(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        try:
            a = check_args("stm.query query", OPS["query"], args)
            if a["direction"] is not None and (a["azimuth"] is not None or a["elevation"] is not None):
                raise ArgError("stm.query query: give either 'direction' or 'azimuth'/'elevation', not both; "
                               f"got direction={a['direction']!r}, azimuth={a['azimuth']!r}, "
                               f"elevation={a['elevation']!r}.")
            now = time.time()
            records = self.ses.query(a["direction"], azimuth=a["azimuth"], elevation=a["elevation"],
                                     neighbours=a["neighbours"], t_from=a["t_from"], t_to=a["t_to"],
                                     kind=a["kind"], now=now)
        except ValueError as exc:  # ArgError, or the sphere's own check (e.g. a zero direction)
            return Reply(ok=False, error=str(exc))
        if a["limit"] is not None:
            records = records[: a["limit"]]
        if a["direction"] is not None:
            looked: int | None = self.ses.nearest_node(a["direction"])
        elif a["azimuth"] is not None or a["elevation"] is not None:
            looked = self.ses.nearest_node(direction_from_azel(a["azimuth"] or 0.0, a["elevation"] or 0.0))
        else:
            looked = None  # the whole sphere
        return {"now": now, "node": looked, "records": [r.to_dict(now) for r in records]}

    def op_nodes(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        check_args("stm.query nodes", OPS["nodes"], args)
        return {"n_nodes": len(self.ses.nodes()), "default_node": self.ses.default_node,
                "body_node": self.body_node, "nodes": [n.to_dict() for n in self.ses.nodes()]}

    def op_stats(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        check_args("stm.query stats", OPS["stats"], args)
        now = time.time()
        held = Counter(r["kind"] for r in self.ses.to_dict(now)["records"])
        return {
            "now": now,
            "held": len(self.ses),
            "held_by_kind": dict(held),
            "counts": dict(self.counts),
            "n_nodes": len(self.ses.nodes()),
            "default_node": self.ses.default_node,
            "body_node": self.body_node,
            "params": {**{k: getattr(self.ses, k) for k in ("frequency", "half_life_s", "forget_below",
                                                            "capacity", "per_node", "default_direction")},
                       **self.p},
        }

