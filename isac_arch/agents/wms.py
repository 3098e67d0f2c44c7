"""Working memory agent: the task-related chunks of the current goal.

Holds a :class:`~isac_arch.memory.WorkingMemory` of ``params.capacity`` chunks (7 by default). A chunk may
carry arrays (a retrieved behaviour model, a planned trajectory): they travel in the request's ``arrays``,
are kept with the chunk, returned by ``get``, and dropped with it when it is removed or evicted.

Serves ``wms.query``:

=======  =========================================  ==============================================
op       args                                       reply
=======  =========================================  ==============================================
put      key, kind, value (JSON), priority;         ``{key, kept, evicted: [keys]}``
         arrays allowed
get      key, arrays (bool, default true)           chunk dict (+ ``array_names``); ``Reply.arrays``
items    kind, values (bool, default true)          ``{capacity, chunks}``, highest priority first
remove   key                                        the removed chunk dict
clear    -                                          ``{removed: n}``
=======  =========================================  ==============================================

Publishes on ``wms.changed`` an :class:`~isac_arch.messages.Event` per change: ``put``, ``evicted``,
``removed``, ``cleared`` (data ``{key, kind, priority}``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from ..agent import Agent
from ..memory.wms import Chunk, WorkingMemory
from ..messages import Event, NdArray, Reply
from ._args import ANY, BOOL, OPT_TEXT, REAL, TEXT, Arg, check_args

__all__ = ["WorkingMemoryAgent"]

OPS = {
    "put": {"key": TEXT.with_(required=True), "kind": TEXT.with_(required=True), "value": ANY,
            "priority": REAL.with_(default=0.0)},
    "get": {"key": TEXT.with_(required=True), "arrays": BOOL.with_(default=True)},
    "items": {"kind": OPT_TEXT, "values": BOOL.with_(default=True)},
    "remove": {"key": TEXT.with_(required=True)},
    "clear": {},
}


class WorkingMemoryAgent(Agent):
    role = "working memory: current goal, retrieved model, planned trajectory"
    writes = ("wms.changed", "error")
    serves = ("wms.query",)
    #: the arguments of every operation, as the agent checks them (``isac call wms --list`` shows them)
    arg_table: ClassVar[dict[str, dict[str, Arg]]] = OPS

    wm: WorkingMemory

    def setup(self) -> None:
        unknown = sorted(set(self.params) - {"capacity"})
        if unknown:
            raise ValueError(f"agents.{self.name}.params: unknown parameter {unknown[0]!r}; expected 'capacity'.")
        self.wm = WorkingMemory(capacity=self.params.get("capacity", 7))  # checks its own range
        self._arrays: dict[str, dict[str, np.ndarray]] = {}

    def _changed(self, name: str, chunk: Chunk, **extra: Any) -> None:
        self.bb.publish(self.bb.key("wms.changed"), Event(name=name, data={
            "key": chunk.key, "kind": chunk.kind, "priority": chunk.priority, **extra}))

    def _chunk(self, chunk: Chunk, *, value: bool = True) -> dict[str, Any]:
        d = chunk.to_dict()
        if not value:
            d.pop("value")
        d["array_names"] = sorted(self._arrays.get(chunk.key, {}))
        return d

    def _check(self, op: str, args: dict[str, Any]) -> dict[str, Any]:
        return check_args(f"wms.query {op}", OPS[op], args)

    # ------------------------------------------------------------------ ops
    def op_put(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        a = self._check("put", args)
        try:
            evicted = self.wm.put(a["key"], a["kind"], a["value"], priority=float(a["priority"]))
        except (ValueError, TypeError) as exc:
            return Reply(ok=False, error=str(exc))
        self._arrays[a["key"]] = dict(arrays)  # a put replaces the chunk, arrays included
        kept = a["key"] in self.wm
        if kept:
            self._changed("put", self.wm.get(a["key"]), array_names=sorted(arrays))
        for c in evicted:  # what the task held is gone: said (a put itself is routine, many a command)
            self._arrays.pop(c.key, None)
            self.log_work(None, "chunk %s (%s, priority %g) evicted by %s: capacity %d", c.key, c.kind,
                          float(c.priority), a["key"], self.wm.capacity)
            self._changed("evicted", c, by=a["key"])
        return {"key": a["key"], "kept": kept, "evicted": [c.key for c in evicted]}

    def op_get(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        a = self._check("get", args)
        try:
            chunk = self.wm.get(a["key"])
        except KeyError as exc:
            return Reply(ok=False, error=f"wms.query get: {exc.args[0]}")
        out = {k: NdArray.from_numpy(v) for k, v in self._arrays.get(chunk.key, {}).items()} if a["arrays"] else {}
        return Reply(ok=True, data=self._chunk(chunk), arrays=out)

    def op_items(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        a = self._check("items", args)
        return {"capacity": self.wm.capacity,
                "chunks": [self._chunk(c, value=a["values"]) for c in self.wm.items(a["kind"])]}

    def op_remove(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        a = self._check("remove", args)
        try:
            chunk = self.wm.remove(a["key"])
        except KeyError as exc:
            return Reply(ok=False, error=f"wms.query remove: {exc.args[0]}")
        self._arrays.pop(chunk.key, None)
        self._changed("removed", chunk)
        return chunk.to_dict()

    def op_clear(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        self._check("clear", args)
        n = len(self.wm)
        self.wm.clear()
        self._arrays.clear()
        self.bb.publish(self.bb.key("wms.changed"), Event(name="cleared", data={"removed": n}))
        return {"removed": n}
