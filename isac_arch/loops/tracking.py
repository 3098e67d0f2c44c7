"""Jacobian-based tracking of a tool-tip path (the paper's eq. 30–38), one control step at a time.

At each control step the next joint setpoint comes from the SENSED joint angles, the Jacobian and the
desired tip position: the quadratic cost of eq. (34) with unit weights,

    dq* = argmin ||J dq - e||^2 + lambda^2 ||dq||^2,   e = x_des(t + dt) - x(q_sensed),

whose solution is dq* = J^T (J J^T + lambda^2 I)^-1 e. Eq. (38) as printed is garbled (its brackets and
transposes do not type-check); this is the damped least-squares solution it stands for, derived in
:func:`isac_sim.kinematics.dls_step`. The arm has 6 joints and the task 3 (the tip position), so the
remaining freedom is used to stay near the plan's joint reference (a null-space term), which keeps the
pen's orientation and the wrist where the demonstration had them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from isac_sim import kinematics as kin

__all__ = ["Tracker", "TrackerConfig"]


@dataclass(frozen=True)
class TrackerConfig:
    damping: float = 2e-3  # lambda, m: bounds the step near singularities
    nullspace_gain: float = 0.2  # per step, pull towards the plan's joint reference
    feedforward_steps: int = 1  # track x_des at t + k dt: the servo lags one control step


@dataclass
class Tracker:
    """Follows ``tip`` (M, 3) world positions at times ``t`` (M,), with joint references ``q_ref`` (M, 6)."""

    t: NDArray[np.float64]
    tip: NDArray[np.float64]
    q_ref: NDArray[np.float64]
    dt: float
    config: TrackerConfig = field(default_factory=TrackerConfig)

    def __post_init__(self) -> None:
        self.model = kin.build_model()
        self.data = self.model.createData()
        self.t = np.asarray(self.t, float)
        self.tip = np.asarray(self.tip, float)
        self.q_ref = np.asarray(self.q_ref, float)
        if not (len(self.t) == len(self.tip) == len(self.q_ref)) or self.tip.shape[1:] != (3,):
            raise ValueError(f"plan arrays disagree: t {self.t.shape}, tip {self.tip.shape}, q {self.q_ref.shape}")
        self.has_tip = bool(np.isfinite(self.tip).all())
        self.errors: list[float] = []

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def _interp(self, arr: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
        tau = float(np.clip(tau, self.t[0], self.t[-1]))
        i = int(np.searchsorted(self.t, tau, side="right")) - 1
        i = min(max(i, 0), len(self.t) - 2)
        a = (tau - self.t[i]) / max(self.t[i + 1] - self.t[i], 1e-12)
        return (1 - a) * arr[i] + a * arr[i + 1]

    def step(self, q_sensed: NDArray[np.float64], tau: float) -> NDArray[np.float64]:
        """The next joint setpoint at plan time ``tau`` (s from the plan's start), from the sensed angles."""
        tau_ff = tau + self.config.feedforward_steps * self.dt
        q_ref = self._interp(self.q_ref, tau_ff)
        if not self.has_tip:  # a joint-space plan: follow the references
            return q_ref
        x_des = self._interp(self.tip, tau_ff)
        q = np.asarray(q_sensed, float)
        J = kin.pen_tip_jacobian(self.model, self.data, q)[:3]  # also runs the forward kinematics
        x = self.data.oMf[kin._frame_id(self.model)].translation
        e = x_des - x
        self.errors.append(float(np.linalg.norm(self._interp(self.tip, tau) - x)))
        lam2 = self.config.damping ** 2
        JJt = J @ J.T + lam2 * np.eye(3)
        dq = J.T @ np.linalg.solve(JJt, e)
        # null space of the task: (I - J^+ J) (q_ref - q), with the damped pseudo-inverse
        Jp = J.T @ np.linalg.inv(JJt)
        dq += self.config.nullspace_gain * (np.eye(6) - Jp @ J) @ (q_ref - q)
        return pin.integrate(self.model, q, dq)

    def rms_error_mm(self) -> float:
        return float(np.sqrt(np.mean(np.square(self.errors))) * 1e3) if self.errors else float("nan")
