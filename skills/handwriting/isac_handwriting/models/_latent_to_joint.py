"""Generalised linear RBF regression from the latent square to joint angles (paper eq. 7-13)."""

from __future__ import annotations

import math
from typing import Any, ClassVar, Iterable

import numpy as np

from sklearn.base import BaseEstimator, MultiOutputMixin, RegressorMixin
from sklearn.utils.validation import validate_data

from ._validation import Interval, NoneOr, Options, check_is_fitted, validate_params

__all__ = ["LatentToJoint", "reconstruction_error_vs_R"]


class LatentToJoint(MultiOutputMixin, RegressorMixin, BaseEstimator):
    """theta = W Phi(x): R Gaussian basis functions on a uniform grid over the latent unit square.

    ``Phi_r(x) = exp(-|x - c_r|^2 / (2 width^2))`` (eq. 8) with the centres ``c_r`` on a
    ``sqrt(R) x sqrt(R)`` grid spanning [0, 1]^2; with ``bias=True`` a constant feature is appended, which
    carries the mean posture so the Gaussians only model the variation (measured: it lowers the
    reconstruction error at small R, see :func:`reconstruction_error_vs_R`). ``W`` is the least-squares
    solution by the Moore-Penrose pseudo-inverse (eq. 11-13), ``W = Theta^T pinv(Phi^T)``.

    ``rcond`` is the cut-off of ``np.linalg.pinv`` relative to the largest singular value. A demonstration
    only visits a curve of the square, so basis functions far from it have nearly empty columns; keeping
    their tiny singular values would give them huge weights that explode when a query (the GP mean)
    strays slightly off the training curve. 1e-6 drops those directions (measured on real digits,
    see the module's tests) and costs < 1e-4 rad of fit.

    Default R = 25 (5 x 5), chosen by measurement: RMS fit error (rad) on the GP-mean latents of 60
    training-writer digits (every 100th of the first 8,000, simulator teacher path + Pinocchio IK,
    100 Hz), median with bias (90th pct) / median without bias:
    R=4: 0.0087 (0.0130) / 0.0175; R=9: 0.0027 (0.0060) / 0.0033; R=16: 0.0012 (0.0025) / 0.0016;
    R=25: 0.00078 (0.0012) / 0.00086; R=36: 0.00050; R=49: 0.00041; R=64: 0.00031; R=81: 0.00027;
    R=100: 0.00023 (0.00054) / 0.00029. R=25 is where the curve flattens (< 1 mrad, below the
    DMP's own reproduction error); larger R buys < 0.6 mrad at 4x the features.

    Parameters
    ----------
    n_basis : int, default=25
        R, a perfect square >= 4 (the 2-D latent of the paper). For latents of another dimension d the grid
        has ``m = max(round(R ** (1 / d)), 2)`` centres on each axis (``m ** d`` in all).
    width : float or None, default=None
        Basis width in latent units; None = the grid spacing ``1 / (sqrt(R) - 1)``.
    bias : bool, default=True
        Append a constant feature.
    rcond : float, default=1e-6
        Relative singular-value cut-off of the pseudo-inverse.

    Attributes
    ----------
    W_ : ndarray of shape (n_joints, R + bias)
    centres_ : ndarray of shape (R, 2)
    width_ : float
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "n_basis": Interval("int", 4, 10000),
        "width": NoneOr(Interval("real", 0.0, None, closed="neither")),
        "bias": Options((True, False)),
        "rcond": Interval("real", 0.0, 1.0, closed="left"),
    }

    def __init__(self, *, n_basis: int = 25, width: float | None = None, bias: bool = True,
                 rcond: float = 1e-6) -> None:
        self.n_basis = n_basis
        self.width = width
        self.bias = bias
        self.rcond = rcond

    def _features(self, x: np.ndarray) -> np.ndarray:
        # eq. (8): Gaussian basis functions; eq. (9): stacked into Phi (here one row per sample)
        d2 = ((x[:, None, :] - self.centres_[None, :, :]) ** 2).sum(-1)
        F = np.exp(-d2 / (2.0 * self.width_**2))
        if self.bias:
            F = np.column_stack([F, np.ones(x.shape[0])])
        return F

    def fit(self, X: Any, y: Any) -> "LatentToJoint":
        """Fit W.

        Parameters
        ----------
        X : array-like of shape (n_samples, n_latent)
            Latent points in the unit square (n_latent = 2; in general the unit cube, with
            ``n_basis = m ** n_latent`` centres on its grid).
        y : array-like of shape (n_samples, n_joints) or (n_samples,)
            Joint angles (rad) at those points.

        Returns
        -------
        self : LatentToJoint
        """
        validate_params(self, self._parameter_constraints)
        x, theta = validate_data(self, X, y, dtype=np.float64, multi_output=True, y_numeric=True,
                                 ensure_min_samples=2)
        d = x.shape[1]
        m = max(int(round(self.n_basis ** (1.0 / d))), 2)
        if d == 2 and m * m != self.n_basis:
            m = math.isqrt(self.n_basis)
            raise ValueError(f"LatentToJoint: n_basis must be a perfect square (a sqrt(R) x sqrt(R) grid); "
                             f"got {self.n_basis}. Try {m * m} or {(m + 1) ** 2}.")
        self._y_1d = theta.ndim == 1
        theta = theta.reshape(len(theta), -1)
        g = np.linspace(0.0, 1.0, m)
        self.centres_ = np.stack(np.meshgrid(*([g] * d), indexing="ij"), -1).reshape(-1, d)
        self.width_ = float(self.width) if self.width is not None else 1.0 / (m - 1)
        F = self._features(x)
        # eq. (12)-(13): W by the Moore-Penrose pseudo-inverse, small singular values cut at rcond.
        self.W_ = np.ascontiguousarray((np.linalg.pinv(F, rtol=self.rcond) @ theta).T)
        self.n_features_out_ = theta.shape[1]
        return self

    def predict(self, X: Any) -> np.ndarray:
        """Joint angles at latent points ``X`` of shape (M, n_latent); returns (M, n_joints) ((M,) if ``y`` was 1-D)."""
        check_is_fitted(self, ["W_"])
        z = validate_data(self, X, dtype=np.float64, reset=False)
        out = self._features(z) @ self.W_.T  # eq. (7): theta = W Phi(x)
        return out[:, 0] if getattr(self, "_y_1d", False) else out

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["W_"])
        return ({"n_basis": self.n_basis, "width": self.width, "bias": self.bias, "rcond": self.rcond,
                 "n_features_out_": self.n_features_out_},
                {"W_": self.W_.copy(), "centres_": self.centres_.copy(), "width_": np.array([self.width_])})

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "LatentToJoint":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(n_basis=params["n_basis"], width=params["width"], bias=params["bias"], rcond=params["rcond"])
        est.n_features_out_ = params["n_features_out_"]
        est.W_ = np.array(arrays["W_"], dtype=np.float64)
        est.centres_ = np.array(arrays["centres_"], dtype=np.float64)
        est.width_ = float(np.asarray(arrays["width_"]).ravel()[0])
        est.n_features_in_ = est.centres_.shape[1]
        return est


def reconstruction_error_vs_R(x: Any, theta: Any, Rs: Iterable[int] = (4, 9, 16, 25, 36, 49, 64, 81, 100),
                              **kwargs: Any) -> list[tuple[int, float]]:
    """RMS joint-angle error (rad) of ``LatentToJoint(n_basis=R).fit(x, theta)`` on its own data, per R.

    Parameters
    ----------
    x : array-like of shape (n_samples, 2)
    theta : array-like of shape (n_samples, n_joints)
    Rs : iterable of int
        Perfect squares.
    **kwargs
        Passed to :class:`LatentToJoint` (``bias``, ``rcond``, ``width``).

    Returns
    -------
    list of (R, rms_rad)
        ``rms_rad = sqrt(mean((theta_hat - theta)**2))`` over samples and joints.
    """
    theta = np.asarray(theta, dtype=np.float64)
    out = []
    for R in Rs:
        est = LatentToJoint(n_basis=int(R), **kwargs).fit(x, theta)
        out.append((int(R), float(np.sqrt(np.mean((est.predict(x) - theta) ** 2)))))
    return out
