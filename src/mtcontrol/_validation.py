"""Argument checks shared by every public entry point.

Each check returns the value in its canonical type or raises, naming the argument:
``TypeError`` when the type is wrong (``None``, a string where a number is needed),
:class:`~mtcontrol.exceptions.InvalidInputError` (a ``ValueError``) when the value is.
"""

from __future__ import annotations

import math
import numbers

from ._defaults import WEIGHT_LIMIT, Z_MAX_LIMIT
from .exceptions import InvalidInputError

__all__ = ["check_positive_int", "check_seed", "check_positive_float", "check_choice",
           "check_gain_penalty", "check_z_max", "check_index", "check_times",
           "check_weights", "check_sign", "SIGNS", "convention", "check_integer"]

#: The loop conventions ``u = sign K(s) y``: the controller's output times ``sign`` is
#: the plant input (``control.feedback(plant, controller, sign=sign)``).
SIGNS = {1: "u = +K(s) y, mtcontrol's convention",
         -1: "u = -K(s) y, python-control's feedback(P, K)"}


def convention(sign: int) -> str:
    """``"sign=+1 (u = +K(s) y, mtcontrol's convention)"`` or its ``-1`` counterpart."""
    return f"sign={sign:+d} ({SIGNS[sign]})"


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


def check_integer(name: str, value, minimum: int, label: str) -> int:
    """``value`` as an ``int >= minimum``: numpy integers too, but neither floats nor
    bools (the fields of JSON rows); the message starts with ``label``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise InvalidInputError(f"{label}: {name} must be an integer >= {minimum}, got {value!r}")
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


def check_sign(value, name: str = "sign") -> int:
    """A loop convention: ``+1`` or ``-1`` (:data:`SIGNS`; integral floats accepted)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be +1 or -1, got {type(value).__name__} {value!r}")
    if value not in (1, -1):
        raise InvalidInputError(f"{name} must be +1 ({SIGNS[1]}) or -1 ({SIGNS[-1]}), "
                                f"got {value!r}")
    return int(value)


def check_z_max(name: str, value) -> float:
    """A bound on the pre-activations: a positive number up to ``Z_MAX_LIMIT``, or inf."""
    value = check_positive_float(name, value, allow_inf=True)
    if math.isfinite(value) and value > Z_MAX_LIMIT:
        raise InvalidInputError(f"{name} must be at most {Z_MAX_LIMIT:g} (or inf for no "
                                f"bound), got {value:g}: larger bounds overflow float64")
    return value


def check_index(name: str, value, size: int, what: str) -> int:
    """``value`` as an index ``0 <= value < size`` of one of ``size`` ``what``; integral
    floats are accepted, ``1.7`` and ``-1`` are not."""
    value = check_positive_int(name, value, minimum=0)
    if value >= size:
        raise InvalidInputError(f"{name} = {value} is out of range: there are {size} {what} "
                                f"(0..{size - 1})")
    return value


def check_times(name: str, values, *, minimum_points: int = 2):
    """``values`` as a list of finite floats ``>= 0``, strictly increasing, at least
    ``minimum_points`` of them."""
    try:
        times = [float(t) for t in values]
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a sequence of numbers") from None
    if len(times) < minimum_points:
        raise InvalidInputError(f"{name} must have at least {minimum_points} points, got "
                                f"{len(times)}")
    bad = [t for t in times if not math.isfinite(t) or t < 0]
    if bad:
        raise InvalidInputError(f"{name} must hold finite times >= 0, got {bad[0]!r}")
    if any(b <= a for a, b in zip(times, times[1:])):
        raise InvalidInputError(f"{name} must be strictly increasing")
    return times


def check_weights(weights) -> None:
    """Task weights given as numbers: each finite, positive and at most
    ``WEIGHT_LIMIT`` (``None`` and names such as ``"relative"`` pass; their own checks
    come with the targets)."""
    if weights is None or isinstance(weights, str):
        return
    try:
        w = [float(x) for x in weights]
    except (TypeError, ValueError):
        raise InvalidInputError(f"weights must be None, 'relative' or numbers, got "
                                f"{weights!r}") from None
    for i, x in enumerate(w):
        if not (0 < x <= WEIGHT_LIMIT):
            raise InvalidInputError(f"weights[{i}] = {x:g} must be a positive number at most "
                                    f"{WEIGHT_LIMIT:g} (larger weighted costs overflow float64)")
