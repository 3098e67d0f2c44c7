"""Helpers shared by the memory structures: declared parameter constraints, JSON conversion.

Private module: nothing here is part of the public API.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

__all__ = ["Interval", "check_params", "to_jsonable", "check_jsonable"]


@dataclass(frozen=True)
class Interval:
    """An allowed range for a numeric parameter, declared as data (scikit-learn style).

    Parameters
    ----------
    kind : {"int", "real"}
        ``"int"`` accepts Python/numpy integers (not bool); ``"real"`` accepts any finite real.
    low, high : float or None
        Bounds; ``None`` means unbounded on that side.
    closed : {"both", "left", "right", "neither"}
        Which bounds are included.
    """

    kind: str
    low: float | None
    high: float | None
    closed: str = "both"

    def accepts(self, value: Any) -> bool:
        if isinstance(value, (bool, np.bool_)):
            return False
        if self.kind == "int":
            if not isinstance(value, (int, np.integer)):
                return False
        elif not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value):
            return False
        if self.low is not None:
            if value < self.low or (value == self.low and self.closed in ("right", "neither")):
                return False
        if self.high is not None:
            if value > self.high or (value == self.high and self.closed in ("left", "neither")):
                return False
        return True

    def __str__(self) -> str:
        left = "[" if self.closed in ("both", "left") else "("
        right = "]" if self.closed in ("both", "right") else ")"
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        name = "an int" if self.kind == "int" else "a finite real"
        return f"{name} in {left}{low}, {high}{right}"


def check_params(owner: str, constraints: Mapping[str, Interval], values: Mapping[str, Any]) -> None:
    """Raise ``ValueError`` naming the first parameter outside its declared range.

    Parameters
    ----------
    owner : str
        Class name used in the message.
    constraints : mapping of str to Interval
        The declared table.
    values : mapping of str to object
        The values given, by parameter name.
    """
    for name, interval in constraints.items():
        value = values[name]
        if not interval.accepts(value):
            raise ValueError(
                f"{owner}: parameter {name!r} must be {interval}; got {value!r} "
                f"({type(value).__name__}). Pass a value in that range."
            )


def to_jsonable(obj: Any) -> Any:
    """Convert ``obj`` to plain JSON types (numpy arrays to nested lists, tuples to lists).

    Raises
    ------
    TypeError
        If some part of ``obj`` has no JSON form (e.g. an arbitrary object).
    """
    if obj is None or isinstance(obj, (str, bool, int, float)):
        return obj
    if isinstance(obj, np.ndarray):
        if obj.dtype.hasobject:
            raise TypeError("an object-dtype numpy array has no JSON form; convert it to numbers first")
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Mapping):
        out = {}
        for key, value in obj.items():
            if not isinstance(key, str):
                raise TypeError(f"JSON object keys must be str; got key {key!r} ({type(key).__name__})")
            out[key] = to_jsonable(value)
        return out
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"a value of type {type(obj).__name__} has no JSON form: {obj!r:.80}")


def check_jsonable(owner: str, what: str, obj: Any) -> None:
    """Raise ``TypeError`` if ``obj`` cannot be sent as JSON (so the failure happens on insert)."""
    try:
        json.dumps(to_jsonable(obj))
    except (TypeError, ValueError) as exc:
        raise TypeError(
            f"{owner}: {what} must be JSON-serialisable (str, numbers, bool, None, lists, dicts with "
            f"str keys, numpy arrays); {exc}. Store a reference (e.g. an LTM id) instead."
        ) from None
