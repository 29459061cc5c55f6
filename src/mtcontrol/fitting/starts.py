"""Where fits start and how long they run: starting points and budgets.

:func:`random_starts` draws feasible random starts, :func:`structured_starts` the
controller of Theorem 3's construction, :func:`initial_point` turns a user's start into
a parameter vector; :data:`BUDGETS` (one table) fixes the default number of starts and
iterations of the ``"multistart"`` method for every ``(M, N)``, :func:`default_budget`
reads it, and :func:`halving_cuts` chooses the successive-halving schedule.
"""

from __future__ import annotations

import numpy as np

from ..activation import logit
from ..bounds.upper import upper_bound
from ..exceptions import InvalidInputError
from ..model.targets import Target
from ..optimize.drivers import (
    SinhCoordinates,
    batch_trust_region,
    halving_schedule,
)
from .budgets import halving_cuts, run_settings

__all__ = ["random_starts", "structured_starts", "multistart_starts", "initial_point",
           "run_multistart"]


def random_starts(objective, count: int, rng: np.random.Generator,
                  *, radius: float = 0.9, self_inhibition=None, z_scale: float = 1.0):
    """Random feasible starting vectors, shape (count, P).

    ``W = R - diag(a)`` with ``R`` Gaussian scaled to spectral norm ``radius < 1`` and
    ``a = 0`` (default) or, with ``self_inhibition = (lo, hi)``, ``a`` log-uniform in
    ``[lo, hi]``.  Every ``-I + D_i W = -(I + D_i diag(a)) + D_i R`` is then Hurwitz
    whatever the ``z_i``: its symmetric part is below ``-(1 - radius) I`` because every
    gain lies in (0, 1).  ``B`` and ``C`` have entries ``N(0, 1/N)``; ``z`` entries
    ``N(0, z_scale^2)``, clipped to ``0.9 z_max``.
    """
    if not 0 < radius < 1:
        raise InvalidInputError(f"radius must lie in (0, 1), got {radius!r}")
    N, m, p, M = objective.N, objective.m, objective.p, objective.M
    W = rng.standard_normal((count, N, N))
    W *= radius / np.linalg.norm(W, 2, axis=(1, 2))[:, None, None]
    if self_inhibition is not None:
        lo, hi = self_inhibition
        a = np.exp(rng.uniform(np.log(lo), np.log(hi), (count, N)))
        W -= a[:, :, None] * np.eye(N)
    B = rng.standard_normal((count, N, m)) / np.sqrt(N)
    C = rng.standard_normal((count, p, N)) / np.sqrt(N)
    z = np.clip(z_scale * rng.standard_normal((count, M, N)),
                -0.9 * objective.z_max, 0.9 * objective.z_max)
    return objective.pack(W, B, C, z)


def structured_starts(objective) -> np.ndarray:
    """Starts built from the targets, shape (k, P), k in {0, 1}.

    The controller of the proof of Theorem 3 (:func:`mtcontrol.bounds.upper.upper_bound`): the
    balanced truncation of the parallel system of all targets, realized with every
    ``D_i = 1/2`` -- one linearization for all tasks, whose cost is the bound's
    construction cost.  Empty if the construction is infeasible.
    """
    targets = [Target(t.A, t.B, t.C) for t in objective.targets]
    try:
        c = upper_bound(targets, objective.N).construction
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):
        return np.zeros((0, objective.n_params))
    x = objective.pack(c.W, c.B, c.C, np.clip(c.pre_activation, -0.9 * objective.z_max,
                                               0.9 * objective.z_max))[None]
    return x[np.isfinite(objective.evaluate(x)[0])]


def multistart_starts(objective, restarts: int, rng: np.random.Generator) -> np.ndarray:
    """The starts of the ``"multistart"`` method.

    Shape (restarts, P): the Theorem 3
    construction (:func:`structured_starts`) and random starts with self-inhibited
    neurons and spread gains, which reach the deep minima far more often than small
    random ones (``benchmarks/RESULTS.md``).
    """
    return np.vstack([structured_starts(objective),
                      random_starts(objective, restarts, rng, self_inhibition=(0.5, 50.0),
                                    z_scale=3.0)])[:restarts]


def initial_point(objective, init) -> np.ndarray:
    """A user-supplied start as a parameter vector.

    ``init`` is a mapping with ``W``, ``B``, ``C`` and either the gains ``D`` ((M, N),
    in (0, 1)) or the pre-activations ``pre_activation`` ((M, N)), or an object whose
    ``as_init()`` returns one (:meth:`mtcontrol.FitResult.as_init`,
    :meth:`mtcontrol.bounds.upper.Construction.as_init`); pre-activations beyond
    ``z_max`` are clipped to it.
    """
    if callable(getattr(init, "as_init", None)):
        init = init.as_init()
    try:
        W, B, C = (np.asarray(init[k], dtype=float) for k in ("W", "B", "C"))
    except (KeyError, TypeError):
        raise InvalidInputError("init must be a FitResult or a mapping with W, B, C and D "
                                "(or pre_activation)") from None
    if "pre_activation" in init:
        z = np.asarray(init["pre_activation"], dtype=float)
    elif "D" in init:
        D = np.asarray(init["D"], dtype=float)
        if not np.all((D > 0) & (D < 1)):
            raise InvalidInputError("init: D must lie strictly inside (0, 1)")
        z = logit(D)
    else:
        raise InvalidInputError("init needs D or pre_activation")
    N, m, p, M = objective.N, objective.m, objective.p, objective.M
    for name, arr, shape in (("W", W, (N, N)), ("B", B, (N, m)), ("C", C, (p, N)),
                             ("D/pre_activation", z, (M, N))):
        if np.shape(arr) != shape:
            raise InvalidInputError(f"init: {name} must have shape {shape}, got {np.shape(arr)}")
    lim = objective.z_max * (1 - 1e-9)
    return objective.pack(W, B, C, np.clip(z, -lim, lim))


def run_multistart(objective, x0, maxiter: int, *, callback=None):
    """Run starts by the ``"multistart"`` method.

    Run starts ``x0`` (K, P) by the ``"multistart"`` method: one batched trust-region
    SR1 run in the coordinates ``arcsinh(theta)``, pruned by successive halving
    (:func:`halving_cuts`, :func:`run_settings`).

    The network's gauge is not held during the run: in these coordinates the runs that
    moved to the balanced gauge at every model refresh ended higher on most measured sets
    (``benchmarks/RESULTS.md``), so only the result is balanced (by the callers).

    Returns
    -------
    run : BatchResult
        Of the coordinates ``arcsinh(theta)``.
    x : (K, P) ndarray
        Every run's final point in ``theta`` (a pruned run's where it was pruned).
    schedule : list of (int, int)
        The successive-halving schedule.
    """
    survivors, hessian_every = run_settings(objective.n_params)
    schedule = halving_schedule(len(x0), maxiter, halving_cuts(len(x0), objective.N),
                                survivors)
    view = SinhCoordinates(objective)
    run = batch_trust_region(view, view.from_theta(x0), maxiter=maxiter,
                             hessian_every=hessian_every, prune=schedule, scaled=False,
                             arrow=objective.arrow, callback=callback)
    return run, view.to_theta(run.x), schedule


