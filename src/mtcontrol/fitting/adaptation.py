"""Adapting a fitted controller to a new task by its bias alone.

The point of the paper's architecture is that the connectivity ``W`` and the input and
output matrices ``B``, ``C`` are shared by every task and only the bias ``d`` changes.
:func:`adapt` takes a fitted controller and a target that was not in its training set
and fits only that task's pre-activation ``z`` (``N`` numbers; Theorem 1 turns it into
the gains ``D = sigmoid(z)``, the equilibrium ``x_eq = softplus(z)`` and the bias
``d = z - W x_eq``), minimizing ``||Sigma^D - (-I + D W, B, C)||_H2^2``.

With ``plants=`` it fits the closed loop instead (:class:`ClosedLoopBiasObjective`):
the loop of the new task's plant with the linearized network against its loop with
the target, finite only while that loop is stable, with the closed-loop fit's
continuation (:func:`mtcontrol.fitting.closed_loop.stabilize`) from starts whose loop is
not stable, so that the result's loop is stable or ``status`` (2) says none could be
made so.
"""

from __future__ import annotations

import copy
import math
import time

import numpy as np

from .._defaults import Z_MAX
from .._progress import progress_callback
from .._validation import check_positive_int, check_seed
from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..lti import hurwitz
from ..model.controller import NeuralController
from ..model.feedback import as_plants
from ..model.targets import as_target, h2_norm_squared
from ..objective.batched import MultiTaskObjective
from ..objective.closed_loop import ClosedLoopObjective
from ..objective.reference import evaluate_cost
from ..optimize.drivers import batch_trust_region, halving_schedule
from .closed_loop import stabilize
from .results import STATUS_MESSAGES, AdaptResult, FitResult, stop_status, warn_unconverged

__all__ = ["adapt", "BiasObjective", "ClosedLoopBiasObjective", "CLOSED_LOOP_STABILIZED"]

#: The closed-loop adaptation brings starts whose loop is not stable into the stable set
#: (by the continuation) while its pool has fewer than this many stable ones, trying at
#: most twice as many.
CLOSED_LOOP_STABILIZED = 4


class BiasObjective:
    """The H2 error of one target as a function of the pre-activation only.

    ``W``, ``B``, ``C`` are held fixed; parameter vectors are ``zeta`` (N,) with
    ``z = z_max tanh(zeta / z_max)`` as in
    :class:`~mtcontrol.objective.batched.MultiTaskObjective`,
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


class ClosedLoopBiasObjective:
    """The closed-loop error of a new task in its bias.

    The closed-loop error of one new task as a function of its pre-activation only.

    ``W``, ``B``, ``C`` are held fixed (in their balanced gauge); parameter vectors are
    ``zeta`` (N,) as for :class:`BiasObjective`; the work is done by a one-task
    :class:`~mtcontrol.objective.closed_loop.ClosedLoopObjective` (relative weight), so
    the cost is ``inf`` where the loop is not stable or ``-I + D W`` is not Hurwitz.
    The methods the continuation uses (``normalize``, ``abscissae``, ``with_shift``,
    ``accurate_cost``) are the base's on the full vector.

    Parameters
    ----------
    controller : NeuralController
        The fixed network.
    target : control.StateSpace or (A, B, C)
        The new task's design.
    plant : control.StateSpace or (A, B, C)
        The new task's plant.
    z_max : float
        Bound on ``|z|``.
    """

    def __init__(self, controller: NeuralController, target, plant, *, z_max=Z_MAX):
        self.controller = controller
        self.objective = ClosedLoopObjective([target], [plant], controller.N,
                                             weights="relative", z_max=z_max)
        o = self.objective
        _, fixed = o.coordinates.gauge(controller.W, controller.B, controller.C)
        self._fixed = np.concatenate([M.ravel() for M in fixed])
        self._z = slice(self._fixed.size, o.n_params)
        self.n_params = controller.N
        self.arrow = None

    def full(self, zetas):
        """The base objective's parameter vectors for ``zetas`` (K, N)."""
        zetas = np.atleast_2d(np.asarray(zetas, dtype=float))
        return np.hstack([np.broadcast_to(self._fixed, (zetas.shape[0], self._fixed.size)),
                          zetas])

    def evaluate(self, zetas):
        """Costs and gradients for a batch of bias vectors.

        Costs (K,) and gradients (K, N) (a single vector gives a scalar and a
        vector); ``inf`` and ``nan`` where infeasible.
        """
        costs, grads = self.objective.evaluate(self.full(zetas))
        if np.ndim(zetas) == 1:
            return costs[0], grads[0, self._z]
        return costs, grads[:, self._z]

    def normalize(self, zetas):
        """The identity: the gauge of the fixed network is fixed."""
        return np.asarray(zetas, dtype=float)

    def abscissae(self, zetas):
        """The loop's largest pole real part, (K, 1)."""
        return self.objective.abscissae(self.full(zetas))

    def with_shift(self, shift, barrier=0.0) -> ClosedLoopBiasObjective:
        """The same objective with the loop shifted by ``shift`` and a barrier."""
        other = copy.copy(self)
        other.objective = self.objective.with_shift(shift, barrier)
        return other

    def accurate_cost(self, zeta) -> float:
        """The relative loop error on the accurate path (``inf`` if unstable)."""
        return self.objective.accurate_cost(self.full(zeta)[0])


def _pool(N, z_max, train_z, rng, pool=512):
    """The screened pool of :func:`_starts`: pre-activations (K, N)."""
    zm = 0.9 * min(z_max, 30.0)
    half = pool // 2
    cand = [np.asarray(train_z, dtype=float).reshape(-1, N), np.full((1, N), -zm),
            3.0 * rng.standard_normal((half, N)), rng.uniform(-zm, zm, (pool - half, N))]
    if N <= 3:
        axis = np.linspace(-zm, zm, {1: 101, 2: 41, 3: 17}[N])
        cand.append(np.stack(np.meshgrid(*([axis] * N), indexing="ij"), -1).reshape(-1, N))
    return np.clip(np.vstack(cand), -zm, zm), 0.2 * zm


def _diverse(order, Z, radius, count):
    """Greedy diverse selection from ``order`` (best first): the best point, then the
    best point farther than ``radius`` (max-norm in ``z``) from every point chosen."""
    chosen = []
    for k in order:
        if all(np.max(np.abs(Z[k] - Z[j])) > radius for j in chosen):
            chosen.append(k)
            if len(chosen) == count:
                break
    return chosen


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
    Z, radius = _pool(problem.n_params, problem.objective.z_max, train_z, rng, pool)
    X = problem.objective.zeta_from_z(Z)
    costs, _ = problem.evaluate(X)
    ok = np.flatnonzero(np.isfinite(costs))
    order = ok[np.argsort(costs[ok], kind="stable")]
    # The lowest points of a pool tend to crowd into one basin.
    chosen = _diverse(order, Z, radius, restarts)
    return X[chosen], int(ok.size), int(len(Z))


def _closed_loop_starts(problem: ClosedLoopBiasObjective, train_z, restarts, rng):
    """Starting ``zeta`` vectors whose loop is stable: the pool of :func:`_starts`
    screened by the closed-loop objective, and, while fewer than
    ``min(restarts, CLOSED_LOOP_STABILIZED)`` are, points with ``-I + D W`` Hurwitz and
    the leftmost loop poles brought into the stable set by the continuation (at most
    twice that many tried).  Returns the starts, the number of stable pool points, the
    pool's size and the number stabilized."""
    Z, radius = _pool(problem.n_params, problem.objective.z_max, train_z, rng)
    X = problem.objective.zeta_from_z(Z)
    costs, _ = problem.evaluate(X)
    ok = np.flatnonzero(np.isfinite(costs))
    chosen = [X[k] for k in _diverse(ok[np.argsort(costs[ok], kind="stable")], Z, radius,
                                     restarts)]
    stabilized, wanted = 0, min(restarts, CLOSED_LOOP_STABILIZED)
    if len(chosen) < wanted:
        W = problem.controller.W
        D = sigmoid(problem.objective.z_from_zeta(X))
        stable = hurwitz(np.linalg.eigvals(-np.eye(W.shape[0]) + D[:, :, None] * W).real.max(-1))
        rest = np.flatnonzero(stable & ~np.isfinite(costs))
        alpha = problem.abscissae(X[rest])[:, 0]
        for k in _diverse(rest[np.argsort(alpha, kind="stable")], Z, radius, 2 * wanted):
            x, _ = stabilize(problem, X[k], stage_iter=30, max_stages=12, callback=None)
            if x is not None:
                chosen.append(x)
                stabilized += 1
                if len(chosen) >= wanted:
                    break
    starts = np.array(chosen).reshape(-1, problem.n_params)
    return starts, int(ok.size), int(len(Z)), stabilized


def _controller_and_starts(result):
    """The fixed network, the pre-activations to seed the pool with and the ``z_max``
    of a fit."""
    if isinstance(result, FitResult):
        return result.controller, result.pre_activation, result.z_max
    if callable(getattr(result, "pre_activations", None)) and hasattr(result, "thetas"):
        # A FamilyResult (mtcontrol.family.result, a layer above): its schedule at and
        # between the training members.
        grid = np.linspace(result.thetas[0], result.thetas[-1], 4 * result.M - 3)
        return result.controller, result.pre_activations(grid), result.z_max
    if isinstance(result, NeuralController):
        return result, np.zeros((0, result.N)), None
    raise InvalidInputError(f"result must be a FitResult or a NeuralController (or a "
                            f"FamilyResult), got {type(result).__name__}")


def adapt(result, new_target, *, plants=None, restarts=64, seed=0, maxiter=500, z_max=None,
          progress=False) -> AdaptResult:
    """Fit only the bias of a new task.

    Fit only the bias of a new task, keeping the controller's ``W``, ``B``, ``C``.

    Parameters
    ----------
    result : FitResult, FamilyResult or NeuralController
        A fitted controller (a :class:`~mtcontrol.fitting.results.FitResult` also supplies the
        training tasks' pre-activations as starts and its ``z_max``; a
        :class:`~mtcontrol.family.result.FamilyResult` its schedule at and between its
        members).
    new_target : control.StateSpace, scipy.signal.StateSpace or (A, B, C)
        The new task: stable, strictly proper, with the controller's input and output
        sizes.
    plants : control.StateSpace, (A, B, C) or a sequence of one, optional
        The new task's plant: fit the closed loop (module docstring) instead of the
        controller alone.  The result's loop is stable unless ``status`` is 2.
    restarts : int
        Local runs (trust-region, :func:`mtcontrol.optimize.drivers.batch_trust_region`, pruned by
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
        ``controller`` is the input's controller object, unchanged; ``h2_error`` is the
        controller's (open-loop) error.  With ``plants``, ``info`` holds the closed-loop
        figures: ``objective`` (``"closed-loop"``), ``closed_loop_error``,
        ``closed_loop_relative_error``, ``closed_loop_abscissa``, ``closed_loop_stable``,
        ``plant``, ``stabilized_starts``.

    Raises
    ------
    ValueError
        If the target is invalid or its input/output sizes differ from the controller's.
    """
    start = time.perf_counter()
    controller, train_z, fitted_z_max = _controller_and_starts(result)
    z_max = (fitted_z_max if fitted_z_max is not None else Z_MAX) if z_max is None else z_max
    target = as_target(new_target, "new target")
    if (target.m, target.p) != (controller.m, controller.p):
        raise InvalidInputError(f"new target has {target.m} inputs and {target.p} outputs, but the "
                         f"controller has {controller.m} inputs and {controller.p} outputs")
    restarts = check_positive_int("restarts", restarts)
    maxiter = check_positive_int("maxiter", maxiter)
    seed = check_seed("seed", seed)
    rng = np.random.default_rng(seed)
    trivial = h2_norm_squared(target)
    if plants is not None:
        plant = as_plants(plants, 1, m=controller.m, p=controller.p)[0]
        problem = ClosedLoopBiasObjective(controller, target, plant, z_max=z_max)
        x0, feasible, pooled, stabilized = _closed_loop_starts(problem, train_z, restarts, rng)
        info = {"objective": "closed-loop", "pool": pooled, "feasible_pool": feasible,
                "stabilized_starts": stabilized,
                "plant": {"A": plant.A.tolist(), "B": plant.B.tolist(), "C": plant.C.tolist()}}
    else:
        problem = BiasObjective(controller, target, z_max=z_max)
        x0, feasible, pooled = _starts(problem, train_z, restarts, rng)
        info = {"pool": pooled, "feasible_pool": feasible}
    if x0.shape[0] == 0:
        status = 3 if plants is None else 2
        adapted = AdaptResult(controller, target, np.full(controller.N, np.nan), math.inf,
                              trivial, z_max, False, STATUS_MESSAGES[status], 0,
                              time.perf_counter() - start, info, status=status)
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
    if plants is not None:
        best = _verified_best(problem, run, info)
    z = problem.objective.z_from_zeta(run.x[best])
    # Reported from the accurate path; below zero only within its error of zero.
    error = max(float(evaluate_cost(controller.W, controller.B, controller.C,
                                    sigmoid(z)[None], [target]).cost), 0.0)
    info["run_errors"] = run.cost.tolist()
    converged = bool(run.converged[best])
    status, stopped = stop_status(converged, run.reason[best], int(run.nit[best]), maxiter)
    message = (f"H2 error {error:.6g} is {error / trivial:.3g} of the trivial value "
               f"{trivial:.6g}" if trivial > 0 else f"H2 error {error:.6g}")
    if plants is not None:
        message = f"closed-loop relative error {info['closed_loop_relative_error']:.6g}; "
        if not info["closed_loop_stable"]:
            status, converged = 2, False
            message += "the loop is NOT stable; "
    elif not error < trivial:
        message += ": no bias found that beats a zero controller with this W, B, C"
    message += f"; {stopped}" if plants is None else (
        stopped if status != 2 else STATUS_MESSAGES[2])
    adapted = AdaptResult(controller, target, z, error, trivial, z_max, converged, message,
                          int(run.nit[best]), time.perf_counter() - start, info,
                          status=status)
    warn_unconverged(adapted)
    return adapted


def _verified_best(problem: ClosedLoopBiasObjective, run, info) -> int:
    """The run whose loop error, recomputed on the accurate path, is lowest (the four
    lowest by the fast path are recomputed); its closed-loop figures go into ``info``."""
    finite = np.flatnonzero(np.isfinite(run.cost))
    order = finite[np.argsort(run.cost[finite], kind="stable")][:4]
    verified = {int(k): problem.accurate_cost(run.x[k]) for k in order}
    ok = {k: c for k, c in verified.items() if np.isfinite(c)}
    best = min(ok, key=ok.get) if ok else int(np.argmin(run.cost))
    errors, _ = problem.objective.accurate_errors(problem.full(run.x[best])[0])
    alpha = float(problem.abscissae(run.x[best])[0, 0])
    info.update({"closed_loop_error": float(errors[0]),
                 "closed_loop_relative_error":
                     float(errors[0] / problem.objective.desired_h2_squared[0]),
                 "closed_loop_abscissa": alpha, "closed_loop_stable": bool(hurwitz(alpha)),
                 "verified_costs": list(verified.values())})
    return best
