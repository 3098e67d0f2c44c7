"""Ijspeert's discrete movement primitive as the pattern generator (paper eq. 22-26)."""

from __future__ import annotations

import math
from typing import Any, Callable, ClassVar

import numpy as np

from sklearn.base import BaseEstimator, MultiOutputMixin, RegressorMixin
from sklearn.utils.validation import validate_data

from ._validation import Interval, NoneOr, Options, check_array, check_is_fitted, check_time, validate_params

__all__ = ["DMP", "INTEGRATORS", "euler_step", "rk4_step"]

_State = np.ndarray  # [y (D), z (D), s (1)]
_Deriv = Callable[[_State], _State]


def euler_step(f: _Deriv, x: _State, dt: float) -> _State:
    """Explicit Euler: x + dt f(x)."""
    return x + dt * f(x)


def rk4_step(f: _Deriv, x: _State, dt: float) -> _State:
    """Classical fourth-order Runge-Kutta."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


#: Integrators by name; ``DMP(integrator=...)`` picks one, a bad name lists these.
INTEGRATORS: dict[str, Callable[[_Deriv, _State, float], _State]] = {"euler": euler_step, "rk4": rk4_step}


class DMP(MultiOutputMixin, RegressorMixin, BaseEstimator):
    """Discrete movement primitive, D-dimensional, one shared canonical system (eq. 22-26).

    Transformation system (Pastor et al. 2009 / Hoffmann et al. 2009 form), per dimension::

        tau * dz/dt = K (g - y) - Dz z - K (g - y0) s + K * scale * f(s)
        tau * dy/dt = z
        tau * ds/dt = -alpha_x s                       (canonical system, eq. 23)
        f(s) = sum_i psi_i(s) w_i s / sum_i psi_i(s),  psi_i = exp(-h_i (s - c_i)^2)   (eq. 24-25)

    with ``K = alpha_z * beta_z`` and ``Dz = alpha_z``. Ijspeert's original form multiplies f by
    ``(g - y0)``: for digits that end where they start (0, 8) that factor is ~0, so the learned
    forcing term vanishes (or its weights blow up when fitted) and any new start/goal rescales it
    wildly. Hoffmann et al. ("Biologically-inspired dynamical systems for movement generation",
    ICRA 2009) drop the factor and add ``-K (g - y0) s``, which moves the attractor smoothly from the
    start to the goal; the forcing term's amplitude is then fixed by ``scale`` alone, so g == y0 is
    an ordinary case. Spatial scaling: ``scale`` multiplies f and, if no goal is given, the displacement
    ``g - y0``, so the whole movement ``y - y0`` scales by ``scale`` exactly (the system is linear).

    As a scikit-learn regressor the input ``X`` is the demonstration's time stamps (shape (n_samples,) or
    (n_samples, 1), strictly increasing) and ``y`` the trajectory; :meth:`predict` is the primitive's own
    reproduction at given times (:meth:`generate` from the demonstration's start, interpolated).

    Parameters
    ----------
    n_basis : int, default=100
        Basis functions of the forcing term, evenly spaced in time.
    alpha_z : float, default=25.0
    beta_z : float or None, default=None
        None = ``alpha_z / 4`` (critical damping).
    alpha_x : float, default=6.9
        Canonical decay; ``s(tau) = exp(-alpha_x) = 1e-3`` so the start-to-goal shift is complete at
        the end of the movement.
    integrator : {"euler", "rk4"}, default="rk4"
    regularisation : float, default=1e-8
        Ridge term of the weight fit, relative to the mean squared feature.

    Attributes
    ----------
    w_ : ndarray of shape (D, n_basis)
    y0_, g_ : ndarray of shape (D,)
        Start and goal of the demonstration.
    tau_ : float
        Demonstration duration (s).
    t0_ : float
        The demonstration's first time stamp (s): :meth:`predict`'s clock starts there.
    n_dims_ : int
        D, the trajectory's dimensions.
    n_features_in_ : int
        1 (the time).
    dt_ : float
        Mean sample period of the demonstration (default step of :meth:`generate`).
    centres_, widths_ : ndarray of shape (n_basis,)
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "n_basis": Interval("int", 2, 10000),
        "alpha_z": Interval("real", 0.0, None, closed="neither"),
        "beta_z": NoneOr(Interval("real", 0.0, None, closed="neither")),
        "alpha_x": Interval("real", 0.0, None, closed="neither"),
        "integrator": Options(tuple(INTEGRATORS)),
        "regularisation": Interval("real", 0.0, None),
    }

    def __init__(self, *, n_basis: int = 100, alpha_z: float = 25.0, beta_z: float | None = None,
                 alpha_x: float = 6.9, integrator: str = "rk4", regularisation: float = 1e-8) -> None:
        self.n_basis = n_basis
        self.alpha_z = alpha_z
        self.beta_z = beta_z
        self.alpha_x = alpha_x
        self.integrator = integrator
        self.regularisation = regularisation

    # ----------------------------------------------------------------------------------------------
    def _gains(self) -> tuple[float, float]:
        bz = self.alpha_z / 4.0 if self.beta_z is None else float(self.beta_z)
        return self.alpha_z * bz, float(self.alpha_z)

    def _features(self, s: np.ndarray) -> np.ndarray:
        # eq. (24)-(25): normalised Gaussians in the phase, gated by s so f vanishes at the end
        psi = np.exp(-self.widths_[None, :] * (s[:, None] - self.centres_[None, :]) ** 2)
        return psi * (s / np.maximum(psi.sum(axis=1), 1e-300))[:, None]

    @staticmethod
    def _times(X: Any) -> Any:
        # the time stamps: (n,) or one column
        if getattr(X, "ndim", None) == 1 or (isinstance(X, (list, tuple)) and np.ndim(X) == 1):
            X = np.asarray(X).reshape(-1, 1)
        return X

    def fit(self, X: Any, y: Any) -> "DMP":
        """Learn the forcing term from one demonstration.

        Parameters
        ----------
        X : array-like of shape (n_samples,) or (n_samples, 1)
            Strictly increasing time stamps (s).
        y : array-like of shape (n_samples, D) or (n_samples,)
            Demonstrated trajectory (e.g. joint angles, rad).

        Returns
        -------
        self : DMP
        """
        validate_params(self, self._parameter_constraints)
        T, Y = validate_data(self, self._times(X), y, dtype=np.float64, multi_output=True,
                             y_numeric=True, ensure_min_samples=3)
        if T.shape[1] != 1:
            raise ValueError(f"DMP: X is the demonstration's time stamps, of shape (n_samples,) or (n_samples, 1); "
                             f"got shape {T.shape}.")
        self._y_1d = Y.ndim == 1
        Y = Y.reshape(len(Y), -1)
        t = check_time(T[:, 0], n=Y.shape[0], owner="DMP", name="X (time stamps)")
        u = t - t[0]
        tau = float(u[-1])
        K, Dz = self._gains()
        self.centres_ = np.exp(-self.alpha_x * np.linspace(0.0, 1.0, self.n_basis))  # even in time
        d = np.diff(self.centres_)
        self.widths_ = 1.0 / np.append(d, d[-1]) ** 2
        yd = np.gradient(Y, u, axis=0, edge_order=2)
        ydd = np.gradient(yd, u, axis=0, edge_order=2)
        s = np.exp(-self.alpha_x * u / tau)
        y0, g = Y[0].copy(), Y[-1].copy()
        # Invert the transformation system for the forcing term that reproduces the demonstration.
        f_target = (tau * tau * ydd + Dz * tau * yd) / K - (g - Y) + (g - y0) * s[:, None]
        F = self._features(s)
        A = F.T @ F
        A.flat[:: A.shape[0] + 1] += self.regularisation * max(float(np.trace(A)) / A.shape[0], 1e-300)
        self.w_ = np.ascontiguousarray(np.linalg.solve(A, F.T @ f_target).T)  # global least squares, all dimensions at once
        self.y0_, self.g_, self.tau_ = y0, g, tau
        self.dt_ = tau / (Y.shape[0] - 1)
        self.t0_ = float(t[0])
        self.n_dims_ = Y.shape[1]
        return self

    def predict(self, X: Any) -> np.ndarray:
        """The primitive's reproduction of the demonstration at times ``X`` (s, the demonstration's clock).

        Integrated from the demonstrated start to the goal at the demonstration's step, then linearly
        interpolated; before the start it is the start, after the end it settles on the goal.

        Parameters
        ----------
        X : array-like of shape (n_queries,) or (n_queries, 1)

        Returns
        -------
        Y : ndarray of shape (n_queries, D) ((n_queries,) if ``y`` was 1-D)
        """
        check_is_fitted(self, ["w_"])
        T = validate_data(self, self._times(X), dtype=np.float64, reset=False)
        u = T[:, 0] - getattr(self, "t0_", 0.0)
        settle = max(float(u.max()) - self.tau_, 0.0) + self.dt_
        tg, Yg = self.generate(settle=settle)
        out = np.column_stack([np.interp(u, tg, Yg[:, d]) for d in range(Yg.shape[1])])
        return out[:, 0] if getattr(self, "_y_1d", False) else out

    def generate(self, *, start: Any = None, goal: Any = None, duration: float | None = None,
                 scale: float = 1.0, n_steps: int | None = None, dt: float | None = None,
                 settle: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Integrate the primitive.

        Parameters
        ----------
        start, goal : array-like of shape (D,) or None
            Default start: the demonstration's; default goal: ``start + scale * (g_demo - y0_demo)``.
        duration : float or None
            Movement time tau (s); default the demonstration's. Temporal scaling.
        scale : float
            Spatial scale of the forcing term (and of the default goal displacement).
        n_steps : int or None
            Number of integration steps over ``duration`` (exclusive with ``dt``).
        dt : float or None
            Step (s); default the demonstration's sample period.
        settle : float
            Extra time (s) integrated after ``duration`` at the same step, letting the attractor pull
            a movement that ended with some speed onto its goal.

        Returns
        -------
        t : ndarray of shape (n_steps + 1 + settle steps,)
        Y : ndarray of shape (n_steps + 1 + settle steps, D)
        """
        check_is_fitted(self, ["w_"])
        validate_params(self, self._parameter_constraints)  # the integrator name may have been changed
        D = self.n_dims_
        y0 = self.y0_.copy() if start is None else check_array(start, name="start", ndim=1, owner="DMP.generate")
        if y0.shape[0] != D:
            raise ValueError(f"DMP.generate: start must have {D} entries; got {y0.shape[0]}.")
        if goal is None:
            g = y0 + scale * (self.g_ - self.y0_)
        else:
            g = check_array(goal, name="goal", ndim=1, owner="DMP.generate")
            if g.shape[0] != D:
                raise ValueError(f"DMP.generate: goal must have {D} entries; got {g.shape[0]}.")
        tau = self.tau_ if duration is None else float(duration)
        if not (np.isfinite(tau) and tau > 0):
            raise ValueError(f"DMP.generate: duration must be a positive number of seconds; got {duration!r}.")
        if n_steps is not None and dt is not None:
            raise ValueError("DMP.generate: give n_steps or dt, not both.")
        if n_steps is None:
            step = self.dt_ * tau / self.tau_ if dt is None else float(dt)
            if not step > 0:
                raise ValueError(f"DMP.generate: dt must be > 0; got {dt!r}.")
            n_steps = max(int(math.ceil(tau / step - 1e-9)), 1)
        elif not (isinstance(n_steps, (int, np.integer)) and n_steps >= 1):
            raise ValueError(f"DMP.generate: n_steps must be an int >= 1; got {n_steps!r}.")
        h = tau / n_steps
        K, Dz = self._gains()
        w = self.w_ * scale
        ax = self.alpha_x

        step_fn = INTEGRATORS[self.integrator]
        n_total = n_steps + (int(math.ceil(settle / h - 1e-9)) if settle > 0 else 0)
        # the canonical system (eq. 23) does not depend on y or z: integrated first, alone, in Python floats
        # (the same arithmetic the full state's phase gets), it gives every phase the integrator will ask the
        # forcing term at, and the forcing term (eq. 24-25) is evaluated at all of them in one vectorised
        # pass instead of once per integrator stage (the plan of a digit asked it ~550 times, 70 % of its cost)
        phases: list[float] = []

        def phase_deriv(s: float) -> float:
            phases.append(s)
            return -ax * s / tau

        s_k = 1.0
        for _ in range(n_total):
            s_k = step_fn(phase_deriv, s_k, h)
        F = iter(K * (self._features(np.asarray(phases)) @ w.T))  # K f(s), one row per stage
        Kgy0 = K * (g - y0)

        def deriv(x: np.ndarray) -> np.ndarray:
            y, z, s = x[:D], x[D: 2 * D], x[2 * D]
            out = np.empty_like(x)
            out[D: 2 * D] = (K * (g - y) - Dz * z - Kgy0 * s + next(F)) / tau  # eq. (22)
            out[:D] = z / tau
            out[2 * D] = -ax * s / tau  # eq. (23)
            return out

        x = np.concatenate([y0, np.zeros(D), [1.0]])
        Y = np.empty((n_total + 1, D))
        Y[0] = y0
        for k in range(n_total):
            x = step_fn(deriv, x, h)
            Y[k + 1] = x[:D]
        return np.arange(n_total + 1) * h, Y

    # --- long-term memory -------------------------------------------------------------------------
    _INIT = ("n_basis", "alpha_z", "beta_z", "alpha_x", "integrator", "regularisation")
    _ARRAYS = ("w_", "y0_", "g_", "centres_", "widths_")

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["w_"])
        params = {k: getattr(self, k) for k in self._INIT}
        params["n_features_in_"] = self.n_dims_  # the stored key's meaning since the first version: D
        arrays = {k: getattr(self, k).copy() for k in self._ARRAYS}
        arrays["tau_dt_"] = np.array([self.tau_, self.dt_])  # floats as an array: bit-exact whatever the store
        arrays["t0_"] = np.array([getattr(self, "t0_", 0.0)])
        return params, arrays

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "DMP":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(**{k: params[k] for k in cls._INIT})
        est.n_dims_, est.n_features_in_ = params["n_features_in_"], 1
        for k in cls._ARRAYS:
            setattr(est, k, np.array(arrays[k], dtype=np.float64))
        est.tau_, est.dt_ = (float(v) for v in np.asarray(arrays["tau_dt_"]))
        est.t0_ = float(np.asarray(arrays["t0_"]).ravel()[0]) if "t0_" in arrays else 0.0
        return est
