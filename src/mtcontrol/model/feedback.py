"""Closed loops of plants with linear and with linearized neural controllers.

Conventions (the paper's Fig. 2): a plant ``(A_p, B_p, C_p)`` and a controller
``(A_K, B_K, C_K)`` are interconnected as::

    x_p' = A_p x_p + B_p u,   y = C_p x_p,   u = C_K x_K + w,   x_K' = A_K x_K + B_K y,

so the loop is ``A_cl = [[A_p, B_p C_K], [B_K C_p, A_K]]``, ``B_cl = [B_p; 0]``,
``C_cl = [C_p, 0]``: an impulse enters the plant input through ``w`` and the plant
output ``y`` is observed.  That is ``control.feedback(plant, controller, sign=+1)``;
python-control's own default is ``sign=-1``, ``u = -C_K x_K + w``, for which its
controllers (an LQG's ``+K x_hat``) are written.  Every function that closes loops takes
``sign=`` (``+1`` or ``-1``) and turns ``sign=-1`` into this module's convention at
its entry, by negating the controllers' output matrices (:func:`signed`,
:func:`positive`); a closed-loop fit records its convention (``info["sign"]``), and
the loops of its result are closed with it.

Used as a controller, the neural controller's command is its output relative to its
equilibrium output, ``u = C x - C x_eq + w``; its linearization ``(-I + D_i W, B, C)``
gives the *linearized neural loop* and the network itself the *nonlinear neural
loop*.

This module builds the loops (:func:`feedback_loop`, :func:`neural_loop`, :func:`loops`)
and judges them (:func:`loop_errors`, :func:`check_desired_loops`); their poles are
:func:`mtcontrol.lti.poles`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import NamedTuple

import control
import numpy as np
import scipy.linalg

from .._validation import check_sign, convention
from ..exceptions import InvalidInputError
from ..h2 import gramian, h2_error
from ..lti import hurwitz, is_hurwitz, spectral_abscissa
from .controller import NeuralController
from .targets import Plant, Target, as_plant

__all__ = ["as_plants", "as_controller", "loop_matrices", "feedback_loop", "neural_loop",
           "loops", "LoopPair", "loop_errors", "dynamic_range_estimate", "conditioning", "signed",
           "result_sign", "positive", "with_sign", "check_desired_loops", "LINEAR_EXCURSION",
           "ACCURACY"]


def as_plants(plants, M=None, *, m=None, p=None) -> list[Plant]:
    """Validate a sequence of plants (a dict is taken in its order).

    Parameters
    ----------
    plants : sequence or dict of control.StateSpace or (A, B, C)
    M : int, optional
        Required number of plants (one per target).
    m, p : int, optional
        The controller's input and output sizes: each plant must have ``m`` outputs and
        ``p`` inputs.
    """
    if isinstance(plants, dict):
        plants = list(plants.values())
    if isinstance(plants, (control.StateSpace, Target)):
        plants = [plants]
    items = list(plants)
    if M is not None and len(items) != M:
        raise InvalidInputError(
            f"need one plant per target: got {len(items)} plants for {M} targets")
    out = [as_plant(P, f"plant {i}") for i, P in enumerate(items)]
    for i, P in enumerate(out):
        if m is not None and P.C.shape[0] != m:
            raise InvalidInputError(f"plant {i} has {P.C.shape[0]} outputs but the controller has "
                             f"{m} inputs")
        if p is not None and P.B.shape[1] != p:
            raise InvalidInputError(f"plant {i} has {P.B.shape[1]} inputs but the controller has "
                             f"{p} outputs")
    return out


def loop_matrices(plant: Plant, A_K, B_K, C_K):
    """``(A_cl, B_cl, C_cl)`` of a plant in loop with a controller.

    ``(A_cl, B_cl, C_cl)`` of the loop of ``plant`` with the controller
    ``(A_K, B_K, C_K)`` (the module's conventions; no validation).
    """
    A_p, B_p, C_p = plant
    n_K = A_K.shape[0]
    A = np.block([[A_p, B_p @ C_K], [B_K @ C_p, A_K]])
    B = np.vstack([B_p, np.zeros((n_K, B_p.shape[1]))])
    C = np.hstack([C_p, np.zeros((C_p.shape[0], n_K))])
    return A, B, C


def feedback_loop(plant, controller, name=None, *, sign=1) -> control.StateSpace:
    """The loop of Figure 2 with a linear controller.

    The loop of Figure 2: plant and linear controller, impulse in ``w``, output ``y``.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
        The plant.
    controller : control.StateSpace, Target or (A_K, B_K, C_K)
        Strictly proper; its input is the plant output, its output (times ``sign``)
        the plant input.
    name : str, optional
        Name of the returned system.
    sign : {1, -1}
        The loop convention ``u = sign K(s) y + w`` (module docstring).

    Returns
    -------
    control.StateSpace
        States ``[x_p; x_K]``, input ``w``, output ``y``; equal to
        ``control.feedback(plant, controller, sign=sign)``.

    Examples
    --------
    >>> import control
    >>> P = control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0)   # double integrator
    >>> K = control.ss(-10, 1, 10, 0)        # a lag, for python-control's sign=-1
    >>> loop = feedback_loop(P, K, sign=-1)
    >>> bool(max(control.poles(loop).real) < 0)
    True
    """
    P = as_plant(plant)
    A_K, B_K, C_K = signed(controller, sign)
    if B_K.shape[1] != P.C.shape[0] or C_K.shape[0] != P.B.shape[1]:
        raise InvalidInputError(f"controller with {B_K.shape[1]} inputs and {C_K.shape[0]} outputs "
                         f"does not fit a plant with {P.B.shape[1]} inputs and "
                         f"{P.C.shape[0]} outputs")
    A, B, C = loop_matrices(P, A_K, B_K, C_K)
    return control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])), name=name)


def as_controller(controller):
    """``(A, B, C)`` of a strictly proper controller.

    Stable or not (a StateSpace, a
    tuple, or anything with ``A``, ``B``, ``C`` attributes, such as a prepared target).
    """
    if isinstance(controller, Target):
        return controller
    if not isinstance(controller, (control.StateSpace, tuple, list)) and all(
            hasattr(controller, k) for k in "ABC"):
        controller = (controller.A, controller.B, controller.C)
    return as_plant(controller, "controller")


def signed(controller, sign) -> Target:
    """The controller ``(A, B, sign C)``, for this module's convention.

    The controller ``(A, B, sign C)``: what closes the loop in this module's
    convention for a controller meant for ``sign`` (:func:`as_controller` first).

    Parameters
    ----------
    controller : control.StateSpace, Target or (A, B, C)
        The controller.
    sign : {1, -1}
        Its loop convention.

    Returns
    -------
    Target
    """
    A, B, C = as_controller(controller)
    return Target(A, B, C) if check_sign(sign) == 1 else Target(A, B, -C)


def result_sign(result, sign=None) -> int:
    """The loop convention of a result.

    The convention in which the loops of ``result`` are closed: ``sign`` if given,
    else the one its fit recorded (``info["sign"]``, written by
    :func:`mtcontrol.fit_closed_loop`), else ``+1``.

    Parameters
    ----------
    result : FitResult
        A fit.
    sign : {1, -1}, optional
        The convention asked for; it must agree with a recorded one.

    Returns
    -------
    int

    Raises
    ------
    InvalidInputError
        If ``sign`` contradicts the convention the result was fitted for.
    """
    recorded = result.info.get("sign") if isinstance(getattr(result, "info", None), dict) \
        else None
    if recorded is not None:
        recorded = check_sign(recorded, "info['sign']")
    if sign is None:
        return 1 if recorded is None else recorded
    sign = check_sign(sign)
    if recorded is not None and sign != recorded:
        raise InvalidInputError(f"the result was fitted for loops with {convention(recorded)}, "
                                f"not {convention(sign)}: leave sign out, or pass "
                                f"sign={recorded:+d}")
    return sign


def positive(result, sign=None):
    """A result in this module's loop convention.

    ``result`` in this module's convention: for a result whose loops are closed with
    ``sign = -1`` (:func:`result_sign`), a copy with the output matrices of the network
    and of the targets negated (every cost is unchanged) that records ``sign = +1``;
    otherwise ``result`` itself.

    Parameters
    ----------
    result : FitResult
        A fit.
    sign : {1, -1}, optional
        See :func:`result_sign`.

    Returns
    -------
    FitResult
    """
    return result if result_sign(result, sign) == 1 else _negated(result, 1)


def with_sign(result, sign):
    """The inverse of :func:`positive`.

    A result in this module's convention expressed
    for loops closed with ``sign`` (output matrices negated for ``-1``), which it records
    (``info["sign"]``).

    Parameters
    ----------
    result : FitResult
        A fit whose loops are closed with ``+1``.
    sign : {1, -1}
        The convention to express it in.

    Returns
    -------
    FitResult
    """
    if check_sign(sign) == 1:
        return replace(result, info={**result.info, "sign": 1})
    if result_sign(result) != 1:
        raise InvalidInputError("with_sign takes a result whose loops are closed with +1")
    return _negated(result, -1)


def _negated(result, recorded):
    """``result`` with the output matrices of the network and the targets negated."""
    c = result.controller
    return replace(result, controller=NeuralController(c.W, c.B, -c.C),
                   targets=[Target(t.A, t.B, -t.C) for t in result.targets],
                   info={**result.info, "sign": recorded})


def check_desired_loops(plants, controllers, sign=1) -> None:
    """Raise unless every desired loop is stable.

    Raise unless every desired loop (plant ``i`` with controller ``i``, closed with
    ``sign``) is stable; the error says which convention was in force and whether the
    other one makes the loop stable.

    Parameters
    ----------
    plants : sequence of Plant
        Validated plants (:func:`as_plants`).
    controllers : sequence of control.StateSpace, Target or (A, B, C)
        One controller per plant.
    sign : {1, -1}
        The loop convention.

    Raises
    ------
    InvalidInputError
        Naming the first unstable loop.
    """
    sign = check_sign(sign)
    for i, (P, K) in enumerate(zip(plants, controllers)):
        A, B, C = signed(K, sign)
        alpha = _abscissa(loop_matrices(P, A, B, C)[0])
        if hurwitz(alpha):
            continue
        other = _abscissa(loop_matrices(P, A, B, -C)[0])
        hint = (f"; with {convention(-sign)} it is stable (largest pole real part "
                f"{other:.4g}): pass sign={-sign:+d}, or negate the controller's output "
                "matrix" if other < 0 else
                f"; with sign={-sign:+d} it is unstable too: controller {i} does not "
                f"stabilize plant {i}")
        raise InvalidInputError(f"desired loop {i} (plant {i} with controller {i}) is unstable "
                                f"with {convention(sign)}: largest pole real part "
                                f"{alpha:.4g}{hint}")


def _abscissa(A) -> float:
    return float(np.linalg.eigvals(A).real.max())


def neural_loop(plant, neural: NeuralController, d=None, *, D=None,
                name=None, sign=1) -> control.StateSpace:
    """The linearized neural loop: the plant with ``(-I + D W, B, C)``.

    Give either the bias ``d`` (the equilibrium is solved for, and ``D`` follows from
    it) or the gains ``D`` directly.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
        The plant.
    neural : NeuralController
        The network.
    d : (N,) array_like, optional
        Bias of the task.
    D : (N,) array_like, optional
        Gains of the task, instead of ``d``.
    name : str, optional
        Name of the returned system.
    sign : {1, -1}
        The loop convention (:func:`feedback_loop`).

    Returns
    -------
    control.StateSpace
        As :func:`feedback_loop`.
    """
    if (d is None) == (D is None):
        raise InvalidInputError("give exactly one of the bias d and the gains D")
    if D is None:
        D = neural.gains(d)
    A_L = neural.linearized_matrix(D)
    return feedback_loop(plant, Target(A_L, neural.B, neural.C), name=name, sign=sign)


class LoopPair(NamedTuple):
    """One task's two closed loops (:func:`loops`), a named tuple.

    Attributes
    ----------
    desired : control.StateSpace
        The plant with the task's desired controller.
    neural : control.StateSpace
        The plant with the linearized network of the task.
    """

    desired: control.StateSpace
    neural: control.StateSpace


def loops(result, plants, *, sign=None) -> list:
    """The desired and the linearized neural loop of every task of a fit.

    Parameters
    ----------
    result : FitResult
        A fit (:class:`~mtcontrol.fitting.results.FitResult`); its targets are the
        desired controllers.
    plants : sequence or dict of control.StateSpace or (A, B, C)
        One plant per task.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded, :func:`result_sign`).

    Returns
    -------
    list of LoopPair
        Per task ``(desired, neural)``: ``for desired, neural in loops(...)`` or
        ``[pair.neural for pair in loops(...)]``.
    """
    sign = result_sign(result, sign)
    plants = as_plants(plants, result.M)
    c = result.controller
    out = []
    for i, (P, t) in enumerate(zip(plants, result.targets)):
        out.append(LoopPair(feedback_loop(P, t, name=f"desired_loop[{i}]", sign=sign),
                            neural_loop(P, c, D=result.D[i], name=f"neural_loop[{i}]",
                                        sign=sign)))
    return out


def loop_errors(result, plants, *, sign=None) -> dict:
    """Per-loop closed-loop diagnostics of a fit.

    For every task: the squared H2 distance between the desired loop (plant with
    target) and the linearized neural loop, its ratio to the desired loop's squared
    norm, and the largest pole real part of the neural loop.  Unlike
    :class:`ClosedLoopObjective`, each loop is judged on its own: an unstable loop gets
    an infinite error without hiding the others.

    Parameters
    ----------
    result : FitResult
        A fit; its targets are the desired controllers.
    plants : sequence or dict of control.StateSpace or (A, B, C)
        One plant per task.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded, :func:`result_sign`).

    Returns
    -------
    dict
        ``errors``, ``relative_errors``, ``abscissa`` (lists, one per task), ``stable``
        (all loops stable).

    Raises
    ------
    InvalidInputError
        If a desired loop is unstable (:func:`check_desired_loops`).
    """
    sign = result_sign(result, sign)
    check_desired_loops(as_plants(plants, result.M), result.targets, sign)
    errors, relative, abscissa = [], [], []
    for desired, neural in loops(result, plants, sign=sign):
        alpha = spectral_abscissa(neural)
        abscissa.append(alpha)
        first = gramian(*(np.asarray(M, dtype=float) for M in (desired.A, desired.B, desired.C)))
        if not hurwitz(alpha):
            errors.append(np.inf)
            relative.append(np.inf)
            continue
        # Accurate on any realization (a rescaled network gives badly scaled loops).
        e = h2_error(first, *(np.asarray(M, dtype=float) for M in (neural.A, neural.B, neural.C)))
        errors.append(max(e.value, 0.0))
        relative.append(max(e.value, 0.0) / first.h2)
    return {"errors": errors, "relative_errors": relative, "abscissa": abscissa,
            "stable": bool(np.all(hurwitz(abscissa)))}


def _loop_peaks(plant, neural: NeuralController, D, T, sign=1):
    """Peaks of the linearized loop over the uniform grid ``T``: of the plant output
    ``y`` and the pre-activation excursion ``|W dx|`` per unit plant-input impulse, and
    of ``y`` per unit perturbation of each controller state (N,); None if unstable."""
    loop = neural_loop(plant, neural, D=np.asarray(D, dtype=float), sign=sign)
    A, B, C = (np.asarray(M, dtype=float) for M in (loop.A, loop.B, loop.C))
    if not is_hurwitz(loop):
        return None
    n_p, N = A.shape[0] - neural.N, neural.N
    E = scipy.linalg.expm(A * (T[1] - T[0]))
    X = np.hstack([B[:, :1], np.vstack([np.zeros((n_p, N)), np.eye(N)])])
    y, z, y_state = np.max(np.abs(C @ X[:, :1])), 0.0, np.max(np.abs(C @ X[:, 1:]), axis=0)
    for _ in range(1, len(T)):
        X = E @ X
        y = max(y, float(np.max(np.abs(C @ X[:, :1]))))
        z = max(z, float(np.max(np.abs(neural.W @ X[n_p:, :1]))))
        y_state = np.maximum(y_state, np.max(np.abs(C @ X[:, 1:]), axis=0))
    return y, z, y_state


def dynamic_range_estimate(plant, neural: NeuralController, D, T, *, sign=1) -> float:
    """A linear estimate of a loop's dynamic range.

    A linear estimate of a loop's dynamic range (:func:`mtcontrol.linear_range`).

    The linear range ends where the pre-activation excursion ``max_h |(W dx)_h|`` reaches
    a few 1e-3 (the measured 1% point on the Fig. 2 fits), so the dynamic range is about
    that excursion times ``peak |y| / (peak |W dx| * peak |y_state|)`` of the linearized
    loop, per unit impulse (``y``, ``W dx``) and per unit controller-state perturbation
    in the worst coordinate (``y_state``).  This returns the ratio; like the dynamic
    range it does not change under a scalar rescaling.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
        The plant.
    neural : NeuralController
        The network.
    D : (N,) array_like
        The task's gains.
    T : 1-D array
        Uniform time grid of the responses.
    sign : {1, -1}
        The loop convention (:func:`feedback_loop`).

    Returns
    -------
    float
        0 for an unstable loop.

    Examples
    --------
    >>> import numpy as np
    >>> from mtcontrol import NeuralController, benchmark_controllers, benchmark_plants
    >>> K = benchmark_controllers()["pendulum"]       # realized exactly at D = 0.5
    >>> c = NeuralController((np.asarray(K.A) + np.eye(2)) / 0.5, K.B, K.C)
    >>> dynamic_range_estimate(benchmark_plants()["pendulum"], c, [0.5, 0.5],
    ...                        np.linspace(0, 10, 1001)) > 0
    True
    """
    peaks = _loop_peaks(plant, neural, D, T, sign)
    if peaks is None:
        return 0.0
    y, z, y_state = peaks
    worst = float(np.max(y_state))
    return y / (z * worst) if z > 0 and worst > 0 else 0.0


#: The pre-activation excursion at which a Fig. 2 loop leaves 1% of its linearization
#: (measured, :func:`mtcontrol.linear_range`), and the accuracy the digits of
#: :func:`conditioning` are counted for.
LINEAR_EXCURSION = 3e-3
ACCURACY = 1e-2


def conditioning(result, plants, T=None, *, sign=None) -> dict:
    """How well conditioned a fitted network is, from its linearized loops.

    Per loop: the pre-activation excursion per unit plant output (``peak |W dx| /
    peak |y|`` for an impulse at the plant input), and an estimate of the significant
    digits the network's absolute state must carry: the state rounds to relative
    precision ``u``, so controller state ``k`` (near ``x_eq,k``) moves the plant
    output by up to ``u x_eq,k peak|y_state,k|``, against the largest output the loop
    carries linearly, ``LINEAR_EXCURSION / excursion``; the digits are
    ``log10(max_k x_eq,k peak|y_state,k| excursion / (LINEAR_EXCURSION ACCURACY))``.
    :func:`mtcontrol.linear_range` measures the same by simulation.

    Parameters
    ----------
    result : FitResult
        A fit.
    plants : sequence or dict of control.StateSpace or (A, B, C)
        One plant per task.
    T : 1-D array, optional
        Uniform time grid (default 0-10 s, 501 points).
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded, :func:`result_sign`).

    Returns
    -------
    dict
        ``W_norm`` (``||W||_F``), ``gain`` (``||W||^2 + ||B||^2 + ||C||^2``), and the
        lists ``excursion_per_output`` and ``state_digits`` (``inf`` for an unstable
        loop).
    """
    result = positive(result, sign)
    T = np.linspace(0.0, 10.0, 501) if T is None else np.asarray(T, dtype=float)
    c = result.controller
    excursion, digits = [], []
    for i, P in enumerate(as_plants(plants, result.M)):
        peaks = _loop_peaks(P, c, result.D[i], T)
        if peaks is None or not peaks[0] > 0:
            excursion.append(np.inf)
            digits.append(np.inf)
            continue
        y, z, y_state = peaks
        excursion.append(z / y)
        worst = float(np.max(result.x_eq[i] * y_state))
        digits.append(float(np.log10(max(worst * (z / y) / (LINEAR_EXCURSION * ACCURACY),
                                         1.0))))
    return {"W_norm": float(np.linalg.norm(c.W)),
            "gain": float(np.sum(c.W ** 2) + np.sum(c.B ** 2) + np.sum(c.C ** 2)),
            "excursion_per_output": excursion, "state_digits": digits}
