"""Gaussian-process regression of the latent trajectory on time, x = f(t) (paper eq. 14-20)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import scipy.optimize

from ._validation import Interval, NoneOr, Options, check_array, check_is_fitted, validate_params

__all__ = ["LatentGP", "HYPER_NAMES", "HYPER_BOUNDS"]

#: Hyperparameter order in ``hyperparameters_`` rows.
HYPER_NAMES = ("theta0", "theta1", "theta2", "theta3", "beta")
#: Search box of the marginal-likelihood optimisation (time normalised to [0, 1], latents in [0, 1]).
#: theta1 in [1, 1e6] is a length scale 1/sqrt(theta1) between the whole movement and 1/1000 of it;
#: beta in [10, 1e9] is a noise standard deviation between 0.3 and 3e-5.
HYPER_BOUNDS = np.array([[1e-3, 1e3], [1.0, 1e6], [1e-6, 1e2], [1e-6, 1e2], [1e1, 1e9]])

_CHOLESKY_FAILED = (
    "LatentGP: the covariance matrix of eq. (17) is not positive definite at theta0={:.3g}, "
    "theta1={:.3g}, theta2={:.3g}, theta3={:.3g}, beta={:.3g} (Cholesky failed). The theta2 and "
    "theta3*t*t' terms are rank one and a long RBF length scale is numerically low rank; increase jitter "
    "(now {:.3g}) or lower beta."
)


def _kernel(ta: np.ndarray, tb: np.ndarray, h: np.ndarray) -> np.ndarray:
    # eq. (16) without the noise term: theta0*exp(-theta1/2*|t-t'|^2) + theta2 + theta3*t*t'
    d = ta[:, None] - tb[None, :]
    return h[0] * np.exp(-0.5 * h[1] * d * d) + h[2] + h[3] * np.outer(ta, tb)


def _neg_lml_and_grad(logh: np.ndarray, t: np.ndarray, y: np.ndarray, d2: np.ndarray,
                      jitter: float) -> tuple[float, np.ndarray]:
    """Negative log marginal likelihood (eq. 19) and its analytic gradient in log-hyperparameters."""
    h = np.exp(logh)
    n = t.shape[0]
    E = np.exp(-0.5 * h[1] * d2)
    K = h[0] * E + h[2] + h[3] * np.outer(t, t)
    K.flat[:: n + 1] += 1.0 / h[4] + jitter  # eq. (17): noise 1/beta on the diagonal (+ jitter)
    try:
        L = scipy.linalg.cholesky(K, lower=True, check_finite=False)
    except np.linalg.LinAlgError:
        # Not a failure of the fit: tell the optimiser this point is infinitely bad, it steps back.
        return 1e25, np.zeros(5)
    alpha = scipy.linalg.cho_solve((L, True), y, check_finite=False)
    nll = 0.5 * float(y @ alpha) + float(np.log(np.diag(L)).sum()) + 0.5 * n * math.log(2 * math.pi)
    Kinv = scipy.linalg.cho_solve((L, True), np.eye(n), check_finite=False)
    A = np.outer(alpha, alpha) - Kinv  # d lml / d p = 1/2 tr(A dK/dp)  (eq. 20)
    AE = A * E
    g = np.empty(5)
    g[0] = h[0] * AE.sum()                          # dK/dlog theta0 = theta0 E
    g[1] = h[0] * (-0.5 * h[1]) * (AE * d2).sum()   # dK/dlog theta1 = theta0 E * (-theta1/2 d^2)
    g[2] = h[2] * A.sum()                           # dK/dlog theta2 = theta2 11^T
    g[3] = h[3] * float(t @ A @ t)                  # dK/dlog theta3 = theta3 t t^T
    g[4] = -(1.0 / h[4]) * float(np.trace(A))       # dK/dlog beta   = -1/beta I
    return nll, -0.5 * g


class LatentGP:
    """One Gaussian process per latent dimension, x_d = f_d(t) (eq. 14-20).

    Covariance, eq. (16)-(17), on time normalised to [0, 1] (``(t - t.min()) / (t.max() - t.min())``
    inside ``fit``, so the hyperparameters do not depend on the movement's duration)::

        k(t, t') = theta0 * exp(-theta1/2 * |t - t'|^2) + theta2 + theta3 * t * t' + (1/beta + jitter) * delta

    The hyperparameters of each dimension maximise its log marginal likelihood (eq. 19) with
    L-BFGS-B over log-hyperparameters with the analytic gradient (eq. 20), from the given values
    and ``n_restarts`` log-uniform draws in :data:`HYPER_BOUNDS`. To keep the O(n^3) evaluations cheap
    the likelihood is optimised on at most ``n_opt_max`` samples evenly spaced in time (a 100 Hz
    latent trajectory is heavily oversampled for its smoothness); the posterior is then conditioned on
    all samples.

    Parameters
    ----------
    theta0, theta1, theta2, theta3, beta : float
        Initial (or, with ``optimise=False``, fixed) hyperparameters of every dimension.
    optimise : bool, default=True
        Maximise the marginal likelihood.
    n_restarts : int, default=1
        Extra random starts of the optimiser (0 = only the given values).
    n_opt_max : int or None, default=60
        Subsample size of the optimisation; None = all samples.
    jitter : float, default=1e-8
        Added to the diagonal on top of 1/beta to keep the Cholesky factorisation possible.
    random_state : int, default=0
        Seed of the restarts.

    Attributes
    ----------
    hyperparameters_ : ndarray of shape (n_dims, 5)
        theta0, theta1, theta2, theta3, beta of each dimension.
    log_marginal_likelihood_ : ndarray of shape (n_dims,)
        At the chosen hyperparameters, on all training samples.
    alpha_ : ndarray of shape (n_dims, n_samples)
    L_ : ndarray of shape (n_dims, n_samples, n_samples)
        Lower Cholesky factors of the training covariances.
    t_train_ : ndarray of shape (n_samples,)
        Normalised training times.
    t_range_ : ndarray of shape (2,)
        (t_min, t_max) of the raw training times.
    """

    _parameter_constraints: ClassVar[dict[str, Any]] = {
        "theta0": Interval("real", 0.0, None, closed="neither"),
        "theta1": Interval("real", 0.0, None, closed="neither"),
        "theta2": Interval("real", 0.0, None, closed="neither"),
        "theta3": Interval("real", 0.0, None, closed="neither"),
        "beta": Interval("real", 0.0, None, closed="neither"),
        "optimise": Options((True, False)),
        "n_restarts": Interval("int", 0, 10),
        "n_opt_max": NoneOr(Interval("int", 10, None)),
        "jitter": Interval("real", 0.0, None),
        "random_state": Interval("int", 0, None),
    }

    def __init__(self, *, theta0: float = 1.0, theta1: float = 100.0, theta2: float = 0.1,
                 theta3: float = 0.1, beta: float = 1e4, optimise: bool = True, n_restarts: int = 1,
                 n_opt_max: int | None = 60, jitter: float = 1e-8, random_state: int = 0) -> None:
        self.theta0 = theta0
        self.theta1 = theta1
        self.theta2 = theta2
        self.theta3 = theta3
        self.beta = beta
        self.optimise = optimise
        self.n_restarts = n_restarts
        self.n_opt_max = n_opt_max
        self.jitter = jitter
        self.random_state = random_state

    # -------------------------------------------------------------------------------------------
    def _optimise(self, tn: np.ndarray, y: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        d2 = (tn[:, None] - tn[None, :]) ** 2
        h0 = np.array([self.theta0, self.theta1, self.theta2, self.theta3, self.beta], dtype=float)
        logb = np.log(HYPER_BOUNDS)
        starts = [np.clip(np.log(h0), logb[:, 0], logb[:, 1])]
        starts += [rng.uniform(logb[:, 0], logb[:, 1]) for _ in range(self.n_restarts)]
        best, best_val = starts[0], np.inf
        for x0 in starts:
            res = scipy.optimize.minimize(_neg_lml_and_grad, x0, args=(tn, y, d2, self.jitter), jac=True,
                                          method="L-BFGS-B", bounds=logb, options={"maxiter": 200})
            if res.fun < best_val:
                best, best_val = res.x, float(res.fun)
        return np.exp(best)

    def _factor(self, tn: np.ndarray, y: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        n = tn.shape[0]
        K = _kernel(tn, tn, h)
        # The theta3*t*t' (and theta2) terms are rank one: K is ill-conditioned when the noise is small,
        # so jitter is added to the diagonal on top of 1/beta.
        K.flat[:: n + 1] += 1.0 / h[4] + self.jitter
        try:
            L = scipy.linalg.cholesky(K, lower=True, check_finite=False)
        except np.linalg.LinAlgError as exc:
            raise np.linalg.LinAlgError(_CHOLESKY_FAILED.format(*h, self.jitter)) from exc
        alpha = scipy.linalg.cho_solve((L, True), y, check_finite=False)
        lml = -0.5 * float(y @ alpha) - float(np.log(np.diag(L)).sum()) - 0.5 * n * math.log(2 * math.pi)
        return L, alpha, lml

    def fit(self, t: Any, X: Any) -> "LatentGP":
        """Fit one GP per column of ``X``.

        Parameters
        ----------
        t : array-like of shape (n_samples,)
            Time stamps (s); need not be sorted, must span a positive interval.
        X : array-like of shape (n_samples, n_dims)
            Latent coordinates (e.g. the normalised temporal-ISOMAP embedding).

        Returns
        -------
        self : LatentGP
        """
        validate_params(self, self._parameter_constraints)
        t = check_array(t, name="t", ndim=1, min_samples=2, owner="LatentGP")
        X = check_array(X, name="X", ndim=2, min_samples=2, owner="LatentGP")
        if X.shape[0] != t.shape[0]:
            raise ValueError(f"LatentGP: t and X must have the same number of samples; got {t.shape[0]} "
                             f"and {X.shape[0]}.")
        t_min, t_max = float(t.min()), float(t.max())
        if not t_max > t_min:
            raise ValueError(f"LatentGP: t must span a positive interval; all {t.shape[0]} stamps equal {t_min}.")
        tn = (t - t_min) / (t_max - t_min)
        n, D = X.shape
        rng = np.random.default_rng(self.random_state)
        if self.n_opt_max is not None and n > self.n_opt_max:
            sub = np.unique(np.linspace(0, n - 1, self.n_opt_max).round().astype(int))
        else:
            sub = np.arange(n)
        H = np.empty((D, 5))
        L = np.empty((D, n, n))
        alpha = np.empty((D, n))
        lml = np.empty(D)
        for d in range(D):  # eq. (14): independent GPs, one per latent dimension
            y = X[:, d]
            if self.optimise:
                H[d] = self._optimise(tn[sub], np.ascontiguousarray(y[sub]), rng)
            else:
                H[d] = [self.theta0, self.theta1, self.theta2, self.theta3, self.beta]
            L[d], alpha[d], lml[d] = self._factor(tn, y, H[d])
        self.hyperparameters_ = H
        self.L_ = L
        self.alpha_ = alpha
        self.log_marginal_likelihood_ = lml
        self.t_train_ = tn
        self.t_range_ = np.array([t_min, t_max])
        self.n_features_in_ = D
        return self

    def predict(self, t_new: Any, return_std: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Posterior mean (eq. 18) and optionally standard deviation of the latent function.

        Parameters
        ----------
        t_new : array-like of shape (n_queries,)
            Time stamps (s), in the units of the training times.
        return_std : bool
            Also return the posterior standard deviation of f (without the observation noise 1/beta).

        Returns
        -------
        mean : ndarray of shape (n_queries, n_dims)
        std : ndarray of shape (n_queries, n_dims), only if ``return_std``
        """
        check_is_fitted(self, ["alpha_"])
        t_new = check_array(t_new, name="t_new", ndim=1, min_samples=1, owner="LatentGP.predict")
        t0, t1 = self.t_range_
        tq = (t_new - t0) / (t1 - t0)
        D = self.alpha_.shape[0]
        mean = np.empty((tq.shape[0], D))
        std = np.empty((tq.shape[0], D)) if return_std else None
        for d in range(D):
            h = self.hyperparameters_[d]
            Ks = _kernel(tq, self.t_train_, h)
            mean[:, d] = Ks @ self.alpha_[d]
            if std is not None:
                v = scipy.linalg.solve_triangular(self.L_[d], Ks.T, lower=True, check_finite=False)
                prior = h[0] + h[2] + h[3] * tq * tq
                std[:, d] = np.sqrt(np.clip(prior - np.einsum("ij,ij->j", v, v), 0.0, None))
        return (mean, std) if return_std else mean

    # --- long-term memory -------------------------------------------------------------------------
    _STATE_ARRAYS = ("hyperparameters_", "L_", "alpha_", "log_marginal_likelihood_", "t_train_", "t_range_")
    _INIT = ("theta0", "theta1", "theta2", "theta3", "beta", "optimise", "n_restarts", "n_opt_max", "jitter",
             "random_state")

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["alpha_"])
        params = {k: getattr(self, k) for k in self._INIT}
        params["n_features_in_"] = self.n_features_in_
        return params, {k: getattr(self, k).copy() for k in self._STATE_ARRAYS}

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "LatentGP":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(**{k: params[k] for k in cls._INIT})
        est.n_features_in_ = params["n_features_in_"]
        for k in cls._STATE_ARRAYS:
            setattr(est, k, np.array(arrays[k], dtype=np.float64))
        return est
