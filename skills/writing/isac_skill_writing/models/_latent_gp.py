"""Gaussian-process regression of the latent trajectory on time, x = f(t) (paper eq. 14-20)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.linalg.lapack import dpotrf as _potrf, dpotri as _potri, dpotrs as _potrs

from sklearn.base import BaseEstimator, MultiOutputMixin, RegressorMixin
from sklearn.utils.validation import validate_data

from ._validation import Interval, NoneOr, Options, check_is_fitted, validate_params

__all__ = ["LatentGP", "HYPER_NAMES", "HYPER_BOUNDS"]

#: Hyperparameter order in ``hyperparameters_`` rows.
HYPER_NAMES = ("theta0", "theta1", "theta2", "theta3", "beta")
#: Search box of the marginal-likelihood optimisation (time normalised to [0, 1], latents in [0, 1]).
#: theta1 in [1, 1e6] is a length scale 1/sqrt(theta1) between the whole movement and 1/1000 of it;
#: beta in [10, 1e9] is a noise standard deviation between 0.3 and 3e-5.
HYPER_BOUNDS = np.array([[1e-3, 1e3], [1.0, 1e6], [1e-6, 1e2], [1e-6, 1e2], [1e1, 1e9]])

_LOG_2PI = math.log(2 * math.pi)

_CHOLESKY_FAILED = (
    "LatentGP: the covariance matrix of eq. (17) is not positive definite at theta0={:.3g}, "
    "theta1={:.3g}, theta2={:.3g}, theta3={:.3g}, beta={:.3g} (Cholesky failed). The theta2 and "
    "theta3*t*t' terms are rank one and a long RBF length scale is numerically low rank; increase jitter "
    "(now {:.3g}) or lower beta."
)


def _sq_dist(ta: np.ndarray, tb: np.ndarray) -> np.ndarray:
    # |t - t'|^2 of inputs of shape (n, d) (time: d = 1, one N x M array instead of three)
    if ta.shape[1] == 1:
        d = ta - tb.T
        return np.multiply(d, d, out=d)
    return np.maximum((ta * ta).sum(1)[:, None] + (tb * tb).sum(1)[None, :] - 2.0 * ta @ tb.T, 0.0)


def _parts(ta: np.ndarray, tb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # what the kernel needs of two sets of inputs, the same for every latent dimension: |t - t'|^2 and t.t'
    return _sq_dist(ta, tb), ta @ tb.T


def _kernel(h: np.ndarray, parts: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    # eq. (16) without the noise term: theta0*exp(-theta1/2*|t-t'|^2) + theta2 + theta3*t.t'
    d2, dot = parts
    K = np.exp(-0.5 * h[1] * d2)
    K *= h[0]
    K += h[2]
    K += h[3] * dot
    return K


def _neg_lml_and_grad(logh: np.ndarray, y: np.ndarray, d2: np.ndarray, tt: np.ndarray,
                      jitter: float) -> tuple[float, np.ndarray]:
    """Negative log marginal likelihood (eq. 19) and its analytic gradient in log-hyperparameters.

    One Cholesky factorisation gives both: alpha = K^-1 y by two triangular solves (LAPACK potrs) and
    K^-1 from the factor (potri), so that d lml / d p = 1/2 tr((alpha alpha^T - K^-1) dK/dp) (eq. 20).
    LAPACK is called directly: at the n_opt_max = 60 samples of the search, the checks of the
    scipy.linalg wrappers cost more than the factorisation. ``d2`` = |t - t'|^2 and ``tt`` = t t'.
    """
    h = np.exp(logh)
    n = y.shape[0]
    E = np.exp(-0.5 * h[1] * d2)
    K = h[0] * E
    K += h[2]
    K += h[3] * tt
    K.flat[:: n + 1] += 1.0 / h[4] + jitter  # eq. (17): noise 1/beta on the diagonal (+ jitter)
    L, info = _potrf(K, lower=1, clean=0, overwrite_a=1)
    if info != 0:
        # Not a failure of the fit: tell the optimiser this point is infinitely bad, it steps back.
        return 1e25, np.zeros(5)
    alpha, _ = _potrs(L, y, lower=1)
    nll = 0.5 * float(y @ alpha) + float(np.log(L.flat[:: n + 1]).sum()) + 0.5 * n * _LOG_2PI
    Kinv, _ = _potri(L, lower=1, overwrite_c=1)  # K^-1 in the lower triangle (the upper still holds K)
    low = np.tril(Kinv, -1)
    A = np.outer(alpha, alpha)
    A -= low
    A -= low.T
    A.flat[:: n + 1] -= Kinv.flat[:: n + 1]  # A = alpha alpha^T - K^-1
    AE = A * E
    g = np.empty(5)
    g[0] = h[0] * AE.sum()                                # dK/dlog theta0 = theta0 E
    g[1] = h[0] * (-0.5 * h[1]) * float(np.vdot(AE, d2))  # dK/dlog theta1 = theta0 E * (-theta1/2 d^2)
    g[2] = h[2] * A.sum()                                 # dK/dlog theta2 = theta2 11^T
    g[3] = h[3] * float(np.vdot(A, tt))                   # dK/dlog theta3 = theta3 t t^T
    g[4] = -(1.0 / h[4]) * float(A.trace())               # dK/dlog beta   = -1/beta I
    return nll, -0.5 * g


class LatentGP(MultiOutputMixin, RegressorMixin, BaseEstimator):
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

    As a scikit-learn regressor, ``X`` is the input (the time stamps: shape (n_samples,) or (n_samples, 1);
    several columns are allowed, each normalised to [0, 1], ``|t - t'|`` then Euclidean and ``t t'`` the dot
    product) and ``y`` the latent coordinates (one GP per column).

    Parameters
    ----------
    theta0, theta1, theta2, theta3, beta : float
        Initial (or, with ``optimise=False``, fixed) hyperparameters of every dimension.
    optimise : bool, default=True
        Maximise the marginal likelihood.
    n_restarts : int, default=0
        Extra random starts of the optimiser (0 = only the given values). 0 by measurement: on 20 real
        demonstrations of held-out writers (through the simulator's teacher path and IK) one random restart
        never found better hyperparameters (the motion model's pen-path reconstruction: median 0.205 mm, 90th
        percentile 0.484 mm, either way) and cost 2.4x the time (141 against 59 ms).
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
    t_train_ : ndarray of shape (n_samples, n_features_in_)
        Normalised training inputs.
    t_range_ : ndarray of shape (2, n_features_in_)
        Minimum and maximum of each raw training input.
    n_features_in_ : int
        Input columns (1: time).
    n_outputs_ : int
        Latent dimensions (columns of ``y``).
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
                 theta3: float = 0.1, beta: float = 1e4, optimise: bool = True, n_restarts: int = 0,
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
    def _optimise(self, y: np.ndarray, parts: tuple[np.ndarray, np.ndarray], rng: np.random.Generator
                  ) -> np.ndarray:
        d2, tt = parts
        h0 = np.array([self.theta0, self.theta1, self.theta2, self.theta3, self.beta], dtype=float)
        logb = np.log(HYPER_BOUNDS)
        starts = [np.clip(np.log(h0), logb[:, 0], logb[:, 1])]
        starts += [rng.uniform(logb[:, 0], logb[:, 1]) for _ in range(self.n_restarts)]
        best, best_val = starts[0], np.inf
        for x0 in starts:
            res = scipy.optimize.minimize(_neg_lml_and_grad, x0, args=(y, d2, tt, self.jitter), jac=True,
                                          method="L-BFGS-B", bounds=logb, options={"maxiter": 200})
            if res.fun < best_val:
                best, best_val = res.x, float(res.fun)
        return np.exp(best)

    def _factor(self, y: np.ndarray, h: np.ndarray, parts: tuple[np.ndarray, np.ndarray]
                ) -> tuple[np.ndarray, np.ndarray, float]:
        n = y.shape[0]
        K = _kernel(h, parts)
        # The theta3*t*t' (and theta2) terms are rank one: K is ill-conditioned when the noise is small,
        # so jitter is added to the diagonal on top of 1/beta.
        K.flat[:: n + 1] += 1.0 / h[4] + self.jitter
        L, info = _potrf(K, lower=1, clean=1, overwrite_a=1)  # LAPACK directly, as in the search
        if info != 0:
            raise np.linalg.LinAlgError(_CHOLESKY_FAILED.format(*h, self.jitter))
        alpha, _ = _potrs(L, y, lower=1)
        lml = -0.5 * float(y @ alpha) - float(np.log(L.flat[:: n + 1]).sum()) - 0.5 * n * _LOG_2PI
        return L, alpha, lml

    @staticmethod
    def _as_inputs(X: Any) -> Any:
        # time stamps of shape (n,) are one input column
        if getattr(X, "ndim", None) == 1 or (isinstance(X, (list, tuple)) and np.ndim(X) == 1):
            return np.asarray(X).reshape(-1, 1)
        return X

    def fit(self, X: Any, y: Any) -> "LatentGP":
        """Fit one GP per column of ``y``.

        Parameters
        ----------
        X : array-like of shape (n_samples,) or (n_samples, n_inputs)
            Inputs: the time stamps (s) of the latent trajectory; need not be sorted, must span a positive
            interval.
        y : array-like of shape (n_samples,) or (n_samples, n_dims)
            Latent coordinates (e.g. the normalised temporal-ISOMAP embedding).

        Returns
        -------
        self : LatentGP
        """
        validate_params(self, self._parameter_constraints)
        t, Xy = validate_data(self, self._as_inputs(X), y, dtype=np.float64, multi_output=True,
                              y_numeric=True, ensure_min_samples=2)
        self._y_1d = Xy.ndim == 1
        X = Xy.reshape(len(Xy), -1)
        t_min, t_max = t.min(axis=0), t.max(axis=0)
        if not np.any(t_max > t_min):
            raise ValueError(f"LatentGP: the inputs (time stamps) must span a positive interval; all {t.shape[0]} "
                             f"equal {t_min.tolist()}.")
        span = np.where(t_max > t_min, t_max - t_min, 1.0)  # a constant column stays constant (0)
        tn = (t - t_min) / span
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
        parts_opt = _parts(tn[sub], tn[sub]) if self.optimise else None
        parts = _parts(tn, tn)
        for d in range(D):  # eq. (14): independent GPs, one per latent dimension
            yd = X[:, d]
            if self.optimise:
                H[d] = self._optimise(np.ascontiguousarray(yd[sub]), parts_opt, rng)
            else:
                H[d] = [self.theta0, self.theta1, self.theta2, self.theta3, self.beta]
            L[d], alpha[d], lml[d] = self._factor(yd, H[d], parts)
        self.hyperparameters_ = H
        self.L_ = L
        self.alpha_ = alpha
        self.log_marginal_likelihood_ = lml
        self.t_train_ = tn
        self.t_range_ = np.stack([t_min, t_min + span])
        self.n_outputs_ = D
        return self

    def predict(self, X: Any, return_std: bool = False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Posterior mean (eq. 18) and optionally standard deviation of the latent function.

        Parameters
        ----------
        X : array-like of shape (n_queries,) or (n_queries, n_inputs)
            Time stamps (s), in the units of the training times.
        return_std : bool
            Also return the posterior standard deviation of f (without the observation noise 1/beta).

        Returns
        -------
        mean : ndarray of shape (n_queries, n_dims) (n_queries,) if ``y`` was 1-D)
        std : ndarray of the same shape, only if ``return_std``
        """
        check_is_fitted(self, ["alpha_"])
        t_new = validate_data(self, self._as_inputs(X), dtype=np.float64, reset=False)
        t0, t1 = self.t_range_
        tq = (t_new - t0) / (t1 - t0)
        D = self.alpha_.shape[0]
        mean = np.empty((tq.shape[0], D))
        std = np.empty((tq.shape[0], D)) if return_std else None
        parts = _parts(tq, self.t_train_)
        for d in range(D):
            h = self.hyperparameters_[d]
            Ks = _kernel(h, parts)
            mean[:, d] = Ks @ self.alpha_[d]
            if std is not None:
                v = scipy.linalg.solve_triangular(self.L_[d], Ks.T, lower=True, check_finite=False)
                prior = h[0] + h[2] + h[3] * (tq * tq).sum(1)
                std[:, d] = np.sqrt(np.clip(prior - np.einsum("ij,ij->j", v, v), 0.0, None))
        if getattr(self, "_y_1d", False):
            mean, std = mean[:, 0], None if std is None else std[:, 0]
        return (mean, std) if return_std else mean

    # --- long-term memory -------------------------------------------------------------------------
    _STATE_ARRAYS = ("hyperparameters_", "L_", "alpha_", "log_marginal_likelihood_", "t_train_", "t_range_")
    _INIT = ("theta0", "theta1", "theta2", "theta3", "beta", "optimise", "n_restarts", "n_opt_max", "jitter",
             "random_state")

    def to_state(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able parameters and the learned arrays; :meth:`from_state` restores them bit for bit."""
        check_is_fitted(self, ["alpha_"])
        params = {k: getattr(self, k) for k in self._INIT}
        params.update(n_features_in_=self.n_features_in_, n_outputs_=self.n_outputs_)
        return params, {k: getattr(self, k).copy() for k in self._STATE_ARRAYS}

    @classmethod
    def from_state(cls, params: dict[str, Any], arrays: dict[str, np.ndarray]) -> "LatentGP":
        """Rebuild a fitted estimator from :meth:`to_state` output."""
        est = cls(**{k: params[k] for k in cls._INIT})
        for k in cls._STATE_ARRAYS:
            setattr(est, k, np.array(arrays[k], dtype=np.float64))
        if "n_outputs_" in params:
            est.n_features_in_, est.n_outputs_ = params["n_features_in_"], params["n_outputs_"]
        else:  # stored before LatentGP was a scikit-learn regressor: time was 1-D, n_features_in_ the latents
            est.n_features_in_, est.n_outputs_ = 1, params["n_features_in_"]
            est.t_train_ = est.t_train_.reshape(-1, 1)
            est.t_range_ = est.t_range_.reshape(2, 1)
        return est

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.multi_output = True
        tags.target_tags.single_output = True
        return tags
