"""Jacobian-based tracking of a tool-tip path (the article's eq. 30–38), one control step at a time.

At each control step the next joint setpoint comes from the SENSED joint angles, the Jacobian and the
desired tip position: the quadratic cost of eq. (34) with unit weights,

    dq* = argmin ||J dq - e||^2 + lambda^2 ||dq||^2,   e = x_des(t + dt) - x(q_sensed),

whose solution is dq* = J^T (J J^T + lambda^2 I)^-1 e. Eq. (38) as printed is garbled (its brackets and
transposes do not type-check); this is the damped least-squares solution it stands for, derived in
:func:`isac_arch.body.kinematics.dls_step`. The arm has n joints (6 for ISAC's, 7 for a redundant arm) and the
task 3 (the tool's position), so the remaining n - 3 degrees of freedom are used to stay near the plan's joint
reference (a null-space term, ``(I - J+ J) r``), which keeps the tool's orientation and the wrist, and a redundant
arm's elbow, where the demonstration had them.

Human movements are fast (a hand moves a held tool at up to ~1 m/s), which a position servo alone follows with millimetres of lag. So the tracker also sends feed-forward: the joint
velocity of the desired path and the torque of its inverse dynamics (Pinocchio's RNEA minus gravity,
which the arm's gravity compensation already cancels), computed on a joint-space reference solved once
from the tip path when the plan arrives.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray
from scipy.interpolate import CubicSpline

from ..body import kinematics as kin

__all__ = ["Tracker", "TrackerConfig", "Command"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class TrackerConfig:
    damping: float = 1e-3  # lambda, m: bounds the step near singularities
    nullspace_gain: float = 0.5  # pull towards the plan's joint reference, in the task's null space
    feedforward: bool = True  # velocity and inverse-dynamics torque feed-forward
    #: the joints' passive damping, N m s/rad (added to the torque feed-forward); None: the body's MJCF's
    joint_damping: tuple[float, ...] | None = None
    ik_iterations: int = 2  # per plan sample, warm-started, when solving the joint reference (a third changed
    # the rehearsed tracking RMS by under 0.1 %, and cost a third of the solve)


@dataclass
class Command:
    q: NDArray[np.float64]
    qd: NDArray[np.float64] | None
    tau: NDArray[np.float64] | None


def _inv3(A: NDArray[np.float64]) -> NDArray[np.float64]:
    """Inverse of a symmetric positive definite 3 x 3 matrix (J J^T + lambda^2 I) by its adjugate: the
    control step's hot path, where LAPACK's call overhead costs more than the arithmetic."""
    (a, b, c), (_, d, e), (_, _, f) = A.tolist()  # Python floats: a third of numpy scalars' cost
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    det = a * c00 + b * c01 + c * c02
    return np.array([[c00, c01, c02],
                     [c01, a * f - c * c, b * c - a * e],
                     [c02, b * c - a * e, a * d - b * b]]) / det


def _without_gravity(model: pin.Model) -> pin.Model:
    """The same model without gravity (the bodies' gravcomp cancels it), made once per model; every tracker
    makes its own scratch data from both."""
    ng = getattr(model, "no_gravity", None)
    if ng is None:
        ng = pin.Model(model)
        ng.gravity.linear[:] = 0.0
        model.no_gravity = ng
    return ng


@lru_cache(maxsize=4)
def _is_vector_space(model: pin.Model) -> bool:
    """Whether integrating on the configuration space is an addition (bounded revolute and prismatic joints,
    composites of them: this arm), checked once on the model itself."""
    if model.nq != model.nv:
        return False
    rng = np.random.default_rng(0)
    q = rng.uniform(-1.0, 1.0, model.nq)
    dq = rng.uniform(-1.0, 1.0, model.nv)
    return bool(np.allclose(pin.integrate(model, q, dq), q + dq, rtol=0.0, atol=1e-12))


@dataclass
class Tracker:
    """Follows ``tip`` (M, 3) world positions at times ``t`` (M,), with joint references ``q_ref`` (M, n_joints).

    ``model`` is the body's constant kinematic model (:func:`isac_arch.body.kinematics.build_model`), whose tool
    frame is tracked; ``q0`` is where the arm is when the plan starts (the first joint reference is solved
    from it).
    """

    t: NDArray[np.float64]
    tip: NDArray[np.float64]
    q_ref: NDArray[np.float64]
    dt: float
    config: TrackerConfig = field(default_factory=TrackerConfig)
    q0: NDArray[np.float64] | None = None
    force: NDArray[np.float64] | None = None  # (M, 3) N, world: force the tip should exert on the surface
    #: the joint reference along the tip path, if already solved for this plan from this q0 (the rehearsal
    #: solves it; the routine loop then reuses it instead of solving again)
    q_solved: NDArray[np.float64] | None = None
    model: pin.Model | None = None

    def __post_init__(self) -> None:
        if self.model is None:
            raise ValueError("a Tracker needs the body's kinematic model: model=isac_arch.body.kinematics."
                             "build_model(spec)")
        self.model_ng = _without_gravity(self.model)
        self.data = self.model.createData()
        self.data_ng = self.model_ng.createData()
        self.fid = kin.tool_frame_id(self.model)
        self._oMtool = self.data.oMf[self.fid]  # a reference into the scratch data: the tool's placement
        self._damp2 = self.config.damping ** 2 * np.eye(3)
        # bounded revolute joints (this arm): integrating on the configuration space is an addition
        self._vector_space = _is_vector_space(self.model)
        self.t = np.asarray(self.t, float)
        self.tip = np.asarray(self.tip, float)
        self.q_ref = np.asarray(self.q_ref, float)
        if not (len(self.t) == len(self.tip) == len(self.q_ref)) or self.tip.shape[1:] != (3,) or len(self.t) < 2:
            raise ValueError(f"plan arrays disagree: t {self.t.shape}, tip {self.tip.shape}, q {self.q_ref.shape}")
        if self.q_ref.shape[1:] != (self.model.nq,):
            raise ValueError(f"plan q has {self.q_ref.shape[1:]} values per sample, the body {self.model.name!r} "
                             f"has {self.model.nq} joints")
        if np.any(np.diff(self.t) <= 0):
            raise ValueError("plan times must increase")
        self.has_tip = bool(np.isfinite(self.tip).all())
        self.sq_errors: list[float] = []  # squared tip error at each step, m^2
        if self.q_solved is not None and np.shape(self.q_solved) == self.q_ref.shape and np.isfinite(self.q_solved).all():
            self.q_d = np.asarray(self.q_solved, float)
        else:
            self.q_d = self._solve_reference() if self.has_tip else self.q_ref.copy()
        # the plan's samples are joined by cubic splines, not chords: at 100 Hz a stroke written at 200 mm/s has
        # samples 2 mm apart, and a tracker following the chords cut every curve by a tenth of a millimetre and
        # more (measured in the writing bench, issue 13); the velocity and acceleration feed-forward are the
        # spline's own derivatives
        q_spline = CubicSpline(self.t, self.q_d, axis=0)
        self.b = np.asarray(self.model.damping if self.config.joint_damping is None else self.config.joint_damping,
                            float)
        if self.force is not None:
            self.force = np.asarray(self.force, float)
            if self.force.shape != self.tip.shape or not np.isfinite(self.force).all():
                raise ValueError(f"plan force must be finite, of shape {self.tip.shape}, got {self.force.shape}")
        # everything the control step needs, sampled once on the control grid (the hot path only indexes)
        self.grid = self.t[0] + np.arange(int(np.ceil(self.duration / self.dt)) + 2) * self.dt

        def on_grid(a: NDArray[np.float64]) -> NDArray[np.float64]:
            return np.stack([np.interp(self.grid, self.t, a[:, j]) for j in range(a.shape[1])], axis=1)

        g = np.clip(self.grid, self.t[0], self.t[-1])  # held at the ends, as the linear interpolation was
        self.g_tip = CubicSpline(self.t, self.tip, axis=0)(g) if self.has_tip else None
        self.g_q, self.g_qd, self.g_qdd = q_spline(g), q_spline(g, 1), q_spline(g, 2)
        self.g_qd[self.grid > self.t[-1]] = 0.0
        self.g_qdd[self.grid > self.t[-1]] = 0.0
        self.g_bqd = self.b * self.g_qd  # the joints' passive damping along the plan, for the torque feed-forward
        # the force is a ramp switched on and off: linear, so it never rings below zero or past its level
        self.g_force = on_grid(self.force) if self.force is not None else None

    def _solve_reference(self) -> NDArray[np.float64]:
        """Joint angles along the tip path: warm-started damped least squares, null space to q_ref."""
        q = np.asarray(self.q0 if self.q0 is not None else self.q_ref[0], float).copy()
        out = np.empty((len(self.t), self.model.nq))
        for k in range(len(self.t)):
            for _ in range(self.config.ik_iterations):
                q = self._dls(q, self.tip[k], self.q_ref[k])
            out[k] = q
        return out

    def _dls(self, q: NDArray[np.float64], x_des: NDArray[np.float64], q_ref: NDArray[np.float64]) -> NDArray[np.float64]:
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, _LWA)[:3]  # and the tool's placement
        k = self.config.nullspace_gain
        r = q_ref - q
        # the damped pseudo-inverse of eq. (38) as derived above, applied as in :meth:`command`
        JT = J.T
        y = np.dot(_inv3(np.dot(J, JT) + self._damp2), x_des - self._oMtool.translation - k * np.dot(J, r))
        dq = np.dot(JT, y) + k * r
        return q + dq if self._vector_space else pin.integrate(self.model, q, dq)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    def command(self, q_sensed: NDArray[np.float64], qd_sensed: NDArray[np.float64] | None, tau: float) -> Command:
        """The setpoint at plan time ``tau`` (s from the plan's start), from the sensed joint angles."""
        n = len(self.grid) - 1
        i_now = min(max(int(round(tau / self.dt)), 0), n)
        i = min(i_now + 1, n)  # the setpoint is for the next control step
        q = np.asarray(q_sensed, float)
        if not self.has_tip:  # a joint-space plan: follow the references
            return Command(self.g_q[i].copy(), None, None)
        # one forward pass gives the sensed tip and the Jacobian (eq. 30-33): Pinocchio's one call for one
        # frame (the kinematics of that frame only), the control step's hot path (the rehearsal runs it ~1000
        # times a plan)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.fid, _LWA)[:3]
        x = self._oMtool.translation
        e_now = self.g_tip[i_now] - x
        self.sq_errors.append(float(np.dot(e_now, e_now)))
        # the damped least-squares solution of eq. (34)-(38) with the null-space pull, Jp e + k (I - Jp J) r,
        # as Jp (e - k J r) + k r: Jp = J^T (J J^T + lambda^2 I)^-1 is never formed, nor the 6 x 6 product
        # (np.dot: on arrays this small, half the cost of @)
        k = self.config.nullspace_gain
        r = self.g_q[i] - q
        JT = J.T
        y = np.dot(_inv3(np.dot(J, JT) + self._damp2), self.g_tip[i] - x - k * np.dot(J, r))
        dq = np.dot(JT, y) + k * r
        q_next = q + dq if self._vector_space else pin.integrate(self.model, q, dq)
        if not self.config.feedforward:
            return Command(q_next, None, None)
        qd, qdd = self.g_qd[i], self.g_qdd[i]
        v = np.asarray(qd_sensed, float) if qd_sensed is not None else qd
        # inverse dynamics of the planned motion, without gravity (the bodies' gravcomp cancels it), plus the
        # joints' passive damping
        tau_ff = pin.rnea(self.model_ng, self.data_ng, q, v, qdd) + self.g_bqd[i]
        if self.g_force is not None:
            tau_ff = tau_ff + np.dot(JT, self.g_force[i])  # exert the planned contact force at the tip: J^T f
        return Command(q_next, qd.copy(), tau_ff)

    def reference(self) -> dict[str, NDArray[np.float64]]:
        """The plan as an open-loop joint trajectory on the control grid: the joint reference, its velocity and
        the torque feed-forward along it (inverse dynamics without gravity, the joints' damping, J^T f).

        What the arm can play by itself when the closed-loop setpoints are late: it goes on along the plan
        instead of stopping in the middle of a stroke (issue 13)."""
        n = len(self.grid)
        tau = np.empty((n, self.model.nq))
        for i in range(n):
            q, qd = self.g_q[i], self.g_qd[i]
            tau[i] = pin.rnea(self.model_ng, self.data_ng, q, qd, self.g_qdd[i]) + self.b * qd
            if self.g_force is not None:
                pin.computeJointJacobians(self.model, self.data, q)
                pin.updateFramePlacements(self.model, self.data)
                J = pin.getFrameJacobian(self.model, self.data, self.fid, _LWA)[:3]
                tau[i] += J.T @ self.g_force[i]
        return {"t": self.grid - self.t[0], "q": self.g_q.copy(), "qd": self.g_qd.copy(), "tau": tau}

    def rms_error_mm(self) -> float:
        return float(np.sqrt(np.mean(self.sq_errors)) * 1e3) if self.sq_errors else float("nan")
