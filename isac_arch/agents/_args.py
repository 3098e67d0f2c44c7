"""Checking the arguments of a query against a table declared as data (private to the memory agents).

Each operation of a memory agent declares its arguments as a dict ``name -> Arg``; :func:`check_args`
returns the arguments with defaults filled in, or raises :class:`ArgError` whose message names the
operation, the argument, what was expected and what came. The agents turn that into a failed ``Reply``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

__all__ = ["Arg", "ArgError", "check_args", "TEXT", "OPT_TEXT", "BOOL", "INT_GE0", "REAL", "OPT_REAL",
           "DICT", "VEC3", "ANY"]


class ArgError(ValueError):
    """A query argument that is missing, unknown or of the wrong type/range."""


@dataclass(frozen=True)
class Arg:
    """One declared argument.

    Parameters
    ----------
    expected : str
        What is accepted, in words, for the error message (e.g. ``"a non-empty str"``).
    accepts : callable
        ``accepts(value) -> bool``.
    required : bool, default False
    default : object, default None
        Used when the argument is absent (or ``None`` for an optional argument).
    choices : tuple, optional
        If given, the value must be one of these.
    """

    expected: str
    accepts: Callable[[Any], bool]
    required: bool = False
    default: Any = None
    choices: tuple[Any, ...] | None = None

    def with_(self, **kw: Any) -> "Arg":
        return Arg(**{**self.__dict__, **kw})


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_vec3(v: Any) -> bool:
    return isinstance(v, (list, tuple)) and len(v) == 3 and all(_is_real(x) for x in v)


TEXT = Arg("a non-empty str", lambda v: isinstance(v, str) and bool(v))
OPT_TEXT = Arg("a non-empty str or null", lambda v: v is None or (isinstance(v, str) and bool(v)))
BOOL = Arg("true or false", lambda v: isinstance(v, bool))
INT_GE0 = Arg("an int >= 0", lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0)
REAL = Arg("a finite number", _is_real)
OPT_REAL = Arg("a finite number or null", lambda v: v is None or _is_real(v))
DICT = Arg("a JSON object (dict)", lambda v: isinstance(v, dict))
VEC3 = Arg("a list of 3 finite numbers (a direction in the robot frame)", _is_vec3)
ANY = Arg("any JSON value", lambda v: True)


def check_args(where: str, spec: Mapping[str, Arg], args: Mapping[str, Any]) -> dict[str, Any]:
    """Validate ``args`` against ``spec``; return them with defaults filled in.

    Parameters
    ----------
    where : str
        E.g. ``"ltm.query put"``, the start of every message.
    spec : mapping of str to Arg
    args : mapping of str to object
        The request's ``args``.

    Raises
    ------
    ArgError
        Naming the first unknown, missing or bad argument, what was expected, and what came.
    """
    unknown = sorted(set(args) - set(spec))
    if unknown:
        raise ArgError(f"{where}: unknown argument {unknown[0]!r}; expected some of {sorted(spec)}. "
                       f"Check the spelling.")
    out: dict[str, Any] = {}
    for name, arg in spec.items():
        if name not in args or (args[name] is None and not arg.required):
            if arg.required:
                raise ArgError(f"{where}: argument {name!r} is required: expected {arg.expected}; got nothing.")
            out[name] = arg.default
            continue
        value = args[name]
        if not arg.accepts(value) or (arg.choices is not None and value not in arg.choices):
            expected = f"one of {list(arg.choices)}" if arg.choices is not None else arg.expected
            raise ArgError(f"{where}: argument {name!r} must be {expected}; got {value!r:.200} "
                           f"({type(value).__name__}).")
        out[name] = value
    return out
