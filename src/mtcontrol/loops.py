"""Closed loops of plants with linear and with linearized neural controllers.

Conventions (the paper's Fig. 2): a plant ``(A_p, B_p, C_p)`` and a controller
``(A_K, B_K, C_K)`` are interconnected as::

    x_p' = A_p x_p + B_p u,   y = C_p x_p,   u = C_K x_K + w,   x_K' = A_K x_K + B_K y,

so the loop is ``A_cl = [[A_p, B_p C_K], [B_K C_p, A_K]]``, ``B_cl = [B_p; 0]``,
``C_cl = [C_p, 0]``: an impulse enters the plant input through ``w`` and the plant
output ``y`` is observed.  Used as a controller, the neural controller's command is its
output relative to its equilibrium output, ``u = C x - C x_eq + w``; its linearization
``(-I + D_i W, B, C)`` gives the *linearized neural loop* and the network itself the
*nonlinear neural loop*.

This module builds the loops (:func:`feedback_loop`, :func:`neural_loop`, :func:`loops`)
and judges them (:func:`loop_errors`); their poles are :func:`mtcontrol.lti.poles`.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.linalg

from .controller import NeuralController
from .exceptions import InvalidInputError
from .h2 import gramian, h2_error
from .lti import spectral_abscissa
from .targets import Plant, Target, as_plant

__all__ = ["as_plants", "as_controller", "loop_matrices", "feedback_loop", "neural_loop",
           "loops", "loop_errors", "dynamic_range_estimate", "conditioning",
           "LINEAR_EXCURSION", "ACCURACY"]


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
    """``(A_cl, B_cl, C_cl)`` of the loop of ``plant`` with the controller
    ``(A_K, B_K, C_K)`` (the module's conventions; no validation)."""
    A_p, B_p, C_p = plant
    n_K = A_K.shape[0]
    A = np.block([[A_p, B_p @ C_K], [B_K @ C_p, A_K]])
    B = np.vstack([B_p, np.zeros((n_K, B_p.shape[1]))])
    C = np.hstack([C_p, np.zeros((C_p.shape[0], n_K))])
    return A, B, C


def feedback_loop(plant, controller, name=None) -> control.StateSpace:
    """The loop of Fig. 2: plant and linear controller, impulse in ``w``, output ``y``.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
    controller : control.StateSpace, Target or (A_K, B_K, C_K)
        Strictly proper; its input is the plant output, its output the plant input.
    name : str, optional
        Name of the returned system.

    Returns
    -------
    control.StateSpace
        States ``[x_p; x_K]``, input ``w``, output ``y``; equal to
        ``control.feedback(plant, controller, sign=+1)``.
    """
    P = as_plant(plant)
    A_K, B_K, C_K = as_controller(controller)
    if B_K.shape[1] != P.C.shape[0] or C_K.shape[0] != P.B.shape[1]:
        raise InvalidInputError(f"controller with {B_K.shape[1]} inputs and {C_K.shape[0]} outputs "
                         f"does not fit a plant with {P.B.shape[1]} inputs and "
                         f"{P.C.shape[0]} outputs")
    A, B, C = loop_matrices(P, A_K, B_K, C_K)
    return control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])), name=name)


def as_controller(controller):
    """``(A, B, C)`` of a strictly proper controller, stable or not (a StateSpace, a
    tuple, or anything with ``A``, ``B``, ``C`` attributes, such as a prepared target)."""
    if isinstance(controller, Target):
        return controller
    if not isinstance(controller, (control.StateSpace, tuple, list)) and all(
            hasattr(controller, k) for k in "ABC"):
        controller = (controller.A, controller.B, controller.C)
    return as_plant(controller, "controller")


def neural_loop(plant, neural: NeuralController, d=None, *, D=None,
                name=None) -> control.StateSpace:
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
    return feedback_loop(plant, Target(A_L, neural.B, neural.C), name=name)


def loops(result, plants, *, desired=True) -> list:
    """The desired and the linearized neural loops of a :class:`~mtcontrol.results.FitResult`.

    Parameters
    ----------
    result : FitResult
        A fit; its targets are the desired controllers.
    plants : sequence or dict of control.StateSpace or (A, B, C)
        One plant per task.
    desired : bool
        Also return each desired loop.

    Returns
    -------
    list of (control.StateSpace, control.StateSpace) if ``desired`` else list of
    control.StateSpace
        Per task ``(desired loop, linearized neural loop)``.
    """
    plants = as_plants(plants, result.M)
    c = result.controller
    out = []
    for i, (P, t) in enumerate(zip(plants, result.targets)):
        lin = neural_loop(P, c, D=result.D[i], name=f"neural_loop[{i}]")
        out.append((feedback_loop(P, t, name=f"desired_loop[{i}]"), lin) if desired else lin)
    return out


def loop_errors(result, plants) -> dict:
    """Per-loop closed-loop diagnostics of a :class:`~mtcontrol.results.FitResult`.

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

    Returns
    -------
    dict
        ``errors``, ``relative_errors``, ``abscissa`` (lists, one per task), ``stable``
        (all loops stable).
    """
    errors, relative, abscissa = [], [], []
    for desired, neural in loops(result, plants):
        alpha = spectral_abscissa(neural)
        abscissa.append(alpha)
        first = gramian(*(np.asarray(M, dtype=float) for M in (desired.A, desired.B, desired.C)))
        if alpha >= 0:
            errors.append(np.inf)
            relative.append(np.inf)
            continue
        # Accurate on any realization (a rescaled network gives badly scaled loops).
        e = h2_error(first, *(np.asarray(M, dtype=float) for M in (neural.A, neural.B, neural.C)))
        errors.append(max(e.value, 0.0))
        relative.append(max(e.value, 0.0) / first.h2)
    return {"errors": errors, "relative_errors": relative, "abscissa": abscissa,
            "stable": bool(np.all(np.array(abscissa) < 0))}


def _loop_peaks(plant, neural: NeuralController, D, T):
    """Peaks of the linearized loop over the uniform grid ``T``: of the plant output
    ``y`` and the pre-activation excursion ``|W dx|`` per unit plant-input impulse, and
    of ``y`` per unit perturbation of each controller state (N,); None if unstable."""
    loop = neural_loop(plant, neural, D=np.asarray(D, dtype=float))
    A, B, C = (np.asarray(M, dtype=float) for M in (loop.A, loop.B, loop.C))
    if spectral_abscissa(loop) >= 0:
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


def dynamic_range_estimate(plant, neural: NeuralController, D, T) -> float:
    """A linear estimate of a loop's dynamic range (:func:`mtcontrol.linear_range`).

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
    peaks = _loop_peaks(plant, neural, D, T)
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


def conditioning(result, plants, T=None) -> dict:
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

    Returns
    -------
    dict
        ``W_norm`` (``||W||_F``), ``gain`` (``||W||^2 + ||B||^2 + ||C||^2``), and the
        lists ``excursion_per_output`` and ``state_digits`` (``inf`` for an unstable
        loop).
    """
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
