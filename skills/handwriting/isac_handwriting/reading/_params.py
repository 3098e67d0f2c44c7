"""The recognition estimators' parameter check: ``_parameter_constraints`` as ``name -> (type, low, high)``."""

from __future__ import annotations

from typing import Any

__all__ = ["check_ranges"]


def check_ranges(estimator: Any, err: str) -> None:
    """Raise ``ValueError(err.format(name=, want=, got=))`` for the first parameter out of its declared range.

    A bool is no number here, and an ``int`` parameter takes an integral value only (4.0 passes, 4.5 does not).
    """
    for name, (typ, lo, hi) in estimator._parameter_constraints.items():
        v = getattr(estimator, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not lo <= v <= hi \
                or (typ is int and int(v) != v):
            raise ValueError(err.format(name=name, want=f"{typ.__name__} in [{lo}, {hi}]", got=v))
