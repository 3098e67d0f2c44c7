"""The dihedral group of the square, and synthetic knowledge models made from real pen paths.

The knowledge model the recognisers receive is the 2-D spatial-ISOMAP embedding of a
demonstration's joint samples, in time order, with a pen-down flag per sample. Until the
real embedding is available everywhere, :func:`distort` turns a real pen path into a
stand-in with the properties the embedding has: an unknown element of the dihedral group of
the square (axis signs and order are arbitrary), unknown scale and offset, a mild smooth
non-linear and anisotropic distortion, noise, 100 Hz sampling by the writer's own timing and
pen-up samples between strokes and around the digit.
"""

from __future__ import annotations

import numpy as np

from ..strokes import Character

__all__ = ["D4", "apply_d4", "distort"]

# The 8 elements of the dihedral group of the square as 2x2 matrices acting on row vectors
# (points @ M.T): rotations by 0/90/180/270 degrees, then the same after a horizontal flip.
_ROT = [np.array([[1, 0], [0, 1]]), np.array([[0, -1], [1, 0]]),
        np.array([[-1, 0], [0, -1]]), np.array([[0, 1], [-1, 0]])]
_FLIP = np.array([[-1, 0], [0, 1]])
D4: np.ndarray = np.stack([r for r in _ROT] + [r @ _FLIP for r in _ROT]).astype(float)
"""array of shape (8, 2, 2): rotations 0/90/180/270, then the same composed with a flip of x."""


def apply_d4(points: np.ndarray, k: int) -> np.ndarray:
    """Apply the k-th element of :data:`D4` to points of shape (n, 2); returns shape (n, 2)."""
    return np.asarray(points, dtype=float) @ D4[k].T



def _smooth_warp(rng: np.random.Generator, amp: float) -> callable:
    """A random smooth diffeomorphism of the unit square (sum of low-frequency sines)."""
    coef = rng.normal(0.0, amp, size=(2, 2, 2))  # (output axis, input axis, harmonic)
    phase = rng.uniform(0, 2 * np.pi, size=(2, 2, 2))

    def warp(p: np.ndarray) -> np.ndarray:
        out = p.copy()
        for o in range(2):
            for i in range(2):
                for h in range(2):
                    # harmonic h+1 of a sine over the unit square; amplitude / (h+1) keeps it smooth
                    out[:, o] += coef[o, i, h] / (h + 1) * np.sin(
                        np.pi * (h + 1) * p[:, i] + phase[o, i, h])
        return out

    return warp


def distort(path: Character, rng: np.random.Generator, *, rate_hz: float = 100.0,
            d4: int | None = None, strength: float = 1.0) -> tuple[np.ndarray, np.ndarray, int]:
    """Make a synthetic knowledge model from a real pen path.

    Parameters
    ----------
    path : Character
        The real character (strokes sampled at ``path.rate_hz``; their millimetres, y up, are used).
    rng : numpy Generator
        Source of every random choice.
    rate_hz : float
        Sampling rate of the demonstration (the arm's encoders), 100 Hz.
    d4 : int or None
        Index into :data:`D4` to force an orientation; ``None`` draws one.
    strength : float
        Multiplies the anisotropy, shear, warp and noise (1.0 = the mild distortion expected
        of the spatial ISOMAP).

    Returns
    -------
    Y : array of shape (n_samples, 2)
        The embedding-like samples, in time order.
    pen_down : bool array of shape (n_samples,)
        False for approach, lifts/moves between strokes and retreat.
    d4 : int
        The orientation applied (index into :data:`D4`).
    """
    strokes = [np.asarray(s, float) for s in path.strokes_mm() if len(s)]
    allp = np.concatenate(strokes)
    lo, hi = allp.min(0), allp.max(0)
    size = float(max(hi - lo)) or 1.0
    strokes = [(s - (lo + hi) / 2) / size + 0.5 for s in strokes]  # unit-ish square
    # Timing: the writer's own (rate_hz of the tablet); pen-up gaps are not recorded, so give
    # each move a duration that grows with its length (a lift, a move, a put-down).
    times, pts, down = [], [], []
    t = 0.0
    # approach: from a random point off the digit
    start_off = strokes[0][0] + rng.normal(0, 0.3, 2)
    seg_t = 0.3 + rng.uniform(0, 0.3)
    times.append(np.array([t, t + seg_t]))
    pts.append(np.stack([start_off, strokes[0][0]]))
    down.append(np.array([False, False]))
    t += seg_t
    dt = 1.0 / path.rate_hz
    for k, s in enumerate(strokes):
        ts = t + np.arange(len(s)) * dt
        times.append(ts)
        pts.append(s)
        down.append(np.ones(len(s), bool))
        t = ts[-1]
        nxt = strokes[k + 1][0] if k + 1 < len(strokes) else s[-1] + rng.normal(0, 0.3, 2)
        gap = 0.15 + 0.4 * float(np.linalg.norm(nxt - s[-1])) + rng.uniform(0, 0.1)
        # a lift leaves the page: in joint space that is a detour, so the embedding of the
        # move bends away from the straight line (a bulge at mid-move)
        mid = (s[-1] + nxt) / 2 + rng.normal(0, 0.08, 2)
        times.append(np.array([t + 1e-6, t + gap / 2, t + gap - 1e-6]))
        pts.append(np.stack([s[-1], mid, nxt]))
        down.append(np.array([False, False, False]))
        t = t + gap
    T = np.concatenate(times)
    P = np.concatenate(pts)
    D = np.concatenate(down)
    order = np.argsort(T, kind="stable")
    T, P, D = T[order], P[order], D[order]
    tq = np.arange(T[0], T[-1], 1.0 / rate_hz)
    Y = np.stack([np.interp(tq, T, P[:, 0]), np.interp(tq, T, P[:, 1])], axis=1)
    # pen state at a query time: the state of the segment it falls in (pen down only
    # strictly inside a stroke's time span)
    pen = np.zeros(len(tq), bool)
    off = 1
    for k in range(len(strokes)):
        ts = times[off]
        pen |= (tq >= ts[0]) & (tq <= ts[-1])
        off += 2
    # mild distortions of the embedding
    Y = _smooth_warp(rng, 0.03 * strength)(Y)
    aniso = np.exp(rng.uniform(-1, 1) * np.log(1.3) * strength / 2)
    A = np.diag([aniso, 1 / aniso]) @ np.array([[1, rng.uniform(-0.1, 0.1) * strength], [0, 1]])
    Y = Y @ A.T
    Y = Y + rng.normal(0, 0.004 * strength, Y.shape)
    k = int(rng.integers(8)) if d4 is None else int(d4)
    Y = apply_d4(Y, k)
    Y = Y * rng.uniform(0.2, 5.0) + rng.normal(0, 3, 2)
    return Y, pen, k
