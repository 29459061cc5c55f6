"""Batched optimizers for any ``evaluate(X) -> (costs, grads)``.

Every optimizer here runs a batch of ``K`` starts in lock step: each iteration sends
all trial points of all runs to one call of ``evaluate``, which takes a ``(K, P)``
array and returns the costs ``(K,)`` and gradients ``(K, P)``.  A trial point with a
non-finite cost is rejected, so a problem marks its infeasible points with ``inf`` and
every accepted iterate stays feasible.  Nothing here knows what is being optimized (as
``scipy.optimize`` keeps its optimizers apart from the problems).

* :func:`batch_bfgs`: BFGS with Armijo backtracking;
* :func:`batch_trust_region`: trust-region SR1 with periodic finite-difference
  Hessians (:func:`fd_hessian`) and successive halving (:func:`halving_schedule`), its
  models in :mod:`mtcontrol.optimize.models` (dense, in the eigenbasis of their last
  Hessian, or for a problem whose Hessian is an arrow -- a sum of terms
  ``f_i(shared, block_i)`` -- on that structure) and their subproblems solved by
  More-Sorensen iterations or truncated conjugate gradients
  (:mod:`mtcontrol.optimize.subproblems`), chosen by size (:func:`choose_solver`);
* :func:`batch_gradient_descent`: plain gradient descent with backtracking;
* :class:`SinhCoordinates`: any such problem in the coordinates ``arcsinh(theta)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mtcontrol.optimize.models import (
    ARROW_MIN_PARAMS,
    SOLVERS,
    Arrow,
    ArrowModel,
    DenseModel,
    SpectralModel,
    choose_solver,
)

__all__ = ["BatchResult", "STOP_REASONS", "batch_bfgs", "batch_trust_region",
           "batch_gradient_descent", "halving_schedule", "HALVING_CUTS",
           "EARLY_HALVING_CUTS", "SinhCoordinates"]


#: Why a run stopped (:attr:`BatchResult.reason`).  ``converged`` is true for ``"gtol"``
#: and ``"ftol"``, and for ``"stalled"`` and ``"radius"`` at a small gradient.
STOP_REASONS = {
    "gtol": "gradient norm below gtol (1 + |f|)",
    "ftol": "relative cost decrease below ftol per iteration over patience iterations",
    "radius": "trust region below 1e-12",
    "stalled": "no step along the search direction decreased the cost",
    "maxiter": "maxiter reached",
    "pruned": "stopped by successive halving",
}


@dataclass
class BatchResult:
    """Final state of a batched optimizer, per run.

    Attributes
    ----------
    x : (K, P) ndarray
        The final points.
    cost : (K,) ndarray
        Their costs.
    nit : (K,) ndarray of int
        Accepted iterations.
    converged : (K,) ndarray of bool
        Whether the run met a convergence test.
    history : list of float
        The best cost after each iteration.
    reason : (K,) ndarray of str
        Why each run stopped (a key of :data:`STOP_REASONS`).
    """

    x: np.ndarray
    cost: np.ndarray
    nit: np.ndarray
    converged: np.ndarray
    history: list
    reason: np.ndarray | None = None


def _reasons(K):
    """Stop reasons of ``K`` runs, all ``"maxiter"`` until something else stops them."""
    return np.full(K, "maxiter", dtype="<U8")


def _stop(reason, rows, why):
    """Record ``why`` for the runs ``rows`` (a mask) that have no reason yet."""
    reason[rows & (reason == "maxiter")] = why


def _backtrack(evaluate, x, f, g, p, t0, active, c1=1e-4, shrink=0.5, max_halvings=40):
    """Armijo backtracking for every active run at once; infeasible trials count as failures.

    Returns the step taken (0 where none was accepted) and the new points, costs, grads.
    """
    K = x.shape[0]
    t = t0.copy()
    slope = np.einsum("kp,kp->k", g, p)
    pending = active.copy()
    x_new, f_new, g_new = x.copy(), f.copy(), g.copy()
    step = np.zeros(K)
    for _ in range(max_halvings):
        idx = np.flatnonzero(pending)
        if idx.size == 0:
            break
        trial = x[idx] + t[idx, None] * p[idx]
        ft, gt = evaluate(trial)
        ok = np.isfinite(ft) & (ft <= f[idx] + c1 * t[idx] * slope[idx])
        acc = idx[ok]
        x_new[acc], f_new[acc], g_new[acc], step[acc] = trial[ok], ft[ok], gt[ok], t[acc]
        pending[acc] = False
        t[idx[~ok]] *= shrink
    return step, x_new, f_new, g_new


def _stop_stalled(window, f, active, converged, ftol, patience, reason):
    """Record ``f`` in ``window``; stop (in place) the active runs whose cost fell by less
    than a relative ``ftol`` per iteration over the last ``patience`` iterations."""
    window.append(f.copy())
    if len(window) > patience:
        old = window.pop(0)
        slow = active & ((old - f) <= ftol * patience * np.abs(f))
        converged |= slow
        _stop(reason, slow, "ftol")
        active &= ~slow


def _evaluate_starts(objective, x):
    """Cost and gradient at the starts, which must all be feasible."""
    f, g = objective.evaluate(x)
    if not np.all(np.isfinite(f)):
        bad = int(np.flatnonzero(~np.isfinite(f))[0])
        raise ValueError(f"start {bad} is infeasible (its cost is not finite)")
    return f, g


def batch_bfgs(objective, x0, *, maxiter=1000, gtol=1e-10, ftol=1e-13, patience=30,
               callback=None):
    """BFGS with Armijo backtracking, run for a batch of starts in lock step.

    Each run keeps its own dense inverse-Hessian estimate; all trial points of an
    iteration are evaluated in one call of ``objective.evaluate``.  A run stops when its
    gradient norm falls below ``gtol * (1 + |f|)`` or its cost has decreased by less
    than a relative ``ftol`` per iteration over ``patience`` iterations.

    Parameters
    ----------
    objective : object with ``evaluate(X) -> (costs, grads)``
    x0 : (K, P) ndarray
        Feasible starts (finite cost).
    callback : callable, optional
        Called as ``callback(iteration, costs)`` after each iteration.
    """
    x = np.array(x0, dtype=float)
    K, P = x.shape
    f, g = _evaluate_starts(objective, x)
    H = np.broadcast_to(np.eye(P), (K, P, P)).copy()
    scaled = np.zeros(K, dtype=bool)
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    reason = _reasons(K)
    nit = np.zeros(K, dtype=int)
    best_window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        gnorm = np.linalg.norm(g, axis=1)
        done = active & (gnorm <= gtol * (1 + np.abs(f)))
        converged |= done
        _stop(reason, done, "gtol")
        active &= ~done
        if not active.any():
            break
        p = -np.einsum("kpq,kq->kp", H, g)
        uphill = np.einsum("kp,kp->k", p, g) >= 0
        H[uphill] = np.eye(P)
        p[uphill] = -g[uphill]
        # First step of a run: unit length in parameter space, as BFGS has no scale yet.
        t0 = np.where(scaled, 1.0, 1.0 / np.maximum(np.linalg.norm(p, axis=1), 1e-300))
        t0 = np.minimum(t0, 1.0)
        step, x_new, f_new, g_new = _backtrack(objective.evaluate, x, f, g, p, t0, active)
        moved = active & (step > 0)
        failed = active & ~moved
        # A failed line search with a curvature estimate: retry from steepest descent next time.
        retry = failed & scaled
        H[retry] = np.eye(P)
        scaled[retry] = False
        stalled = failed & ~retry
        converged |= stalled & (gnorm <= 1e-6 * (1 + np.abs(f)))
        _stop(reason, stalled, "stalled")
        active &= ~stalled
        s = x_new - x
        y = g_new - g
        sy = np.einsum("kp,kp->k", s, y)
        upd = moved & (sy > 1e-12 * np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1))
        first = upd & ~scaled
        if first.any():  # Nocedal & Wright (6.20): scale H0 before the first update.
            yy = np.einsum("kp,kp->k", y[first], y[first])
            H[first] = (sy[first] / yy)[:, None, None] * np.eye(P)
            scaled[first] = True
        if upd.any():  # the BFGS inverse update, all runs at once
            Hk, sk, yk = H[upd], s[upd], y[upd]
            rho = 1.0 / sy[upd]
            Hy = np.einsum("kpq,kq->kp", Hk, yk)
            yHy = np.einsum("kp,kp->k", yk, Hy)
            coef = (rho * rho * yHy + rho)[:, None, None]
            H[upd] = (Hk + (coef * sk[:, :, None] * sk[:, None, :])
                      - rho[:, None, None] * (Hy[:, :, None] * sk[:, None, :]
                                              + sk[:, :, None] * Hy[:, None, :]))
        x, f, g = x_new, f_new, g_new
        nit[moved] += 1
        _stop_stalled(best_window, f, active, converged, ftol, patience, reason)
        history.append(float(np.min(f)))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history, reason)


def batch_trust_region(objective, x0, *, maxiter=1000, hessian_every=50, delta0=0.5,
                       gtol=1e-10, ftol=1e-12, patience=100, prune=(), scaled=True,
                       arrow=None, solver="auto", normalize=None, callback=None):
    """Trust-region quasi-Newton (SR1) method for a batch of starts in lock step.

    The model Hessian of each run starts as a finite-difference Hessian
    (:func:`fd_hessian`), is refreshed that way every ``hessian_every`` iterations (0:
    never) and is updated by the symmetric rank-one formula in between, from every trial
    point whose gradient is finite, accepted or not -- SR1 can represent the negative
    curvature that this problem has almost everywhere, which BFGS cannot (updating from
    accepted trials only, or reusing a decomposition for a second iteration, ends much
    higher at equal iterations: ``benchmarks/RESULTS.md``).  Each iteration solves the
    trust-region subproblem to within 1 % of the radius
    (:func:`~mtcontrol.optimize.subproblems.dense_steps`: Cholesky-based More-Sorensen
    iterations, or an eigendecomposition for small problems and the hard case).  With ``scaled`` the
    region is measured in the relative variable ``p / (1 + |x|)``, which lets a run
    travel far out in geometrically growing strides; :func:`mtcontrol.fit` instead runs
    it on :class:`SinhCoordinates` with ``scaled=False``, which does the same and also makes
    the quadratic model follow costs that vary with log-parameters.  A trial point
    with a non-finite cost (for a fit: some ``-I + D_i W`` not Hurwitz) is rejected, so
    every accepted iterate stays feasible.

    A run stops when its gradient norm falls below ``gtol * (1 + |f|)``, when its trust
    region has shrunk below ``1e-12`` (scaled), or when its cost has decreased by less
    than a relative ``ftol`` per iteration over ``patience`` iterations.

    Parameters
    ----------
    objective : object with ``evaluate(X) -> (costs, grads)``
    x0 : (K, P) ndarray
        Feasible starts.
    maxiter : int
    hessian_every : int
        Iterations between finite-difference Hessians (each costs ``P`` gradients per run,
        evaluated as one batch); also the most SR1 terms a structured or spectral model
        keeps (a run that has used them up is refreshed early).
    delta0 : float
        Initial trust radius (scaled).
    prune : sequence of (int, int)
        Successive halving: ``(i, k)`` stops, after iteration ``i``, every run but the
        ``k`` lowest-cost ones still running (pruned runs are not ``converged``).
    scaled : bool
        Measure the region in ``p / (1 + |x|)`` (default) or in plain ``p``.
    arrow : (int, int) or Arrow, optional
        ``(shared, block)``: the Hessian is an arrow (:class:`Arrow`: the first
        ``shared`` parameters coupled to all, then blocks of ``block`` coupled only to
        them), as for any sum of terms ``f_i(shared, block_i)``.  The model Hessians
        then take their finite differences in ``shared + block`` gradients instead of
        ``P`` (from ``ARROW_MIN_PARAMS`` parameters on), and the structured solvers keep
        only these blocks and solve the subproblems on them.
    solver : {"auto", "dense", "spectral", "arrow", "cg"}
        The subproblem solver.  ``"dense"``: dense models, Cholesky-based More-Sorensen
        iterations (eigendecomposition below ``CHOLESKY_MIN_PARAMS`` parameters);
        ``"spectral"``: the same iteration in the eigenbasis of each model's last
        finite-difference Hessian, with the SR1 terms by Woodbury (``P k^2`` a
        factorization for ``k`` terms, one eigendecomposition per refresh);
        ``"arrow"``: the same iteration on block factorizations with a Schur complement
        on the shared block (cost linear in the number of blocks); ``"cg"``: Steihaug's
        truncated conjugate gradients, which use only products with the arrow model.
        ``"auto"`` (:func:`choose_solver`): dense below 128 parameters, else the one of
        least estimated work (:func:`solver_work`; ``"arrow"`` and ``"cg"`` need
        ``arrow``).
    normalize : callable, optional
        ``normalize(X) -> X'`` maps points to points of equal cost (a symmetry of the
        problem; for a fit, the network's balanced gauge).  The starts are normalized,
        and every run again just before each refresh of its model, so that a flat
        direction of the problem cannot carry a run off (the model is rebuilt there
        anyway).
    callback : callable, optional
        ``callback(iteration, costs)`` after each iteration.

    Returns
    -------
    BatchResult
    """
    x = np.array(x0, dtype=float)
    if normalize is not None:
        x = np.asarray(normalize(x), dtype=float)
    K, P = x.shape
    prune = dict(prune)
    if arrow is not None and not isinstance(arrow, Arrow):
        arrow = Arrow(*arrow)
    if solver == "auto":
        solver = choose_solver(P, arrow, hessian_every or 50)
    if solver not in SOLVERS or (solver in ("arrow", "cg") and arrow is None):
        raise ValueError(f"solver {solver!r}: expected 'auto' or one of {SOLVERS} "
                         "('arrow' and 'cg' need an arrow structure)")
    f, g = _evaluate_starts(objective, x)
    rank = hessian_every or 50
    if solver in ("arrow", "cg"):
        model = ArrowModel(arrow, K, P, solver, rank=rank)
    elif solver == "spectral":
        model = SpectralModel(K, P, arrow if P >= ARROW_MIN_PARAMS else None, rank)
    else:  # (below ARROW_MIN_PARAMS the plain differences: the path the budgets were tuned on)
        model = DenseModel(K, P, arrow if P >= ARROW_MIN_PARAMS else None)
    model.refresh(objective, np.arange(K), x, g, initial=True)
    delta = np.full(K, float(delta0))
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    reason = _reasons(K)
    nit = np.zeros(K, dtype=int)
    since_hessian = np.zeros(K, dtype=int)
    shift = np.zeros(K)
    window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        xa, ga = x[idx], g[idx]
        if scaled:
            sc = 1.0 + np.abs(xa)
            pt, predicted = model.steps(idx, ga * sc, sc, delta[idx], shift)
            step = pt * sc
        else:  # (the steps in plain p: no products with ones)
            pt, predicted = model.steps(idx, ga, None, delta[idx], shift)
            step = pt
        ft, gt = objective.evaluate(xa + step)
        finite = np.isfinite(ft)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(finite & (predicted > 0), (f[idx] - ft) / predicted, -1.0)
        norm = np.linalg.norm(pt, axis=1)
        delta[idx] = np.where(rho < 0.25, 0.25 * norm,
                              np.where((rho > 0.75) & (norm > 0.8 * delta[idx]),
                                       2.0 * delta[idx], delta[idx]))
        if finite.any():  # SR1 from every trial with a finite gradient, accepted or not
            model.update(idx[finite], step[finite], gt[finite] - ga[finite])
        accept = rho > 1e-4
        acc = idx[accept]
        x[acc] = xa[accept] + step[accept]
        f[acc] = ft[accept]
        g[acc] = gt[accept]
        nit[acc] += 1
        since_hessian[idx] += 1
        # (A structured model also refreshes when its rank-one terms are used up.)
        due = idx[((since_hessian[idx] >= hessian_every) if hessian_every else False)
                  | model.full[idx]]
        if due.size:
            if normalize is not None:
                _normalize_runs(objective, normalize, due, x, f, g)
            model.refresh(objective, due, x[due], g[due])
            since_hessian[due] = 0
        gnorm = np.linalg.norm(g, axis=1)
        small = gnorm <= gtol * (1 + np.abs(f))
        done = active & (small | (delta < 1e-12))
        converged |= done
        _stop(reason, done & small, "gtol")
        _stop(reason, done, "radius")
        active &= ~done
        _stop_stalled(window, f, active, converged, ftol, patience, reason)
        if it in prune:
            running = np.flatnonzero(active)
            keep = running[np.argsort(f[running], kind="stable")[:prune[it]]]
            _stop(reason, active, "pruned")
            reason[keep] = "maxiter"
            active[:] = False
            active[keep] = True
        # (The best cost so far: a normalized run's cost may move by rounding.)
        history.append(min(history[-1], float(np.min(f))))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history, reason)


def _normalize_runs(objective, normalize, rows, x, f, g):
    """Move the runs ``rows`` to their normalized points, in place, where those are
    feasible (their cost equals the old one up to rounding; the gradient changes)."""
    xn = np.asarray(normalize(x[rows]), dtype=float)
    fn, gn = objective.evaluate(xn)
    ok = np.isfinite(fn) & np.all(np.isfinite(gn), axis=1)
    keep = rows[ok]
    x[keep], f[keep], g[keep] = xn[ok], fn[ok], gn[ok]


def batch_gradient_descent(objective, x0, *, maxiter=5000, step0=1e-2, ftol=1e-13,
                           patience=50, callback=None):
    """Gradient descent with backtracking for a batch of starts.

    The paper's procedure: gradient descent with backtracking, for a batch of starts.

    (:func:`mtcontrol.fit` runs it on the paper's coordinates, in which the gains
    ``D_i`` are optimized directly.)  The step grows by 1.2 after each accepted step and halves on
    rejection (a step that leaves the Hurwitz set or fails Armijo's test is rejected).
    """
    x = np.array(x0, dtype=float)
    K = x.shape[0]
    f, g = objective.evaluate(x)
    t = np.full(K, step0)
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    reason = _reasons(K)
    nit = np.zeros(K, dtype=int)
    window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        if not active.any():
            break
        step, x_new, f_new, g_new = _backtrack(objective.evaluate, x, f, g, -g, t, active)
        moved = active & (step > 0)
        _stop(reason, active & ~moved, "stalled")
        active &= moved
        t = np.where(moved, 1.2 * np.maximum(step, 1e-300), t)
        x, f, g = x_new, f_new, g_new
        nit[moved] += 1
        _stop_stalled(window, f, active, converged, ftol, patience, reason)
        history.append(float(np.min(f)))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history, reason)


#: Fractions of ``maxiter`` after which :func:`halving_schedule` cuts: by default and,
#: in :func:`mtcontrol.fit`, with more than 16 starts and ``N > 2``.
HALVING_CUTS = (0.2, 0.35, 0.5, 0.7)
EARLY_HALVING_CUTS = (0.1, 0.25, 0.4, 0.6)


def halving_schedule(restarts: int, maxiter: int, cuts=HALVING_CUTS,
                     survivors: int = 2) -> list[tuple[int, int]]:
    """Successive halving: when to cut the running starts.

    Successive halving: after each fraction ``cuts`` of ``maxiter`` (20, 35, 50 and
    70 % by default) the running starts are cut to the best half, never below
    ``survivors`` (``(iteration, keep)`` pairs for :func:`batch_trust_region`).
    """
    schedule, keep = [], restarts
    for frac in cuts:
        if keep <= survivors:
            break
        keep = max(survivors, keep // 2)
        schedule.append((max(1, int(frac * maxiter)), keep))
    return schedule


class SinhCoordinates:
    """The objective in the coordinates ``u = arcsinh(theta)``, entry by entry.

    Near 0 the map is the identity; far out ``u ~ sign(theta) log(2 |theta|)``, so a
    quadratic model in ``u`` follows costs that change with the logarithm of a
    parameter.  That is the shape of this problem's deep valleys: along them a neuron's
    self-inhibition and its input weight grow by orders of magnitude while the cost
    keeps falling (a fast neuron approaching a static map), and a trust-region method
    in ``u`` travels them in far fewer iterations than one in ``theta``, even with
    relative steps (measured in ``benchmarks/RESULTS.md``).  The gradient is
    ``dJ/du = dJ/dtheta * cosh(u)``.
    """

    def __init__(self, objective):
        self.objective = objective
        self.n_params = objective.n_params

    @staticmethod
    def to_theta(u):
        with np.errstate(over="ignore"):  # beyond |u| ~ 710 theta is inf: infeasible
            return np.sinh(u)

    @staticmethod
    def from_theta(theta):
        return np.arcsinh(theta)

    def evaluate(self, u):
        u = np.asarray(u, dtype=float)
        costs, grads = self.objective.evaluate(self.to_theta(u))
        with np.errstate(over="ignore", invalid="ignore"):
            return costs, grads * np.cosh(u)

    def normalize(self, u):
        """The problem's ``normalize`` in these coordinates.

        The problem's ``normalize`` (see :func:`batch_trust_region`) in these
        coordinates.
        """
        return self.from_theta(self.objective.normalize(self.to_theta(u)))
