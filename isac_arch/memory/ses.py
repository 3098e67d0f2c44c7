"""Short-term memory: the Sensory EgoSphere (SES) of Peters and Kawamura.

The SES is a geodesic dome centred on the robot. Its nodes are the vertices of an icosahedron whose
triangles are split in four ``frequency`` times and pushed back onto the unit sphere, so the node count is
``10 * 4**frequency + 2``:

=========  =====  ======================================
frequency  nodes  angle between neighbours (min-max)
=========  =====  ======================================
0          12     63.4 deg
1          42     31.7-36.0 deg
2          162    15.9-18.7 deg
3          642    7.9-9.4 deg
=========  =====  ======================================

Each node is a unit direction in the robot frame (x forward, y left, z up); two nodes are neighbours when
they share a mesh edge (the 12 original vertices have 5 neighbours, all others 6). The icosahedron is in the
standard orientation (vertices ``(0, +-1, +-phi)`` and cyclic permutations), so for ``frequency >= 1`` the
six axis directions (forward, left, up, ...) are nodes exactly.

A percept is registered at the node nearest its direction; a percept with no direction (a typed command, a
sound with no bearing) sits at the default node. Its salience decays exponentially with a half-life, and
percepts that fell below ``forget_below`` are forgotten. All times come from an injectable clock, so the
structure is deterministic under test.
"""

from __future__ import annotations

import itertools
import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from ._common import Interval, check_jsonable, check_params, to_jsonable

__all__ = [
    "PerceptRecord",
    "SesNode",
    "SensoryEgoSphere",
    "geodesic_sphere",
    "direction_from_azel",
]

_PHI = (1.0 + math.sqrt(5.0)) / 2.0

_MAX_FREQUENCY = 6  # 40,962 nodes; beyond that a dome is no longer "small".


def geodesic_sphere(frequency: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and triangles of an icosahedron subdivided ``frequency`` times.

    Parameters
    ----------
    frequency : int
        Number of 1-to-4 subdivisions, ``>= 0``.

    Returns
    -------
    vertices : ndarray of shape (10 * 4**frequency + 2, 3)
        Unit vectors.
    faces : ndarray of shape (20 * 4**frequency, 3)
        Vertex indices of each triangle.
    """
    if not Interval("int", 0, _MAX_FREQUENCY).accepts(frequency):
        raise ValueError(
            f"geodesic_sphere: frequency must be an int in [0, {_MAX_FREQUENCY}]; got {frequency!r}."
        )
    base = []
    for a, b in itertools.product((-1.0, 1.0), repeat=2):
        # The three golden rectangles, in the three coordinate planes.
        base += [(0.0, a, b * _PHI), (a, b * _PHI, 0.0), (b * _PHI, 0.0, a)]
    verts = [np.asarray(v) / np.linalg.norm(v) for v in base]
    # Faces of the icosahedron: the triples whose three sides all have the edge length.
    edge = min(np.linalg.norm(verts[0] - v) for v in verts[1:])
    faces = [
        f
        for f in itertools.combinations(range(12), 3)
        if all(abs(np.linalg.norm(verts[i] - verts[j]) - edge) < 1e-9 for i, j in itertools.combinations(f, 2))
    ]
    for _ in range(frequency):
        midpoint: dict[tuple[int, int], int] = {}

        def mid(i: int, j: int) -> int:
            key = (min(i, j), max(i, j))
            if key not in midpoint:
                m = verts[i] + verts[j]
                verts.append(m / np.linalg.norm(m))
                midpoint[key] = len(verts) - 1
            return midpoint[key]

        new_faces = []
        for a, b, c in faces:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            new_faces += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        faces = new_faces
    return np.asarray(verts), np.asarray(faces, dtype=np.int64)


def direction_from_azel(azimuth: float, elevation: float = 0.0) -> np.ndarray:
    """Unit direction in the robot frame from azimuth and elevation (radians).

    Parameters
    ----------
    azimuth : float
        Angle from +x (forward) towards +y (left), in radians.
    elevation : float
        Angle above the horizontal x-y plane, towards +z (up), in radians.

    Returns
    -------
    ndarray of shape (3,)
    """
    ce = math.cos(elevation)
    return np.array([ce * math.cos(azimuth), ce * math.sin(azimuth), math.sin(elevation)])


@dataclass(frozen=True)
class SesNode:
    """One node of the egosphere (static geometry).

    Attributes
    ----------
    index : int
    direction : tuple of 3 float
        Unit vector in the robot frame.
    azimuth, elevation : float
        The same direction in radians (see :func:`direction_from_azel`).
    neighbours : tuple of int
        Indices of the nodes sharing a mesh edge with this one, ascending.
    """

    index: int
    direction: tuple[float, float, float]
    azimuth: float
    elevation: float
    neighbours: tuple[int, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "index": self.index,
            "direction": list(self.direction),
            "azimuth": self.azimuth,
            "elevation": self.elevation,
            "neighbours": list(self.neighbours),
        }


@dataclass(frozen=True)
class PerceptRecord:
    """A percept posted on the egosphere.

    Attributes
    ----------
    id : int
        Sequential, starting at 1, never reused by one sphere.
    kind : str
        What sensed it, e.g. ``"command"``, ``"joint_state"``.
    payload : dict
        JSON-serialisable content (stored as given; do not mutate it afterwards).
    node : int
        Index of the node it was registered at.
    direction : tuple of 3 float or None
        The unit direction given at registration, or ``None`` for a percept with no direction.
    t : float
        Registration time, in the sphere's clock.
    salience0 : float
        Salience at time ``t``.
    half_life_s : float
        Half-life of the salience.
    """

    id: int
    kind: str
    payload: dict[str, Any]
    node: int
    direction: tuple[float, float, float] | None
    t: float
    salience0: float
    half_life_s: float = field(repr=False)

    def salience(self, now: float) -> float:
        """Salience at time ``now``: ``salience0 * 2 ** (-(now - t) / half_life_s)``.

        Times before registration return ``salience0`` (salience never grows).
        """
        age = max(0.0, now - self.t)
        return self.salience0 * 0.5 ** (age / self.half_life_s)

    def to_dict(self, now: float | None = None) -> dict[str, Any]:
        """JSON-ready form; with ``now``, also the current ``salience``."""
        out: dict[str, Any] = {
            "id": self.id,
            "kind": self.kind,
            "payload": to_jsonable(self.payload),
            "node": self.node,
            "direction": None if self.direction is None else list(self.direction),
            "t": self.t,
            "salience0": self.salience0,
            "half_life_s": self.half_life_s,
        }
        if now is not None:
            out["salience"] = self.salience(now)
        return out


class SensoryEgoSphere:
    """Short-term memory of percepts, indexed by direction around the robot and by time.

    Parameters
    ----------
    frequency : int, default 2
        Subdivisions of the icosahedron: 12, 42, 162, 642 nodes for 0, 1, 2, 3 (``10 * 4**f + 2``).
    half_life_s : float, default 30.0
        Seconds for a percept's salience to halve.
    forget_below : float, default 0.05
        A percept whose salience is below this is forgotten: :meth:`query` no longer returns it and
        :meth:`decay` removes it.
    capacity : int, default 1024
        Most percepts held in total.
    per_node : int, default 32
        Most percepts held at one node.
    default_direction : sequence of 3 float, default (1, 0, 0)
        Where percepts with no direction go (the node nearest it; forward by default).
    clock : callable, default time.monotonic
        Returns the current time in seconds; inject a fake one for deterministic runs.

    Notes
    -----
    **Bound.** After every call, ``len(self) <= capacity`` and each node holds ``<= per_node`` percepts,
    so memory is O(capacity) whatever the input rate. A new percept is always admitted (what was just
    sensed is kept); to make room, the existing percept with the lowest current salience is evicted,
    ties going to the oldest (smallest ``t``, then smallest id): first at the percept's node while that
    node is full, then over the whole sphere while the sphere is full.
    """

    _parameter_constraints: dict[str, Interval] = {
        "frequency": Interval("int", 0, _MAX_FREQUENCY),
        "half_life_s": Interval("real", 0.0, None, closed="right"),
        "forget_below": Interval("real", 0.0, None, closed="left"),
        "capacity": Interval("int", 1, None),
        "per_node": Interval("int", 1, None),
    }

    def __init__(
        self,
        *,
        frequency: int = 2,
        half_life_s: float = 30.0,
        forget_below: float = 0.05,
        capacity: int = 1024,
        per_node: int = 32,
        default_direction: Sequence[float] = (1.0, 0.0, 0.0),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        check_params(type(self).__name__, self._parameter_constraints, locals())
        self.frequency = int(frequency)
        self.half_life_s = float(half_life_s)
        self.forget_below = float(forget_below)
        self.capacity = int(capacity)
        self.per_node = int(per_node)
        self.clock = clock

        self._directions, faces = geodesic_sphere(self.frequency)
        adjacency: list[set[int]] = [set() for _ in range(len(self._directions))]
        for tri in faces:
            for i, j in itertools.combinations(tri.tolist(), 2):
                adjacency[i].add(j)
                adjacency[j].add(i)
        self._adjacency = tuple(tuple(sorted(a)) for a in adjacency)
        self._nodes = tuple(
            SesNode(
                index=i,
                direction=(float(d[0]), float(d[1]), float(d[2])),
                azimuth=math.atan2(d[1], d[0]),
                elevation=math.asin(max(-1.0, min(1.0, d[2]))),
                neighbours=self._adjacency[i],
            )
            for i, d in enumerate(self._directions)
        )
        self.default_direction = tuple(float(x) for x in self._unit(default_direction, "default_direction"))
        self.default_node = self.nearest_node(self.default_direction)

        self._records: dict[int, PerceptRecord] = {}
        self._by_node: list[dict[int, None]] = [{} for _ in self._nodes]  # insertion-ordered id sets
        self._next_id = 1

    # ------------------------------------------------------------------ geometry
    @property
    def directions(self) -> np.ndarray:
        """Node directions, ndarray of shape (n_nodes, 3) (a copy)."""
        return self._directions.copy()

    def nodes(self) -> list[SesNode]:
        """All nodes, by index."""
        return list(self._nodes)

    def nearest_node(self, direction: Sequence[float] | np.ndarray) -> int:
        """Index of the node nearest ``direction`` (largest cosine; ties to the lowest index).

        Parameters
        ----------
        direction : array-like of shape (3,)
            Any non-zero vector in the robot frame; only its direction matters.
        """
        u = self._unit(direction, "direction")
        return int(np.argmax(self._directions @ u))

    def neighbourhood(self, node: int, k: int = 1) -> list[int]:
        """Nodes within ``k`` mesh edges of ``node`` (the k-ring, ``node`` included), ascending."""
        if not 0 <= node < len(self._nodes):
            raise IndexError(f"SensoryEgoSphere: node {node} does not exist; nodes are 0..{len(self._nodes) - 1}.")
        if not Interval("int", 0, None).accepts(k):
            raise ValueError(f"SensoryEgoSphere: neighbours must be an int >= 0; got {k!r}.")
        seen = {node}
        frontier = deque([(node, 0)])
        while frontier:
            n, depth = frontier.popleft()
            if depth == k:
                continue
            for m in self._adjacency[n]:
                if m not in seen:
                    seen.add(m)
                    frontier.append((m, depth + 1))
        return sorted(seen)

    # ------------------------------------------------------------------ records
    def __len__(self) -> int:
        return len(self._records)

    def __contains__(self, record_id: object) -> bool:
        return record_id in self._records

    def get(self, record_id: int) -> PerceptRecord:
        """The record with this id; ``KeyError`` if it was never registered, evicted or forgotten."""
        try:
            return self._records[record_id]
        except KeyError:
            raise KeyError(
                f"SensoryEgoSphere: no percept with id {record_id!r} (never registered, evicted or "
                f"forgotten); {len(self._records)} percepts are held."
            ) from None

    def register(
        self,
        kind: str,
        payload: dict[str, Any],
        *,
        direction: Sequence[float] | np.ndarray | None = None,
        azimuth: float | None = None,
        elevation: float | None = None,
        salience: float = 1.0,
        t: float | None = None,
    ) -> PerceptRecord:
        """Post a percept at the node nearest its direction.

        Parameters
        ----------
        kind : str
            Non-empty label of the percept's type.
        payload : dict
            JSON-serialisable content.
        direction : array-like of shape (3,), optional
            Where it was sensed, robot frame. Give this, or ``azimuth``/``elevation`` (radians; a missing one
            is 0), or neither: then the percept sits at the default node.
        salience : float, default 1.0
            Initial salience, ``> 0``.
        t : float, optional
            Registration time; default ``clock()``.

        Returns
        -------
        PerceptRecord
            The stored record (it is always admitted; older ones may be evicted, see the class Notes).
        """
        if not isinstance(kind, str) or not kind:
            raise ValueError(f"SensoryEgoSphere.register: kind must be a non-empty str; got {kind!r}.")
        if not isinstance(payload, dict):
            raise TypeError(
                f"SensoryEgoSphere.register: payload must be a dict; got {type(payload).__name__}. "
                f"Wrap the value, e.g. {{'value': ...}}."
            )
        check_jsonable("SensoryEgoSphere.register", "payload", payload)
        if not Interval("real", 0.0, None, closed="right").accepts(salience):
            raise ValueError(f"SensoryEgoSphere.register: salience must be a finite real > 0; got {salience!r}.")
        t = self._time(t, "t")
        u = self._resolve_direction(direction, azimuth, elevation)
        node = self.default_node if u is None else int(np.argmax(self._directions @ u))
        record = PerceptRecord(
            id=self._next_id,
            kind=kind,
            payload=payload,
            node=node,
            direction=None if u is None else (float(u[0]), float(u[1]), float(u[2])),
            t=t,
            salience0=float(salience),
            half_life_s=self.half_life_s,
        )
        self._next_id += 1
        # Make room among the records already held; the new one is always admitted.
        while len(self._by_node[node]) >= self.per_node:
            self._drop(self._weakest(self._by_node[node], t))
        while len(self._records) >= self.capacity:
            self._drop(self._weakest(self._records, t))
        self._records[record.id] = record
        self._by_node[node][record.id] = None
        return record

    def decay(self, now: float | None = None) -> list[PerceptRecord]:
        """Forget every percept whose salience at ``now`` is below ``forget_below``.

        Returns
        -------
        list of PerceptRecord
            The forgotten records, oldest first.
        """
        now = self._time(now, "now")
        gone = [r for r in self._records.values() if r.salience(now) < self.forget_below]
        for r in gone:
            self._drop(r.id)
        return sorted(gone, key=lambda r: (r.t, r.id))

    def query(
        self,
        direction: Sequence[float] | np.ndarray | None = None,
        *,
        azimuth: float | None = None,
        elevation: float | None = None,
        neighbours: int = 0,
        t_from: float | None = None,
        t_to: float | None = None,
        kind: str | None = None,
        now: float | None = None,
    ) -> list[PerceptRecord]:
        """Percepts around a direction, in a time window, of a kind.

        Parameters
        ----------
        direction : array-like of shape (3,), optional
            Look at the nearest node and its ``neighbours``-ring. ``None`` (and no azimuth/elevation)
            means the whole sphere.
        neighbours : int, default 0
            0: the nearest node only; 1: plus its adjacent nodes; k: all nodes within k mesh edges.
        t_from, t_to : float, optional
            Keep records with ``t_from <= t <= t_to`` (registration time).
        kind : str, optional
            Keep only this kind.
        now : float, optional
            Time at which salience is evaluated (default ``clock()``); records already below
            ``forget_below`` are not returned, even if :meth:`decay` has not run yet.

        Returns
        -------
        list of PerceptRecord
            Most salient at ``now`` first; ties newest first.
        """
        now = self._time(now, "now")
        u = self._resolve_direction(direction, azimuth, elevation)
        if u is None:
            candidates: list[int] = list(self._records)
        else:
            ring = self.neighbourhood(int(np.argmax(self._directions @ u)), neighbours)
            candidates = [rid for n in ring for rid in self._by_node[n]]
        out = []
        for rid in candidates:
            r = self._records[rid]
            if kind is not None and r.kind != kind:
                continue
            if (t_from is not None and r.t < t_from) or (t_to is not None and r.t > t_to):
                continue
            if r.salience(now) < self.forget_below:
                continue
            out.append(r)
        out.sort(key=lambda r: (-r.salience(now), -r.t, -r.id))
        return out

    def to_dict(self, now: float | None = None) -> dict[str, Any]:
        """JSON-ready snapshot: parameters and every held record (salience at ``now``)."""
        now = self._time(now, "now")
        return {
            "frequency": self.frequency,
            "n_nodes": len(self._nodes),
            "half_life_s": self.half_life_s,
            "forget_below": self.forget_below,
            "capacity": self.capacity,
            "per_node": self.per_node,
            "default_node": self.default_node,
            "records": [r.to_dict(now) for r in sorted(self._records.values(), key=lambda r: r.id)],
        }

    # ------------------------------------------------------------------ internals
    def _weakest(self, ids: Any, now: float) -> int:
        # Eviction order: least salient now, then oldest, then lowest id.
        return min(ids, key=lambda rid: (self._records[rid].salience(now), self._records[rid].t, rid))

    def _drop(self, record_id: int) -> None:
        record = self._records.pop(record_id)
        del self._by_node[record.node][record_id]

    def _time(self, value: float | None, name: str) -> float:
        if value is None:
            return float(self.clock())
        if not Interval("real", None, None).accepts(value):
            raise ValueError(f"SensoryEgoSphere: {name} must be a finite real time in seconds; got {value!r}.")
        return float(value)

    def _resolve_direction(
        self, direction: Any, azimuth: float | None, elevation: float | None
    ) -> np.ndarray | None:
        if direction is not None:
            if azimuth is not None or elevation is not None:
                raise ValueError(
                    "SensoryEgoSphere: give either direction or azimuth/elevation, not both."
                )
            return self._unit(direction, "direction")
        if azimuth is None and elevation is None:
            return None
        return direction_from_azel(float(azimuth or 0.0), float(elevation or 0.0))

    @staticmethod
    def _unit(direction: Any, name: str) -> np.ndarray:
        v = np.asarray(direction, dtype=float)
        if v.shape != (3,) or not np.all(np.isfinite(v)) or not np.linalg.norm(v) > 0.0:
            raise ValueError(
                f"SensoryEgoSphere: {name} must be a finite non-zero vector of shape (3,) in the robot "
                f"frame; got {np.asarray(direction).tolist()!r}."
            )
        return v / np.linalg.norm(v)
