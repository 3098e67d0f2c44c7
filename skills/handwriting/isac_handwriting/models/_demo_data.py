"""Realistic demonstrations for tests and benchmarks: real UNIPEN digits as joint trajectories.

A digit's pen-down strokes (tablet units, y up, sampled at ``rate_hz``) are turned into what ISAC's
encoders would record during kinesthetic teaching: the pen path in metres on a table, with a smooth
approach (pen lowered) before, a lift between strokes (pen-up motion is not in the data; it is bridged by
a raised straight move) and a retract after, resampled at 100 Hz, then mapped to six joint angles.

The map to joint space is a closed-form inverse kinematics of an anthropomorphic 6-joint arm (base yaw,
shoulder pitch, elbow pitch from a two-link reach; wrist pitch keeping the pen vertical; wrist roll and
pen twist following the yaw). It is a smooth nonlinear map of the page, as a real arm's IK is. When the
body's kinematics (:mod:`isac_arch.body.kinematics`) is wanted instead, callers pass their own ``ik``.
"""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from isac_handwriting.strokes import is_held_out  # the one writer split of the project

__all__ = [
    "DATA_PATH",
    "is_held_out",
    "iter_digits",
    "digit_page_path",
    "arm_ik",
    "digit_demonstration",
    "sim_demonstration",
]

def _data_path() -> Path:
    """The shared UNIPEN file (``$ISAC_UNIPEN``, or ``shared/data`` beside the repository: see
    :func:`isac_handwriting.strokes.shared_data_file`); else the held-out subset the project ships, so benchmarks
    run on real digits on any clone."""
    from isac_handwriting.strokes import DEFAULT_SUBSET, shared_data_file

    return shared_data_file() or DEFAULT_SUBSET


DATA_PATH = _data_path()

# Link lengths (m) and table geometry of the closed-form arm, ISAC-like proportions.
_L1, _L2, _PEN = 0.30, 0.28, 0.12
_SHOULDER_Z = 0.25  # shoulder above the table
_PAGE_ORIGIN = np.array([0.38, -0.05])  # where the digit's lower-left sits on the table (x forward, y left)



def iter_digits(*, held_out: bool | None = None, path: Path = DATA_PATH,
                min_rate_hz: float = 50.0) -> Iterator[dict[str, Any]]:
    """Yield UNIPEN digits (dicts as stored), filtered by the writer split and tablet rate.

    Parameters
    ----------
    held_out : bool or None
        True: only held-out writers (tests/evaluation); False: only the others; None: all.
    min_rate_hz : float
        Skip tablets slower than this (10 Hz tablets give too few samples for a trajectory).
    """
    with gzip.open(path, "rt") as f:
        for line in f:
            d = json.loads(line)
            if d["rate_hz"] < min_rate_hz:
                continue
            if held_out is not None and is_held_out(d["writer"]) != held_out:
                continue
            yield d


def _smoothstep(u: np.ndarray) -> np.ndarray:
    # minimum-jerk profile: zero velocity and acceleration at both ends
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def digit_page_path(digit: dict[str, Any], *, rate_hz: float = 100.0, height_m: float = 0.08,
                    lift_m: float = 0.02, approach_s: float = 0.3) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pen path of a digit in table coordinates, resampled at ``rate_hz``.

    Returns
    -------
    t : ndarray of shape (N,)
        Time stamps (s), starting at 0.
    P : ndarray of shape (N, 3)
        Pen tip (x forward, y left, z up) in metres; the digit is scaled to ``height_m`` tall.
    pen_down : ndarray of shape (N,), bool
        True where the pen touches the table (the recorded strokes).
    """
    strokes = [np.asarray(s, dtype=float) for s in digit["strokes"] if len(s) > 0]
    allp = np.concatenate(strokes)
    lo, hi = allp.min(0), allp.max(0)
    scale = height_m / max(hi[1] - lo[1], 1e-9 + 0.3 * (hi[0] - lo[0]))
    src_dt = 1.0 / float(digit["rate_hz"])
    segs: list[np.ndarray] = []  # each (n, 4): x, y, z, pen_down
    dt = 1.0 / rate_hz

    def move(a: np.ndarray, b: np.ndarray, dur: float) -> np.ndarray:
        n = max(int(round(dur * rate_hz)), 2)
        u = _smoothstep(np.linspace(0, 1, n + 1)[1:])
        return np.column_stack([a[None, :] + u[:, None] * (b - a)[None, :], np.zeros(n)])

    def stroke(s: np.ndarray) -> np.ndarray:
        p = (s - lo) * scale
        if len(p) == 1:
            p = np.vstack([p, p])
        ts = np.arange(len(p)) * src_dt
        tq = np.arange(0, ts[-1] + 1e-12, dt)
        xy = np.column_stack([np.interp(tq, ts, p[:, 0]), np.interp(tq, ts, p[:, 1])])
        return np.column_stack([xy, np.zeros(len(tq)), np.ones(len(tq))])

    first = stroke(strokes[0])
    up = lambda q: np.array([q[0], q[1], lift_m])  # noqa: E731
    start = up(first[0, :2])
    segs.append(np.column_stack([start[None, :], [[0.0]]]))
    segs.append(move(start, np.array([*first[0, :2], 0.0]), approach_s))
    segs.append(first)
    prev = first
    for s in strokes[1:]:
        nxt = stroke(s)
        a, b = np.array([*prev[-1, :2], 0.0]), np.array([*nxt[0, :2], 0.0])
        gap = float(np.linalg.norm(b - a))
        dur = 0.15 + gap / 0.15  # a raised move at ~15 cm/s
        segs.append(move(a, up(a[:2]), 0.1))
        segs.append(move(up(a[:2]), up(b[:2]), dur))
        segs.append(move(up(b[:2]), b, 0.1))
        segs.append(nxt)
        prev = nxt
    end = np.array([*prev[-1, :2], 0.0])
    segs.append(move(end, up(end[:2]), approach_s))
    A = np.concatenate(segs)
    P = A[:, :3].copy()
    P[:, :2] += _PAGE_ORIGIN
    t = np.arange(len(P)) * dt
    return t, P, A[:, 3] > 0.5


def arm_ik(P: np.ndarray) -> np.ndarray:
    """Closed-form IK of a 6-joint arm holding the pen vertical at pen-tip positions ``P``.

    Parameters
    ----------
    P : ndarray of shape (N, 3)
        Pen tip positions (m), table frame.

    Returns
    -------
    theta : ndarray of shape (N, 6)
        Joint angles (rad): base yaw, shoulder pitch, elbow, wrist pitch, wrist roll, pen twist.
    """
    x, y, z = P[:, 0], P[:, 1], P[:, 2]
    q1 = np.arctan2(y, x)
    r = np.hypot(x, y)
    h = z + _PEN - _SHOULDER_Z  # the wrist sits a pen length above the tip
    d2 = r**2 + h**2
    c3 = np.clip((d2 - _L1**2 - _L2**2) / (2 * _L1 * _L2), -1.0, 1.0)
    q3 = -np.arccos(c3)  # elbow up
    q2 = np.arctan2(h, r) - np.arctan2(_L2 * np.sin(q3), _L1 + _L2 * np.cos(q3))
    q4 = -np.pi / 2 - q2 - q3  # keep the pen vertical
    q5 = 0.3 * np.sin(q1)  # a mild wrist roll coupled to the yaw, as a redundant arm's IK gives
    q6 = -q1  # keep the pen's twist fixed in the table frame
    return np.column_stack([q1, q2, q3, q4, q5, q6])


def digit_demonstration(digit: dict[str, Any], *, rate_hz: float = 100.0,
                        ik: Callable[[np.ndarray], np.ndarray] | None = None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A kinesthetic demonstration of ``digit``: ``(t (N,), theta (N, 6), pen_down (N,), P (N, 3))``."""
    t, P, pen_down = digit_page_path(digit, rate_hz=rate_hz)
    theta = (ik or arm_ik)(P)
    return t, theta, pen_down, P


def sim_demonstration(digit: dict[str, Any], *, rate_hz: float = 100.0, size_mm: float = 40.0, body: Any = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The same demonstration through the simulator's own teacher path and Pinocchio IK of ``body`` (a
    :class:`~isac_arch.body.BodySpec`; default: the default body).

    Uses :func:`isac_handwriting.strokes.teacher_path` (pen path on the page, pen-up moves synthesised) and
    :func:`isac_arch.body.kinematics.inverse_kinematics` on every sample (pose target: the pen kept at the
    home orientation, warm-started from the previous sample), at ``rate_hz``.

    Returns
    -------
    t : ndarray of shape (N,)
    theta : ndarray of shape (N, n_joints)
        Joint angles (rad).
    pen_down : ndarray of shape (N,), bool
    xy_page_mm : ndarray of shape (N, 2)
        The pen on the page (mm).
    """
    import pinocchio as pin  # lazy: only the simulator path needs them
    from .. import strokes as sim_strokes
    from isac_arch.body import kinematics as kin
    from isac_arch.body import load_body

    body = body if body is not None else load_body()
    HOME_Q = np.asarray(body.home, float)

    d = sim_strokes.Character(id=digit["id"], writer=digit["writer"], label=digit["label"],
                         rate_hz=float(digit["rate_hz"]), mm_per_unit=float(digit["mm_per_unit"]),
                         strokes=[np.asarray(s, dtype=float) for s in digit["strokes"]],
                         source=digit.get("source", ""), quality=digit.get("quality", ""))
    from ..teaching import reach_centre_mm

    path = sim_strokes.teacher_path(d, size_mm=size_mm, at=reach_centre_mm(body), dt_s=1.0 / rate_hz)
    model = _sim_model(kin, body)
    data = model.createData()
    oMpage = kin.surface_placement(body)
    R = kin.tool_placement(model, data, HOME_Q).rotation.copy()
    q = np.asarray(HOME_Q, dtype=float).copy()
    # start from the IK of the first point with a generous budget, then warm-start sample to sample
    P = np.array([oMpage.act(p / 1000.0) for p in path.xyz_page_mm])
    theta = np.empty((len(P), body.n_joints))
    for i, p in enumerate(P):
        q = kin.inverse_kinematics(model, data, pin.SE3(R, p), q, max_iter=500 if i == 0 else 100, tol=1e-6)
        theta[i] = q
    return path.t - path.t[0], theta, path.pen_down.copy(), path.xyz_page_mm[:, :2].copy()


_SIM_MODEL: dict[str, Any] = {}


def _sim_model(kin: Any, body: Any) -> Any:
    if body.name not in _SIM_MODEL:
        _SIM_MODEL[body.name] = kin.build_model(body)
    return _SIM_MODEL[body.name]
