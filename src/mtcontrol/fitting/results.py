"""Result objects of the fits and their persistence as JSON.

:class:`FitResult` (from :func:`mtcontrol.fit` and :func:`mtcontrol.fit_closed_loop`)
and :class:`AdaptResult` (from :func:`mtcontrol.adapt`) share one shape: ``success``,
``status`` and ``message`` mean what they mean in :class:`scipy.optimize.OptimizeResult`
(whether the optimizer met its convergence test, a code, and a sentence), and
``to_dict``/``from_dict``/``save``/``load`` write and read strict JSON
(non-finite numbers as the strings ``"inf"``, ``"-inf"``, ``"nan"``).  Files are
written atomically.

Theorem 1 of the paper turns the stored pre-activations ``z_i = W x_eq,i + d_i`` into
everything else: ``D_i = sigmoid(z_i)``, ``x_eq,i = softplus(z_i)`` and
``d_i = z_i - W x_eq,i`` (:class:`TaskViews`).
"""

from __future__ import annotations

import math
import numbers
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._serialize import as_float, atomic_write_text, dumps, jsonable, read_json
from .._validation import check_index
from ..activation import sigmoid, softplus
from ..exceptions import ConvergenceWarning, InvalidInputError, NotHurwitzError
from ..model.controller import NeuralController
from ..model.discrete import DiscreteController
from ..model.feedback import result_sign
from ..model.iosys import NeuralIOSystem
from ..model.targets import Target, as_plant, as_target, as_targets, h2_norm_squared, to_statespace
from ..objective.reference import evaluate_cost
from ..optimize.drivers import STOP_REASONS

__all__ = ["TaskViews", "PersistentResult", "FitResult", "AdaptResult", "FORMAT_VERSION",
           "STATUS_MESSAGES", "stop_status", "warn_unconverged", "fit_fields", "check_fit_result",
           "adapt_fields", "check_adapt_result", "family_fields", "costs_close",
           "COST_RTOL", "COST_ERROR_FACTOR"]


#: ``status`` codes of the results (:mod:`mtcontrol.fitting.results`).  Files of mtcontrol 0.2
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
    """The fields of a FitResult file, checked.

    The keyword arguments of :class:`~mtcontrol.fitting.results.FitResult` from a file's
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
    """Check a FitResult read back against the mathematics.

    Raise :class:`~mtcontrol.exceptions.InvalidInputError` unless every linearization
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
    """The fields of an AdaptResult file, checked.

    The keyword arguments of :class:`~mtcontrol.fitting.results.AdaptResult` from a file's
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
    """Check an AdaptResult read back against the mathematics.

    Raise :class:`~mtcontrol.exceptions.InvalidInputError` unless ``result``'s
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
    """The fields of a FamilyResult file, checked.

    The fields of a ``mtcontrol.FamilyResult`` file (:mod:`mtcontrol.family`), every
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
    """Whether a stored cost matches its recomputation.

    Within :data:`COST_RTOL` of it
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


#: Version of the JSON formats written by :meth:`FitResult.save` and
#: :meth:`AdaptResult.save`.
FORMAT_VERSION = 1

#: The status of a run that did not converge, by why it stopped
#: (:data:`mtcontrol.optimize.drivers.STOP_REASONS`).
_NOT_CONVERGED = {"maxiter": 1, "stalled": 5, "pruned": 6}


def stop_status(converged, reason=None, nit=0, maxiter=None,
                budget_name="maxiter") -> tuple[int, str]:
    """``(status, message)`` from the optimizer's verdict.

    ``(status, message)`` of a result from the optimizer's verdict on its kept run.

    Parameters
    ----------
    converged : bool
        Whether the run met a convergence test.
    reason : str, optional
        Why it stopped (:attr:`mtcontrol.optimize.drivers.BatchResult.reason`); without it a
        run that did not converge counts as having reached ``maxiter``.
    nit : int
        Its accepted iterations.
    maxiter : int, optional
        The iteration budget (named in the message).
    budget_name : str
        The keyword that sets that budget, as the message names it.

    Returns
    -------
    (int, str)
        A code of :data:`STATUS_MESSAGES` and a sentence that names the cause.
    """
    reason = str(reason) if reason is not None else None
    if converged:
        why = STOP_REASONS.get(reason, STATUS_MESSAGES[0].split(": ", 1)[1])
        return 0, f"converged after {nit} iterations: {why}"
    status = _NOT_CONVERGED.get(reason, 1)
    if status == 1:
        budget = f"{budget_name} = {maxiter}" if maxiter is not None else budget_name
        return 1, (f"not converged: {budget} reached ({nit} steps accepted) before the "
                   "convergence test was met; the result is the best point found, and a "
                   f"larger {budget_name} may lower its cost")
    return status, f"{STATUS_MESSAGES[status]} (after {nit} iterations)"


def warn_unconverged(result, stacklevel: int = 3) -> None:
    """Warn with the result's message unless it converged.

    Issue a :class:`~mtcontrol.exceptions.ConvergenceWarning` with the result's
    message unless its ``status`` is 0 (the fits call it last, so that the warning
    points at their caller).

    Parameters
    ----------
    result : FitResult or AdaptResult
        A fit.
    stacklevel : int
        As for :func:`warnings.warn`, counted from the caller of this function.
    """
    if result.status != 0:
        warnings.warn(f"{type(result).__name__} status {result.status}: {result.message}",
                      ConvergenceWarning, stacklevel=stacklevel)


class TaskViews:
    """Gains, equilibria and biases derived from ``pre_activation`` by Theorem 1.

    For a class with attributes ``controller`` and ``pre_activation`` (``z``):
    ``D = sigmoid(z)``, ``x_eq = softplus(z)``, ``bias = z - W x_eq``.
    """

    @property
    def D(self) -> np.ndarray:
        """The gains ``D = sigmoid(z)``."""
        return sigmoid(self.pre_activation)

    @property
    def x_eq(self) -> np.ndarray:
        """The equilibria ``x_eq = softplus(z)``."""
        return softplus(self.pre_activation)

    @property
    def bias(self) -> np.ndarray:
        """The biases ``d = z - W x_eq``."""
        return self.controller.bias_for_pre_activation(self.pre_activation)[0]

    @property
    def N(self) -> int:
        """The controller order."""
        return self.controller.N


class PersistentResult:
    """``save``/``load`` over ``to_dict``/``from_dict`` and a format name."""

    FORMAT = ""

    def to_dict(self) -> dict:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def save(self, path) -> Path:
        """Write :meth:`to_dict` as strict JSON, atomically (parents created).

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        pathlib.Path
            The file written.
        """
        return atomic_write_text(path, dumps(self.to_dict()))

    @classmethod
    def _from_fields(cls, fields: dict, **extra):
        """The result of checked ``fields``, its network rebuilt from ``W``, ``B``, ``C``."""
        controller = NeuralController(fields.pop("W"), fields.pop("B"), fields.pop("C"))
        return cls(controller=controller, **fields, **extra)

    @classmethod
    def _check_header(cls, data) -> None:
        if not isinstance(data, dict) or data.get("format") != cls.FORMAT:
            if isinstance(data, dict):
                raise InvalidInputError(f"not an {cls.FORMAT} (format is "
                                        f"{data.get('format')!r})")
            hint = " (a targets file?)" if isinstance(data, list) else ""
            raise InvalidInputError(f"not an {cls.FORMAT} but a JSON "
                                    f"{type(data).__name__}{hint}")
        version = data.get("version")
        if type(version) is not int or version != FORMAT_VERSION:  # true == 1 in Python
            raise InvalidInputError(f"unsupported {cls.FORMAT} version {data.get('version')!r} "
                                    f"(this mtcontrol reads version {FORMAT_VERSION})")

    @classmethod
    def load(cls, path):
        """Read a result written by :meth:`save`.

        Errors name the file and the field (:meth:`from_dict` says what is checked).

        Parameters
        ----------
        path : str or os.PathLike
            The file.
        """
        data = read_json(path, cls.FORMAT.split(".")[-1])
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise InvalidInputError(f"{path}: {exc}") from None


@dataclass
class FitResult(TaskViews, PersistentResult):
    """The outcome of a fit.

    The outcome of :func:`mtcontrol.fit` (and of :func:`mtcontrol.fit_closed_loop`).

    Attributes
    ----------
    cost : float
        Weighted multi-task cost ``sum_i w_i ||Sigma_i^D - Sigma_i^L||^2``.
    task_costs : (M,) ndarray
        Unweighted per-task H2 errors (rounding below zero is clipped at 0).
    controller : NeuralController
        The fitted ``W``, ``B``, ``C``.
    pre_activation : (M, N) ndarray
        ``z_i = W x_eq,i + d_i``; ``D = sigmoid(z)``.
    targets : list of Target
    weights : (M,) ndarray
    z_max : float
        The bound on ``|z|`` the fit used (``inf`` for none).
    method : str
    seed : int or None
    success : bool
        Whether the optimizer met its convergence test (``status == 0``).  It says
        nothing of the fit's quality: the costs (and, for a closed-loop fit, the loop
        errors in ``info``) do.
    status : int
        0 converged, 1 ``maxiter`` reached, 2 no stabilizing start (closed-loop fit), 4
        no improvement over the trivial controller ``C = 0``, 5 the search stalled (no
        step decreased the cost), 6 stopped by successive halving; see
        :data:`STATUS_MESSAGES`.  A fit that ends with a status other than 0 issues a
        :class:`~mtcontrol.exceptions.ConvergenceWarning`.
    message : str
    nit : int
        Iterations of the kept run.
    seconds : float
        Wall time of the fit.
    history : list of float
        Best cost after each iteration.
    info : dict
        Method-specific diagnostics (budget, costs of every start, closed-loop figures).
    """

    FORMAT = "mtcontrol.FitResult"

    cost: float
    task_costs: np.ndarray
    controller: NeuralController
    pre_activation: np.ndarray
    targets: list
    weights: np.ndarray
    z_max: float
    method: str
    seed: int | None
    success: bool
    message: str
    nit: int
    seconds: float
    history: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    status: int = 0

    @property
    def M(self) -> int:
        """The number of tasks."""
        return len(self.targets)

    def linearized(self) -> list:
        """The linearizations ``(-I + D_i W, B, C)`` as ``control.StateSpace``."""
        c = self.controller
        return [to_statespace(Target(c.linearized_matrix(Di), c.B, c.C), f"linearized[{i}]")
                for i, Di in enumerate(self.D)]

    def as_init(self) -> dict:
        """The start that :func:`mtcontrol.fit` accepts as ``init``.

        ``W``, ``B``, ``C``
        and ``pre_activation``.
        """
        c = self.controller
        return {"W": c.W, "B": c.B, "C": c.C, "pre_activation": self.pre_activation}

    def rescaled(self, S) -> FitResult:
        """The equivalent controller rescaled by a diagonal ``S``.

        The equivalent controller in the coordinates scaled by a positive diagonal ``S``.

        ``(W, B, C) -> (S^-1 W S, S^-1 B, C S)``; the pre-activations ``z_i``, and with
        them ``D_i`` and ``x_eq,i``, are kept, and the biases follow from Theorem 1
        (``d_i = z_i - S^-1 W S x_eq,i``).  Since ``-I + D_i S^-1 W S =
        S^-1 (-I + D_i W) S``, every linearization, hence every cost and closed loop,
        is unchanged; the nonlinear network is not: an input moves the
        pre-activations ``S^-1`` times as far, so a scalar ``S = s`` multiplies every
        loop's linear range (:func:`mtcontrol.linear_range`) by exactly ``s``, and the
        readout ``C S`` by ``s`` too.

        Parameters
        ----------
        S : float or (N,) array_like
            Positive scale, one for all neurons or one per neuron.

        Returns
        -------
        FitResult
            A copy with the new controller; ``info["realization_scale"]`` holds the
            per-neuron scale accumulated over successive rescalings.

        Examples
        --------
        >>> import numpy as np
        >>> from mtcontrol import fit, random_targets
        >>> r = fit(random_targets(2, 2, seed=0), 2, seed=0, restarts=2, maxiter=50)
        >>> r10 = r.rescaled(10.0)
        >>> bool(np.allclose(r10.controller.C, 10 * r.controller.C))
        True
        """
        s = np.asarray(S, dtype=float)
        if s.ndim == 0:
            s = np.full(self.N, float(s))
        if s.shape != (self.N,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise InvalidInputError(f"S must be a positive finite scalar or {self.N} of them, "
                                    f"got {np.asarray(S).tolist()!r}")
        c = self.controller
        controller = NeuralController(c.W * s[None, :] / s[:, None], c.B / s[:, None],
                                      c.C * s[None, :])
        info = dict(self.info)
        info["realization_scale"] = (np.asarray(info.get("realization_scale", 1.0)) * s).tolist()
        return replace(self, controller=controller, pre_activation=self.pre_activation.copy(),
                       history=list(self.history), info=info)

    def to_nlsys(self, task=0, *, inputs=None, outputs=None, states=None, name=None,
                 sign=None) -> NeuralIOSystem:
        """The fitted network as a ``control.NonlinearIOSystem``.

        The fitted network as a ``control.NonlinearIOSystem`` whose task is a parameter.

        The state is the network's absolute state (start at ``x_eq[task]``), the input
        the plant output ``y`` and the output the command ``u = sign (C x - C x_eq,j)``
        of the active task ``j``: ``x' = -x + Phi(W x + d_j) + B y``.  The parameter
        ``task`` selects ``j``, bias and command offset together, wherever
        python-control passes parameters (``input_output_response``, ``linearize``, an
        interconnection that contains the system); a change of ``task`` with the state
        kept is the paper's bias-only switch (mechanism ``"bias"`` of
        :func:`mtcontrol.simulate_switching`).  The exact Jacobian and linearization
        are :class:`~mtcontrol.model.iosys.NeuralIOSystem`'s.

        Parameters
        ----------
        task : int
            The default task (``params={"task": task}``).
        inputs, outputs, states : list of str, optional
            Signal names (default ``y[i]``, ``u[i]``, ``x[i]``, so that a plant made by
            ``control.ss`` -- inputs ``u[i]``, outputs ``y[i]`` -- connects by name).
        name : str, optional
            The system's name (default ``"neural"``).
        sign : {1, -1}, optional
            The loop convention (default: the one the fit recorded,
            :func:`mtcontrol.model.feedback.result_sign`); the output is the plant input in
            either, so the loop is ``control.feedback(plant, nl, sign=+1)``.

        Returns
        -------
        NeuralIOSystem

        Examples
        --------
        A network for two plants, in closed loop with python-control; after 5 s the
        plant and the task change (``params``), with the network's deviation from
        its equilibrium carried over (mechanism ``"transfer"``):

        >>> import control
        >>> import numpy as np
        >>> import mtcontrol
        >>> plants = mtcontrol.benchmark_plants()
        >>> K = mtcontrol.benchmark_controllers(plants)
        >>> names = ["pendulum", "pendulum_friction"]
        >>> r = mtcontrol.fit_closed_loop([K[n] for n in names],
        ...                               [plants[n] for n in names], 2,
        ...                               restarts=2, maxiter=40,
        ...                               open_loop_maxiter=40)
        >>> nl = r.to_nlsys()             # input y[0], output u[0], states x[i]
        >>> loops = [control.interconnect([control.ss(plants[n], name="plant"), nl],
        ...                               inplist=[], outlist=["y[0]"])
        ...          for n in names]      # connected by signal name
        >>> kick = 1e-3 * np.ravel(plants["pendulum"].B)
        >>> x0 = np.concatenate([kick, r.x_eq[0]])
        >>> T = np.linspace(0, 5, 501)
        >>> first = control.input_output_response(
        ...     loops[0], T, 0, x0, params={"task": 0}, solve_ivp_method="Radau")
        >>> x1 = first.states[:, -1] + np.concatenate([kick, r.x_eq[1] - r.x_eq[0]])
        >>> second = control.input_output_response(
        ...     loops[1], T + 5, 0, x1, params={"task": 1}, solve_ivp_method="Radau")
        >>> bool(np.max(np.abs(second.outputs)) < 2 * np.max(np.abs(first.outputs)))
        True
        """

        task = check_index("task", task, self.M, "tasks")
        return NeuralIOSystem(self.controller, self.bias, self.x_eq, params={"task": task},
                              name=name, inputs=inputs, outputs=outputs, states=states,
                              sign=result_sign(self, sign))

    def discretize(self, dt, *, dtype=np.float32):
        """The network as a sampled controller in a given precision.

        The network as a sampled controller that holds its absolute state in ``dtype``
        (:class:`~mtcontrol.model.discrete.DiscreteController`: RK4 steps with the input held,
        the command offset calibrated on the equilibrium the discrete network holds).

        Parameters
        ----------
        dt : float
            Sample time.
        dtype : {numpy.float32, numpy.float64, numpy.float16}
            State and arithmetic.

        Returns
        -------
        DiscreteController

        Examples
        --------
        >>> import numpy as np
        >>> from mtcontrol import fit, random_targets
        >>> r = fit(random_targets(2, 2, seed=0), 2, seed=0, restarts=2, maxiter=50)
        >>> net = r.discretize(1e-3, dtype=np.float32)
        >>> x = net.step(net.x_eq[0], [0.0], task=0)
        >>> x.dtype == np.float32 and bool(np.all(net.command(x, 0) == 0))
        True
        """
        c = self.controller
        return DiscreteController(c.W, c.B, c.C, self.bias, self.x_eq, dt, dtype)

    @classmethod
    def from_objective(cls, objective, theta, *, method, seed, converged, nit, history,
                       start_time, info=None, reason=None) -> FitResult:
        """The result at a parameter vector of an objective.

        The result at the parameter vector ``theta`` of a
        :class:`~mtcontrol.objective.batched.MultiTaskObjective`.

        Parameters
        ----------
        objective : MultiTaskObjective
            The objective that was minimized.
        theta : (P,) ndarray
            The parameter vector kept.
        method : str
            Name of the fit method.
        seed : int or None
            Seed of the fit.
        converged : bool
            Whether the optimizer met its convergence test.
        nit : int
            Iterations of the kept run.
        history : sequence of float
            Best cost after each iteration.
        start_time : float
            ``time.perf_counter()`` when the fit started.
        info : dict, optional
            Method-specific diagnostics (its ``maxiter`` is named in the message).
        reason : str, optional
            Why the kept run stopped (:attr:`mtcontrol.optimize.drivers.BatchResult.reason`).

        Returns
        -------
        FitResult
        """
        W, B, C, z = objective.unpack(theta)
        # Reported costs come from the accurate path (mtcontrol.h2.h2_error), never from
        # the optimizer's fast one; there an error is negative only within its error
        # estimate of zero (a target the controller matches exactly), and is 0.
        ev = evaluate_cost(W, B, C, sigmoid(z), objective.targets, weights=objective.weights)
        task = np.maximum(ev.task_costs, 0.0)
        cost = float(objective.weights @ task)
        status, message = stop_status(converged, reason, nit, (info or {}).get("maxiter"))
        trivial = float(objective.weights @ [t.h2_squared for t in objective.targets])
        if method != "closed-loop" and not cost < trivial * (1 - 1e-9):
            # C = 0 is a stationary point, so a run can pass the convergence test there
            # (a target with a pole at -1e-12 did, after one iteration): say what it is.
            status, converged = 4, False
            message = f"{STATUS_MESSAGES[4]} (cost {trivial:.6g})"
        return cls(
            cost=float(cost), task_costs=np.asarray(task), controller=NeuralController(W, B, C),
            pre_activation=np.asarray(z),
            targets=[Target(t.A, t.B, t.C) for t in objective.targets],
            weights=objective.weights, z_max=objective.z_max, method=method, seed=seed,
            success=bool(converged), status=status, message=message, nit=int(nit),
            seconds=time.perf_counter() - start_time, history=list(history), info=info or {})

    def __repr__(self) -> str:
        return (f"FitResult(cost={self.cost:.6g}, M={self.M}, N={self.N}, method={self.method!r}, "
                f"success={self.success}, nit={self.nit}, seconds={self.seconds:.2f})")

    def to_dict(self) -> dict:
        """The JSON-ready form written by :meth:`save`.

        Keys: ``format`` (``"mtcontrol.FitResult"``), ``version``, ``cost``,
        ``task_costs``, ``W``, ``B``, ``C``, the pre-activations ``pre_activation``
        (``M`` x ``N``), the derived ``bias`` and ``x_eq``, ``targets`` as ``{A, B, C}``
        objects, ``weights``, ``z_max``, ``method``, ``seed``, ``success``, ``status``,
        ``message``, ``nit``, ``seconds``, ``history`` and ``info``.
        """
        c = self.controller
        return jsonable({
            "format": self.FORMAT, "version": FORMAT_VERSION,
            "cost": float(self.cost), "task_costs": np.asarray(self.task_costs, dtype=float),
            "W": c.W, "B": c.B, "C": c.C,
            "pre_activation": self.pre_activation, "bias": self.bias, "x_eq": self.x_eq,
            "targets": [{"A": t.A, "B": t.B, "C": t.C} for t in self.targets],
            "weights": np.asarray(self.weights, dtype=float), "z_max": float(self.z_max),
            "method": self.method, "seed": self.seed, "success": bool(self.success),
            "status": int(self.status), "message": self.message, "nit": int(self.nit),
            "seconds": float(self.seconds), "history": [float(h) for h in self.history],
            "info": self.info,
        })

    @classmethod
    def from_dict(cls, data: dict) -> FitResult:
        """The inverse of :meth:`to_dict`, trusting nothing.

        Every field is checked for presence, type and shape, then for consistency: every
        linearization must be Hurwitz and ``cost`` and ``task_costs`` must be what the
        stored controller gives (recomputed); errors name the field.

        Parameters
        ----------
        data : dict
            As :meth:`to_dict` writes it.

        Returns
        -------
        FitResult
        """
        cls._check_header(data)
        result = cls._from_fields(fit_fields(data))
        check_fit_result(result)
        return result


@dataclass
class AdaptResult(TaskViews, PersistentResult):
    """The outcome of :func:`mtcontrol.adapt`.

    Attributes
    ----------
    controller : NeuralController
        The controller that was adapted -- the very object of the input result: ``W``,
        ``B`` and ``C`` are not touched.
    target : Target
        The new task.
    pre_activation : (N,) ndarray
        The fitted ``z``; ``D = sigmoid(z)``, ``x_eq = softplus(z)``, ``bias = z - W x_eq``.
    h2_error : float
        ``||Sigma^D - Sigma^L||_H2^2`` at the fitted bias (rounding below zero is
        clipped at 0).
    trivial : float
        ``||Sigma^D||_H2^2``, the error of a zero controller.  The fixed ``C`` does not
        allow a zero output, so beating it is not automatic.
    z_max : float
    success : bool
        Whether the kept run met its convergence test.
    status : int
        0 converged, 1 ``maxiter`` reached, 3 no feasible start, 5 the search stalled, 6
        stopped by successive halving (:data:`STATUS_MESSAGES`).
    message : str
    nit : int
    seconds : float
    info : dict
    """

    FORMAT = "mtcontrol.AdaptResult"

    controller: NeuralController
    target: Target
    pre_activation: np.ndarray
    h2_error: float
    trivial: float
    z_max: float
    success: bool
    message: str
    nit: int
    seconds: float
    info: dict = field(default_factory=dict)
    status: int = 0

    @property
    def beats_trivial(self) -> bool:
        """Whether the error is below that of a zero controller (``trivial``)."""
        return bool(self.h2_error < self.trivial)

    @property
    def relative_error(self) -> float:
        """``h2_error / trivial``."""
        return self.h2_error / self.trivial if self.trivial > 0 else math.inf

    def __repr__(self) -> str:
        return (f"AdaptResult(h2_error={self.h2_error:.6g}, trivial={self.trivial:.6g}, "
                f"N={self.N}, success={self.success})")

    def to_dict(self) -> dict:
        """The JSON-ready form written by :meth:`save`.

        JSON-ready form (format ``mtcontrol.AdaptResult``): the fitted ``pre_activation``
        with ``D``, ``bias`` and ``x_eq``, the errors, the ``target`` and the fixed
        ``W``, ``B``, ``C``, and the optimizer's ``success``, ``status``, ``message``.
        """
        t = self.target
        return jsonable({
            "format": self.FORMAT, "version": FORMAT_VERSION,
            "h2_error": float(self.h2_error), "trivial": float(self.trivial),
            "pre_activation": self.pre_activation, "D": self.D, "bias": self.bias,
            "x_eq": self.x_eq, "target": {"A": t.A, "B": t.B, "C": t.C},
            "W": self.controller.W, "B": self.controller.B, "C": self.controller.C,
            "z_max": float(self.z_max), "success": bool(self.success),
            "status": int(self.status), "message": self.message, "nit": int(self.nit),
            "seconds": float(self.seconds), "info": self.info,
        })

    @classmethod
    def from_dict(cls, data: dict) -> AdaptResult:
        """The inverse of :meth:`to_dict`, trusting nothing.

        Fields are checked as in
        :meth:`FitResult.from_dict` and ``h2_error`` and ``trivial`` are recomputed.

        Parameters
        ----------
        data : dict
            As :meth:`to_dict` writes it.

        Returns
        -------
        AdaptResult
        """
        cls._check_header(data)
        result = cls._from_fields(adapt_fields(data))
        check_adapt_result(result)
        return result

