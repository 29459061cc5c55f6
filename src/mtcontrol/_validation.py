"""Argument checks shared by every public entry point.

Each check returns the value in its canonical type or raises, naming the argument:
``TypeError`` when the type is wrong (``None``, a string where a number is needed),
:class:`~mtcontrol.exceptions.InvalidInputError` (a ``ValueError``) when the value is.
"""

from __future__ import annotations

import math
import numbers

from .exceptions import InvalidInputError

__all__ = ["check_positive_int", "check_seed", "check_positive_float", "check_choice",
           "check_gain_penalty"]


def check_positive_int(name: str, value, minimum: int = 1) -> int:
    """``value`` as an ``int >= minimum``; integral floats such as ``3.0`` are accepted."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if not isinstance(value, numbers.Integral):
        if not (math.isfinite(value) and float(value).is_integer()):
            raise InvalidInputError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        what = {0: "a nonnegative integer", 1: "a positive integer"}.get(
            minimum, f"an integer >= {minimum}")
        raise InvalidInputError(f"{name} must be {what}, got {value!r}")
    return int(value)


def check_seed(name: str, value) -> int:
    """A random seed: an integer ``>= 0``."""
    return check_positive_int(name, value, minimum=0)


def check_positive_float(name: str, value, *, allow_inf: bool = False) -> float:
    """``value`` as a float ``> 0`` (finite unless ``allow_inf``)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if math.isnan(value) or value <= 0 or (math.isinf(value) and not allow_inf):
        what = "a positive number" + (" (or inf)" if allow_inf else "")
        raise InvalidInputError(f"{name} must be {what}, got {value!r}")
    return value


def check_choice(name: str, value, choices) -> str:
    """``value`` if it is one of ``choices``."""
    if value not in choices:
        raise InvalidInputError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_gain_penalty(value, name: str = "gain_penalty") -> float:
    """The conditioning weight ``gain_penalty`` as a float ``>= 0`` (finite)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    value = float(value)
    if not (value >= 0 and math.isfinite(value)):
        raise InvalidInputError(f"{name} must be a finite number >= 0, got {value!r}")
    return value
