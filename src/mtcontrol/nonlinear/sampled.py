"""The sampled network in closed loop, in a given precision.

The fitted network as a sampled controller, in the precision hardware runs it.

:class:`DiscreteController` (from :meth:`mtcontrol.FitResult.discretize`) holds the
network's *absolute* state ``x`` -- not its deviation from ``x_eq`` -- in a chosen
floating-point type, and advances it by one fixed step of the classical Runge-Kutta
method with the input held over the step (zero-order hold): state and arithmetic in
``dtype``.  Its command is ``C x - offset_i``, the offset calibrated on the equilibrium
the discrete network actually holds in that precision (the fixed point of its own step),
so that a network at rest commands exactly zero.  :meth:`DiscreteController.c_source`
writes the arrays and the step as C.

:func:`simulate_discrete` closes the loop with a plant discretized exactly (zero-order
hold, float64), as a sampled-data implementation runs, and :func:`state_digits`
measures how many significant digits the state must carry for a loop to stay within a
tolerance of its linearization (by rounding the state to that many digits at every
step).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from .._validation import check_index, check_positive_float, check_positive_int, check_sign
from ..lti import impulse_response, is_hurwitz
from ..model.discrete import DiscreteController
from ..model.feedback import as_plants, feedback_loop, neural_loop, result_sign

__all__ = ["simulate_discrete", "loop_deviation", "state_digits"]


def _plant_step(plant, dt):
    """The plant's exact zero-order-hold step ``x+ = Phi x + Gamma u`` (float64)."""
    A, B = np.asarray(plant.A, dtype=float), np.asarray(plant.B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


def simulate_discrete(controller: DiscreteController, plant, task, impulse, t_end, *,
                      input=0, digits=None, blowup=1e6, sign=1):
    """Simulate the sampled-data loop.

    The sampled-data loop: the plant (exact ZOH, float64) with the discrete network.

    At every sample the plant output ``y = C_p x_p`` enters the network, whose state
    advances by :meth:`DiscreteController.step`; the command ``C x - offset`` (converted
    to float64) is held over the next sample.  The run starts at rest (``x_p = 0``,
    ``x`` the network's calibrated equilibrium) with an impulse of size ``impulse`` into
    plant input ``input`` (``x_p(0+) = impulse B_p e_input``).

    Parameters
    ----------
    controller : DiscreteController
        The network.
    plant : control.StateSpace or (A, B, C)
        The plant.
    task : int
        The active task.
    impulse : float
        Size of the impulse.
    t_end : float
        End of the run (samples at ``0, dt, 2 dt, ...``).
    input : int
        Plant input of the impulse.
    digits : int or sequence of int, optional
        Round the state to this many significant decimal digits after every step (an
        emulation of a narrower number format); a sequence runs one loop per entry, side
        by side.
    blowup : float
        A run stops once ``max |x_p|`` exceeds ``blowup`` times its initial value (its
        remaining outputs are ``nan``).
    sign : {1, -1}
        The loop convention: the plant input is ``sign`` times the command
        (:mod:`mtcontrol.model.feedback`).

    Returns
    -------
    t : (K,) ndarray
        Sample times.
    y : (K, p) ndarray, or (L, K, p) for a sequence of ``digits``
        Plant outputs.
    """
    P = as_plants([plant])[0]
    sign = check_sign(sign)
    task = check_index("task", task, controller.M, "tasks")
    input = check_index("input", input, P.B.shape[1], "plant inputs")
    levels = [None] if digits is None or np.isscalar(digits) else list(digits)
    if np.isscalar(digits):
        levels = [digits]
    levels = [None if d is None else check_positive_int("digits", d) for d in levels]
    Phi, Gamma = _plant_step(P, controller.dt)
    steps = int(round(check_positive_float("t_end", t_end) / controller.dt))
    t = controller.dt * np.arange(steps + 1)
    L = len(levels)
    y = np.full((L, steps + 1, P.C.shape[0]), np.nan)
    x_p = np.tile(impulse * P.B[:, input], (L, 1))
    limit = blowup * max(float(np.max(np.abs(x_p))), 1e-300)
    x = np.tile(controller.x_eq[task], (L, 1))
    rounded = np.array([d is not None for d in levels])
    quanta = np.array([0 if d is None else d for d in levels], dtype=float)[rounded, None]
    alive = np.ones(L, dtype=bool)
    for k in range(steps + 1):
        out = x_p @ P.C.T
        y[alive, k] = out[alive]
        u = sign * (x @ controller.C.T - controller.offsets[task]).astype(float)
        x_p = x_p @ Phi.T + u @ Gamma.T
        x = controller.step_batch(x, out, task)
        if rounded.any():
            x[rounded] = _round_significant(x[rounded], quanta)
        alive &= np.all(np.isfinite(x), axis=1) & (np.max(np.abs(x_p), axis=1) <= limit)
        if not alive.any():
            break
        x_p[~alive] = 0.0
        x[~alive] = controller.x_eq[task]
    return t, (y if digits is not None and not np.isscalar(digits) else y[0])


def _round_significant(x, digits):
    """``x`` rounded to ``digits`` significant decimal digits (broadcast), entry by
    entry."""
    v = x.astype(float)
    with np.errstate(divide="ignore"):
        exponent = np.floor(np.log10(np.abs(v)))
    quantum = 10.0 ** (np.where(np.isfinite(exponent), exponent, 0.0) - digits + 1)
    return (np.round(v / quantum) * quantum).astype(x.dtype)


def loop_deviation(result, plant, task, controller: DiscreteController, impulse, t_end,
                   *, input=0, digits=None, sign=None):
    """The sampled loop's deviation from the linearized loop.

    ``max |y - y_linearized| / max |y_linearized|`` of the sampled-data loop
    (:func:`simulate_discrete`) against the continuous linearized loop at the sample
    times; ``inf`` where a run diverged.  A sequence of ``digits`` gives one deviation
    each.

    Parameters
    ----------
    result : FitResult
        The fit (its linearization is the reference).
    plant : control.StateSpace or (A, B, C)
        The plant.
    task : int
        The task.
    controller : DiscreteController
        The discrete network.
    impulse : float
        Size of the impulse.
    t_end : float
        Length of the run.
    input : int
        Plant input of the impulse.
    digits : int or sequence of int, optional
        As in :func:`simulate_discrete`.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    float or (L,) ndarray
    """
    sign = result_sign(result, sign)
    t, y = simulate_discrete(controller, plant, task, impulse, t_end, input=input,
                             digits=digits, sign=sign)
    lin = neural_loop(plant, result.controller, D=result.D[task], sign=sign)
    y_l = impulse * impulse_response(lin, t, input=input)
    Y = y if y.ndim == 3 else y[None]
    with np.errstate(invalid="ignore"):
        dev = np.max(np.abs(Y - y_l), axis=(1, 2)) / np.max(np.abs(y_l))
    dev = np.where(np.any(np.isnan(Y), axis=(1, 2)), np.inf, dev)
    return dev if y.ndim == 3 else float(dev[0])


def state_digits(result, plants, *, output=0.05, controllers=None, dt=1e-3, t_end=10.0,
                 tol=0.01, input=0, impulses=None, sign=None):
    """The significant digits each loop's absolute network state must carry.

    For task ``i`` the sampled-data loop (:func:`simulate_discrete`, float64 with the
    state rounded to ``k`` significant digits after every step, ``k = 3..16`` side by
    side) runs at the impulse ``impulses[i]`` -- by default the one whose desired loop
    (plant ``i`` with ``controllers[i]``, default the fit's targets) peaks at ``output``
    -- and the result is the smallest ``k`` from which on it stays within ``tol`` of the
    linearized loop; 17 means not even float64 does, ``inf`` marks an unstable loop.

    Parameters
    ----------
    result : FitResult
        The fit in the realization to judge.
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    output : float
        Desired-loop output peak (rad) that sets the impulse.
    controllers : sequence, optional
        The desired controllers (default: the fit's targets).
    dt : float
        Sample time.
    t_end : float
        Length of the runs.
    tol : float
        Relative deviation allowed.
    input : int
        Plant input of the impulses.
    impulses : (M,) array_like, optional
        The impulses instead of ``output``.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    (M,) ndarray
    """
    sign = result_sign(result, sign)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    controllers = result.targets if controllers is None else list(controllers)
    T = np.linspace(0.0, t_end, 1001)
    if impulses is None:
        impulses = [output / np.max(np.abs(impulse_response(feedback_loop(Pi, K, sign=sign), T,
                                                            input=input)))
                    for Pi, K in zip(P, controllers)]
    c = result.controller
    network = DiscreteController(c.W, c.B, c.C, result.bias, result.x_eq, dt, np.float64)
    levels = np.arange(3, 17)
    out = np.full(result.M, np.inf)
    for i, Pi in enumerate(P):
        if not is_hurwitz(neural_loop(Pi, c, D=result.D[i], sign=sign)):
            continue
        dev = loop_deviation(result, Pi, i, network, impulses[i], t_end, input=input,
                             digits=levels, sign=sign)
        ok = dev <= tol
        # The smallest k from which every larger one holds too.
        failing = np.flatnonzero(~ok)
        out[i] = 17 if not ok[-1] else levels[failing[-1] + 1] if failing.size else levels[0]
    return out
