"""Long-term memory agent: the only writer of the SQLite store.

Serves ``ltm.query``; every operation is ``op_<name>(args, arrays)``:

==============  ===========================================================  =====================================
op              args                                                         reply
==============  ===========================================================  =====================================
put             memory, kind, meta, label, status, skill, parent; the        ``{id, memory, kind, label, status}``
                request's ``arrays`` are stored with the entry (lossless)
get             id, arrays (bool, default true)                              entry dict; arrays in ``Reply.arrays``
list            memory, kind, label, status, skill, parent, limit,           list of entry dicts (no array data)
                newest_first
relabel         id, label                                                    entry dict
update_meta     id, patch (dict, shallow-merged)                             entry dict
update_status   id, status                                                   entry dict
delete          id                                                           ``{id, removed: true}``
count           memory, kind, label, status, skill                           ``{count}``
integrity       -                                                            ``{ok, result}``
==============  ===========================================================  =====================================

After each change an :class:`~isac_arch.messages.Event` goes to ``ltm.changed`` (``stored``, ``relabelled``,
``updated``, ``removed``; data ``{id, memory, kind, label, status, skill}``); relabelling a behaviour model
also publishes ``label_changed`` on ``event/label_changed`` (a skill may cache models by label).

Being the only writer is what makes a change announced: everything that writes through this agent is seen
on ``ltm.changed``. A store write is one committed transaction before the reply goes out, so an
acknowledged ``put`` survives ``kill -9`` of this process (WAL, see :mod:`isac_arch.memory.ltm`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..agent import Agent
from ..memory.ltm import MEMORIES, Entry, LtmStore
from ..messages import Event, NdArray, Reply
from ._args import BOOL, DICT, INT_GE0, OPT_TEXT, TEXT, Arg, check_args

__all__ = ["LongTermMemoryAgent"]

_MEMORY = TEXT.with_(choices=MEMORIES)
_OPT_MEMORY = OPT_TEXT.with_(choices=(None, *MEMORIES))
_FILTERS: dict[str, Arg] = {
    "memory": _OPT_MEMORY,
    "kind": OPT_TEXT,
    "label": OPT_TEXT,
    "status": OPT_TEXT,
    "skill": OPT_TEXT,
}

#: The arguments of every operation, declared as data (see :func:`._args.check_args`).
OPS: dict[str, dict[str, Arg]] = {
    "put": {
        "memory": _MEMORY.with_(required=True),
        "kind": TEXT.with_(required=True),
        "meta": DICT.with_(default={}),
        "label": OPT_TEXT,
        "status": OPT_TEXT,
        "skill": OPT_TEXT,
        "parent": OPT_TEXT,
    },
    "get": {"id": TEXT.with_(required=True), "arrays": BOOL.with_(default=True)},
    "list": {**_FILTERS, "parent": OPT_TEXT, "limit": INT_GE0, "newest_first": BOOL.with_(default=False)},
    "relabel": {"id": TEXT.with_(required=True), "label": TEXT.with_(required=True)},
    "update_meta": {"id": TEXT.with_(required=True), "patch": DICT.with_(required=True)},
    "update_status": {"id": TEXT.with_(required=True), "status": TEXT.with_(required=True)},
    "delete": {"id": TEXT.with_(required=True)},
    "count": dict(_FILTERS),
    "integrity": {},
}

_PARAMS = {"synchronous": ("FULL", "NORMAL"), "timeout_s": None}


def _refused(where: str, exc: BaseException) -> Reply:
    # KeyError's str() adds quotes around the message; show the message itself.
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    return Reply(ok=False, error=f"{where}: {text}")


class LongTermMemoryAgent(Agent):
    role = "long-term memory: procedural, semantic, episodic (SQLite)"
    writes = ("ltm.changed", "event", "error")
    serves = ("ltm.query",)

    store: LtmStore

    # ------------------------------------------------------------------ lifecycle
    def setup(self) -> None:
        unknown = sorted(set(self.params) - set(_PARAMS))
        if unknown:
            raise ValueError(f"agents.{self.name}.params: unknown parameter {unknown[0]!r}; expected some of "
                             f"{sorted(_PARAMS)}.")
        path = Path(self.cfg.paths.ltm)
        path.parent.mkdir(parents=True, exist_ok=True)
        self.store = LtmStore(path, synchronous=self.params.get("synchronous", "FULL"),
                              timeout_s=float(self.params.get("timeout_s", 10.0)))
        self.log.info("LTM store %s: %d entries, schema %d", path, self.store.count(), self.store.schema_version)

    def shutdown(self) -> None:
        store = getattr(self, "store", None)
        if store is not None:
            store.close()

    # ------------------------------------------------------------------ helpers
    def _args(self, op: str, args: dict[str, Any]) -> dict[str, Any]:
        return check_args(f"ltm.query {op}", OPS[op], args)

    def _changed(self, name: str, entry: Entry, request_id: str | None = None, **extra: Any) -> None:
        data = {"id": entry.id, "memory": entry.memory, "kind": entry.kind, "label": entry.label,
                "status": entry.status, "skill": entry.skill, **extra}
        self.bb.publish(self.bb.key("ltm.changed"), Event(name=name, data=data, request_id=request_id))

    def _run(self, op: str, args: dict[str, Any], fn: Any) -> Any:
        """Check the args (a mistake there is the caller's: ``Agent.on_query`` answers it), run ``fn(checked)``;
        the store refusing the request becomes a failed Reply, not an error event."""
        a = self._args(op, args)
        try:
            return fn(a)
        except (ValueError, KeyError, PermissionError) as exc:  # the store's own checks (unknown id, NaN, ...)
            return _refused(f"ltm.query {op}", exc)

    # ------------------------------------------------------------------ writes
    def op_put(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def put(a: dict[str, Any]) -> dict[str, Any]:
            entry_id = self.store.put(a["memory"], a["kind"], meta=a["meta"], arrays=arrays, label=a["label"],
                                      status=a["status"], skill=a["skill"], parent=a["parent"])
            entry = self.store.get(entry_id, arrays=False)
            self._changed("stored", entry)
            return {"id": entry.id, "memory": entry.memory, "kind": entry.kind, "label": entry.label,
                    "status": entry.status}
        return self._run("put", args, put)

    def op_relabel(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def relabel(a: dict[str, Any]) -> dict[str, Any]:
            old = self.store.get(a["id"], arrays=False)
            entry = self.store.relabel(a["id"], a["label"])
            self._changed("relabelled", entry, old_label=old.label, old_status=old.status)
            if entry.kind == "behaviour_model":
                self.publish_event("label_changed", {"id": entry.id, "skill": entry.skill, "memory": entry.memory,
                                                     "kind": entry.kind, "old_label": old.label,
                                                     "label": entry.label})
            return entry.to_dict()
        return self._run("relabel", args, relabel)

    def op_update_meta(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def update(a: dict[str, Any]) -> dict[str, Any]:
            entry = self.store.update_meta(a["id"], a["patch"])
            self._changed("updated", entry, fields=sorted(a["patch"]))
            return entry.to_dict()
        return self._run("update_meta", args, update)

    def op_update_status(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def update(a: dict[str, Any]) -> dict[str, Any]:
            entry = self.store.update_status(a["id"], a["status"])
            self._changed("updated", entry, fields=["status"])
            return entry.to_dict()
        return self._run("update_status", args, update)

    def op_delete(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def delete(a: dict[str, Any]) -> dict[str, Any]:
            entry = self.store.get(a["id"], arrays=False)
            self.store.delete(a["id"])
            self._changed("removed", entry)
            return {"id": entry.id, "removed": True}
        return self._run("delete", args, delete)

    # ------------------------------------------------------------------ reads
    def op_get(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def get(a: dict[str, Any]) -> Reply:
            entry = self.store.get(a["id"], arrays=a["arrays"])
            # NdArray carries the .npy bytes: dtype, byte order, shape and every bit come back identical.
            return Reply(ok=True, data=entry.to_dict(),
                         arrays={k: NdArray.from_numpy(v) for k, v in entry.arrays.items()})
        return self._run("get", args, get)

    def op_list(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        return self._run("list", args, lambda a: [e.to_dict() for e in self.store.list(**a)])

    def op_count(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        return self._run("count", args, lambda a: {"count": self.store.count(**a)})

    def op_integrity(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def integrity(a: dict[str, Any]) -> dict[str, Any]:
            result = self.store.integrity_check()
            return {"ok": result == "ok", "result": result, "path": self.store.path,
                    "count": self.store.count(), "schema_version": self.store.schema_version}
        return self._run("integrity", args, integrity)
