"""The closed-loop-aware fit.

The closed-loop-aware fit: neural controllers whose closed loops match the desired ones.

The paper fits the controllers alone and gives no closed-loop stability guarantee: a
small H2 error of the controller does not keep the loop stable (for the Fig. 2 plants at
``N = 3`` the best open-loop fits leave the aircraft loop unstable).
:func:`fit_closed_loop` minimizes the H2 distance between the desired and the neural
*closed loops* (:class:`~mtcontrol.objective.closed_loop.ClosedLoopObjective`), which
is finite only while every neural loop is stable, so every accepted iterate keeps every
loop stable.

The search (measured in ``benchmarks/closed_loop_quality.py``):

1. starts in open-loop space: the ``"multistart"`` method of :func:`mtcontrol.fit` on
   the relative open-loop objective (the Theorem 3 construction and random starts,
   :func:`~mtcontrol.fitting.starts.multistart_starts`), every run's end point kept, and the
   user's ``init``;
2. each start brought into the stable set by a continuation in the stability shift
   (:func:`stabilize`);
3. the stabilized starts refined together by the batched trust region with successive
   halving (:func:`~mtcontrol.optimize.drivers.batch_trust_region`);
4. the best few polished while the conditioning weight is relaxed to the requested
   ``gain_penalty`` (:func:`polish`, :func:`penalty_schedule`);
5. their loop errors recomputed on the accurate path (:func:`mtcontrol.h2.h2_error`),
   and the best verified one kept.

Every stage holds the network in its balanced gauge, and stages 1-3 bound its size
(``search_gain_penalty``): the penalty keeps the search out of the far-out valleys of
huge fast neurons, where each start ends in a different basin: on the Fig. 2 plants
the loop errors and their spread over seeds fall, and the network is far smaller
(``benchmarks/RESULTS.md``).

The stages (:func:`stabilize`, :func:`refine`, :func:`polish`, :func:`verified_choice`)
take any objective with the closed-loop objective's methods (``evaluate``,
``normalize``, ``abscissae``, ``with_shift``, ``with_gain_penalty``, ``accurate_cost``,
``arrow``); :func:`mtcontrol.fit_family` runs them on a scheduled one.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from .._defaults import SEARCH_GAIN_PENALTY, Z_MAX
from .._progress import progress_callback
from .._validation import check_gain_penalty, check_positive_int, check_seed, check_sign
from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..lti import hurwitz
from ..model.controller import NeuralController
from ..model.feedback import (
    as_plants,
    check_desired_loops,
    conditioning,
    dynamic_range_estimate,
    loop_errors,
    signed,
    with_sign,
)
from ..model.targets import as_targets
from ..objective.batched import MultiTaskObjective
from ..objective.closed_loop import ClosedLoopObjective
from ..optimize.drivers import batch_bfgs, batch_trust_region, halving_schedule
from .budgets import closed_loop_budget
from .results import STATUS_MESSAGES, FitResult, warn_unconverged
from .starts import initial_point, multistart_starts, run_multistart

__all__ = ["fit_closed_loop", "closed_loop_info", "stabilize", "refine", "polish",
           "verified_choice", "penalty_schedule", "VERIFIED"]

#: How many refined runs are polished and have their cost recomputed on the accurate
#: path before one is chosen (the fast path's ranking is trusted beyond that).
VERIFIED = 4

#: The polishing continuation: the conditioning weight falls by this factor a stage,
#: to ``POLISH_FLOOR`` times the search's, then to the requested ``gain_penalty``; each
#: stage runs the trust region for ``POLISH_ITER`` iterations, the last one for the
#: closed-loop budget's ``maxiter``.
POLISH_FACTOR = 10 ** 0.5
POLISH_FLOOR = 1e-2
POLISH_ITER = 300


def stabilize(objective: ClosedLoopObjective, theta, *, stage_iter, max_stages, callback):
    """Bring a point into the stable set by continuation.

    Continuation in the stability shift from a point whose loops may be unstable.

    With ``alpha`` the largest pole real part of the neural loops, the objective shifted
    by ``s > alpha`` is finite.  Its matching term alone can settle with a weakly
    observable pole just right of the axis (the aircraft loop does), so each stage adds
    the barrier ``mu sum_i tr P_i`` (:class:`ClosedLoopObjective`), which grows without
    bound as any pole approaches ``s``.  ``mu`` starts equal to the matching term and
    grows tenfold whenever a stage fails to move ``alpha`` by a tenth of its distance
    to 0.  The shift never increases, and every accepted iterate keeps ``alpha`` below
    it, so ``alpha`` stays under a non-increasing bound.  Each stage starts from the
    balanced gauge.

    Returns
    -------
    theta : ndarray or None
        A point with every loop stable, or None after ``max_stages`` stages.
    used : int
        BFGS iterations spent.
    """
    used, factor, shift, last = 0, 1.0, np.inf, None
    for _ in range(max_stages + 1):
        theta = objective.normalize(theta)
        alpha = float(objective.abscissae(theta).max())
        if hurwitz(alpha) and np.isfinite(objective.evaluate(theta)[0]):
            return theta, used
        if last is not None and alpha > last - 0.1 * abs(last):
            factor *= 10.0
        last = alpha
        shift = min(shift, alpha + max(0.05, 0.5 * abs(alpha)))
        shifted = objective.with_shift(shift)
        c0 = shifted.evaluate(theta)[0]
        b0 = objective.with_shift(shift, 1.0).evaluate(theta)[0] - c0
        if not (np.isfinite(c0) and np.isfinite(b0)) or b0 <= 0:
            return None, used
        staged = objective.with_shift(shift, barrier=factor * max(c0, 1e-12) / b0)
        run = batch_bfgs(staged, theta[None], maxiter=stage_iter, callback=callback)
        used += int(run.nit[0])
        theta = run.x[0]
    return None, used


def refine(objective, X, maxiter, callback):
    """Refine stabilized starts together by the trust region.

    The stabilized starts ``X`` refined together: the trust region with relative
    steps and successive halving, the gauge held at every model refresh.
    """
    schedule = halving_schedule(len(X), maxiter)
    run = batch_trust_region(objective, X, maxiter=maxiter, hessian_every=50, scaled=True,
                             prune=schedule, arrow=objective.arrow,
                             normalize=objective.normalize, callback=callback)
    return run, schedule


def penalty_schedule(search, final):
    """The conditioning weights of the polishing stages.

    From ``search`` down to
    ``final`` (:data:`POLISH_FACTOR`, :data:`POLISH_FLOOR`).
    """
    weights = []
    w = search / POLISH_FACTOR
    while w > max(final, POLISH_FLOOR * search) * (1 + 1e-9):
        weights.append(w)
        w /= POLISH_FACTOR
    return weights + [final]


def polish(objective, X, schedule, maxiter, callback, stage_iter=POLISH_ITER):
    """Refine candidates while the conditioning weight relaxes.

    The candidates ``X`` refined stage by stage with the conditioning weight relaxed
    along ``schedule`` (``stage_iter`` iterations a stage, ``maxiter`` the last):
    the search's weight finds a well-conditioned basin, relaxing it fits the loops
    better within that basin (``benchmarks/RESULTS.md``).
    """
    for k, weight in enumerate(schedule):
        stage = objective.with_gain_penalty(weight)
        last = k == len(schedule) - 1
        run = batch_trust_region(stage, X, maxiter=maxiter if last else stage_iter,
                                 hessian_every=50, scaled=True, arrow=stage.arrow,
                                 normalize=stage.normalize, callback=callback)
        X = run.x
    return run


def verified_choice(objective, X, slack):
    """The candidate to keep, judged on the accurate path.

    The candidate to keep: the one whose weighted loop errors, recomputed on the
    accurate path, are lowest (with ``slack``, see :func:`_select_dynamic_range`).

    Returns the index, the verified costs ``{index: cost}`` and the selection record.
    """
    verified = {k: objective.accurate_cost(x) for k, x in enumerate(X)}
    ok = {k: c for k, c in verified.items() if np.isfinite(c)}
    if not ok:
        return None, verified, None
    if slack is not None:
        best, record = _select_dynamic_range(objective, X, ok, slack)
        return best, verified, record
    return min(ok, key=ok.get), verified, None


def fit_closed_loop(targets, plants, N, *, seed=0, restarts=None, maxiter=None,
                    weights="relative", z_max=Z_MAX, gain_penalty=0.0,
                    search_gain_penalty=SEARCH_GAIN_PENALTY, init=None, progress=False,
                    stage_iter=30, max_stages=12, open_loop_maxiter=None,
                    dynamic_range_slack=None, sign=1) -> FitResult:
    """Fit the neural controller to the desired closed loops.

    Fit the neural controller so that its closed loops match the desired closed loops.

    Minimizes the :class:`ClosedLoopObjective` (the H2 distance between the loop of
    plant ``i`` with target ``i`` and the loop of plant ``i`` with the linearized neural
    controller of task ``i``, plus ``gain_penalty`` times the network's size), which is
    finite only while every neural loop is stable; the optimizers reject any step that
    leaves that set, so from a stabilizing start every accepted iterate -- and the
    result -- keeps every loop stable.  The search is in the module docstring
    (:mod:`mtcontrol.fitting.closed_loop`).

    Parameters
    ----------
    targets : sequence
        The desired controllers.
    plants : sequence or dict of control.StateSpace
        One plant per target.
    N : int
        The controller order.
    seed : int
        Seed of the random starts; the result is deterministic for a given seed.
    restarts : int, optional
        Starts of the open-loop stage (default
        :func:`~mtcontrol.fitting.budgets.closed_loop_budget`).
    maxiter : int, optional
        Iterations of the closed-loop refinement (default from the budget).
    weights : None, "relative" or (M,) array_like
        Weights of the closed-loop terms (see :class:`ClosedLoopObjective`; default
        ``"relative"``: each loop's error relative to the desired loop's squared norm);
        the recorded open-loop cost uses the same specification on the controllers.
    z_max : float
        Bound on the pre-activations ``|z_i|``.
    gain_penalty : float
        Weight of the conditioning term in the objective of the result: the network's
        size that no diagonal rescaling can shrink
        (:meth:`~mtcontrol.objective.coordinates.NetworkCoordinates.gain`); larger values trade
        loop error for a smaller network (fewer digits in its state).
    search_gain_penalty : float
        The weight the search runs with (at least ``gain_penalty``), relaxed to
        ``gain_penalty`` in the polishing stages (:func:`penalty_schedule`): it keeps the
        search in well-conditioned basins, which makes it reliable (measured over seeds
        and plant sets in ``benchmarks/closed_loop_quality.py``); 0: none.
    init : FitResult, mapping or list of them, optional
        Extra starts (see :func:`~mtcontrol.fitting.starts.initial_point`), beside the open-loop
        stage's, in the convention ``sign``.
    progress : bool or None
        Show a progress bar (``None``: only on a terminal).
    stage_iter, max_stages : int
        BFGS iterations per continuation stage and the most stages per start.
    open_loop_maxiter : int, optional
        Iterations of the open-loop stage (default from the budget).
    dynamic_range_slack : float, optional
        Trade loop error for dynamic range (:func:`mtcontrol.linear_range`): among the
        verified runs whose closed-loop cost is at most ``1 + dynamic_range_slack``
        times the best, return the one whose worst loop has the largest
        :func:`~mtcontrol.model.feedback.dynamic_range_estimate` (default: the best cost).
        ``info["selection"]`` records the candidates.
    sign : {1, -1}
        The loop convention ``u = sign K(s) y`` of the desired controllers: ``+1``
        (mtcontrol's) or ``-1`` (python-control's ``feedback(P, K)``, for which an LQG
        written the python-control way, output ``+K x_hat``, is designed).  The fitted
        network stands in for the targets in the same convention (its linearizations
        approximate them); the result records it (``info["sign"]``), and the functions
        that close its loops use it (:func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    FitResult
        ``cost`` and ``task_costs`` are the controllers' (open-loop) H2 errors, as for
        every fit; ``method`` is ``"closed-loop"`` and ``info`` holds ``sign``, the
        closed-loop figures of :func:`closed_loop_info` (recomputed on the accurate path),
        ``gain_penalty``, ``starts``, ``stabilized_starts``, ``restart_costs`` (the
        final closed-loop objective of every refined run), ``verified_costs``,
        ``schedule``, ``continuation_iterations``, ``restarts``, ``maxiter`` and
        ``open_loop_maxiter``.  If no start could be stabilized, the best open-loop
        start is returned with ``success = False``, status 2 and
        ``closed_loop_stable = False``.
    """
    start_time = time.perf_counter()
    N = check_positive_int("N", N)
    seed = check_seed("seed", seed)
    for name, value in (("restarts", restarts), ("maxiter", maxiter),
                        ("open_loop_maxiter", open_loop_maxiter)):
        if value is not None:
            check_positive_int(name, value)
    stage_iter = check_positive_int("stage_iter", stage_iter)
    max_stages = check_positive_int("max_stages", max_stages, minimum=0)
    if dynamic_range_slack is not None:
        dynamic_range_slack = float(dynamic_range_slack)
        if not (dynamic_range_slack >= 0 and np.isfinite(dynamic_range_slack)):
            raise InvalidInputError("dynamic_range_slack must be a finite number >= 0, got "
                                    f"{dynamic_range_slack!r}")
    gain_penalty = check_gain_penalty(gain_penalty)
    search_weight = max(check_gain_penalty(search_gain_penalty, "search_gain_penalty"),
                        gain_penalty)
    sign = check_sign(sign)
    # The fit runs in mtcontrol's convention: for sign = -1 on the controllers
    # (A, B, -C), which give the same loops; the result is negated back at the end.
    targets = as_targets(targets)
    check_desired_loops(as_plants(plants, len(targets), m=targets[0].m, p=targets[0].p),
                        targets, sign)
    targets = [signed(t, sign) for t in targets]
    objective = ClosedLoopObjective(targets, plants, N, weights=weights, z_max=z_max,
                                    gain_penalty=search_weight)
    final = objective.with_gain_penalty(gain_penalty)
    # The starts come from the relative open-loop objective: the unweighted one ignores
    # targets of small norm (the aircraft's LQG has ||Sigma^D||^2 = 0.007 against 40-56).
    warm = MultiTaskObjective(objective.targets, N, weights="relative", z_max=z_max,
                              gain_penalty=objective.gain_penalty)
    record = MultiTaskObjective(objective.targets, N, weights=weights, z_max=z_max)
    budget = closed_loop_budget(objective.M, N, objective.m, objective.p)
    restarts, open_loop_maxiter = restarts or budget[0], open_loop_maxiter or budget[1]
    maxiter = maxiter or budget[2]
    inits = [] if init is None else list(init) if isinstance(init, (list, tuple)) else [init]
    extra = [initial_point(warm, _signed_init(i, sign)) for i in inits]
    rng = np.random.default_rng(seed)
    schedule = penalty_schedule(search_weight, gain_penalty) if search_weight else []
    info = {"restarts": restarts, "maxiter": maxiter, "open_loop_maxiter": open_loop_maxiter,
            "gain_penalty": gain_penalty, "search_gain_penalty": search_weight,
            "penalty_schedule": schedule}

    with progress_callback(progress, f"closed-loop fit N={N} M={objective.M}", None) as \
            callback, threadpool_limits(limits=1, user_api="blas"):
        _, starts, _ = run_multistart(warm, multistart_starts(warm, restarts, rng),
                                      open_loop_maxiter, callback=callback)
        if extra:
            starts = np.vstack([starts, np.vstack(extra)])
        stabilized, used = [], 0
        for theta in starts:
            th, nit = stabilize(objective, theta, stage_iter=stage_iter,
                                 max_stages=max_stages, callback=callback)
            used += nit
            if th is not None:
                stabilized.append(th)
        info.update({"starts": len(starts), "stabilized_starts": len(stabilized),
                     "continuation_iterations": used})
        best = None
        if stabilized:
            run, info["schedule"] = refine(objective, np.vstack(stabilized), maxiter,
                                            callback)
            info["restart_costs"] = run.cost.tolist()
            finite = np.flatnonzero(np.isfinite(run.cost))
            candidates = finite[np.argsort(run.cost[finite], kind="stable")][:VERIFIED]
            if schedule and candidates.size:
                run = polish(objective, run.x[candidates], schedule, maxiter, callback)
            elif candidates.size:
                run = replace(run, x=run.x[candidates], cost=run.cost[candidates],
                              nit=run.nit[candidates], converged=run.converged[candidates],
                              reason=run.reason[candidates])
            best, verified, selection = verified_choice(final, run.x, dynamic_range_slack)
            info["verified_costs"] = list(verified.values())
            if selection is not None:
                info["selection"] = selection

    if best is not None:
        theta, converged, nit, history, reason = (
            final.normalize(run.x[best]), bool(run.converged[best]), int(run.nit[best]),
            run.history, run.reason[best])
    else:
        costs = warm.evaluate(starts)[0]
        k = int(np.argmin(costs))
        theta, converged, nit, history, reason = starts[k], False, 0, [], None
    result = FitResult.from_objective(record, theta, method="closed-loop", seed=seed,
                                      converged=converged, nit=nit, history=history,
                                      start_time=start_time, info=info, reason=reason)
    result.info.update(closed_loop_info(result, final))
    if best is None:
        abscissa = np.round(result.info["closed_loop_abscissa"], 4).tolist()
        result.success, result.status = False, 2
        result.message = (f"{STATUS_MESSAGES[2]}; returned the best open-loop start, whose "
                          f"loops are NOT all stable (largest pole real parts {abscissa})")
    result = with_sign(result, sign)
    warn_unconverged(result)
    return result


def _signed_init(init, sign):
    """A start given in the convention ``sign``, in mtcontrol's (its ``C`` negated for
    ``-1``)."""
    if sign == 1:
        return init
    if callable(getattr(init, "as_init", None)):
        init = init.as_init()
    try:
        return {**init, "C": -np.asarray(init["C"], dtype=float)}
    except (KeyError, TypeError):
        return init      # initial_point says what is missing


def _select_dynamic_range(objective, X, costs, slack):
    """Index of the verified run with the largest worst-loop dynamic-range estimate
    among those within ``1 + slack`` of the best verified cost, and the record."""
    T = np.linspace(0.0, 10.0, 501)
    low = min(costs.values())
    estimates = []
    for k in sorted(k for k, c in costs.items() if c <= (1 + slack) * low):
        W, B, C, z = objective.unpack(X[k])
        neural = NeuralController(W, B, C)
        worst = min(dynamic_range_estimate(P, neural, sigmoid(z[i]), T)
                    for i, P in enumerate(objective.plants))
        estimates.append((worst, int(k)))
    _, best = max(estimates)
    return best, {"slack": slack, "best_cost": low, "chosen_cost": costs[best],
                  "candidates": [{"start": k, "cost": costs[k],
                                  "dynamic_range_estimate": e} for e, k in estimates]}


def closed_loop_info(result: FitResult, objective: ClosedLoopObjective) -> dict:
    """Closed-loop diagnostics of a fit, for ``FitResult.info``.

    Closed-loop diagnostics of a fit (recorded in ``FitResult.info``): the loop errors
    of :func:`mtcontrol.loop_errors` (the accurate path), their weighted sum, the
    weights, the network's :func:`~mtcontrol.model.feedback.conditioning` and the plants.
    """
    errs = loop_errors(result, objective.plants)
    errors = np.asarray(errs["errors"], dtype=float)
    return {
        "conditioning": conditioning(result, objective.plants),
        "objective": "closed-loop",
        "closed_loop_cost": float(objective.weights @ errors),
        "closed_loop_errors": errors.tolist(),
        "closed_loop_relative_errors": list(errs["relative_errors"]),
        "closed_loop_abscissa": list(errs["abscissa"]),
        "closed_loop_stable": bool(errs["stable"]),
        "closed_loop_weights": objective.weights.tolist(),
        "plants": [{"A": P.A.tolist(), "B": P.B.tolist(), "C": P.C.tolist()}
                   for P in objective.plants],
    }
