"""The rows of a benchmark's table and the goals they judge (:mod:`isac_arch.bench.registry` names them too).

Here, below the registry: a benchmark's module builds its rows from these, and the registry imports the
benchmarks' modules to list them.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

__all__ = ["Row", "at_least", "at_most", "missed"]


class Row(NamedTuple):
    """One line of a benchmark's table: the figure, its value as printed, and the goal it is held to.

    ``met`` is True or False when the row states a goal, None when it only reports; a NaN or missing
    value never meets a goal.
    """

    figure: str
    value: str
    goal: str = ""
    met: bool | None = None


def at_most(x: Any, bound: float) -> bool:
    """``x <= bound``, False for a missing or NaN ``x``."""
    return x is not None and not (isinstance(x, float) and math.isnan(x)) and x <= bound


def at_least(x: Any, bound: float) -> bool:
    """``x >= bound``, False for a missing or NaN ``x``."""
    return x is not None and not (isinstance(x, float) and math.isnan(x)) and x >= bound


def missed(rows: list[Row]) -> list[Row]:
    """The rows whose goal was missed."""
    return [r for r in rows if r.met is False]
