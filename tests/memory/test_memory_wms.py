"""Working memory: capacity, eviction order (priority, then age), replacement, queries."""

from __future__ import annotations

import json

import numpy as np
import pytest

from isac_arch.memory import WorkingMemory


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        self.t += 1.0
        return self.t


def test_eviction_lowest_priority_then_oldest() -> None:
    wm = WorkingMemory(capacity=3, clock=FakeClock())
    assert wm.put("a", "note", 1) == []
    assert wm.put("b", "goal", 2, priority=1.0) == []
    assert wm.put("c", "note", 3) == []
    (ev,) = wm.put("d", "note", 4)  # a and c tie at priority 0: older a goes
    assert ev.key == "a" and ev.value == 1
    (ev,) = wm.put("e", "model", 5, priority=2.0)
    assert ev.key == "c"
    assert len(wm) == 3 and {c.key for c in wm.items()} == {"b", "d", "e"}
    (ev,) = wm.put("f", "note", 6, priority=0.5)  # d (priority 0) goes before b (1.0)
    assert ev.key == "d"
    assert [c.key for c in wm.items()] == ["e", "b", "f"]


def test_new_chunk_below_everything_is_not_kept() -> None:
    wm = WorkingMemory(capacity=2, clock=FakeClock())
    wm.put("goal", "goal", "write 3", priority=5.0)
    wm.put("model", "behaviour_model", "proc-000001", priority=4.0)
    (ev,) = wm.put("noise", "note", None, priority=-1.0)
    assert ev.key == "noise" and "noise" not in wm and len(wm) == 2


def test_explicit_t_orders_age() -> None:
    wm = WorkingMemory(capacity=2)
    wm.put("late", "x", 0, t=10.0)
    wm.put("early", "x", 0, t=1.0)
    assert [c.key for c in wm.put("new", "x", 0, t=11.0)] == ["early"]


def test_same_key_replaces_and_refreshes() -> None:
    wm = WorkingMemory(capacity=2, clock=FakeClock())
    wm.put("a", "x", 1)
    wm.put("b", "x", 2)
    assert wm.put("a", "x", 10) == []  # replacement, not eviction
    assert len(wm) == 2 and wm.get("a").value == 10 and wm.get("a").t > wm.get("b").t
    (ev,) = wm.put("c", "x", 3)
    assert ev.key == "b"  # a was refreshed, so b is now the oldest


def test_get_items_remove_clear() -> None:
    wm = WorkingMemory(clock=FakeClock())
    traj = np.linspace(0, 1, 21).reshape(-1, 7)
    wm.put("goal", "goal", {"label": "3"}, priority=3.0)
    wm.put("traj", "trajectory", traj, priority=1.0)
    wm.put("model", "behaviour_model", "proc-000004", priority=2.0)
    assert [c.key for c in wm.items()] == ["goal", "model", "traj"]
    assert [c.key for c in wm.items(kind="trajectory")] == ["traj"]
    assert wm.get("traj").value is traj
    snap = json.loads(json.dumps(wm.to_dict()))
    assert snap["chunks"][2]["value"] == traj.tolist()
    assert wm.remove("model").value == "proc-000004" and "model" not in wm
    with pytest.raises(KeyError, match=r"no chunk 'model'; held: \['goal', 'traj'\]"):
        wm.get("model")
    with pytest.raises(KeyError):
        wm.remove("model")
    wm.clear()
    assert len(wm) == 0 and wm.items() == []


def test_bound_holds_and_bad_input() -> None:
    rng = np.random.default_rng(0)
    wm = WorkingMemory(capacity=7, clock=FakeClock())
    for i in range(500):
        evicted = wm.put(f"k{rng.integers(30)}", "x", i, priority=float(rng.integers(3)))
        assert len(wm) <= 7 and len(evicted) <= 1
    with pytest.raises(ValueError, match="'capacity' must be an int in \\[1, inf\\]; got 0"):
        WorkingMemory(capacity=0)
    with pytest.raises(TypeError, match="must be JSON-serialisable"):
        wm.put("k", "x", object())
    with pytest.raises(ValueError, match="priority must be a finite real"):
        wm.put("k", "x", 1, priority=float("nan"))
