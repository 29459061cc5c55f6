"""The closed-loop-aware fit: neural controllers whose closed loops match the desired ones.

The paper fits the controllers alone and gives no closed-loop stability guarantee: a
small H2 error of the controller does not keep the loop stable (for the Fig. 2 plants at
``N = 3`` the best open-loop fits leave the aircraft loop unstable).
:func:`fit_closed_loop` minimizes the H2 distance between the desired and the neural
*closed loops* (:class:`~mtcontrol.closed_loop_objective.ClosedLoopObjective`), which
is finite only while every neural loop is stable, so every accepted iterate keeps every
loop stable.
"""

from __future__ import annotations

import time

import numpy as np

from ._defaults import Z_MAX
from ._progress import progress_callback
from ._validation import check_positive_int, check_seed
from .activation import sigmoid
from .closed_loop_objective import ClosedLoopObjective
from .controller import NeuralController
from .exceptions import InvalidInputError
from .loops import dynamic_range_estimate
from .multitask_objective import MultiTaskObjective
from .optimize import batch_bfgs
from .results import STATUS_MESSAGES, FitResult
from .starts import initial_point, random_starts

__all__ = ["fit_closed_loop", "closed_loop_info"]


def _stabilize(objective: ClosedLoopObjective, theta, *, stage_iter, max_stages, callback):
    """Continuation in the stability shift from a point whose loops may be unstable.

    With ``alpha`` the largest pole real part of the neural loops, the objective shifted
    by ``s > alpha`` is finite.  Its matching term alone can settle with a weakly
    observable pole just right of the axis (the aircraft loop does), so each stage adds
    the barrier ``mu sum_i tr P_i`` (:class:`ClosedLoopObjective`), which grows without
    bound as any pole approaches ``s``.  ``mu`` starts equal to the matching term and
    grows tenfold whenever a stage fails to move ``alpha`` by a tenth of its distance
    to 0.  The shift never increases, and every accepted iterate keeps ``alpha`` below
    it, so ``alpha`` stays under a non-increasing bound.

    Returns
    -------
    theta : ndarray or None
        A point with every loop stable, or None after ``max_stages`` stages.
    used : int
        BFGS iterations spent.
    """
    used, factor, shift, last = 0, 1.0, np.inf, None
    for _ in range(max_stages + 1):
        alpha = float(objective.abscissae(theta).max())
        if alpha < 0 and np.isfinite(objective.evaluate(theta)[0]):
            return theta, used
        if last is not None and alpha > last - 0.1 * abs(last):
            factor *= 10.0
        last = alpha
        shift = min(shift, alpha + max(0.05, 0.5 * abs(alpha)))
        c0 = objective.with_shift(shift).evaluate(theta)[0]
        b0 = objective.with_shift(shift, 1.0).evaluate(theta)[0] - c0
        if not (np.isfinite(c0) and np.isfinite(b0)) or b0 <= 0:
            return None, used
        staged = objective.with_shift(shift, barrier=factor * max(c0, 1e-12) / b0)
        run = batch_bfgs(staged, theta[None], maxiter=stage_iter, callback=callback)
        used += int(run.nit[0])
        theta = run.x[0]
    return None, used


def fit_closed_loop(targets, plants, N, *, seed=0, maxiter=2000, restarts=8, weights=None,
                    z_max=Z_MAX, init=None, progress=False, stage_iter=30, max_stages=12,
                    open_loop_maxiter=None, dynamic_range_slack=None) -> FitResult:
    """Fit the neural controller so that its closed loops match the desired closed loops.

    Minimizes the :class:`ClosedLoopObjective` (the H2 distance between the loop of
    plant ``i`` with target ``i`` and the loop of plant ``i`` with the linearized neural
    controller of task ``i``), which is finite only while every neural loop is stable;
    the line search rejects any step that leaves that set, so from a stabilizing start
    every accepted iterate -- and the result -- keeps every loop stable.

    Starts: without ``init``, an open-loop fit (the paper's objective with relative
    weights ``w_i = 1 / ||Sigma_i^D||^2``, ``restarts`` random starts, all kept); with
    ``init``, those points only.  Starts whose loops are unstable are first brought into
    the stable set by a continuation in the stability shift (:func:`_stabilize`), and
    dropped if that fails.  All stabilized starts are refined together by BFGS and the
    one with the lowest closed-loop cost is returned.

    Parameters
    ----------
    targets : sequence
        The desired controllers.
    plants : sequence or dict of control.StateSpace
        One plant per target.
    N : int
    seed, maxiter, restarts, z_max, init, progress
        As in :func:`mtcontrol.fit`; ``maxiter`` bounds the closed-loop BFGS.
    weights : None, "relative" or (M,) array_like
        Weights of the closed-loop terms (see :class:`ClosedLoopObjective`); the
        recorded open-loop cost uses the same specification on the controllers.
    stage_iter, max_stages : int
        BFGS iterations per continuation stage and the most stages per start.
    open_loop_maxiter : int, optional
        Iterations of the open-loop start fit (default ``maxiter``).
    dynamic_range_slack : float, optional
        Trade loop error for dynamic range (:func:`mtcontrol.linear_range`): among the
        refined starts whose closed-loop cost is at most ``1 + dynamic_range_slack``
        times the best, return the one whose worst loop has the largest
        :func:`~mtcontrol.loops.dynamic_range_estimate` (default: the best cost).
        The rescaling that sets the linear range cannot change the dynamic range; the
        choice among fits can.  ``info["selection"]`` records the candidates.

    Returns
    -------
    FitResult
        ``cost`` and ``task_costs`` are the controllers' (open-loop) H2 errors, as for
        every fit; ``method`` is ``"closed-loop"`` and ``info`` holds ``objective``
        (``"closed-loop"``), ``closed_loop_cost``, ``closed_loop_errors`` (unweighted
        per loop), ``closed_loop_relative_errors`` (over ``||desired loop||^2``),
        ``closed_loop_abscissa`` (largest pole real part per loop),
        ``closed_loop_stable``, ``closed_loop_weights``, ``plants`` (their ``A, B, C``),
        ``stabilized_starts`` and ``start_costs``.  If no start could be stabilized,
        the best open-loop start is returned with ``success = False``, a message
        saying so and ``closed_loop_stable = False``.
    """
    start_time = time.perf_counter()
    N = check_positive_int("N", N)
    seed = check_seed("seed", seed)
    maxiter = check_positive_int("maxiter", maxiter)
    restarts = check_positive_int("restarts", restarts)
    if dynamic_range_slack is not None:
        dynamic_range_slack = float(dynamic_range_slack)
        if not (dynamic_range_slack >= 0 and np.isfinite(dynamic_range_slack)):
            raise InvalidInputError("dynamic_range_slack must be a finite number >= 0, got "
                                    f"{dynamic_range_slack!r}")
    objective = ClosedLoopObjective(targets, plants, N, weights=weights, z_max=z_max)
    open_obj = MultiTaskObjective(objective.targets, N, weights=weights, z_max=z_max)
    rng = np.random.default_rng(seed)

    with progress_callback(progress, f"closed-loop fit N={N} M={objective.M}", None) as callback:
        if init is not None:
            inits = init if isinstance(init, (list, tuple)) else [init]
            starts = np.vstack([initial_point(open_obj, i)[None] for i in inits])
        else:
            # The unweighted open-loop cost ignores targets of small norm (the aircraft's
            # LQG has ||Sigma^D||^2 = 0.007 against 40-56), so start from relative weights.
            warm = MultiTaskObjective(objective.targets, N, weights="relative", z_max=z_max)
            run = batch_bfgs(warm, random_starts(warm, restarts, rng),
                             maxiter=open_loop_maxiter or maxiter, callback=callback)
            starts = run.x
        stabilized, used, selection = [], 0, None
        for theta in starts:
            th, nit = _stabilize(objective, theta, stage_iter=stage_iter,
                                 max_stages=max_stages, callback=callback)
            used += nit
            if th is not None:
                stabilized.append(th)
        if stabilized:
            run = batch_bfgs(objective, np.vstack(stabilized), maxiter=maxiter,
                             callback=callback)
            best = int(np.argmin(run.cost))
            if dynamic_range_slack is not None:
                best, selection = _select_dynamic_range(objective, run, dynamic_range_slack)
            theta, converged, nit = run.x[best], bool(run.converged[best]), int(run.nit[best])
            history, start_costs = run.history, run.cost.tolist()
        else:
            costs = open_obj.evaluate(starts)[0]
            best = int(np.argmin(costs))
            theta, converged, nit, history = starts[best], False, 0, []
            start_costs = []

    info = closed_loop_info(objective, theta)
    info.update({"stabilized_starts": len(stabilized), "starts": len(starts),
                 "start_costs": start_costs, "continuation_iterations": used,
                 "restarts": restarts, "maxiter": maxiter})
    if selection is not None:
        info["selection"] = selection
    result = FitResult.from_objective(open_obj, theta, method="closed-loop", seed=seed,
                                      converged=converged, nit=nit, history=history,
                                      start_time=start_time, info=info)
    if not stabilized:
        abscissa = np.round(info["closed_loop_abscissa"], 4).tolist()
        result.success, result.status = False, 2
        result.message = (f"{STATUS_MESSAGES[2]}; returned the best open-loop start, whose "
                          f"loops are NOT all stable (largest pole real parts {abscissa})")
    return result


def _select_dynamic_range(objective, run, slack):
    """Index of the refined start with the largest worst-loop dynamic-range estimate
    among those within ``1 + slack`` of the best closed-loop cost, and the record."""
    costs = np.asarray(run.cost, dtype=float)
    T = np.linspace(0.0, 10.0, 501)
    estimates = []
    for k in np.flatnonzero(costs <= (1 + slack) * np.min(costs)):
        W, B, C, z = objective.unpack(run.x[k])
        neural = NeuralController(W, B, C)
        worst = min(dynamic_range_estimate(P, neural, sigmoid(z[i]), T)
                    for i, P in enumerate(objective.plants))
        estimates.append((worst, int(k)))
    worst, best = max(estimates)
    return best, {"slack": slack, "best_cost": float(np.min(costs)),
                  "chosen_cost": float(costs[best]),
                  "candidates": [{"start": k, "cost": float(costs[k]),
                                  "dynamic_range_estimate": e} for e, k in estimates]}


def closed_loop_info(objective: ClosedLoopObjective, theta) -> dict:
    """Closed-loop diagnostics of one parameter vector (recorded in ``FitResult.info``)."""
    alpha = objective.abscissae(theta)[0]
    cost, _, errors = objective.evaluate_tasks(theta)
    return {
        "objective": "closed-loop",
        "closed_loop_cost": float(cost),
        "closed_loop_errors": np.asarray(errors, dtype=float).tolist(),
        "closed_loop_relative_errors": (np.asarray(errors) / objective.desired_h2_squared).tolist(),
        "closed_loop_abscissa": alpha.tolist(),
        "closed_loop_stable": bool(np.all(alpha < 0)),
        "closed_loop_weights": objective.weights.tolist(),
        "plants": [{"A": P.A.tolist(), "B": P.B.tolist(), "C": P.C.tolist()}
                   for P in objective.plants],
    }
