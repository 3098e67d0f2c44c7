"""Long-term memory agent: the only one that writes the SQLite store.

Serves ``ltm.query``; every operation is ``op_<name>(args, arrays)``:

==============  ===========================================================  =====================================
op              args                                                         reply
==============  ===========================================================  =====================================
put             memory, kind, meta, label, status, skill, parent,            ``{id, memory, kind, label, status,
                request_id; the request's ``arrays`` are stored with the       request_id, duplicate}``
                entry (lossless)
get             id, arrays (bool, default true)                              entry dict; arrays in ``Reply.arrays``
list            memory, kind, label, status, skill, person, parent, limit,   list of entry dicts (no array data;
                newest_first, meta (bool, default true)                        meta ``{}`` with ``meta`` false)
relabel         id, label                                                    entry dict
update_meta     id, patch (dict, shallow-merged)                             entry dict
update_status   id, status                                                   entry dict
delete          id                                                           ``{id, removed: true}``
count           memory, kind, label, status, skill, person                   ``{count}``
integrity       -                                                            ``{ok, result}``
==============  ===========================================================  =====================================

After each change an :class:`~isac_arch.messages.Event` goes to ``ltm.changed`` (``stored``, ``relabelled``,
``updated``, ``removed``; data ``{id, memory, kind, label, status, skill}``); relabelling a behaviour model
also publishes ``label_changed`` on ``event/label_changed`` (a skill may cache models by label).

A corrupt file (``PRAGMA quick_check`` fails when the store opens: the whole file up to ``full_check_max_mb``,
256 MB, else every table but the arrays', whose damaged blocks the read that lands on one finds) does not make
the agent crash and be restarted in a loop: it says so in one line (``error/ltm`` code ``ltm_corrupt``, the log, and
``event/agent_degraded``, which the supervisor shows in ``isac ps``), stays up, and refuses every write (reads
too, unless the file still opens read-only). A ``put`` carrying a ``request_id`` already stored returns the
entry stored then instead of a duplicate, so a put retried after a lost answer is harmless.

Being the only one that writes is what makes a change announced: everything that writes through this agent is seen
on ``ltm.changed``. A store write is one committed transaction before the reply goes out, so an
acknowledged ``put`` survives ``kill -9`` of this process (WAL, see :mod:`isac_arch.memory.ltm`).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from ..agent import Agent
from ..memory.ltm import FULL_CHECK_MAX_MB, MEMORIES, Entry, LtmCorrupt, LtmStore, open_check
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
    # who taught it: the entry's meta.person (``isac teach --by``)
    "person": OPT_TEXT,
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
        "request_id": Arg("a non-empty str of at most 200 characters, or null",
                          lambda v: v is None or (isinstance(v, str) and 0 < len(v) <= 200)),
    },
    "get": {"id": TEXT.with_(required=True), "arrays": BOOL.with_(default=True),
            # arrays whose names begin so are left out (a model's pictures, when only its numbers are wanted)
            "skip_prefix": OPT_TEXT},
    # meta false: each entry's meta is {} (a listing that shows none: ``isac memory ls``)
    "list": {**_FILTERS, "parent": OPT_TEXT, "limit": INT_GE0, "newest_first": BOOL.with_(default=False),
             "meta": BOOL.with_(default=True)},
    "relabel": {"id": TEXT.with_(required=True), "label": TEXT.with_(required=True)},
    "update_meta": {"id": TEXT.with_(required=True), "patch": DICT.with_(required=True)},
    "update_status": {"id": TEXT.with_(required=True), "status": TEXT.with_(required=True)},
    "delete": {"id": TEXT.with_(required=True)},
    "count": dict(_FILTERS),
    "integrity": {},
}

_PARAMS = {"synchronous": ("FULL", "NORMAL"), "timeout_s": None, "full_check_max_mb": None}  # the last: once
# isac_arch.params.LtmParams declares it (until then the config refuses it, and FULL_CHECK_MAX_MB holds)
_WRITES = frozenset({"put", "relabel", "update_meta", "update_status", "delete"})
#: how often a degraded agent says so again (the supervisor may have missed the first word)
_DEGRADED_EVERY_S = 5.0


def _command_of(meta: Any) -> str | None:
    """The command (or teaching) an entry was stored for, as its meta says it: what its log line is tagged with
    (``[req ID]``). A put's own ``request_id`` is no command's: it is the put's, against a retry stored twice."""
    if isinstance(meta, dict):
        for k in ("request_id", "teach_id"):
            if isinstance(meta.get(k), str) and meta[k]:
                return meta[k]
    return None


def _refused(where: str, exc: BaseException) -> Reply:
    # KeyError's str() adds quotes around the message; show the message itself.
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
    return Reply(ok=False, error=f"{where}: {text}")


class LongTermMemoryAgent(Agent):
    role = "long-term memory: procedural, semantic, episodic (SQLite)"
    writes = ("ltm.changed", "event", "error")
    events = ("agent_degraded", "label_changed")
    serves = ("ltm.query",)
    #: the arguments of every operation, as the agent checks them (``isac call ltm --list`` shows them)
    arg_table: ClassVar[dict[str, dict[str, Arg]]] = OPS

    store: LtmStore | None
    #: the one line saying the file is corrupt, or None
    corrupt: str | None = None

    # ------------------------------------------------------------------ lifecycle
    def setup(self) -> None:
        unknown = sorted(set(self.params) - set(_PARAMS))
        if unknown:
            raise ValueError(f"agents.{self.name}.params: unknown parameter {unknown[0]!r}; expected some of "
                             f"{sorted(_PARAMS)}.")
        path = Path(self.cfg.paths.ltm)
        path.parent.mkdir(parents=True, exist_ok=True)
        check = open_check(path, float(self.params.get("full_check_max_mb", FULL_CHECK_MAX_MB)))
        try:
            self.store = LtmStore(path, synchronous=self.params.get("synchronous", "FULL"),
                                  timeout_s=float(self.params.get("timeout_s", 10.0)), check=check)
        except LtmCorrupt as exc:
            self._degrade(str(exc), path)
            return
        self.log.info("LTM store %s: %d entries, schema %d", path, self.store.count(), self.store.schema_version)

    def _degrade(self, line: str, path: Path) -> None:
        # restarting would only meet the same file again: stay up, say it, refuse writes; keep reading if it
        # still opens (what can be read helps whoever salvages it)
        self.corrupt = line
        if getattr(self, "store", None) is not None:
            self.store.close()
        try:
            self.store = LtmStore(path, readonly=True, check=False)
            self.store.count()
        except Exception:
            self.store = None
        self.log.error("%s", line)
        self.bb.error("ltm_corrupt", line)
        self._say_degraded()
        self.tick_hz = 1.0 / _DEGRADED_EVERY_S

    def _say_degraded(self) -> None:
        self.publish_event("agent_degraded", {"agent": self.name, "reason": self.corrupt})

    def tick(self, now: float) -> None:
        if self.corrupt:
            self._say_degraded()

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
        if self.corrupt and op != "integrity" and (op in _WRITES or self.store is None):
            return Reply(ok=False, error=f"ltm.query {op}: refused: {self.corrupt}")
        try:
            return fn(a)
        except (ValueError, KeyError, PermissionError) as exc:  # the store's own checks (unknown id, NaN, ...)
            return _refused(f"ltm.query {op}", exc)
        except sqlite3.DatabaseError as exc:  # a damaged block the open's check did not read (an array's)
            if self.store is not None and not self.corrupt:
                self._degrade(self.store._corrupt(str(exc)), Path(self.store.path))
            return Reply(ok=False, error=f"ltm.query {op}: refused: {self.corrupt or exc}")

    # ------------------------------------------------------------------ writes
    def op_put(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def put(a: dict[str, Any]) -> dict[str, Any]:
            rid = a["request_id"]
            stored = self.store.request_entry(rid) if rid is not None else None
            if stored is not None:  # a retry: the entry is there already, and was announced then
                entry = self.store.get(stored, arrays=False)
                return {"id": entry.id, "memory": entry.memory, "kind": entry.kind, "label": entry.label,
                        "status": entry.status, "request_id": rid, "duplicate": True}
            entry_id = self.store.put(a["memory"], a["kind"], meta=a["meta"], arrays=arrays, label=a["label"],
                                      status=a["status"], skill=a["skill"], parent=a["parent"], request_id=rid)
            entry = self.store.get(entry_id, arrays=False)
            if entry.memory != "semantic":  # a model or an episode (its semantic note follows the model's)
                self.log_work(_command_of(entry.meta), "stored %s %s %s (label %s, skill %s)", entry.memory,
                              entry.kind, entry.id, entry.label or "none", entry.skill or "none")
            self._changed("stored", entry, request_id=rid)
            return {"id": entry.id, "memory": entry.memory, "kind": entry.kind, "label": entry.label,
                    "status": entry.status, "request_id": rid, "duplicate": False}
        return self._run("put", args, put)

    def op_relabel(self, args: dict[str, Any], arrays: dict[str, np.ndarray]) -> Any:
        def relabel(a: dict[str, Any]) -> dict[str, Any]:
            old = self.store.get(a["id"], arrays=False)
            entry = self.store.relabel(a["id"], a["label"])
            self.log_work(_command_of(entry.meta), "relabelled %s %s: %s -> %s", entry.kind, entry.id,
                          old.label or "none", entry.label)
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
            entry = self.store.get(a["id"], arrays=a["arrays"], skip_prefix=a["skip_prefix"])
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
            if self.corrupt:
                return {"ok": False, "result": self.corrupt, "path": self.cfg.paths.ltm}
            result = self.store.integrity_check()
            return {"ok": result == "ok", "result": result, "path": self.store.path,
                    "count": self.store.count(), "schema_version": self.store.schema_version}
        return self._run("integrity", args, integrity)
