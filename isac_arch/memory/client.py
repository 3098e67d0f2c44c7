"""A typed client of the LTM agent, for other agents and the CLI: every change goes through the agent."""

from __future__ import annotations

import uuid
from typing import Any

import numpy as np

from ..blackboard import Blackboard, QueryFailed

__all__ = ["LtmCalls", "LtmClient", "LtmError"]


class LtmError(RuntimeError):
    pass


class LtmCalls:
    """The LTM requests, each as an :class:`~isac_arch.agent.Call`: an agent's task ``yield``s them (see
    :mod:`isac_arch.agent`); :class:`LtmClient` sends the same calls and waits. The result is the call's
    ``result``; a failure is :class:`LtmError`.
    """

    def __init__(self, *, timeout: float = 10.0):
        self.timeout = timeout

    def _call(self, op: str, args: dict[str, Any], result: Any, arrays: dict[str, np.ndarray] | None = None) -> Any:
        from ..agent import Call

        return Call("ltm.query", op, args, arrays, self.timeout, result=result, error=LtmError)

    def put(self, memory: str, kind: str, *, meta: dict[str, Any], arrays: dict[str, np.ndarray] | None = None,
            label: str | None = None, status: str | None = None, skill: str | None = None,
            parent: str | None = None, request_id: str | None = None) -> Any:
        # every put carries a request id (made here unless given): the call retried, the LTM agent returns the
        # entry it stored the first time instead of a duplicate
        args = {"memory": memory, "kind": kind, "meta": meta, "label": label, "status": status, "skill": skill,
                "parent": parent, "request_id": request_id or uuid.uuid4().hex}
        return self._call("put", args, lambda r: r.data["id"] if isinstance(r.data, dict) else r.data, arrays or {})

    def get(self, entry_id: str, *, arrays: bool = True, skip_prefix: str | None = None) -> Any:
        return self._call("get", {"id": entry_id, "arrays": arrays, "skip_prefix": skip_prefix},
                          lambda r: (r.data, {k: v.to_numpy() for k, v in r.arrays.items()}))

    def list(self, **filters: Any) -> Any:
        return self._call("list", {k: v for k, v in filters.items() if v is not None}, _entries)

    def relabel(self, entry_id: str, label: str) -> Any:
        return self._call("relabel", {"id": entry_id, "label": label}, _data)

    def update_meta(self, entry_id: str, patch: dict[str, Any]) -> Any:
        return self._call("update_meta", {"id": entry_id, "patch": patch}, _data)

    def update_status(self, entry_id: str, status: str) -> Any:
        return self._call("update_status", {"id": entry_id, "status": status}, _data)


def _entries(r: Any) -> list[dict[str, Any]]:
    return list(r.data if not isinstance(r.data, dict) else r.data.get("entries", []))


def _data(r: Any) -> Any:
    return r.data


class LtmClient:
    """Requests to ``ltm.query`` that wait for their answer (the CLI, tests): the calls of :class:`LtmCalls`.

    Results are the entry dicts of :meth:`Entry.to_dict` (arrays apart).
    """

    def __init__(self, bb: Blackboard, *, timeout: float = 10.0):
        self.bb = bb
        self.calls = LtmCalls(timeout=timeout)

    def _run(self, call: Any) -> Any:
        try:
            r = self.bb.request(self.bb.key(call.key_name), call.op, call.args, arrays=call.arrays,
                                timeout=call.timeout)
        except QueryFailed as exc:
            raise LtmError(f"LTM {call.op}: {exc}") from exc
        if not r.ok:
            raise LtmError(f"LTM {call.op}: {r.error}")
        return call.result(r)

    def put(self, memory: str, kind: str, **kw: Any) -> str:
        return self._run(self.calls.put(memory, kind, **kw))

    def get(self, entry_id: str, *, arrays: bool = True,
            skip_prefix: str | None = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        return self._run(self.calls.get(entry_id, arrays=arrays, skip_prefix=skip_prefix))

    def list(self, **filters: Any) -> list[dict[str, Any]]:
        return self._run(self.calls.list(**filters))

    def relabel(self, entry_id: str, label: str) -> dict[str, Any]:
        return self._run(self.calls.relabel(entry_id, label))

    def update_meta(self, entry_id: str, patch: dict[str, Any]) -> dict[str, Any]:
        return self._run(self.calls.update_meta(entry_id, patch))

    def update_status(self, entry_id: str, status: str) -> dict[str, Any]:
        return self._run(self.calls.update_status(entry_id, status))
