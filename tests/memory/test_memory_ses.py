"""Sensory EgoSphere: geometry, registration, decay, forgetting, capacity, neighbour queries."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from isac_arch.memory import SensoryEgoSphere, direction_from_azel, geodesic_sphere


class FakeClock:
    def __init__(self, t: float = 0.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _edges(faces: np.ndarray) -> set[tuple[int, int]]:
    return {(min(a, b), max(a, b)) for f in faces.tolist() for a, b in ((f[0], f[1]), (f[1], f[2]), (f[2], f[0]))}


@pytest.mark.parametrize("frequency, n_nodes", [(0, 12), (1, 42), (2, 162), (3, 642)])
def test_node_count_and_mesh(frequency: int, n_nodes: int) -> None:
    verts, faces = geodesic_sphere(frequency)
    assert verts.shape == (n_nodes, 3) == (10 * 4**frequency + 2, 3)
    assert faces.shape == (20 * 4**frequency, 3)
    np.testing.assert_allclose(np.linalg.norm(verts, axis=1), 1.0, atol=1e-12)
    assert len(_edges(faces)) == 30 * 4**frequency  # Euler: V - E + F = 2
    # No two nodes coincide.
    gram = verts @ verts.T
    assert np.max(gram[~np.eye(n_nodes, dtype=bool)]) < 1.0 - 1e-6

    ses = SensoryEgoSphere(frequency=frequency)
    degrees = [len(n.neighbours) for n in ses.nodes()]
    assert degrees.count(5) == 12 and degrees.count(6) == n_nodes - 12
    for n in ses.nodes():
        for m in n.neighbours:
            assert n.index in ses.nodes()[m].neighbours  # symmetric
        np.testing.assert_allclose(direction_from_azel(n.azimuth, n.elevation), n.direction, atol=1e-12)


def test_axes_are_nodes_from_frequency_one() -> None:
    ses = SensoryEgoSphere(frequency=2)
    for axis in np.vstack([np.eye(3), -np.eye(3)]):
        node = ses.nearest_node(axis)
        np.testing.assert_allclose(ses.directions[node], axis, atol=1e-12)


def test_registration_lands_on_nearest_node() -> None:
    ses = SensoryEgoSphere(frequency=2, capacity=10_000, per_node=10, clock=FakeClock())
    rng = np.random.default_rng(0)
    dirs = ses.directions
    # Each node's own direction, perturbed by less than half the smallest neighbour angle, maps back to it.
    min_angle = min(
        math.acos(np.clip(dirs[n.index] @ dirs[m], -1, 1)) for n in ses.nodes() for m in n.neighbours
    )
    for i, d in enumerate(dirs):
        perturb = rng.standard_normal(3)
        perturb -= (perturb @ d) * d
        perturb *= 0.4 * min_angle / np.linalg.norm(perturb)
        rec = ses.register("touch", {"i": i}, direction=3.0 * (d + perturb))  # length does not matter
        assert rec.node == i
        np.testing.assert_allclose(np.linalg.norm(rec.direction), 1.0)
    # Random directions: the chosen node is the angularly closest one.
    for u in rng.standard_normal((500, 3)):
        node = ses.nearest_node(u)
        ang = np.arccos(np.clip(dirs @ (u / np.linalg.norm(u)), -1, 1))
        assert ang[node] == pytest.approx(ang.min(), abs=1e-12)
        assert ang[node] < math.radians(12)  # covering radius of the frequency-2 dome


def test_azimuth_elevation_registration() -> None:
    ses = SensoryEgoSphere(frequency=2, clock=FakeClock())
    left = ses.register("sound", {}, azimuth=math.pi / 2)
    up = ses.register("sound", {}, azimuth=0.3, elevation=math.pi / 2)
    np.testing.assert_allclose(ses.directions[left.node], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(ses.directions[up.node], [0, 0, 1], atol=1e-12)
    with pytest.raises(ValueError, match="either direction or azimuth"):
        ses.register("sound", {}, direction=(1, 0, 0), azimuth=0.0)
    with pytest.raises(ValueError, match="non-zero vector of shape"):
        ses.register("sound", {}, direction=(0, 0, 0))


def test_default_node_for_percepts_without_direction() -> None:
    ses = SensoryEgoSphere(frequency=2, clock=FakeClock())
    rec = ses.register("command", {"text": "write 3"})
    assert rec.direction is None
    assert rec.node == ses.default_node == ses.nearest_node((1, 0, 0))
    np.testing.assert_allclose(ses.directions[rec.node], [1, 0, 0], atol=1e-12)
    assert [r.id for r in ses.query((1, 0, 0))] == [rec.id]

    up = SensoryEgoSphere(frequency=1, default_direction=(0, 0, 2), clock=FakeClock())
    assert up.register("command", {}).node == up.nearest_node((0, 0, 1))
    np.testing.assert_allclose(up.directions[up.default_node], [0, 0, 1], atol=1e-12)


def test_salience_halves_after_half_life() -> None:
    clock = FakeClock(100.0)
    ses = SensoryEgoSphere(half_life_s=4.0, forget_below=0.01, clock=clock)
    rec = ses.register("joint_state", {}, salience=0.8)
    assert rec.t == 100.0
    assert rec.salience(100.0) == 0.8
    assert rec.salience(104.0) == pytest.approx(0.4, rel=1e-12)
    assert rec.salience(108.0) == pytest.approx(0.2, rel=1e-12)
    assert rec.salience(90.0) == 0.8  # never grows before registration
    clock.t = 104.0
    (got,) = ses.query()
    assert got.to_dict(now=clock.t)["salience"] == pytest.approx(0.4, rel=1e-12)


def test_forgetting_below_threshold() -> None:
    clock = FakeClock(0.0)
    ses = SensoryEgoSphere(half_life_s=10.0, forget_below=0.3, clock=clock)
    weak = ses.register("a", {}, salience=1.0, t=0.0)  # 0.5 at t=10, 0.25 at t=20
    strong = ses.register("b", {}, salience=2.0, t=0.0)  # 0.5 at t=20
    assert ses.decay(now=10.0) == [] and len(ses) == 2
    # Below threshold: hidden from queries at once, removed by decay().
    assert [r.id for r in ses.query(now=20.0)] == [strong.id]
    assert len(ses) == 2
    assert [r.id for r in ses.decay(now=20.0)] == [weak.id]
    assert len(ses) == 1 and weak.id not in ses and strong.id in ses
    with pytest.raises(KeyError, match="no percept with id"):
        ses.get(weak.id)
    clock.t = 40.0  # strong is 0.125 now; decay() defaults to the clock
    assert [r.id for r in ses.decay()] == [strong.id]
    assert len(ses) == 0


def test_capacity_evicts_least_salient_then_oldest() -> None:
    ses = SensoryEgoSphere(capacity=3, per_node=100, half_life_s=1e12, clock=FakeClock())
    a = ses.register("x", {"n": "a"}, salience=1.0, t=0.0, azimuth=0.0)
    b = ses.register("x", {"n": "b"}, salience=0.5, t=1.0, azimuth=1.0)
    c = ses.register("x", {"n": "c"}, salience=0.5, t=2.0, azimuth=2.0)
    d = ses.register("x", {"n": "d"}, salience=0.9, t=3.0, azimuth=3.0)  # b and c tie: older b goes
    assert sorted(r.id for r in ses.query(now=3.0)) == [a.id, c.id, d.id]
    ses.register("x", {"n": "e"}, salience=0.1, t=4.0)  # new one always admitted; c goes
    assert sorted(r.payload["n"] for r in ses.query(now=4.0)) == ["a", "d", "e"]
    assert b.id not in ses and c.id not in ses


def test_eviction_uses_decayed_salience() -> None:
    ses = SensoryEgoSphere(capacity=2, half_life_s=10.0, forget_below=0.0, clock=FakeClock())
    old = ses.register("x", {}, salience=1.0, t=0.0)  # 0.5 at t=10
    mid = ses.register("x", {}, salience=0.6, t=10.0)
    ses.register("x", {}, salience=0.6, t=10.0)
    assert old.id not in ses and mid.id in ses


def test_per_node_bound_evicts_only_at_that_node() -> None:
    ses = SensoryEgoSphere(capacity=100, per_node=2, half_life_s=1e12, clock=FakeClock())
    elsewhere = ses.register("x", {}, salience=0.01, direction=(0, 0, 1), t=0.0)
    here = [ses.register("x", {}, salience=s, direction=(1, 0, 0), t=float(i + 1)) for i, s in enumerate([0.7, 0.2, 0.9])]
    assert here[1].id not in ses  # the least salient at the full node
    assert here[0].id in ses and here[2].id in ses and elsewhere.id in ses
    assert len(ses.query((1, 0, 0))) == 2


def test_bound_holds_under_a_random_stream() -> None:
    rng = np.random.default_rng(1)
    ses = SensoryEgoSphere(frequency=1, capacity=50, per_node=4, half_life_s=5.0, forget_below=0.0, clock=FakeClock())
    for i in range(2000):
        ses.register("x", {"i": i}, direction=rng.standard_normal(3), salience=float(rng.uniform(0.1, 1.0)), t=0.01 * i)
        assert len(ses) <= 50
    per_node = np.bincount([r.node for r in ses.query(now=20.0)], minlength=42)
    assert per_node.max() <= 4 and len(ses) == 50


def test_neighbour_queries() -> None:
    ses = SensoryEgoSphere(frequency=2, capacity=1000, clock=FakeClock())
    dirs = ses.directions
    centre = ses.nearest_node((1, 0, 0))
    ring1 = ses.neighbourhood(centre, 1)
    ring2 = ses.neighbourhood(centre, 2)
    assert ring1 == sorted([centre, *ses.nodes()[centre].neighbours])
    assert set(ring1) < set(ring2)
    assert ses.neighbourhood(centre, 0) == [centre]
    assert len(ses.neighbourhood(centre, 50)) == 162
    outer = sorted(set(ring2) - set(ring1))
    far = ses.nearest_node((-1, 0, 0))
    ids = {}
    for node in [centre, ring1[0] if ring1[0] != centre else ring1[1], outer[0], far]:
        ids[node] = ses.register("x", {"node": node}, direction=dirs[node], t=0.0).id
    n1 = next(n for n in ids if n in ring1 and n != centre)
    got0 = {r.id for r in ses.query((1, 0, 0), neighbours=0, now=0.0)}
    got1 = {r.id for r in ses.query((1, 0, 0), neighbours=1, now=0.0)}
    got2 = {r.id for r in ses.query((1, 0, 0), neighbours=2, now=0.0)}
    assert got0 == {ids[centre]}
    assert got1 == {ids[centre], ids[n1]}
    assert got2 == {ids[centre], ids[n1], ids[outer[0]]}
    assert len(ses.query(now=0.0)) == 4  # no direction: whole sphere


def test_time_window_kind_and_order() -> None:
    ses = SensoryEgoSphere(half_life_s=1e12, clock=FakeClock())
    for i in range(6):
        ses.register("speech" if i % 2 else "vision", {"i": i}, salience=1.0, t=float(i))
    got = ses.query(t_from=1.0, t_to=4.0, kind="speech", now=10.0)
    assert [r.payload["i"] for r in got] == [3, 1]  # equal salience: newest first
    ses.register("vision", {"i": 99}, salience=5.0, t=6.0)
    assert ses.query(kind="vision", now=10.0)[0].payload["i"] == 99  # most salient first


def test_deterministic_with_injected_clock_and_json() -> None:
    def run() -> str:
        clock = FakeClock(5.0)
        ses = SensoryEgoSphere(frequency=1, capacity=5, clock=clock)
        rng = np.random.default_rng(3)
        for i in range(20):
            clock.t += 0.5
            ses.register("x", {"i": i, "v": np.arange(3)}, direction=rng.standard_normal(3), salience=float(rng.uniform()))
        ses.decay()
        return json.dumps(ses.to_dict())

    a, b = run(), run()
    assert a == b
    snap = json.loads(a)
    assert snap["n_nodes"] == 42 and len(snap["records"]) <= 5
    assert snap["records"][0]["payload"]["v"] == [0, 1, 2]
    assert json.loads(json.dumps([n.to_dict() for n in SensoryEgoSphere(frequency=0).nodes()]))[0]["index"] == 0


def test_bad_input_is_refused_with_a_clear_message() -> None:
    with pytest.raises(ValueError, match="'frequency' must be an int in \\[0, 6\\]; got 7"):
        SensoryEgoSphere(frequency=7)
    with pytest.raises(ValueError, match="'half_life_s'"):
        SensoryEgoSphere(half_life_s=0.0)
    with pytest.raises(ValueError, match="'capacity'"):
        SensoryEgoSphere(capacity=0)
    ses = SensoryEgoSphere(clock=FakeClock())
    with pytest.raises(TypeError, match="payload must be JSON-serialisable"):
        ses.register("x", {"f": object()})
    with pytest.raises(ValueError, match="salience must be a finite real > 0"):
        ses.register("x", {}, salience=0.0)
    with pytest.raises(ValueError, match="neighbours must be an int >= 0"):
        ses.query((1, 0, 0), neighbours=-1)
