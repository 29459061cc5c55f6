"""Validation of result files read back by :meth:`mtcontrol.FitResult.from_dict` and
:meth:`mtcontrol.AdaptResult.from_dict`.

A file is trusted only after two kinds of checks, each naming the offending field:
its shape and types (every field present, matrices numeric, finite and of sizes that
fit together), then its consistency with the mathematics: every linearization
``-I + D_i W`` is Hurwitz and the stored costs are what the stored controller gives
(recomputed with the reference solvers of :mod:`mtcontrol.objective`).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ._serialize import as_float
from .activation import sigmoid
from .exceptions import InvalidInputError, NotHurwitzError
from .objective import evaluate_cost
from .targets import as_plant, as_target, as_targets, h2_norm_squared

__all__ = ["fit_fields", "check_fit_result", "adapt_fields", "check_adapt_result",
           "family_fields", "costs_close", "COST_RTOL", "COST_ERROR_FACTOR",
           "STATUS_MESSAGES"]

#: ``status`` codes of the results (:mod:`mtcontrol.results`).  Files of mtcontrol 0.2
#: wrote 1 for "maxiter reached or the line search could not decrease the cost"; those
#: two are 1 and 5 now.
STATUS_MESSAGES = {
    0: "converged: gradient or relative cost decrease below tolerance",
    1: "not converged: maxiter reached before the convergence test was met",
    2: "no start could be brought to a controller that stabilizes every loop",
    3: "no start is feasible (no pre-activation tried makes -I + D W Hurwitz)",
    4: "no improvement over the trivial controller C = 0: the fit stopped at its cost",
    5: "not converged: no step decreased the cost (the search stalled before its "
       "convergence test)",
    6: "not converged: the run was stopped by successive halving",
}

#: Relative tolerance of the recomputed costs.  Files are written from the accurate path
#: (:func:`mtcontrol.h2.h2_error`), which another machine reproduces to its last few
#: digits; the check adds, per cost, a multiple of the recomputation's own error
#: estimate (which grows with the conditioning of the stored controller), so a cost far
#: smaller than the terms it is the difference of is judged by what can be resolved.
COST_RTOL = 1e-6

#: How many times its error estimate a recomputed cost may be off.
COST_ERROR_FACTOR = 10.0


def _get(data, name):
    if name not in data:
        raise InvalidInputError(f"field {name!r} is missing")
    return data[name]


def _entry(v, allow_nan) -> bool:
    if isinstance(v, str):  # how non-finite numbers are written (mtcontrol._serialize)
        return allow_nan and v in ("nan", "inf", "-inf")
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def _matrix(data, name, shape=None, *, ndim=2, allow_nan=False):
    value = _get(data, name)
    try:
        arr = np.array(value, dtype=object) if isinstance(value, list) else None
    except ValueError:  # ragged
        arr = None
    if arr is None or arr.ndim != ndim or arr.size == 0 or not all(
            _entry(v, allow_nan) for v in arr.flat):
        raise InvalidInputError(f"field {name!r} must be a {ndim}-D list of numbers"
                                + (f" of shape {shape}" if shape else ""))
    arr = np.array([as_float(v, f"field {name!r}") for v in arr.flat]).reshape(arr.shape)
    if shape is not None and arr.shape != shape:
        raise InvalidInputError(f"field {name!r} has shape {arr.shape}, expected {shape}")
    if not allow_nan and not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"field {name!r} has non-finite entries")
    return arr


def _number(data, name, *, minimum=None, finite=True):
    value = as_float(_get(data, name), f"field {name!r}")
    if (finite and not math.isfinite(value)) or (minimum is not None and value < minimum):
        what = "a finite number" if finite else "a number"
        raise InvalidInputError(f"field {name!r} must be {what}"
                                + (f" >= {minimum}" if minimum is not None else "")
                                + f", got {value!r}")
    return value


def _int(data, name, minimum=0):
    value = _get(data, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise InvalidInputError(f"field {name!r} must be an integer >= {minimum}, "
                                f"got {value!r}")
    return value


def _bool(data, name):
    value = _get(data, name)
    if not isinstance(value, bool):
        raise InvalidInputError(f"field {name!r} must be true or false, got {value!r}")
    return value


def _str(data, name):
    value = _get(data, name)
    if not isinstance(value, str):
        raise InvalidInputError(f"field {name!r} must be a string, got {value!r}")
    return value


def _z_max(data):
    # Version-1 files of mtcontrol 0.1.0 wrote null for "no bound".
    if data.get("z_max") is None:
        return math.inf
    value = as_float(data["z_max"], "field 'z_max'")
    if not value > 0:
        raise InvalidInputError(f"field 'z_max' must be positive (or \"inf\"), got {value!r}")
    return value


def _status(data):
    """The ``status`` code (from ``success`` in files without one), checked against
    :data:`STATUS_MESSAGES` and against ``success`` (true exactly for status 0)."""
    success = _bool(data, "success")
    if "status" not in data:
        return 0 if success else 1
    status = _int(data, "status")
    if status not in STATUS_MESSAGES:
        raise InvalidInputError(f"field 'status' = {status} is not a status code "
                                f"({', '.join(map(str, STATUS_MESSAGES))})")
    if success != (status == 0):
        raise InvalidInputError(f"field 'success' = {str(success).lower()} contradicts field "
                                f"'status' = {status} (success is true exactly for status 0)")
    return status


def _controller_fields(data):
    W = _matrix(data, "W")
    N = W.shape[0]
    if W.shape != (N, N):
        raise InvalidInputError(f"field 'W' must be square, got shape {W.shape}")
    B = _matrix(data, "B")
    C = _matrix(data, "C")
    if B.shape[0] != N:
        raise InvalidInputError(f"field 'B' has {B.shape[0]} rows but W is {N}x{N}")
    if C.shape[1] != N:
        raise InvalidInputError(f"field 'C' has {C.shape[1]} columns but W is {N}x{N}")
    return W, B, C


def _check_z(z, z_max):
    if np.any(np.abs(z[np.isfinite(z)]) > z_max):
        raise InvalidInputError(f"field 'pre_activation' has entries beyond z_max = {z_max:g}")


def fit_fields(data) -> dict:
    """The keyword arguments of :class:`~mtcontrol.results.FitResult` from a file's
    dictionary, every field checked for presence, type and shape.

    Parameters
    ----------
    data : dict
        The parsed JSON of a ``mtcontrol.FitResult`` file (header already checked).

    Returns
    -------
    dict
        ``cost``, ``task_costs``, ``W``, ``B``, ``C``, ``pre_activation``, ``targets``,
        ``weights`` and the scalar fields.
    """
    W, B, C = _controller_fields(data)
    N = W.shape[0]
    raw = _get(data, "targets")
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        raise InvalidInputError("field 'targets' must be a nonempty list of {A, B, C} objects")
    try:
        targets = as_targets(raw)
    except InvalidInputError as exc:
        raise InvalidInputError(f"field 'targets': {exc}") from None
    M = len(targets)
    if (targets[0].m, targets[0].p) != (B.shape[1], C.shape[0]):
        raise InvalidInputError(f"fields 'B', 'C' have {B.shape[1]} inputs and {C.shape[0]} "
                                f"outputs but the targets {targets[0].m} and {targets[0].p}")
    z_max = _z_max(data)
    z = _matrix(data, "pre_activation", (M, N))
    _check_z(z, z_max)
    weights = _matrix(data, "weights", (M,), ndim=1)
    if np.any(weights <= 0):
        raise InvalidInputError("field 'weights' must be positive")
    costs = _get(data, "task_costs")
    if not isinstance(costs, list) or len(costs) != M:
        raise InvalidInputError(f"field 'task_costs' must be a list of M = {M} numbers")
    task_costs = np.array([_number({"task_costs": c}, "task_costs") for c in costs])
    seed = data.get("seed")
    if seed is not None:
        seed = _int(data, "seed")
    history = data.get("history", [])
    if not isinstance(history, list):
        raise InvalidInputError("field 'history' must be a list of numbers")
    info = data.get("info", {})
    if not isinstance(info, dict):
        raise InvalidInputError("field 'info' must be an object")
    sign = info.get("sign", 1)
    if isinstance(sign, bool) or sign not in (1, -1):
        raise InvalidInputError(f"field 'info'['sign'] (the loop convention of a closed-loop "
                                f"fit) must be 1 or -1, got {sign!r}")
    return dict(
        cost=_number(data, "cost"), task_costs=task_costs, W=W, B=B, C=C,
        pre_activation=z, targets=targets, weights=weights, z_max=z_max,
        method=_str(data, "method"), seed=seed, success=_bool(data, "success"),
        status=_status(data), message=_str(data, "message"), nit=_int(data, "nit"),
        seconds=_number(data, "seconds", minimum=0),
        history=[as_float(h, "field 'history'") for h in history], info=dict(info))


def _recomputed(W, B, C, z, targets, weights=None):
    try:
        return evaluate_cost(W, B, C, sigmoid(np.atleast_2d(z)), targets, weights=weights)
    except NotHurwitzError as exc:
        raise InvalidInputError(f"fields 'W', 'pre_activation': {exc}; not a result of a "
                                "fit") from None


def _close(stored, computed, accuracy):
    return abs(stored - computed) <= (COST_RTOL * abs(computed) + COST_ERROR_FACTOR * accuracy
                                      + 1e-300)


def _mismatch(field, stored, computed, what):
    return InvalidInputError(f"field {field} = {float(stored):.10g} does not match {what} "
                             f"of the stored controller ({float(computed):.10g})")


def check_fit_result(result) -> None:
    """Raise :class:`~mtcontrol.exceptions.InvalidInputError` unless every linearization
    of ``result`` is Hurwitz and its ``cost`` and ``task_costs`` are what its controller
    gives (recomputed on the accurate path, within :data:`COST_RTOL` and
    :data:`COST_ERROR_FACTOR` times the recomputation's error estimate).

    Parameters
    ----------
    result : FitResult
    """
    c = result.controller
    ev = _recomputed(c.W, c.B, c.C, result.pre_activation, result.targets, result.weights)
    clipped = np.maximum(ev.task_costs, 0)
    for i, (stored, computed, acc) in enumerate(zip(result.task_costs, clipped,
                                                    ev.task_accuracy)):
        if not _close(stored, computed, acc):
            raise _mismatch(f"'task_costs'[{i}]", stored, computed, "the H2 error")
    weighted = float(result.weights @ clipped)
    if not _close(result.cost, weighted, float(result.weights @ ev.task_accuracy)):
        raise _mismatch("'cost'", result.cost, weighted, "the cost")


def adapt_fields(data) -> dict:
    """The keyword arguments of :class:`~mtcontrol.results.AdaptResult` from a file's
    dictionary (see :func:`fit_fields`).

    Parameters
    ----------
    data : dict
        The parsed JSON of a ``mtcontrol.AdaptResult`` file (header already checked).

    Returns
    -------
    dict
    """
    W, B, C = _controller_fields(data)
    raw = _get(data, "target")
    if not isinstance(raw, dict):
        raise InvalidInputError("field 'target' must be an {A, B, C} object")
    try:
        target = as_target(raw, "field 'target'")
    except InvalidInputError as exc:
        raise InvalidInputError(str(exc)) from None
    status = _status(data)
    # A search with no feasible start (status 3) stores NaN pre-activations and an
    # infinite error.
    z = _matrix(data, "pre_activation", (W.shape[0],), ndim=1, allow_nan=status == 3)
    z_max = _z_max(data)
    _check_z(z, z_max)
    info = data.get("info", {})
    if not isinstance(info, dict):
        raise InvalidInputError("field 'info' must be an object")
    return dict(W=W, B=B, C=C, target=target, pre_activation=z,
                h2_error=_number(data, "h2_error", finite=status != 3),
                trivial=_number(data, "trivial", minimum=0), z_max=z_max,
                success=_bool(data, "success"), status=status,
                message=_str(data, "message"), nit=_int(data, "nit"),
                seconds=_number(data, "seconds", minimum=0), info=dict(info))


def check_adapt_result(result) -> None:
    """Raise :class:`~mtcontrol.exceptions.InvalidInputError` unless ``result``'s
    ``trivial`` and ``h2_error`` are those of its target and fixed controller (and its
    linearization is Hurwitz).

    Parameters
    ----------
    result : AdaptResult
    """
    trivial = h2_norm_squared(result.target)
    if not _close(result.trivial, trivial, 0.0):
        raise InvalidInputError(f"field 'trivial' = {float(result.trivial):.10g} is not the "
                                f"squared H2 norm of the target ({trivial:.10g})")
    if result.status == 3:
        return
    c = result.controller
    ev = _recomputed(c.W, c.B, c.C, result.pre_activation, [result.target])
    error = max(float(ev.cost), 0.0)
    if not _close(result.h2_error, error, float(ev.task_accuracy[0])):
        raise _mismatch("'h2_error'", result.h2_error, error, "the H2 error")


def _systems(data, name, count, reader):
    raw = _get(data, name)
    if not isinstance(raw, list) or len(raw) != count or not all(
            isinstance(t, dict) for t in raw):
        raise InvalidInputError(f"field {name!r} must be a list of {count} {{A, B, C}} objects")
    try:
        return [reader(t, f"field {name!r}[{i}]") for i, t in enumerate(raw)]
    except InvalidInputError as exc:
        raise InvalidInputError(str(exc)) from None


def _parameters(data, name, count=None):
    values = _matrix(data, name, None if count is None else (count,), ndim=1)
    if np.any(np.diff(values) <= 0):
        raise InvalidInputError(f"field {name!r} must be strictly increasing")
    return values


def family_fields(data) -> dict:
    """The fields of a ``mtcontrol.FamilyResult`` file (:mod:`mtcontrol.family`), every
    one checked for presence, type and shape (see :func:`fit_fields`).

    Parameters
    ----------
    data : dict
        The parsed JSON (header already checked).

    Returns
    -------
    dict
        ``W``, ``B``, ``C``, ``schedule`` (``kind``, ``lo``, ``hi``), ``coefficients``,
        ``z_max``, ``thetas``, ``targets``, ``plants``, ``weights``, ``loop_errors``,
        ``collocation``, ``collocation_plants`` and the scalar fields.
    """
    W, B, C = _controller_fields(data)
    N, m, p = W.shape[0], B.shape[1], C.shape[0]
    schedule = _get(data, "schedule")
    if not isinstance(schedule, dict):
        raise InvalidInputError("field 'schedule' must be an object {kind, lo, hi}")
    schedule = {"kind": _str(schedule, "kind"), "lo": _number(schedule, "lo"),
                "hi": _number(schedule, "hi")}
    thetas = _parameters(data, "thetas")
    M = thetas.size
    targets = _systems(data, "targets", M, as_target)
    plants = _systems(data, "plants", M, as_plant)
    for i, (t, P) in enumerate(zip(targets, plants)):
        if (t.m, t.p) != (m, p) or P.C.shape[0] != m or P.B.shape[1] != p:
            raise InvalidInputError(f"fields 'targets'[{i}], 'plants'[{i}] do not fit a "
                                    f"controller with {m} inputs and {p} outputs")
    z_max = _z_max(data)
    coefficients = _matrix(data, "coefficients")
    if coefficients.shape[1] != N:
        raise InvalidInputError(f"field 'coefficients' has {coefficients.shape[1]} columns "
                                f"but W is {N}x{N}")
    weights = _matrix(data, "weights", (M,), ndim=1)
    if np.any(weights <= 0):
        raise InvalidInputError("field 'weights' must be positive")
    loop_errors = _matrix(data, "loop_errors", (M,), ndim=1, allow_nan=True)
    if np.any(np.isnan(loop_errors)) or np.any(loop_errors < 0):
        raise InvalidInputError("field 'loop_errors' must hold numbers >= 0 (or \"inf\")")
    collocation = np.array([], dtype=float)
    if _get(data, "collocation") != []:
        collocation = _parameters(data, "collocation")
    collocation_plants = _systems(data, "collocation_plants", collocation.size, as_plant)
    seed = data.get("seed")
    if seed is not None:
        seed = _int(data, "seed")
    history = data.get("history", [])
    if not isinstance(history, list):
        raise InvalidInputError("field 'history' must be a list of numbers")
    info = data.get("info", {})
    if not isinstance(info, dict):
        raise InvalidInputError("field 'info' must be an object")
    return dict(
        W=W, B=B, C=C, schedule=schedule, coefficients=coefficients, z_max=z_max,
        thetas=thetas, targets=targets, plants=plants, weights=weights,
        loop_errors=loop_errors, collocation=collocation,
        collocation_plants=collocation_plants, seed=seed, success=_bool(data, "success"),
        status=_status(data), message=_str(data, "message"), nit=_int(data, "nit"),
        seconds=_number(data, "seconds", minimum=0),
        history=[as_float(h, "field 'history'") for h in history], info=dict(info))


def costs_close(stored, computed, accuracy) -> bool:
    """Whether a stored cost matches its recomputation: within :data:`COST_RTOL` of it
    plus :data:`COST_ERROR_FACTOR` times the recomputation's error estimate ``accuracy``.

    Parameters
    ----------
    stored, computed, accuracy : float
        The stored value, the recomputed one and its error estimate.

    Returns
    -------
    bool
    """
    return _close(stored, computed, accuracy)
