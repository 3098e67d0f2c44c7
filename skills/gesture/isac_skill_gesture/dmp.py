"""A discrete dynamic movement primitive over joint angles (Ijspeert et al. 2013), small on purpose.

Per joint: ``tau^2 y'' = alpha (beta (g - y) - tau y') + f(s) (g - y0)``, canonical ``tau s' = -alpha_s s``,
forcing ``f(s) = sum_i psi_i(s) w_i s / sum_i psi_i(s)`` with Gaussian bases spaced evenly in time; the
weights come from locally weighted regression on the demonstration. When the goal equals the start
(``g - y0`` near 0, as in a wave that ends where it began) the forcing is not scaled by it: the
amplitude is learned as is, so such a movement is reproduced and never divided by zero.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["JointDMP"]


class JointDMP:
    """Fit with :meth:`fit`, replay from any start with :meth:`generate`.

    Parameters
    ----------
    n_basis : int, default 30
    alpha : float, default 25.0
        Gain of the transformation system (beta = alpha / 4: critically damped).
    alpha_s : float, default 4.0
        Decay of the canonical system.
    """

    def __init__(self, n_basis: int = 30, *, alpha: float = 25.0, alpha_s: float = 4.0):
        if n_basis < 2:
            raise ValueError(f"JointDMP: n_basis must be >= 2, got {n_basis}")
        self.n_basis = n_basis
        self.alpha = alpha
        self.alpha_s = alpha_s

    def _basis(self, s: NDArray) -> NDArray:
        c = np.exp(-self.alpha_s * np.linspace(0, 1, self.n_basis))
        h = 1.0 / np.diff(c) ** 2
        h = np.r_[h, h[-1]]
        psi = np.exp(-h * (s[:, None] - c) ** 2)
        return psi / (psi.sum(1, keepdims=True) + 1e-12)

    def fit(self, t: NDArray, Y: NDArray) -> "JointDMP":
        """Learn from a demonstration: ``t`` (N,) s, ``Y`` (N, D)."""
        t = np.asarray(t, float)
        Y = np.asarray(Y, float)
        if Y.ndim != 2 or len(t) != len(Y) or len(t) < 3 or not np.all(np.diff(t) > 0):
            raise ValueError(f"JointDMP.fit wants t (N,) increasing and Y (N, D), N >= 3; got {t.shape}, {Y.shape}")
        if not np.isfinite(Y).all():
            raise ValueError("JointDMP.fit: the demonstration has NaN or infinite values")
        self.tau_ = float(t[-1] - t[0])
        x = (t - t[0]) / self.tau_
        self.y0_, self.g_ = Y[0].copy(), Y[-1].copy()
        dY = np.gradient(Y, t, axis=0) * self.tau_
        ddY = np.gradient(dY, t, axis=0) * self.tau_
        beta = self.alpha / 4.0
        s = np.exp(-self.alpha_s * x)
        f_target = ddY - self.alpha * (beta * (self.g_ - Y) - dY)  # tau^2 y'' - alpha (...)
        Psi = self._basis(s) * s[:, None]
        # least squares with a small ridge: f = Psi w (the amplitude kept as learned, see the module)
        A = Psi.T @ Psi + 1e-8 * np.eye(self.n_basis)
        self.w_ = np.linalg.solve(A, Psi.T @ f_target)  # (n_basis, D)
        return self

    def generate(self, y0: NDArray | None = None, *, dt: float = 0.01, settle: float = 0.0) -> tuple[NDArray, NDArray]:
        """Replay from ``y0`` (default: the demonstration's start), the goal shifted by as much: ``(t, Y)``."""
        y0 = self.y0_ if y0 is None else np.asarray(y0, float)
        g = self.g_ + (y0 - self.y0_)
        n = int(round((self.tau_ + settle) / dt)) + 1
        beta = self.alpha / 4.0
        y, z, s = y0.copy(), np.zeros_like(y0), 1.0
        out = np.empty((n, len(y0)))
        for k in range(n):
            out[k] = y
            psi = self._basis(np.array([s]))[0] * s
            f = psi @ self.w_
            zd = (self.alpha * (beta * (g - y) - z) + f) / self.tau_
            yd = z / self.tau_
            z = z + zd * dt
            y = y + yd * dt
            s = s - self.alpha_s * s / self.tau_ * dt
        return np.arange(n) * dt, out

    def to_arrays(self) -> dict[str, NDArray]:
        return {"w": self.w_, "y0": self.y0_, "g": self.g_,
                "params": np.array([self.tau_, self.alpha, self.alpha_s, self.n_basis], float)}

    @classmethod
    def from_arrays(cls, a: dict[str, NDArray]) -> "JointDMP":
        tau, alpha, alpha_s, n = np.asarray(a["params"], float)
        d = cls(int(n), alpha=float(alpha), alpha_s=float(alpha_s))
        d.tau_, d.w_, d.y0_, d.g_ = float(tau), np.asarray(a["w"]), np.asarray(a["y0"]), np.asarray(a["g"])
        return d
