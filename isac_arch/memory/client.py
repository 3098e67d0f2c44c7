"""A typed client of the LTM agent, for other agents and the CLI: every change goes through the agent."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..blackboard import Blackboard, QueryFailed

__all__ = ["LtmCalls", "LtmClient", "LtmError"]


class LtmError(RuntimeError):
    pass


class LtmClient:
    """Requests to ``ltm.query``. Results are the entry dicts of :meth:`Entry.to_dict` (arrays apart)."""

    def __init__(self, bb: Blackboard, *, timeout: float = 10.0):
        self.bb = bb
        self.timeout = timeout

    def _call(self, op: str, args: dict[str, Any], arrays: dict[str, np.ndarray] | None = None) -> Any:
        try:
            r = self.bb.request(self.bb.key("ltm.query"), op, args, arrays=arrays, timeout=self.timeout)
        except QueryFailed as exc:
            raise LtmError(f"LTM {op}: {exc}") from exc
        if not r.ok:
            raise LtmError(f"LTM {op}: {r.error}")
        return r

    def put(self, memory: str, kind: str, *, meta: dict[str, Any], arrays: dict[str, np.ndarray] | None = None,
            label: str | None = None, status: str | None = None, skill: str | None = None,
            parent: str | None = None) -> str:
        r = self._call("put", {"memory": memory, "kind": kind, "meta": meta, "label": label, "status": status,
                               "skill": skill, "parent": parent}, arrays or {})
        return r.data["id"] if isinstance(r.data, dict) else r.data

    def get(self, entry_id: str, *, arrays: bool = True) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        r = self._call("get", {"id": entry_id, "arrays": arrays})
        return r.data, {k: v.to_numpy() for k, v in r.arrays.items()}

    def list(self, **filters: Any) -> list[dict[str, Any]]:
        r = self._call("list", {k: v for k, v in filters.items() if v is not None})
        return list(r.data if not isinstance(r.data, dict) else r.data.get("entries", []))

    def relabel(self, entry_id: str, label: str) -> dict[str, Any]:
        return self._call("relabel", {"id": entry_id, "label": label}).data

    def update_meta(self, entry_id: str, patch: dict[str, Any]) -> dict[str, Any]:
        return self._call("update_meta", {"id": entry_id, "patch": patch}).data

    def update_status(self, entry_id: str, status: str) -> dict[str, Any]:
        return self._call("update_status", {"id": entry_id, "status": status}).data


def _entries(r: Any) -> list[dict[str, Any]]:
    return list(r.data if not isinstance(r.data, dict) else r.data.get("entries", []))


class LtmCalls:
    """The same requests for an agent's tasks, which ``yield`` them instead of waiting (see :mod:`isac_arch.agent`).

    Each method returns an :class:`~isac_arch.agent.Call` whose result is what the :class:`LtmClient` method
    returns; a failure is raised into the task as :class:`LtmError`.
    """

    def __init__(self, *, timeout: float = 10.0):
        self.timeout = timeout

    def _call(self, op: str, args: dict[str, Any], result: Any, arrays: dict[str, np.ndarray] | None = None) -> Any:
        from ..agent import Call

        return Call("ltm.query", op, args, arrays, self.timeout, result=result, error=LtmError)

    def put(self, memory: str, kind: str, *, meta: dict[str, Any], arrays: dict[str, np.ndarray] | None = None,
            label: str | None = None, status: str | None = None, skill: str | None = None,
            parent: str | None = None) -> Any:
        args = {"memory": memory, "kind": kind, "meta": meta, "label": label, "status": status, "skill": skill,
                "parent": parent}
        return self._call("put", args, lambda r: r.data["id"] if isinstance(r.data, dict) else r.data, arrays or {})

    def get(self, entry_id: str, *, arrays: bool = True) -> Any:
        return self._call("get", {"id": entry_id, "arrays": arrays},
                          lambda r: (r.data, {k: v.to_numpy() for k, v in r.arrays.items()}))

    def list(self, **filters: Any) -> Any:
        return self._call("list", {k: v for k, v in filters.items() if v is not None}, _entries)

    def relabel(self, entry_id: str, label: str) -> Any:
        return self._call("relabel", {"id": entry_id, "label": label}, lambda r: r.data)
