"""Shared validation for the writing-skill estimators.

Parameter constraints are declared as data on each estimator (``_parameter_constraints``: a dict
``name -> Constraint``) and checked in ``fit`` by :func:`validate_params`, the scikit-learn way.
Array checks (:func:`check_array`) reject NaN / inf and wrong shapes with a message that names the
argument, what was expected and what came.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

__all__ = [
    "Interval",
    "Options",
    "NoneOr",
    "NotFittedError",
    "check_array",
    "check_is_fitted",
    "validate_params",
    "check_time",
    "TIME_SERIES_EXPECTED_FAILURES",
]

_TIME_ONLY = ("X is one demonstration's time stamps (a single, strictly increasing column); the check fits "
              "random, unordered or several feature columns, which are no movement in time")

#: scikit-learn's checks that cannot apply to a model of one movement in time (check name -> why), for
#: ``check_estimator(est, expected_failed_checks=...)``; ``tests/writing/test_models_estimators.py`` runs the rest
TIME_SERIES_EXPECTED_FAILURES: dict[str, str] = {name: _TIME_ONLY for name in (
    "check_fit_score_takes_y",
    "check_estimators_overwrite_params",
    "check_dont_overwrite_parameters",
    "check_estimators_fit_returns_self",
    "check_readonly_memmap_input",
    "check_n_features_in_after_fitting",
    "check_positive_only_tag_during_fit",
    "check_estimators_dtypes",
    "check_dtype_object",
    "check_pipeline_consistency",
    "check_estimators_nan_inf",
    "check_estimators_pickle",
    "check_f_contiguous_array_estimator",
    "check_regressors_train",
    "check_regressor_data_not_an_array",
    "check_regressor_multioutput",
    "check_regressors_no_decision_function",
    "check_supervised_y_2d",
    "check_regressors_int",
    "check_methods_sample_order_invariance",
    "check_methods_subset_invariance",
    "check_fit2d_1feature",
    "check_dict_unchanged",
    "check_fit_idempotent",
    "check_fit_check_is_fitted",
    "check_n_features_in",
    "check_fit2d_predict1d",
)}



# scikit-learn's own (a ValueError and an AttributeError): ``except NotFittedError`` catches the models'
# and scikit-learn's alike
from sklearn.exceptions import NotFittedError  # noqa: E402


@dataclass(frozen=True)
class Interval:
    """A numeric parameter in ``[low, high]`` (bounds optional, open with ``closed``).

    Parameters
    ----------
    kind : {"int", "real"}
        ``"int"`` accepts integers only; ``"real"`` accepts ints and floats.
    low, high : float or None
        Bounds (None: unbounded).
    closed : {"both", "left", "right", "neither"}
        Which bounds are included.
    """

    kind: str
    low: float | None = None
    high: float | None = None
    closed: str = "both"

    def accepts(self, value: Any) -> bool:
        if isinstance(value, bool):
            return False
        if self.kind == "int":
            if not isinstance(value, numbers.Integral):
                return False
        elif not isinstance(value, numbers.Real):
            return False
        v = float(value)
        if not np.isfinite(v) and not (np.isinf(v) and (self.high is None or self.low is None)):
            return False
        if self.low is not None:
            if v < self.low or (v == self.low and self.closed in ("right", "neither")):
                return False
        if self.high is not None:
            if v > self.high or (v == self.high and self.closed in ("left", "neither")):
                return False
        return True

    def __str__(self) -> str:
        lo = "-inf" if self.low is None else f"{self.low:g}"
        hi = "inf" if self.high is None else f"{self.high:g}"
        lb = "[" if self.closed in ("both", "left") else "("
        rb = "]" if self.closed in ("both", "right") else ")"
        return f"{'an int' if self.kind == 'int' else 'a real number'} in {lb}{lo}, {hi}{rb}"


@dataclass(frozen=True)
class Options:
    """A parameter taking one of a fixed set of values."""

    values: tuple[Any, ...]

    def accepts(self, value: Any) -> bool:
        return any(value is v or (type(value) is type(v) and value == v) for v in self.values)

    def __str__(self) -> str:
        return "one of " + ", ".join(repr(v) for v in self.values)


@dataclass(frozen=True)
class NoneOr:
    """``None`` or a value accepted by ``inner``."""

    inner: Interval | Options

    def accepts(self, value: Any) -> bool:
        return value is None or self.inner.accepts(value)

    def __str__(self) -> str:
        return f"None or {self.inner}"


def validate_params(estimator: Any, constraints: Mapping[str, Any]) -> None:
    """Check every constrained attribute of ``estimator`` against its declared constraint.

    Raises
    ------
    ValueError
        Naming the estimator, the parameter, what was expected and what came.
    """
    name = type(estimator).__name__
    for param, constraint in constraints.items():
        value = getattr(estimator, param)
        if not constraint.accepts(value):
            raise ValueError(
                f"{name}: parameter {param!r} must be {constraint}; got {value!r} "
                f"({type(value).__name__}). Pass a valid {param}= to {name}(...)."
            )


def check_array(
    X: Any,
    *,
    name: str,
    ndim: int = 2,
    n_features: int | None = None,
    min_samples: int = 1,
    owner: str = "",
) -> np.ndarray:
    """Return ``X`` as a C-contiguous float64 array after checking shape and finiteness.

    Parameters
    ----------
    X : array-like
        Input.
    name : str
        Argument name used in error messages.
    ndim : int
        Required number of dimensions (1 or 2).
    n_features : int or None
        Required number of columns (2-D) if given.
    min_samples : int
        Minimum number of rows.
    owner : str
        Name of the calling estimator / function for messages.
    """
    where = f"{owner}: " if owner else ""
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}{name} must be a numeric array; could not convert it ({exc}).") from exc
    if A.ndim != ndim:
        shape = "(n_samples,)" if ndim == 1 else "(n_samples, n_features)"
        raise ValueError(
            f"{where}{name} must be a {ndim}-D array of shape {shape}; got shape {A.shape}."
            + (" Reshape with X.reshape(-1, 1) for a single feature." if ndim == 2 and A.ndim == 1 else "")
        )
    if A.shape[0] < min_samples:
        raise ValueError(f"{where}{name} needs at least {min_samples} samples; got {A.shape[0]}.")
    if n_features is not None and A.shape[1] != n_features:
        raise ValueError(f"{where}{name} must have {n_features} columns; got shape {A.shape}.")
    if not np.all(np.isfinite(A)):
        bad = int(np.count_nonzero(~np.isfinite(A)))
        raise ValueError(
            f"{where}{name} contains {bad} NaN or infinite value(s); remove or interpolate them first."
        )
    return np.ascontiguousarray(A)


def check_time(t: Any, *, n: int | None = None, name: str = "t", owner: str = "",
               strictly_increasing: bool = True) -> np.ndarray:
    """Check a time vector of shape (n_samples,): finite, optionally matching ``n`` rows, increasing."""
    where = f"{owner}: " if owner else ""
    tt = check_array(t, name=name, ndim=1, min_samples=2, owner=owner)
    if n is not None and tt.shape[0] != n:
        raise ValueError(f"{where}{name} must have one entry per sample ({n}); got {tt.shape[0]}.")
    if strictly_increasing and np.any(np.diff(tt) <= 0):
        i = int(np.argmax(np.diff(tt) <= 0))
        raise ValueError(
            f"{where}{name} must be strictly increasing; {name}[{i}]={tt[i]!r} >= {name}[{i + 1}]={tt[i + 1]!r}. "
            "Sort the samples by time and drop duplicate time stamps."
        )
    return tt


def check_is_fitted(estimator: Any, attributes: Iterable[str]) -> None:
    """Raise :class:`NotFittedError` unless every attribute in ``attributes`` exists."""
    missing = [a for a in attributes if not hasattr(estimator, a)]
    if missing:
        raise NotFittedError(
            f"This {type(estimator).__name__} instance is not fitted yet (missing {', '.join(missing)}); "
            "call fit(...) first, or from_state(...) to restore one."
        )
