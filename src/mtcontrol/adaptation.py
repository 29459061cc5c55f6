"""Adapting a fitted controller to a new task by its bias alone.

The point of the paper's architecture is that the connectivity ``W`` and the input and
output matrices ``B``, ``C`` are shared by every task and only the bias ``d`` changes.
:func:`adapt` takes a fitted controller and a target that was not in its training set
and fits only that task's pre-activation ``z`` (``N`` numbers; Theorem 1 turns it into
the gains ``D = sigmoid(z)``, the equilibrium ``x_eq = softplus(z)`` and the bias
``d = z - W x_eq``), minimizing ``||Sigma^D - (-I + D W, B, C)||_H2^2``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ._defaults import Z_MAX
from ._progress import progress_callback
from ._validation import check_positive_int, check_seed
from .activation import sigmoid
from .controller import NeuralController
from .exceptions import InvalidInputError
from .multitask_objective import MultiTaskObjective
from .objective import evaluate_cost
from .optimize import batch_trust_region, halving_schedule
from .results import STATUS_MESSAGES, AdaptResult, FitResult, stop_status, warn_unconverged
from .targets import as_target, h2_norm_squared

__all__ = ["adapt", "BiasObjective"]


class BiasObjective:
    """The H2 error of one target as a function of the pre-activation only.

    ``W``, ``B``, ``C`` are held fixed; parameter vectors are ``zeta`` (N,) with
    ``z = z_max tanh(zeta / z_max)`` as in
    :class:`~mtcontrol.multitask_objective.MultiTaskObjective`,
    whose batched :meth:`evaluate` does the work.  ``evaluate(X)`` returns the costs (K,)
    and gradients (K, N), ``inf`` where ``-I + D W`` is not Hurwitz.
    """

    def __init__(self, controller: NeuralController, target, *, z_max=Z_MAX):
        self.controller = controller
        self.objective = MultiTaskObjective([target], controller.N, z_max=z_max)
        o = self.objective
        # The fixed network in its balanced gauge: the same linearizations for every
        # z (the gauge commutes with D), in a realization the solves are accurate in.
        _, fixed = o.coordinates.gauge(controller.W, controller.B, controller.C)
        self._fixed = np.concatenate([M.ravel() for M in fixed])
        self._z = slice(self._fixed.size, o.n_params)
        self.n_params = controller.N

    def full(self, zetas):
        zetas = np.atleast_2d(np.asarray(zetas, dtype=float))
        return np.hstack([np.broadcast_to(self._fixed, (zetas.shape[0], self._fixed.size)),
                          zetas])

    def evaluate(self, zetas):
        costs, grads = self.objective.evaluate(self.full(zetas))
        return costs, grads[:, self._z]


def _starts(problem: BiasObjective, train_z, restarts, rng, pool=512):
    """Feasible starting ``zeta`` vectors, best first (at most ``restarts``).

    A pool -- the training tasks' pre-activations (a new task often resembles an old
    one), the nearly "off" state ``z = -0.9 z_max`` (``-I + D W`` close to ``-I``,
    Hurwitz), ``pool`` random points (half ``N(0, 3^2)``, half uniform in
    ``[-0.9, 0.9] z_max``: good biases often saturate some gains) and, for ``N <= 3``, a
    regular grid on that box -- is screened in one batched evaluation; the best feasible
    point and then, greedily, the best ones more than ``0.18 z_max`` (max-norm) from
    every point already chosen are kept, up to ``restarts``.
    """
    N, zm = problem.n_params, 0.9 * min(problem.objective.z_max, 30.0)
    half = pool // 2
    cand = [np.asarray(train_z, dtype=float).reshape(-1, N), np.full((1, N), -zm),
            3.0 * rng.standard_normal((half, N)), rng.uniform(-zm, zm, (pool - half, N))]
    if N <= 3:
        axis = np.linspace(-zm, zm, {1: 101, 2: 41, 3: 17}[N])
        cand.append(np.stack(np.meshgrid(*([axis] * N), indexing="ij"), -1).reshape(-1, N))
    Z = np.clip(np.vstack(cand), -zm, zm)
    X = problem.objective.zeta_from_z(Z)
    costs, _ = problem.evaluate(X)
    ok = np.flatnonzero(np.isfinite(costs))
    order = ok[np.argsort(costs[ok], kind="stable")]
    # Greedy diverse selection: the best point, then the best point farther than
    # ``radius`` (in z) from every point chosen so far, ... -- the lowest points of a pool
    # tend to crowd into one basin.
    radius = 0.2 * zm
    chosen = []
    for k in order:
        if all(np.max(np.abs(Z[k] - Z[j])) > radius for j in chosen):
            chosen.append(k)
            if len(chosen) == restarts:
                break
    return X[chosen], int(ok.size), int(len(Z))


def adapt(result, new_target, *, restarts=64, seed=0, maxiter=500, z_max=None,
          progress=False) -> AdaptResult:
    """Fit only the bias of a new task, keeping the controller's ``W``, ``B``, ``C``.

    Parameters
    ----------
    result : FitResult or NeuralController
        A fitted controller (a :class:`~mtcontrol.results.FitResult` also supplies the
        training tasks' pre-activations as starts and its ``z_max``).
    new_target : control.StateSpace, scipy.signal.StateSpace or (A, B, C)
        The new task: stable, strictly proper, with the controller's input and output
        sizes.
    restarts : int
        Local runs (trust-region, :func:`mtcontrol.optimize.batch_trust_region`, pruned by
        successive halving to 4) from diverse low points of a screened pool (training
        ``z``'s, random draws and, for ``N <= 3``, a grid).
    seed : int
        Seed of the random part of the pool; the result is deterministic for a seed.
    maxiter : int
        Iterations per run.
    z_max : float, optional
        Bound on ``|z|`` (default: the result's, or 20).
    progress : bool
        Show a progress bar (only on a terminal).

    Returns
    -------
    AdaptResult
        ``controller`` is the input's controller object, unchanged.

    Raises
    ------
    ValueError
        If the target is invalid or its input/output sizes differ from the controller's.
    """
    start = time.perf_counter()
    if isinstance(result, FitResult):
        controller, train_z = result.controller, result.pre_activation
        z_max = result.z_max if z_max is None else z_max
    elif isinstance(result, NeuralController):
        controller, train_z = result, np.zeros((0, result.N))
    else:
        raise InvalidInputError(f"result must be a FitResult or a NeuralController, "
                         f"got {type(result).__name__}")
    z_max = Z_MAX if z_max is None else z_max
    target = as_target(new_target, "new target")
    if (target.m, target.p) != (controller.m, controller.p):
        raise InvalidInputError(f"new target has {target.m} inputs and {target.p} outputs, but the "
                         f"controller has {controller.m} inputs and {controller.p} outputs")
    restarts = check_positive_int("restarts", restarts)
    maxiter = check_positive_int("maxiter", maxiter)
    seed = check_seed("seed", seed)
    problem = BiasObjective(controller, target, z_max=z_max)
    rng = np.random.default_rng(seed)
    x0, feasible, pooled = _starts(problem, train_z, restarts, rng)
    trivial = h2_norm_squared(target)
    info = {"pool": pooled, "feasible_pool": feasible}
    if x0.shape[0] == 0:
        adapted = AdaptResult(controller, target, np.full(controller.N, np.nan), math.inf,
                              trivial, z_max, False, STATUS_MESSAGES[3], 0,
                              time.perf_counter() - start, info, status=3)
        warn_unconverged(adapted)
        return adapted
    with progress_callback(progress, "adapt", maxiter) as callback:
        # Plain (unscaled) regions: z is a bounded coordinate, and good biases can sit in
        # narrow slivers of the Hurwitz set where relative steps keep failing.
        # Many diverse starts, pruned by successive halving: the lowest pool points are
        # often on a wide plateau, while the best basin starts higher.
        run = batch_trust_region(problem, x0, maxiter=maxiter, scaled=False,
                                 prune=halving_schedule(len(x0), maxiter), callback=callback)
    best = int(np.argmin(run.cost))
    z = problem.objective.z_from_zeta(run.x[best])
    # Reported from the accurate path; below zero only within its error of zero.
    error = max(float(evaluate_cost(controller.W, controller.B, controller.C,
                                    sigmoid(z)[None], [target]).cost), 0.0)
    info["run_errors"] = run.cost.tolist()
    converged = bool(run.converged[best])
    status, stopped = stop_status(converged, run.reason[best], int(run.nit[best]), maxiter)
    message = (f"H2 error {error:.6g} is {error / trivial:.3g} of the trivial value "
               f"{trivial:.6g}" if trivial > 0 else f"H2 error {error:.6g}")
    if not error < trivial:
        message += ": no bias found that beats a zero controller with this W, B, C"
    message += f"; {stopped}"
    adapted = AdaptResult(controller, target, z, error, trivial, z_max, converged, message,
                          int(run.nit[best]), time.perf_counter() - start, info,
                          status=status)
    warn_unconverged(adapted)
    return adapted
