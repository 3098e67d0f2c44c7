"""Gaussian-process regression of the latent trajectory on time, x = f(t) (paper eq. 14-20)."""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dpotrf as _potrf, dpotri as _potri, dpotrs as _potrs, dsyevd as _syevd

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
#: d2 nll / dp_i^2 gets + d nll / dp_i where K_ii = K_i (theta0, theta2, theta3), - where K_44 = -K_4 (beta)
_DIAG_SIGNS = np.array([1.0, 0.0, 1.0, 1.0, -1.0])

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


def _kernel(h: np.ndarray, parts: tuple[np.ndarray, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
    # eq. (16) without the noise term: theta0*exp(-theta1/2*|t-t'|^2) + theta2 + theta3*t.t'
    d2, dot = parts
    K = np.multiply(-0.5 * h[1], d2, out=out)
    K += math.log(h[0])  # theta0 inside the exponential: one pass over K fewer
    np.exp(K, out=K)
    K += h[2]
    K += h[3] * dot
    return K


def _nll_derivatives(logh: np.ndarray, y: np.ndarray, d2: np.ndarray, tt: np.ndarray, tm: np.ndarray,
                     jitter: float,
                     derivatives: bool) -> tuple[float, np.ndarray | None, np.ndarray | None]:
    """Negative log marginal likelihood (eq. 19), with its analytic gradient and Hessian in log-hyperparameters.

    One Cholesky factorisation gives all three: alpha = K^-1 y by two triangular solves (LAPACK potrs), K^-1
    from the factor (potri), and with K_i = dK/dlog h_i, M_i = K^-1 K_i::

        d nll / dp_i       = 1/2 tr(M_i) - 1/2 alpha^T K_i alpha                                      (eq. 20)
        d2 nll / dp_i dp_j = 1/2 tr(K^-1 K_ij) - 1/2 alpha^T K_ij alpha - 1/2 tr(M_i M_j)
                             + (K_i alpha)^T K^-1 (K_j alpha)

    K_0 = theta0 E (E the RBF), K_1 = K_0 * F (F = -theta1/2 |t - t'|^2), K_2 = theta2 11^T,
    K_3 = theta3 T T^T (``tm`` = T, the inputs, one column for time; ``tt`` = T T^T), K_4 = -I/beta; the only second
    derivatives that are neither zero nor K_i itself are K_01 = K_1 and K_11 = K_1 + K_1 * F. K_2 and K_3 are
    of rank one (for time) and K_4 a multiple of I, so two n x n products remain (M_0, M_1). LAPACK is called
    directly: at the n_opt_max = 60 samples of the search, the checks of the scipy.linalg wrappers cost more
    than the factorisation. ``d2`` = |t - t'|^2. A covariance that is not positive definite gives
    ``(inf, None, None)``: not a failure of the fit, the search steps back.
    """
    h = np.exp(logh)
    n = y.shape[0]
    E = np.exp(-0.5 * h[1] * d2)
    K0 = h[0] * E
    K = K0 + h[2]
    K += h[3] * tt
    K.flat[:: n + 1] += 1.0 / h[4] + jitter  # eq. (17): noise 1/beta on the diagonal (+ jitter)
    L, info = _potrf(K, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        return np.inf, None, None
    alpha, _ = _potrs(L, y, lower=1)
    nll = 0.5 * float(y @ alpha) + float(np.log(L.flat[:: n + 1]).sum()) + 0.5 * n * _LOG_2PI
    if not derivatives:
        return nll, None, None
    Ki, _ = _potri(L, lower=1, overwrite_c=1)  # K^-1 in the lower triangle, zeros above (clean=1)
    diag = Ki.diagonal().copy()
    Ki += Ki.T
    Ki.flat[:: n + 1] = diag
    F = (-0.5 * h[1]) * d2
    S = np.empty((2, n, n))  # K_0, K_1
    S[0] = K0
    np.multiply(K0, F, out=S[1])
    P = Ki @ S  # M_0, M_1
    C = np.empty((n, 1 + tm.shape[1]))
    C[:, 0] = 1.0
    C[:, 1:] = tm
    W = Ki @ C  # u = K^-1 1 and V = K^-1 T: M_2 = theta2 u 1^T, M_3 = theta3 V T^T
    u, V = W[:, 0], W[:, 1:]
    ta = tm.T @ alpha
    b = np.empty((5, n))  # K_i alpha
    b[:2] = S @ alpha
    b[2] = h[2] * alpha.sum()
    b[3] = h[3] * (tm @ ta)
    b[4] = alpha * (-1.0 / h[4])
    PW = P @ W  # M_i u, M_i V
    Pf = P.reshape(2, -1)
    pp = Pf @ P.transpose(0, 2, 1).reshape(2, -1).T  # tr(M_i M_j), i, j in 0, 1
    pk = Pf @ Ki.reshape(-1)  # tr(M_i K^-1)
    su = float(u.sum())
    tr = np.empty(5)
    tr[0] = P[0].trace()
    tr[1] = P[1].trace()
    tr[2] = h[2] * su
    tr[3] = h[3] * float(np.vdot(V, tm))
    tr[4] = -float(diag.sum()) / h[4]
    g = 0.5 * (tr - b @ alpha)
    h2, h3, ib = h[2], h[3], 1.0 / h[4]
    A = tm.T @ V  # T^T K^-1 T
    T = np.empty((5, 5))  # tr(M_i M_j), upper triangle, then mirrored
    T[:2, :2] = pp
    T[:2, 2] = h2 * PW[:, :, 0].sum(axis=1)
    T[:2, 3] = h3 * (PW[:, :, 1:] * tm[None]).sum(axis=(1, 2))
    T[:2, 4] = -ib * pk
    T[2, 2] = (h2 * su) ** 2
    T[2, 3] = h2 * h3 * float(V.sum(axis=0) @ (tm.T @ u))
    T[2, 4] = -h2 * ib * float(u @ u)
    T[3, 3] = h3 * h3 * float(np.vdot(A, A.T))
    T[3, 4] = -h3 * ib * float(np.vdot(V, V))
    T[4, 4] = ib * ib * float(np.vdot(Ki, Ki))
    T[2:, :2] = T[:2, 2:].T
    T[3, 2], T[4, 2], T[4, 3] = T[2, 3], T[2, 4], T[3, 4]
    Hs = (b @ Ki) @ b.T
    Hs -= 0.5 * T
    K11 = S[1] * F
    Hs[1, 1] += 0.5 * (float(np.vdot(Ki, K11)) - float(alpha @ (K11 @ alpha))) + g[1]
    Hs[0, 1] += g[1]
    Hs[1, 0] += g[1]
    Hs.flat[::6] += g * _DIAG_SIGNS
    return nll, g, 0.5 * (Hs + Hs.T)


def _trust_step(g: np.ndarray, H: np.ndarray, radius: float) -> tuple[np.ndarray, bool]:
    """The step p minimising g p + 1/2 p H p within |p| <= radius (More & Sorensen: H + lam I, lam >= 0),
    and whether it is the Newton step (H positive definite, the step inside the radius).

    LAPACK directly (a 5 x 5 matrix: numpy's wrappers cost ten times the work). The Newton step when H is
    positive definite and the step fits; otherwise lam from the eigenpairs of H.
    """
    L, info = _potrf(H, lower=1, clean=0, overwrite_a=0)
    if info == 0:
        p, _ = _potrs(L, g, lower=1)
        if p @ p <= radius * radius:
            return -p, True
    mu, Q, _ = _syevd(H, compute_v=1, lower=1)
    a = Q.T @ g
    lo = max(0.0, -mu[0]) * (1.0 + 1e-12) + 1e-12 * max(1.0, abs(mu[-1]))
    lam = lo
    for _ in range(60):  # Newton's method on 1/|p(lam)| - 1/radius, monotone from the left
        q = a / (mu + lam)
        nq = math.sqrt(float(q @ q))
        phi = 1.0 / nq - 1.0 / radius
        if phi >= -1e-3 / radius and (phi <= 1e-3 / radius or lam <= lo):
            break
        lam = max(lo, lam - phi * nq ** 3 / float((q * q / (mu + lam)).sum()))
    return -(Q @ (a / (mu + lam))), False


def _trust_region_newton(fun: Any, x0: np.ndarray, lo: np.ndarray, hi: np.ndarray, max_iter: int = 100
                         ) -> tuple[np.ndarray, float]:
    """Minimise ``fun(x, True) -> (f, g, H)`` over the box [lo, hi] by Newton steps in a trust region.

    The negative log likelihood has five variables, so its exact Hessian is cheap beside the Cholesky
    factorisation that gives it. Measured on 40 real demonstrations and the learning bench's N = 300-3000
    (86 searches from the default start): about 11 evaluations with the Hessian and 15 of the likelihood
    alone per search, where L-BFGS-B (scipy, the analytic gradient) took a median of 41 with the gradient,
    each also paying ~130 us of scipy's machinery. The likelihood has local optima and the two searches take
    different paths: on the 40 demonstrations 30 of 40 motion models came out the same, 6 reconstructed the
    pen path better and 4 worse (median 0.457 -> 0.380 mm, 90th percentile 0.816 -> 0.739 mm). Bounds: a variable at its bound with the gradient
    pushing outward is held there (the step is taken in the others), and a step is projected onto the box.
    A step is tried by the likelihood alone (``fun(x, False)``, one Cholesky) and accepted when it lowers it;
    the radius grows after good steps and shrinks after poor ones. Where the function falls faster than its
    model (a hyperparameter running off towards its bound along an exponential tail, where each Newton step
    moves it by a fixed amount), the step is doubled while that keeps lowering it. Stops when the model
    expects less than 1e-10 (relative) from a step, or the projected gradient is below 1e-9: at least as
    tight as L-BFGS-B's defaults (relative reduction 2.2e-9, projected gradient 1e-5). Returns the point and
    its value.
    """
    x = np.clip(x0, lo, hi)
    f, g, H = fun(x, True)
    if g is None:
        return x, f  # not positive definite at the start: nothing to search from (kept, as L-BFGS-B would)
    radius = 1.0
    for _ in range(max_iter):
        free = ~(((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0)))
        if not free.any() or np.abs(g[free]).max() < 1e-9:
            break
        if free.all():
            p, newton = _trust_step(g, H, radius)
        else:
            p = np.zeros_like(x)
            p[free], newton = _trust_step(g[free], H[np.ix_(free, free)], radius)
        xn = np.clip(x + p, lo, hi)
        s = xn - x
        pred = float(g @ s + 0.5 * s @ H @ s)
        if pred > -1e-14 * max(1.0, abs(f)) or (newton and -pred < 1e-10 * max(1.0, abs(f))):
            break  # converged: the Newton step itself would gain less than 1e-10 (relative)
        fn = fun(xn, False)[0]
        rho = (fn - f) / pred
        ns = math.sqrt(float(s @ s))
        if rho < 0.25:
            radius = 0.25 * ns
        elif rho > 0.75 and ns > 0.99 * radius:
            radius *= 2.0
        if rho <= 1e-4:
            if radius < 1e-12:
                break
            continue
        if rho > 1.1 and ns < 0.99 * radius:  # falling faster than the model: try going further
            for k in (2.0, 4.0, 8.0, 16.0):
                x2 = np.clip(x + k * p, lo, hi)
                f2 = fun(x2, False)[0]
                if not f2 < fn:
                    break
                xn, fn = x2, f2
            radius = max(radius, math.sqrt(float((xn - x) @ (xn - x))))
        x = xn
        f, g, H = fun(x, True)
        if g is None:  # cannot happen after fun(x, False) succeeded; kept for safety
            break
    return x, f


class LatentGP(MultiOutputMixin, RegressorMixin, BaseEstimator):
    """One Gaussian process per latent dimension, x_d = f_d(t) (eq. 14-20).

    Covariance, eq. (16)-(17), on time normalised to [0, 1] (``(t - t.min()) / (t.max() - t.min())``
    inside ``fit``, so the hyperparameters do not depend on the movement's duration)::

        k(t, t') = theta0 * exp(-theta1/2 * |t - t'|^2) + theta2 + theta3 * t * t' + (1/beta + jitter) * delta

    The hyperparameters of each dimension maximise its log marginal likelihood (eq. 19) over
    log-hyperparameters in :data:`HYPER_BOUNDS` by trust-region Newton steps with the analytic gradient
    (eq. 20) and Hessian (:func:`_trust_region_newton`), from the given values and ``n_restarts``
    log-uniform draws in the bounds. To keep the O(n^3) evaluations cheap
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
    def _optimise(self, y: np.ndarray, parts: tuple[np.ndarray, np.ndarray], tm: np.ndarray,
                  rng: np.random.Generator) -> np.ndarray:
        d2, tt = parts
        h0 = np.array([self.theta0, self.theta1, self.theta2, self.theta3, self.beta], dtype=float)
        logb = np.log(HYPER_BOUNDS)
        starts = [np.clip(np.log(h0), logb[:, 0], logb[:, 1])]
        starts += [rng.uniform(logb[:, 0], logb[:, 1]) for _ in range(self.n_restarts)]
        best, best_val = starts[0], np.inf
        for x0 in starts:
            x, f = _trust_region_newton(lambda q, d: _nll_derivatives(q, y, d2, tt, tm, self.jitter, d), x0,
                                        logb[:, 0], logb[:, 1])
            if f < best_val:
                best, best_val = x, f
        return np.exp(best)

    def _factor(self, y: np.ndarray, h: np.ndarray, parts: tuple[np.ndarray, np.ndarray], L: np.ndarray
                ) -> tuple[np.ndarray, float]:
        """Covariance of eq. (17) into ``L`` (C-ordered (n, n)), factored there in place: ``L`` is then its lower
        Cholesky factor (zeros above); returns alpha = K^-1 y and the log marginal likelihood."""
        n = y.shape[0]
        K = _kernel(h, parts, out=L)
        # The theta3*t*t' (and theta2) terms are rank one: K is ill-conditioned when the noise is small,
        # so jitter is added to the diagonal on top of 1/beta.
        K.flat[:: n + 1] += 1.0 / h[4] + self.jitter
        # LAPACK directly, as in the search. K is symmetric, so its transpose (column-major, no copy) is K too:
        # the upper factor U of that, in place, is the lower factor L = U^T in K's own row-major memory
        U, info = _potrf(K.T, lower=0, clean=1, overwrite_a=1)
        if info != 0:
            raise np.linalg.LinAlgError(_CHOLESKY_FAILED.format(*h, self.jitter))
        if not np.shares_memory(U, L):  # not expected (f2py keeps a column-major array), kept exact regardless
            L[...] = U.T
        alpha, _ = _potrs(U, y, lower=0)
        lml = -0.5 * float(y @ alpha) - float(np.log(U.flat[:: n + 1]).sum()) - 0.5 * n * _LOG_2PI
        return alpha, lml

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
                H[d] = self._optimise(np.ascontiguousarray(yd[sub]), parts_opt, tn[sub], rng)
            else:
                H[d] = [self.theta0, self.theta1, self.theta2, self.theta3, self.beta]
            alpha[d], lml[d] = self._factor(yd, H[d], parts, L[d])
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
