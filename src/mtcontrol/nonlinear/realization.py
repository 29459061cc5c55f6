"""The network's linear range and the realization that makes it usable.

The fitted network as a nonlinear controller: its linear range, and the realization
that makes the range usable.

A fit fixes only the linearizations ``(-I + D_i W, B, C)``.  They are invariant under a
positive diagonal similarity ``S`` (:meth:`mtcontrol.FitResult.rescaled`), but the
network is not: an input into it moves the pre-activations ``z_i + W dx`` by ``S^-1``
times as much, so the range of disturbances over which the *nonlinear* loop behaves like
its linearization grows with ``S``, and the readout ``C S`` grows with it.

:func:`linear_range` measures, per task, the largest impulse into the plant input at
which the nonlinear loop's plant output stays within ``tol`` of the linearized loop's,
the plant-output peak it produces, and the *dynamic range*: that peak over the plant
output caused by a unit perturbation of the controller state.  A scalar ``S = s``
multiplies the first two by ``s`` and leaves the dynamic range unchanged: it is the
figure of the fit itself, the one rescaling cannot improve.

:func:`realize` is the default realization of ``mtcontrol demo``: the smallest scalar
``s`` (a power of 2, so that the rescaling is exact in float64) for which every task's
linear range covers an impulse whose *desired* loop output peaks at ``output``
(0.05 rad by default) with a margin.  The smallest such ``s`` keeps the readout as well
conditioned as the requirement allows: the plant output caused by rounding the state to
float64 (``rounding_output``) is ``eps |x_eq|`` times the state-perturbation output, and
it grows with ``s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._defaults import DEFAULT_OUTPUT
from .._validation import check_index, check_positive_float, check_positive_int, check_times
from ..exceptions import InvalidInputError
from ..lti import impulse_response, is_hurwitz, time_grid
from ..model.feedback import (
    as_plants,
    check_desired_loops,
    feedback_loop,
    loops,
    positive,
    result_sign,
)
from .sampled import state_digits
from .simulation import nonlinear_impulse_response, pre_activation_peak

__all__ = ["LinearRange", "linear_range", "realize", "DEFAULT_MARGIN"]


#: Factor by which the default realization's linear range exceeds what is required
#: (before rounding the scale up to a power of 2).
DEFAULT_MARGIN = 1.5

_EPS = np.finfo(float).eps


@dataclass
class LinearRange:
    """Per-task linear range of the nonlinear loops (:func:`linear_range`).

    Attributes
    ----------
    impulse : (M,) ndarray
        Largest plant-input impulse at which the nonlinear loop's plant output stays
        within ``tol`` (relative to its peak) of the linearized loop's; 0 for an
        unstable loop.
    output_peak : (M,) ndarray
        Peak plant output of the linearized loop at that impulse.
    dynamic_range : (M,) ndarray
        ``output_peak / state_output``.
    state_output : (M,) ndarray
        Peak plant output of the linearized loop after a unit perturbation of the
        controller state, in its worst coordinate direction.
    error : (M,) ndarray
        Relative deviation at ``impulse``.
    tol : float
    digits : (M,) ndarray
        The significant digits the network's *absolute* state must carry for the loop
        to stay within ``tol`` of its linearization at half of ``impulse``, measured on
        the sampled loop with the state rounded at every step
        (:func:`mtcontrol.nonlinear.sampled.state_digits`; 17: not even float64, ``inf``: an
        unstable loop).  Unchanged by a scalar rescaling.
    """

    impulse: np.ndarray
    output_peak: np.ndarray
    dynamic_range: np.ndarray
    state_output: np.ndarray
    error: np.ndarray
    tol: float
    digits: np.ndarray | None = None

    def rescaled(self, s) -> LinearRange:
        """The linear range of ``result.rescaled(s)``, without simulating.

        The linear range of ``result.rescaled(s)`` for a scalar ``s > 0``, without
        simulating: the nonlinear loop with impulse ``s a`` has exactly ``s`` times the
        plant output of the loop with impulse ``a``, so impulses, peaks and the
        state-perturbation output scale by ``s`` and the dynamic range is unchanged.

        Parameters
        ----------
        s : float
            The scalar scale of :meth:`mtcontrol.FitResult.rescaled`.

        Returns
        -------
        LinearRange
        """
        s = check_positive_float("s", s)
        return LinearRange(self.impulse * s, self.output_peak * s, self.dynamic_range.copy(),
                           self.state_output * s, self.error.copy(), self.tol,
                           None if self.digits is None else self.digits.copy())

    def to_dict(self) -> dict:
        """The figures as lists (JSON-ready)."""
        return {"impulse": self.impulse.tolist(), "output_peak": self.output_peak.tolist(),
                "dynamic_range": self.dynamic_range.tolist(),
                "state_output": self.state_output.tolist(), "error": self.error.tolist(),
                "tol": self.tol,
                "digits": None if self.digits is None else self.digits.tolist()}


def _deviation(plant, result, i, T, y_l, size):
    """``max |y_nonlinear / size - y_linearized| / max |y_linearized|`` (inf if it diverged)."""
    y_n = nonlinear_impulse_response(plant, result.controller, result.bias[i], T, size=size,
                                     x_eq=result.x_eq[i], blowup=1e6).y[0]
    if np.any(np.isnan(y_n)):
        return math.inf
    return float(np.max(np.abs(y_n - y_l)) / np.max(np.abs(y_l)))


def _largest_size(err, a0, tol, tries, ratio):
    """The largest ``a`` with ``err(a) <= tol``, to within the factor ``ratio``.

    The deviation is of second order in the state, so ``err`` grows about linearly in
    ``a``: each step jumps to the size the last measurement predicts (by at most a
    factor 1e3), then the bracket is bisected geometrically.  Returns ``(a, err(a))``,
    ``(0, inf)`` if no size tried qualifies.
    """
    lo, e_lo, hi, a = 0.0, math.inf, math.inf, a0
    for _ in range(tries):
        e = err(a)
        if e <= tol:
            lo, e_lo = a, e
        else:
            hi = a
        if lo > 0 and hi / lo <= ratio:
            break
        if lo > 0 and math.isfinite(hi):
            a = math.sqrt(lo * hi)
        else:
            guess = a * 0.9 * tol / e if 0 < e < math.inf else a * (1e3 if e == 0 else 1e-3)
            a = min(max(guess, a * 1e-3), a * 1e3)
            if math.isfinite(hi) and a >= hi:
                a = math.sqrt(a * hi)
    return lo, e_lo


def _state_output(loop, n_p, T):
    """Peak ``|y(t)|`` of the loop from a unit controller-state perturbation, worst
    coordinate direction, on the grid ``T`` (exact matrix-exponential steps)."""
    A, C = np.asarray(loop.A), np.asarray(loop.C)
    E = scipy.linalg.expm(A * (T[1] - T[0]))
    X = np.zeros((A.shape[0], A.shape[0] - n_p))
    X[n_p:] = np.eye(A.shape[0] - n_p)
    peak = np.abs(C @ X).max(axis=0)
    for _ in range(1, T.size):
        X = E @ X
        peak = np.maximum(peak, np.abs(C @ X).max(axis=0))
    return float(peak.max())


def linear_range(result, plants, *, tol=0.01, T=None, input=0, tries=10, ratio=1.1,
                 excursion=0.01, digits=True, sign=None) -> LinearRange:
    """The largest disturbance each nonlinear loop tolerates as its linearization.

    For task ``i`` the plant ``plants[i]`` runs with the *nonlinear* network of bias
    ``result.bias[i]`` (command ``C x - C x_eq,i``) from rest, an impulse of size
    ``a`` entering the plant input; the loop counts as linear at ``a`` while
    ``max_t |y_nonlinear(t) / a - y_linearized(t)| <= tol max_t |y_linearized(t)|``.
    The search starts at the impulse that moves the pre-activations by ``excursion``
    (:func:`~mtcontrol.nonlinear.simulation.pre_activation_peak`) and brackets the largest such
    ``a`` to within the factor ``ratio``.

    Parameters
    ----------
    result : FitResult
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    tol : float
        Relative deviation allowed (1%).
    T : 1-D array, optional
        Time grid of the impulse responses (default 0 to 10 s in steps of 0.01 s).
    input : int
        Plant input the impulse enters.
    tries : int
        Nonlinear simulations per task at most.
    ratio : float
        Width of the final bracket (> 1).
    excursion : float
        Pre-activation excursion of the first impulse tried.
    digits : bool
        Also measure the digits the absolute state needs (:attr:`LinearRange.digits`).
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    LinearRange

    Examples
    --------
    >>> from mtcontrol import benchmark_plants, benchmark_controllers, fit_closed_loop
    >>> plants = benchmark_plants()
    >>> names = ["pendulum", "bicycle"]
    >>> K = benchmark_controllers(plants)
    >>> r = fit_closed_loop([K[n] for n in names], [plants[n] for n in names], 3,
    ...                     restarts=2, maxiter=100)          # doctest: +SKIP
    >>> linear_range(r, [plants[n] for n in names]).output_peak  # doctest: +SKIP
    """
    result = positive(result, sign)
    tol = check_positive_float("tol", tol)
    if not (isinstance(ratio, (int, float)) and 1 < ratio < math.inf):
        raise InvalidInputError(f"ratio must be a finite number > 1, got {ratio!r}")
    tries = check_positive_int("tries", tries)
    excursion = check_positive_float("excursion", excursion)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    input = check_index("input", input, P[0].B.shape[1], "plant inputs")
    T = time_grid(np.linspace(0.0, 10.0, 1001) if T is None else check_times("T", T))
    M = result.M
    out = {k: np.zeros(M) for k in ("impulse", "output_peak", "state_output")}
    out["error"] = np.full(M, math.inf)
    for i, (_, lin) in enumerate(loops(result, P)):
        n_p = P[i].A.shape[0]
        out["state_output"][i] = _state_output(lin, n_p, T)
        if not is_hurwitz(lin):
            continue
        y_l = impulse_response(lin, T, input=input)[:, 0]
        gain = pre_activation_peak(P[i], result.controller, result.D[i], T, input=input)
        a, e = _largest_size(lambda a, i=i, y_l=y_l: _deviation(P[i], result, i, T, y_l, a),
                             excursion / gain if gain > 0 else 1.0, tol, tries, ratio)
        out["impulse"][i], out["error"][i] = a, e
        out["output_peak"][i] = a * float(np.max(np.abs(y_l)))
    # At half the range's impulse: at the impulse itself the loop is already ``tol``
    # from linear, and no precision brings it back.
    digits = state_digits(result, P, impulses=np.maximum(0.5 * out["impulse"], 1e-300),
                          tol=tol, input=input, t_end=float(T[-1])) if digits else None
    return LinearRange(dynamic_range=out["output_peak"] / out["state_output"], tol=tol,
                       digits=digits, **out)


def realize(result, plants, controllers, *, output=DEFAULT_OUTPUT, margin=DEFAULT_MARGIN,
            tol=0.01, T=None, input=0, ranges=None, sign=None):
    """The default realization: the rescaling that covers a disturbance.

    The default realization: the smallest scalar rescaling that makes every task's
    linear range cover a disturbance of ``output`` in the desired loop.

    With ``a_i`` the impulse at which the desired loop (plant ``i`` with controller
    ``controllers[i]``) peaks at ``output`` and ``r_i`` the current linear range, the
    scale is ``s = 2^ceil(log2(margin max_i a_i / r_i))``.  The linear range scales
    by exactly ``s`` (:meth:`~mtcontrol.FitResult.rescaled`), so every task ends with a
    range of at least ``margin a_i``; a power of 2 makes the rescaling exact in
    float64.  ``s < 1`` (a range larger than needed) shrinks the readout.

    Parameters
    ----------
    result : FitResult
    plants : sequence of control.StateSpace or (A, B, C)
    controllers : sequence of control.StateSpace
        The desired controllers (the targets), one per task.
    output : float
        Plant-output peak (rad) of the desired loop that the range must cover.
    margin : float
        Safety factor (>= 1) on the impulse.
    tol : float
        Relative deviation allowed (:func:`linear_range`).
    T : 1-D array, optional
        Time grid (:func:`linear_range`).
    input : int
        Plant input of the impulses.
    ranges : LinearRange, optional
        :func:`linear_range` of ``result`` when already measured.
    sign : {1, -1}, optional
        The loop convention of the network and of ``controllers`` (default: the one the
        fit recorded, :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    FitResult
        The rescaled result; ``info["realization"]`` records ``scale``, ``output``,
        ``margin``, the linear range before (``linear_range_before``), the impulses
        required (``impulse_required``) and ``rounding_output``, the plant output caused
        by rounding the controller state to float64 in the new realization, per task.

    Raises
    ------
    InvalidInputError
        If a loop is unstable (no rescaling gives it a linear range), or a desired loop
        is (:func:`mtcontrol.model.feedback.check_desired_loops`).

    Examples
    --------
    >>> from mtcontrol import benchmark_plants, benchmark_controllers
    >>> plants = benchmark_plants()                                   # doctest: +SKIP
    >>> K = benchmark_controllers(plants)                             # doctest: +SKIP
    >>> usable = realize(result, list(plants.values()), list(K.values()))  # doctest: +SKIP
    >>> usable.info["realization"]["scale"]                           # doctest: +SKIP
    """
    output = check_positive_float("output", output)
    if not (isinstance(margin, (int, float)) and 1 <= margin < math.inf):
        raise InvalidInputError(f"margin must be a finite number >= 1, got {margin!r}")
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    controllers = list(controllers)
    if len(controllers) != result.M:  # before the linear range, which takes minutes
        raise InvalidInputError(f"need one controller per task: got {len(controllers)} for "
                                f"{result.M} tasks")
    input = check_index("input", input, P[0].B.shape[1], "plant inputs")
    sign = result_sign(result, sign)
    check_desired_loops(P, controllers, sign)
    T = time_grid(np.linspace(0.0, 10.0, 1001) if T is None else check_times("T", T))
    lr = ranges if ranges is not None else linear_range(result, P, tol=tol, T=T, input=input,
                                                        sign=sign)
    bad = [i for i in range(result.M) if not lr.impulse[i] > 0]
    if bad:
        raise InvalidInputError(f"task {bad[0]}: its neural loop is unstable or never within "
                                f"{tol:g} of its linearization; no rescaling helps")
    peaks = np.array([np.max(np.abs(impulse_response(feedback_loop(Pi, K, sign=sign), T,
                                                     input=input)))
                      for Pi, K in zip(P, controllers)])
    required = output / peaks
    s = 2.0 ** math.ceil(math.log2(margin * float(np.max(required / lr.impulse))))
    new = result.rescaled(s)
    scale = np.asarray(new.info["realization_scale"])
    rounding = _EPS * np.max(np.abs(new.x_eq), axis=1) * lr.state_output * s
    new.info["realization"] = {
        "scale": s, "output": output, "margin": margin, "tol": tol,
        "impulse_required": required.tolist(), "linear_range_before": lr.to_dict(),
        "per_neuron_scale": scale.tolist(), "rounding_output": rounding.tolist(),
    }
    return new
