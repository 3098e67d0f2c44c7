"""Working memory system (WMS): the few task-related chunks the robot is acting on.

A chunk is whatever the current task needs at hand: the current goal, the behaviour model retrieved from
long-term memory, the planned trajectory. Capacity is small (7 by default, after Miller's "seven plus or
minus two"); when it is exceeded the least important chunk goes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable

from ._common import Interval, check_jsonable, check_params, to_jsonable

__all__ = ["Chunk", "WorkingMemory"]


@dataclass(frozen=True)
class Chunk:
    """One working-memory chunk.

    Attributes
    ----------
    key : str
        Unique name in the memory, e.g. ``"goal"``, ``"model"``, ``"trajectory"``.
    kind : str
        Its type, e.g. ``"goal"``, ``"behaviour_model"``.
    value : object
        JSON-serialisable content (numpy arrays allowed); stored as given, do not mutate it afterwards.
    priority : float
        Higher is kept longer.
    t : float
        Time it was put, in the memory's clock.
    seq : int
        Insertion counter, breaks ties between equal ``t``.
    """

    key: str
    kind: str
    value: Any
    priority: float
    t: float
    seq: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form (numpy arrays become nested lists)."""
        return {
            "key": self.key,
            "kind": self.kind,
            "value": to_jsonable(self.value),
            "priority": self.priority,
            "t": self.t,
            "seq": self.seq,
        }


class WorkingMemory:
    """A bounded set of task chunks, keyed by name.

    Parameters
    ----------
    capacity : int, default 7
        Most chunks held.
    clock : callable, default time.monotonic
        Returns the current time in seconds; inject a fake one for deterministic runs.

    Notes
    -----
    **Bound.** ``len(self) <= capacity`` after every call. When a put makes the memory hold
    ``capacity + 1`` chunks, the one with the lowest priority goes, ties to the oldest (smallest ``t``,
    then earliest put). The new chunk competes too: a chunk of lower priority than everything in a full
    memory is not kept, and :meth:`put` returns it as evicted. Putting an existing key replaces that chunk
    (a replacement is not an eviction).
    """

    _parameter_constraints: dict[str, Interval] = {"capacity": Interval("int", 1, None)}

    def __init__(self, *, capacity: int = 7, clock: Callable[[], float] = time.monotonic) -> None:
        check_params(type(self).__name__, self._parameter_constraints, {"capacity": capacity})
        self.capacity = int(capacity)
        self.clock = clock
        self._chunks: dict[str, Chunk] = {}
        self._seq = 0

    def __len__(self) -> int:
        return len(self._chunks)

    def __contains__(self, key: object) -> bool:
        return key in self._chunks

    def put(self, key: str, kind: str, value: Any, *, priority: float = 0.0, t: float | None = None) -> list[Chunk]:
        """Store ``value`` under ``key``, evicting what no longer fits.

        Parameters
        ----------
        key, kind : str
            Non-empty.
        value : object
            JSON-serialisable content (numpy arrays allowed).
        priority : float, default 0.0
            Finite; higher is kept longer.
        t : float, optional
            Time of the put; default ``clock()``.

        Returns
        -------
        list of Chunk
            The chunks evicted (empty, or one; may be the new chunk itself, see the class Notes).
        """
        for name, s in (("key", key), ("kind", kind)):
            if not isinstance(s, str) or not s:
                raise ValueError(f"WorkingMemory.put: {name} must be a non-empty str; got {s!r}.")
        if not Interval("real", None, None).accepts(priority):
            raise ValueError(f"WorkingMemory.put: priority must be a finite real; got {priority!r}.")
        check_jsonable("WorkingMemory.put", f"the value of {key!r}", value)
        if t is None:
            t = float(self.clock())
        elif not Interval("real", None, None).accepts(t):
            raise ValueError(f"WorkingMemory.put: t must be a finite real time in seconds; got {t!r}.")
        self._seq += 1
        self._chunks.pop(key, None)  # same key replaces
        self._chunks[key] = Chunk(key, kind, value, float(priority), float(t), self._seq)
        evicted = []
        while len(self._chunks) > self.capacity:
            # Lowest priority first, then oldest.
            victim = min(self._chunks.values(), key=lambda c: (c.priority, c.t, c.seq))
            evicted.append(self._chunks.pop(victim.key))
        return evicted

    def get(self, key: str) -> Chunk:
        """The chunk stored under ``key``; ``KeyError`` naming the keys held if absent."""
        try:
            return self._chunks[key]
        except KeyError:
            raise KeyError(
                f"WorkingMemory: no chunk {key!r}; held: {sorted(self._chunks)}. "
                f"It was never put, was removed, or was evicted by a higher-priority chunk."
            ) from None

    def items(self, kind: str | None = None) -> list[Chunk]:
        """Chunks (of ``kind`` if given), highest priority first, ties oldest first."""
        out = [c for c in self._chunks.values() if kind is None or c.kind == kind]
        out.sort(key=lambda c: (-c.priority, c.t, c.seq))
        return out

    def remove(self, key: str) -> Chunk:
        """Remove and return the chunk under ``key``; ``KeyError`` if absent."""
        chunk = self.get(key)
        del self._chunks[key]
        return chunk

    def clear(self) -> None:
        """Remove every chunk."""
        self._chunks.clear()

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready snapshot."""
        return {"capacity": self.capacity, "chunks": [c.to_dict() for c in self.items()]}
