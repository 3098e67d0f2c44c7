"""Benchmark of kinesthetic teaching on held-out writers.

``bench_teaching`` teaches N digits (seeded draw, random placement in the writing band) and
measures, per digit and in aggregate:

* ``rms_fk_mm``: RMS distance between the teacher's pen path and the FORWARD KINEMATICS
  (Pinocchio) OF THE RECORDED JOINT ANGLES, on the teacher's pen-down samples (3-D; also
  ``rms_fk_xy_mm`` in the page plane); goal <= 0.5 mm for 40 mm digits;
* ``contact_agreement``: share of samples whose recorded contact equals the teacher's pen
  state; goal >= 0.99;
* ``rtf``: real-time factor of the simulation, rendering off (simulated s / wall s, the
  whole ``teach`` call including the reachability check and the teacher's planning);
  goal >= 20; ``rtf_cpu`` is the same per CPU second of this process (independent of other
  load on the machine);
* ``rtf_bare``: the physics' own speed in the same run: after each digit, bare ``mj_step`` of the
  same arm (at home, teach mode, nothing touching, without the teacher's hand BodyPhysics adds:
  MuJoCo's cheapest step of it) for as many
  steps as the demonstration took, in one call (``nstep``); ``rtf_share`` = teaching's real-time
  factor / bare's over all digits (total bare wall s / total teaching wall s), goal >= 0.25: the
  figure other load on the machine changes least (``rtf_share_cpu`` the same in CPU s);
* ``rms_ink_mm``: symmetric RMS point-to-polyline distance between the ink
  (:class:`~isac_handwriting.ink.InkRecorder`) and the teacher's strokes; goal <= 0.5 mm.

``python -m isac_skill_writing.bench.teaching --limit 30`` prints the table and the aggregate.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from isac_arch.body import kinematics as kin
from isac_arch.body.physics import BodyPhysics
from isac_arch.body.teaching import TeachParams

from isac_handwriting.strokes import Character, is_held_out, load_characters, teacher_path
from isac_handwriting.ink import InkRecorder
from isac_handwriting.teaching import teach

__all__ = ["GOALS", "bench_teaching", "rms_fk_mm", "polyline_rms_mm", "main"]

#: Goals of the teaching benchmark.
GOALS: dict[str, tuple[str, float]] = {
    "rms_fk_mm": ("<=", 0.5),
    "contact_agreement": (">=", 0.99),
    "rtf": (">=", 20.0),
    "rms_ink_mm": ("<=", 0.5),
    "rtf_share": (">=", 0.25),
}


def _point_polyline_dist(points: NDArray, polylines: Sequence[NDArray]) -> NDArray:
    """Distance (n,) from each point (n, 2) to the nearest segment of any polyline."""
    segs_a, segs_b = [], []
    for pl in polylines:
        pl = np.asarray(pl, dtype=float).reshape(-1, 2)
        if len(pl) == 1:
            pl = np.r_[pl, pl]
        segs_a.append(pl[:-1])
        segs_b.append(pl[1:])
    if not segs_a or len(points) == 0:
        return np.full(len(points), np.inf)
    a = np.concatenate(segs_a)
    b = np.concatenate(segs_b)
    ab = b - a
    L2 = np.maximum((ab**2).sum(1), 1e-18)
    ap = points[:, None, :] - a[None]
    s = np.clip((ap * ab[None]).sum(-1) / L2[None], 0.0, 1.0)
    closest = a[None] + s[..., None] * ab[None]
    return np.sqrt(((points[:, None, :] - closest) ** 2).sum(-1)).min(axis=1)


def polyline_rms_mm(ink: Sequence[NDArray], reference: Sequence[NDArray]) -> float:
    """Symmetric RMS distance between two sets of strokes (mm): ink->reference and back."""
    pi = np.concatenate([np.asarray(s).reshape(-1, 2) for s in ink]) if ink else np.zeros((0, 2))
    pr = np.concatenate([np.asarray(s).reshape(-1, 2) for s in reference]) if reference else np.zeros((0, 2))
    if len(pi) == 0 or len(pr) == 0:
        return float("inf")
    d = np.r_[_point_polyline_dist(pi, reference), _point_polyline_dist(pr, ink)]
    return float(np.sqrt(np.mean(d**2)))


def rms_fk_mm(physics: BodyPhysics, model, episode) -> tuple[float, float]:
    """RMS (3-D, and in the page plane) between teacher path and FK of recorded q, pen-down, mm."""
    data = model.createData()
    fk = physics.world_to_surface(kin.tool_position(model, data, episode.q))
    m = episode.teacher_pen_down
    diff = fk[m] - episode.teacher_xyz[m]
    return float(np.sqrt(np.mean((diff**2).sum(1)))), float(np.sqrt(np.mean((diff[:, :2] ** 2).sum(1))))


def _pick(digits: list[Character], limit: int, seed: int) -> list[Character]:
    held = [d for d in digits if is_held_out(d.writer)]
    rng = np.random.default_rng(seed)
    idx = rng.permutation(len(held))[: min(limit, len(held))]
    return [held[i] for i in sorted(idx)]


def bench_teaching(
    data_path: str | Path | None = None,
    limit: int = 10,
    seed: int = 0,
    *,
    size_mm: float = 40.0,
    sample_hz: float = 100.0,
    params: TeachParams | None = None,
    random_placement: bool = True,
    body: Any = None,
) -> dict:
    """Teach ``limit`` held-out digits and measure fidelity, contact and speed.

    Parameters
    ----------
    data_path : str or Path, optional
        Digits file (default: the shipped held-out subset); only held-out writers are used.
    limit, seed : int
        How many digits, drawn with this seed.
    size_mm : float
        Character height on the page.
    sample_hz : float
        Encoder rate.
    params : TeachParams, optional
    random_placement : bool
        Place each digit at a random spot of the body's reach on its surface (seeded); else at its centre.
    body : BodySpec or str, optional
        The body to teach (default: the default body).

    Returns
    -------
    dict
        ``rows``: one dict per digit (id, writer, label, at_mm, n_samples, rms_fk_mm,
        rms_fk_xy_mm, max_fk_mm, contact_agreement, rms_ink_mm, rtf, rtf_cpu, rtf_bare, mean_force_n);
        ``aggregate``: means (and worst values) of those, and over all digits the bare physics' speed
        (``bare_steps_per_s``, ``rtf_bare``), teaching's (``rtf_all``) and their ratio (``rtf_share``,
        ``rtf_share_cpu``); ``goals``: goal and whether met.
    """
    digits = _pick(load_characters(data_path), limit, seed)
    rng = np.random.default_rng(seed + 1)
    physics = BodyPhysics.of(body)
    bare = BodyPhysics.of(body, hand=False)  # the arm as its MJCF has it: no teacher's hand (a step 4 % cheaper)
    model = kin.build_model(physics.spec)
    bx0, by0, bx1, by1 = physics.spec.surface().reach_mm
    rows = []
    tot = {"sim": 0.0, "wall": 0.0, "cpu": 0.0, "bare_wall": 0.0, "bare_cpu": 0.0, "bare_steps": 0}
    for dg in digits:
        if random_placement:
            at = (float(rng.uniform(bx0 + 30, bx1 - 30)), float(rng.uniform(by0 + size_mm / 2, by1 - size_mm / 2)))
        else:
            at = ((bx0 + bx1) / 2, (by0 + by1) / 2)
        path = teacher_path(dg, size_mm=size_mm, at=at)
        physics.reset()
        ink = InkRecorder()  # every control step
        wall0, cpu0 = time.perf_counter(), time.process_time()
        ep = teach(physics, path, sample_hz=sample_hz, params=params, ink=ink, model=model)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        bare_wall, bare_cpu, n_bare = _bare_steps(bare, ep.sim_time_s)
        tot["sim"] += ep.sim_time_s
        tot["wall"] += wall
        tot["cpu"] += cpu
        tot["bare_wall"] += bare_wall
        tot["bare_cpu"] += bare_cpu
        tot["bare_steps"] += n_bare
        rms3, rms2 = rms_fk_mm(physics, model, ep)
        data = model.createData()
        fk = physics.world_to_surface(kin.tool_position(model, data, ep.q))
        m = ep.teacher_pen_down
        rows.append({
            "id": dg.id,
            "writer": dg.writer,
            "label": dg.label,
            "at_mm": [round(at[0], 1), round(at[1], 1)],
            "n_samples": int(len(ep.t)),
            "rms_fk_mm": rms3,
            "rms_fk_xy_mm": rms2,
            "max_fk_mm": float(np.linalg.norm(fk[m] - ep.teacher_xyz[m], axis=1).max()),
            "contact_agreement": float(np.mean(ep.contact == ep.teacher_pen_down)),
            "rms_ink_mm": polyline_rms_mm(ink.strokes, path.strokes_mm()),
            "rtf": float(ep.sim_time_s / wall),
            "rtf_cpu": float(ep.sim_time_s / max(cpu, 1e-9)),
            "rtf_bare": float(n_bare * physics.timestep / max(bare_wall, 1e-9)),
            "mean_force_n": float(ep.force[ep.contact].mean()) if ep.contact.any() else 0.0,
        })
    keys = ["rms_fk_mm", "rms_fk_xy_mm", "max_fk_mm", "contact_agreement", "rms_ink_mm", "rtf", "rtf_cpu",
            "rtf_bare", "mean_force_n"]
    agg = {k: float(np.mean([r[k] for r in rows])) for k in keys}
    agg["worst_rms_fk_mm"] = float(max(r["rms_fk_mm"] for r in rows))
    agg["worst_contact_agreement"] = float(min(r["contact_agreement"] for r in rows))
    agg["worst_rms_ink_mm"] = float(max(r["rms_ink_mm"] for r in rows))
    agg["min_rtf"] = float(min(r["rtf"] for r in rows))
    agg["n_digits"] = len(rows)
    # the physics' own speed beside teaching's, the same steps of the same arm in the same run
    agg["bare_steps_per_s"] = tot["bare_steps"] / max(tot["bare_wall"], 1e-9)
    agg["rtf_bare"] = tot["bare_steps"] * physics.timestep / max(tot["bare_wall"], 1e-9)
    agg["rtf_all"] = tot["sim"] / max(tot["wall"], 1e-9)
    agg["rtf_share"] = tot["bare_wall"] / max(tot["wall"], 1e-9)
    agg["rtf_share_cpu"] = tot["bare_cpu"] / max(tot["cpu"], 1e-9)
    goals = {}
    for k, (op, v) in GOALS.items():
        val = agg[k]
        goals[k] = {"goal": f"{op} {v}", "value": val, "met": bool(val <= v if op == "<=" else val >= v)}
    return {"rows": rows, "aggregate": agg, "goals": goals}


def _bare_steps(physics: BodyPhysics, sim_s: float) -> tuple[float, float, int]:
    """Bare ``mj_step`` of the arm for ``sim_s`` simulated seconds, at home in teach mode (gravity compensated,
    servos off, nothing touching it), in one call: (wall s, CPU s, steps)."""
    n = max(1, int(round(sim_s / physics.timestep)))
    physics.reset()
    physics.teach_mode()
    wall0, cpu0 = time.perf_counter(), time.process_time()
    mujoco.mj_step(physics.model, physics.data, nstep=n)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    physics.reset()
    return wall, cpu, n


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m isac_skill_writing.bench.teaching [--data PATH] [--limit 30] [--seed 0] [--json OUT]``."""
    ap = argparse.ArgumentParser(prog="python -m isac_skill_writing.bench.teaching")
    ap.add_argument("--data", type=Path, default=None)
    ap.add_argument("--limit", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    res = bench_teaching(args.data, limit=args.limit, seed=args.seed)
    print(f"{'label':>5} {'rms_fk':>7} {'rms_xy':>7} {'max':>6} {'contact':>8} {'ink':>6} {'rtf':>6}  id")
    for r in res["rows"]:
        print(f"{r['label']:>5} {r['rms_fk_mm']:7.3f} {r['rms_fk_xy_mm']:7.3f} {r['max_fk_mm']:6.3f} "
              f"{r['contact_agreement']:8.4f} {r['rms_ink_mm']:6.3f} {r['rtf']:6.1f}  {r['id']}")
    a = res["aggregate"]
    print(f"mean  {a['rms_fk_mm']:7.3f} {a['rms_fk_xy_mm']:7.3f} {a['max_fk_mm']:6.3f} "
          f"{a['contact_agreement']:8.4f} {a['rms_ink_mm']:6.3f} {a['rtf']:6.1f}  (n = {a['n_digits']}, "
          f"rtf per CPU s {a['rtf_cpu']:.1f}, mean force {a['mean_force_n']:.2f} N)")
    print(f"worst rms_fk {a['worst_rms_fk_mm']:.3f} mm, contact {a['worst_contact_agreement']:.4f}, "
          f"ink {a['worst_rms_ink_mm']:.3f} mm, rtf {a['min_rtf']:.1f}")
    print(f"bare mj_step of the same arm: {a['bare_steps_per_s']:,.0f} steps/s, rtf {a['rtf_bare']:.1f}; teaching "
          f"rtf {a['rtf_all']:.1f} = {a['rtf_share']:.1%} of it ({a['rtf_share_cpu']:.1%} per CPU s)")
    for k, g in res["goals"].items():
        print(f"goal {k}: {g['goal']} -> {g['value']:.4f} {'MET' if g['met'] else 'NOT MET'}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
