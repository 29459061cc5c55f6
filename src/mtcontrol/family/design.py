"""One network and a bias schedule for a whole plant family.

:func:`fit_family` fits one ``W``, ``B``, ``C`` and a bias schedule ``z(theta)``
(:mod:`mtcontrol.family.objective`) to the closed loops of a few training members of a
plant family ``plant_of(theta)`` with their designs ``controller_of(theta)`` (default:
the LQG design, :func:`mtcontrol.lqg_controller`), with the loops of the scheduled
network kept stable at collocation points between the members.  The search is the
closed-loop fit's (:mod:`mtcontrol.fitting.closed_loop`) on the scheduled objective:

1. starts in open-loop space: the ``"multistart"`` method on the relative open-loop
   objective composed with the schedule (the Theorem 3 construction and random starts,
   their pre-activations projected onto the schedule), every run's end point kept, and
   the user's ``init``;
2. each start brought into the stable set -- every training *and* collocation loop --
   by the continuation in the stability shift with a barrier
   (:func:`~mtcontrol.fitting.closed_loop.stabilize`);
3. the stabilized starts refined together by the batched trust region with successive
   halving, the network held in its balanced gauge;
4. the best :data:`FAMILY_VERIFIED` polished while the conditioning
   weight is relaxed to ``gain_penalty``;
5. their loop errors recomputed on the accurate path (:func:`mtcontrol.h2.h2_error`),
   each candidate's loops checked for stability on a grid :data:`CHECK_POINTS` times
   finer than the members' spacing, the candidates whose loops depart from those of
   the interpolated training designs far more than the others' do set aside
   (:data:`DEPARTURE_GUARD`), and the best verified one kept;
6. that one run on alone for :data:`FINISH_ITER` iterations, and kept finished if its
   loops are still stable on the check grid and its verified cost did not rise.

The search weight of the conditioning term is :data:`SEARCH_GAIN_PENALTY`, a hundred
times below the closed-loop fit's: a family's loops are matched to relative errors of
1e-7 to 1e-5, against which the closed-loop fit's weight decides the basin
(``benchmarks/RESULTS.md``, section 14).

:class:`FamilyResult` holds the fit; :meth:`FamilyResult.at` gives the controller of
any member (:class:`FamilyMember`: the pre-activation, gains, equilibrium, bias and
command offset at that ``theta``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
from threadpoolctl import threadpool_limits

from .._defaults import Z_MAX
from .._progress import progress_callback
from .._validation import check_gain_penalty, check_positive_int, check_seed, check_z_max
from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..fitting.closed_loop import penalty_schedule, polish, refine, stabilize
from ..fitting.results import STATUS_MESSAGES, stop_status, warn_unconverged
from ..fitting.starts import initial_point, multistart_starts, run_multistart
from ..h2 import gramian, h2_error
from ..lti import hurwitz, is_hurwitz
from ..model.controller import NeuralController
from ..model.feedback import as_controller, loop_matrices
from ..model.lqg import lqg_controller
from ..model.targets import Target, as_plant, to_statespace
from ..objective.batched import MultiTaskObjective
from ..objective.closed_loop import ClosedLoopObjective
from .objective import CollocationLoops, Schedule, ScheduledObjective
from .result import FamilyResult

__all__ = ["fit_family", "family_members", "interpolated_design", "loop_comparison",
           "SEARCH_GAIN_PENALTY", "COLLOCATION_POINTS", "CHECK_POINTS", "FAMILY_BUDGET",
           "POLISH_STAGE_ITER", "DEPARTURE_GUARD", "FAMILY_VERIFIED", "FINISH_ITER"]

#: The conditioning weight the family search runs with (the closed-loop fit's is
#: :data:`mtcontrol._defaults.SEARCH_GAIN_PENALTY`): on the three families of
#: ``benchmarks/family.py`` the closed-loop fit's weight leaves the mass-spring-damper
#: family above LQG interpolation, no weight lets the networks grow huge, and at a
#: tenth of this one that family's basin depends on the seed (its median above
#: interpolation's on 5 of 12 seeds, on none at this weight: ``benchmarks/RESULTS.md``).
SEARCH_GAIN_PENALTY = 1e-7

#: Collocation points per interval between consecutive training members (where the
#: loops must stay stable during the fit), and the points per interval of the finer
#: grid on which every candidate's loops are checked before one is chosen.
COLLOCATION_POINTS = 2
CHECK_POINTS = 16

#: The default ``(restarts, open_loop_maxiter, maxiter)`` of :func:`fit_family`: the
#: schedule has fewer parameters than a closed-loop fit of the same members, so twice
#: the closed-loop fit's starts fit in about its time (``benchmarks/RESULTS.md``).
FAMILY_BUDGET = (32, 400, 300)

#: How many refined candidates are polished and verified (the closed-loop fit's
#: :data:`~mtcontrol.fitting.closed_loop.VERIFIED`): with the departure guard setting
#: some aside, four left a mass-spring-damper seed above LQG interpolation's median
#: loop error, eight below it (``benchmarks/family.py``, ``benchmarks/RESULTS.md``).
FAMILY_VERIFIED = 8

#: Trust-region iterations of each intermediate polishing stage (the closed-loop fit
#: runs :data:`~mtcontrol.fitting.closed_loop.POLISH_ITER`): on the three families
#: fewer of them reach the same loop errors in less time (``benchmarks/RESULTS.md``).
POLISH_STAGE_ITER = 100

#: A polished candidate whose loops depart from those of the interpolated training
#: designs (at the collocation parameters) by more than this many times the least
#: departing candidate's is not chosen, whatever its training error: it matches the
#: members through a slow mode that it hides from them, and departs from every design
#: between them (seen on the pendulum family: a candidate with a fraction of the others'
#: training error and many times their error between the members,
#: ``benchmarks/RESULTS.md``).
DEPARTURE_GUARD = 4.0

#: Trust-region iterations the chosen candidate runs on, alone, at the requested
#: ``gain_penalty`` (the last polishing stage gives every candidate ``maxiter``): the
#: candidates are still descending when one is chosen, and finishing only that one
#: costs a fraction of polishing them all as far.
FINISH_ITER = 700


def _parameter_grid(thetas, per_interval):
    """``per_interval`` evenly spaced points inside each interval between consecutive
    ``thetas``."""
    return np.concatenate([np.linspace(a, b, per_interval + 2)[1:-1]
                           for a, b in zip(thetas, thetas[1:])]) if per_interval else \
        np.zeros(0)


def family_members(plant_of, thetas, controller_of=None, *, designs=True):
    """The plants (and designs) of a family at ``thetas``, validated.

    Parameters
    ----------
    plant_of : callable
        ``plant_of(theta)``: the family member (control.StateSpace, scipy.signal
        StateSpace, transfer function or (A, B, C)).
    thetas : sequence of float
        The parameters.
    controller_of : callable, optional
        ``controller_of(theta)``: the member's design (default: the LQG design of
        ``plant_of(theta)``, :func:`mtcontrol.lqg_controller`).
    designs : bool
        Also design the controllers.

    Returns
    -------
    plants : list of Plant
    controllers : list of control.StateSpace or None
    """
    if not callable(plant_of):
        raise InvalidInputError(f"plant_of must be a callable theta -> plant, got "
                                f"{type(plant_of).__name__}")
    if controller_of is not None and not callable(controller_of):
        raise InvalidInputError(f"controller_of must be a callable theta -> controller, "
                                f"got {type(controller_of).__name__}")
    plants = [as_plant(plant_of(float(t)), f"plant_of({float(t):g})") for t in thetas]
    sizes = {(P.B.shape[1], P.C.shape[0]) for P in plants}
    if len(sizes) > 1:
        raise InvalidInputError(f"the family's members have different input and output "
                                f"sizes {sorted(sizes)}")
    if not designs:
        return plants, None
    if controller_of is None:
        controllers = [lqg_controller(to_statespace(P, f"member_{i}"), name=f"lqg_{i}")
                       for i, P in enumerate(plants)]
    else:
        controllers = [controller_of(float(t)) for t in thetas]
    return plants, controllers


def interpolated_design(thetas, designs, theta):
    """The designs' state-space matrices interpolated linearly at ``theta``.

    Between the training members ``thetas[j] <= theta <= thetas[j + 1]`` the matrices
    are ``(1 - a) X_j + a X_{j+1}``, ``a = (theta - thetas[j]) / (thetas[j + 1] -
    thetas[j])``; outside the range the end member's design (a schedule does not
    extrapolate).  At a training member it is that member's design exactly.

    Parameters
    ----------
    thetas : (M,) array_like
        The training members' parameters, strictly increasing.
    designs : sequence
        Their designs (control.StateSpace, Target or ``(A, B, C)``).
    theta : float
        The parameter.

    Returns
    -------
    (A, B, C) tuple of ndarray, or None
        None where the two bracketing designs have different orders.
    """
    thetas = np.asarray(thetas, dtype=float)
    if theta <= thetas[0]:
        return as_controller(designs[0])
    if theta >= thetas[-1]:
        return as_controller(designs[-1])
    j = int(np.searchsorted(thetas, theta, side="right")) - 1
    a = (theta - thetas[j]) / (thetas[j + 1] - thetas[j])
    left, right = as_controller(designs[j]), as_controller(designs[j + 1])
    if left.A.shape != right.A.shape:
        return None
    if a == 0.0:
        return left
    return tuple((1.0 - a) * X + a * Y for X, Y in zip(left, right))


def loop_comparison(plant, desired, controller):
    """The loop of ``plant`` with ``controller`` against its loop with ``desired``.

    Parameters
    ----------
    plant : Plant
        The plant.
    desired : Gramian
        The desired loop's :func:`mtcontrol.h2.gramian`.
    controller : (A, B, C) tuple
        The controller.

    Returns
    -------
    relative_error : float
        ``||T_desired - T||^2 / ||T_desired||^2`` (``inf`` if the loop is unstable).
    abscissa : float
        The loop's largest pole real part.
    """
    A, B, C = loop_matrices(plant, *controller)
    alpha = float(np.linalg.eigvals(A).real.max())
    if not hurwitz(alpha):
        return np.inf, alpha
    return max(h2_error(desired, A, B, C).value, 0.0) / desired.h2, alpha


def _check_thetas(thetas, minimum):
    try:
        t = np.asarray(thetas, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError("thetas must be a sequence of numbers") from None
    if t.size < minimum:
        raise InvalidInputError(f"thetas must hold at least {minimum} training members for "
                                f"this schedule, got {t.size}")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise InvalidInputError(f"thetas must be finite and strictly increasing, got "
                                f"{t.tolist()}")
    return t


def _collocation(collocation, thetas):
    if isinstance(collocation, (int, np.integer)) and not isinstance(collocation, bool):
        return _parameter_grid(thetas, check_positive_int("collocation", collocation,
                                                          minimum=0))
    try:
        c = np.sort(np.asarray(collocation, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        raise InvalidInputError("collocation must be a count per interval or a sequence of "
                                "parameters") from None
    if not np.all(np.isfinite(c)):
        raise InvalidInputError("collocation parameters must be finite")
    return c


def fit_family(plant_of, thetas, N, *, controller_of=None, schedule="affine",
               collocation=COLLOCATION_POINTS, seed=0, restarts=None, maxiter=None,
               open_loop_maxiter=None, weights="relative", z_max=Z_MAX, gain_penalty=0.0,
               search_gain_penalty=SEARCH_GAIN_PENALTY, init=None, stage_iter=30,
               max_stages=12, finish_iter=FINISH_ITER, progress=False) -> FamilyResult:
    """Fit one network and a bias schedule to the closed loops of a plant family.

    Minimizes the :class:`~mtcontrol.objective.closed_loop.ClosedLoopObjective` of the
    training members (plant ``plant_of(theta_i)`` with its design
    ``controller_of(theta_i)`` against the plant with the linearized network at
    ``z(theta_i)``) over ``W``, ``B``, ``C`` and the schedule's coefficients
    (:class:`~mtcontrol.family.objective.ScheduledObjective`), finite only while every
    training loop and every collocation loop (the plant ``plant_of(theta)`` with the
    network at ``z(theta)`` between the members) is stable: from a stabilizing start
    every accepted iterate, and the result, keeps them all stable.  The search is in
    the module docstring (:mod:`mtcontrol.family`).

    Parameters
    ----------
    plant_of : callable
        ``plant_of(theta)`` -> the family member: control.StateSpace, scipy.signal
        StateSpace, transfer function or ``(A, B, C)``; every member with the same
        inputs and outputs.
    thetas : sequence of float
        The training members' parameters, strictly increasing (at least 2 for
        ``"affine"``, 3 for ``"quadratic"``).
    N : int
        The controller order.
    controller_of : callable, optional
        ``controller_of(theta)`` -> the member's design (stable, strictly proper);
        default the LQG design of ``plant_of(theta)`` (:func:`mtcontrol.lqg_controller`).
        Only the training members' designs are used.
    schedule : {"affine", "quadratic"}
        The bias schedule (:class:`~mtcontrol.family.objective.Schedule`).
    collocation : int or sequence of float
        Collocation points per interval between consecutive members (evenly spaced), or
        the collocation parameters themselves.
    seed : int
        Seed of the random starts; the result is deterministic for a given seed.
    restarts, maxiter, open_loop_maxiter : int, optional
        Starts of the open-loop stage, iterations of the refinement and last polishing
        stage, iterations of the open-loop stage (default :data:`FAMILY_BUDGET`).
    weights : None, "relative" or (M,) array_like
        Weights of the training loops (as in :func:`mtcontrol.fit_closed_loop`).
    z_max : float
        Bound on the pre-activations, ``|z(theta)| < z_max`` for every ``theta``.
    gain_penalty : float
        Weight of the conditioning term in the objective of the result.
    search_gain_penalty : float
        The weight the search runs with (:data:`SEARCH_GAIN_PENALTY`), relaxed to
        ``gain_penalty`` in the polishing stages.
    init : FitResult, FamilyResult or list of them, optional
        Extra starts: a fit of the training members (its pre-activations projected onto
        the schedule) or a family fit of the same schedule.
    stage_iter, max_stages : int
        BFGS iterations per continuation stage and the most stages per start.
    finish_iter : int
        Trust-region iterations the chosen candidate runs on alone at ``gain_penalty``
        (:data:`FINISH_ITER`; 0: none).
    progress : bool or None
        Show a progress bar (``None``: only on a terminal).

    Returns
    -------
    FamilyResult
        ``status`` 2 (``success`` False) if no start could be stabilized: then the best
        open-loop start is returned, whose loops are not all stable.
    """
    start_time = time.perf_counter()
    kind = schedule
    N = check_positive_int("N", N)
    seed = check_seed("seed", seed)
    z_max = check_z_max("z_max", z_max)
    restarts, open_loop_maxiter, maxiter = (
        check_positive_int(name, value) if value is not None else default
        for name, value, default in zip(("restarts", "open_loop_maxiter", "maxiter"),
                                        (restarts, open_loop_maxiter, maxiter),
                                        FAMILY_BUDGET))
    stage_iter = check_positive_int("stage_iter", stage_iter)
    finish_iter = check_positive_int("finish_iter", finish_iter, minimum=0)
    max_stages = check_positive_int("max_stages", max_stages, minimum=0)
    gain_penalty = check_gain_penalty(gain_penalty)
    search_weight = max(check_gain_penalty(search_gain_penalty, "search_gain_penalty"),
                        gain_penalty)
    if kind not in ("affine", "quadratic"):
        raise InvalidInputError(f"schedule must be 'affine' or 'quadratic', got {kind!r}")
    thetas = _check_thetas(thetas, 2 if kind == "affine" else 3)
    sched = Schedule(kind, thetas[0], thetas[-1])
    col_thetas = _collocation(collocation, thetas)
    check_thetas = np.union1d(col_thetas, _parameter_grid(thetas, CHECK_POINTS))
    plants, designs = family_members(plant_of, thetas, controller_of)
    col_plants, _ = family_members(plant_of, col_thetas, designs=False)
    check_plants, _ = family_members(plant_of, check_thetas, designs=False)

    base = ClosedLoopObjective(designs, plants, N, weights=weights, z_max=z_max,
                               gain_penalty=search_weight)
    m, p = base.m, base.p
    objective = ScheduledObjective(base, sched.basis(thetas),
                                   CollocationLoops(col_plants, sched.basis(col_thetas), N, m, p)
                                   if col_thetas.size else None)
    final = objective.with_gain_penalty(gain_penalty)
    checked = ScheduledObjective(final.base, final.basis,
                                 CollocationLoops(check_plants, sched.basis(check_thetas), N, m, p))
    warm_base = MultiTaskObjective(base.targets, N, weights="relative", z_max=z_max,
                                   gain_penalty=search_weight)
    warm = ScheduledObjective(warm_base, sched.basis(thetas))
    extra = _init_starts(init, warm, sched, thetas)
    rng = np.random.default_rng(seed)
    polish_weights = penalty_schedule(search_weight, gain_penalty) if search_weight else []
    info = {"restarts": restarts, "maxiter": maxiter, "open_loop_maxiter": open_loop_maxiter,
            "gain_penalty": gain_penalty, "search_gain_penalty": search_weight,
            "penalty_schedule": polish_weights}

    with progress_callback(progress, f"family fit N={N} M={thetas.size}", None) as callback, \
            threadpool_limits(limits=1, user_api="blas"):
        X0 = warm.from_base(multistart_starts(warm_base, restarts, rng))
        X0 = X0[np.isfinite(warm.evaluate(X0)[0])]
        starts = run_multistart(warm, X0, open_loop_maxiter, callback=callback)[1] \
            if len(X0) else np.zeros((0, warm.n_params))
        if extra:
            starts = np.vstack([starts] + extra)
        stabilized, used = [], 0
        for x in starts:
            th, nit = stabilize(objective, x, stage_iter=stage_iter, max_stages=max_stages,
                                callback=callback)
            used += nit
            if th is not None:
                stabilized.append(th)
        info.update({"starts": len(starts), "stabilized_starts": len(stabilized),
                     "continuation_iterations": used})
        best, run = None, None
        if stabilized:
            run, info["halving"] = refine(objective, np.vstack(stabilized), maxiter, callback)
            info["restart_costs"] = run.cost.tolist()
            finite = np.flatnonzero(np.isfinite(run.cost))
            candidates = finite[np.argsort(run.cost[finite], kind="stable")][:FAMILY_VERIFIED]
            if polish_weights and candidates.size:
                run = polish(objective, run.x[candidates], polish_weights, maxiter, callback,
                             stage_iter=POLISH_STAGE_ITER)
            elif candidates.size:
                run = replace(run, x=run.x[candidates], cost=run.cost[candidates],
                              nit=run.nit[candidates], converged=run.converged[candidates],
                              reason=run.reason[candidates])
            if candidates.size:
                best = _choice(checked, objective, run.x, thetas, designs, col_thetas,
                               col_plants, sched, info)
            if best is not None and finish_iter:
                run, best = _finish(objective, checked, run, best, gain_penalty, finish_iter,
                                    callback, info)
    if best is not None:
        x, converged, nit, history, reason = (
            final.normalize(run.x[best]), bool(run.converged[best]), int(run.nit[best]),
            run.history, run.reason[best])
    else:
        k = int(np.argmin(warm.evaluate(starts)[0])) if len(starts) else None
        x = starts[k] if k is not None else warm.from_base(
            multistart_starts(warm_base, 1, np.random.default_rng(seed)))[0]
        converged, nit, history, reason = False, 0, [], None
    W, B, C = (np.asarray(a)[0] for a in objective.network(x, sched.basis(thetas))[:3])
    _, coefficients = objective.split(x)
    result = FamilyResult(
        controller=NeuralController(W, B, C), schedule=sched, coefficients=coefficients,
        z_max=z_max, thetas=thetas, targets=[Target(t.A, t.B, t.C) for t in base.targets],
        plants=list(plants), weights=np.asarray(base.weights), loop_errors=np.zeros(0),
        collocation=col_thetas, collocation_plants=list(col_plants), seed=seed,
        success=converged, message="", nit=nit, seconds=0.0, history=list(history),
        info=info, status=0)
    result.loop_errors = result.recomputed_loop_errors()[0]
    info.update(_diagnostics(result, checked, check_thetas, x))
    result.seconds = time.perf_counter() - start_time
    if best is None:
        result.success, result.status = False, 2
        result.message = (f"{STATUS_MESSAGES[2]}; returned the best open-loop start, whose "
                          "loops are NOT all stable")
    else:
        finished = info.get("finish", {}).get("kept", False)
        result.status, result.message = stop_status(
            converged, reason, nit, finish_iter if finished else maxiter,
            "finish_iter" if finished else "maxiter")
    warn_unconverged(result)
    return result


def _choice(checked, objective, X, thetas, designs, col_thetas, col_plants, sched, info):
    """The candidate to keep: the lowest training loop errors on the accurate path, among
    those whose loops are stable on the check grid and depart from the loops of the
    interpolated training designs at most :data:`DEPARTURE_GUARD` times as much as the
    least departing candidate's (:func:`departure`).  Records ``verified_costs``,
    ``departures`` and the ``chosen`` index in ``info``; None if no candidate is
    verified."""
    verified = {k: checked.accurate_cost(x) for k, x in enumerate(X)}
    info["verified_costs"] = list(verified.values())
    ok = [k for k, c in verified.items() if np.isfinite(c)]
    if not ok:
        return None
    gone = {k: departure(objective, X[k], thetas, designs, col_thetas, col_plants, sched)
            for k in ok}
    info["departures"] = [gone.get(k, np.inf) for k in range(len(X))]
    low = min(gone.values())
    if np.isfinite(low):
        ok = [k for k in ok if gone[k] <= DEPARTURE_GUARD * low]
    info["chosen"] = min(ok, key=verified.get)
    return info["chosen"]


def _finish(objective, checked, run, best, gain_penalty, finish_iter, callback, info):
    """The chosen candidate run on alone for ``finish_iter`` iterations at
    ``gain_penalty``, kept if its loops are still stable on the check grid (the search
    sees only the collocation points) and its verified cost is not higher.  Returns the
    run to report and the index of the result in it; records ``finish`` in ``info``."""
    more = polish(objective, run.x[best][None], [gain_penalty], finish_iter, callback)
    cost = checked.accurate_cost(more.x[0])
    kept = bool(np.isfinite(cost) and cost <= info["verified_costs"][best])
    info["finish"] = {"iterations": int(more.nit[0]), "verified_cost": float(cost),
                      "kept": kept}
    if not kept:
        return run, best
    return replace(more, nit=more.nit + run.nit[best],
                   history=list(run.history) + list(more.history)), 0


def departure(objective, x, thetas, designs, col_thetas, col_plants, sched) -> float:
    """The largest squared relative H2 distance, over the collocation parameters,
    between the loop of the plant with the scheduled network and its loop with the
    interpolated training designs (:func:`interpolated_design`); 0 without collocation,
    ``inf`` where the designs' orders differ.

    Parameters
    ----------
    objective : ScheduledObjective
        The family objective.
    x : (P,) ndarray
        A parameter vector.
    thetas, designs : sequence
        The training members and their designs.
    col_thetas, col_plants : sequence
        The collocation parameters and plants.
    sched : Schedule
        The schedule.

    Returns
    -------
    float
    """
    if not len(col_thetas):
        return 0.0
    W, B, C, z, _ = objective.network(x, sched.basis(col_thetas))
    worst = 0.0
    for theta, P, z_j in zip(col_thetas, col_plants, z[0]):
        design = interpolated_design(thetas, designs, theta)
        if design is None:
            return np.inf
        A_d, B_d, C_d = loop_matrices(P, *design)
        if not is_hurwitz(A_d):
            continue              # the interpolated design does not stabilize: no reference
        network = (-np.eye(W.shape[-1]) + sigmoid(z_j)[:, None] * W[0], B[0], C[0])
        worst = max(worst, loop_comparison(P, gramian(A_d, B_d, C_d), network)[0])
    return worst


def _init_starts(init, warm, sched, thetas):
    """User starts as scheduled parameter vectors."""
    if init is None:
        return []
    out = []
    for item in init if isinstance(init, (list, tuple)) else [init]:
        if isinstance(item, FamilyResult):
            if item.schedule.kind != sched.kind or item.N != warm.N:
                raise InvalidInputError("init: a FamilyResult must have the same schedule "
                                        "and order")
            z = item.pre_activations(thetas)
            item = {"W": item.controller.W, "B": item.controller.B, "C": item.controller.C,
                    "pre_activation": z}
        out.append(warm.from_base(initial_point(warm.base, item))[None])
    return out


def _diagnostics(result, checked, check_thetas, x):
    """Closed-loop figures of a family fit (recorded in ``info``): the training loops'
    weighted and relative errors, and the loops' largest pole real parts on the check
    grid."""
    col = checked.collocation
    W, B, C, z, _ = checked.network(x, col.basis)
    alpha = col.abscissae(W, B, C, z)[0]
    return {"closed_loop_cost": float(result.weights @ result.loop_errors),
            "relative_loop_errors": result.relative_loop_errors.tolist(),
            "check_thetas": np.asarray(check_thetas).tolist(),
            "check_abscissa": alpha.tolist(),
            "check_stable": bool(np.all(hurwitz(alpha))),
            "W_norm": float(np.linalg.norm(result.controller.W))}
