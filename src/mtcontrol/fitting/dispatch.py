"""Fitting the neural controller to a set of targets: :func:`fit`.

:func:`fit` minimizes the multi-task H2 cost (paper eq. 5) over ``W``, ``B``, ``C`` and
the per-task pre-activations ``z_i`` (``D_i = sigmoid(z_i)``, Theorem 1's coordinate),
and returns a :class:`~mtcontrol.fitting.results.FitResult`.  Three methods (:data:`METHODS`):

``"multistart"`` (default)
    Starts (the Theorem 3 construction and random ones with self-inhibited neurons,
    :mod:`mtcontrol.fitting.starts`; how many and how long:
    :func:`~mtcontrol.fitting.budgets.default_budget`) run as one batch by a trust-region SR1
    method (:func:`~mtcontrol.optimize.drivers.batch_trust_region`) with periodic
    finite-difference Hessians, in the coordinates ``arcsinh(theta)``
    (:class:`~mtcontrol.optimize.drivers.SinhCoordinates`), pruned by successive halving to the
    2 best (1 from 128 parameters on: :func:`~mtcontrol.fitting.budgets.run_settings`), which
    run on to ``maxiter``.  The optimizer is told the Hessian's arrow
    structure (``MultiTaskObjective.arrow``: ``W``, ``B``, ``C`` shared, one block per
    task) and picks its subproblem solver by size
    (:func:`~mtcontrol.optimize.models.choose_solver`).  The problem is strongly non-convex and its
    good minima lie far out (fast neurons, saturated gains), along valleys in which
    parameters grow by orders of magnitude; on random target sets this finds lower
    costs than many long BFGS runs in a small fraction of their time
    (``benchmarks/fit_quality.py``, ``benchmarks/RESULTS.md``).
``"bfgs"``
    Quasi-Newton from several random starts run as one batch
    (:func:`~mtcontrol.optimize.drivers.batch_bfgs`), the best one kept.
``"paper-gd"``
    The paper's procedure: plain gradient descent on ``(W, B, C, D_i)`` with the
    Theorem 2 gradient (:class:`PaperCoordinates`), ``D_i`` kept inside
    ``[sigmoid(-z_max), sigmoid(z_max)]``.

:func:`fit` checks its arguments once, then runs one private function per method
(``_METHODS``, as ``scipy.optimize.minimize`` does); with ``plants`` it runs the
closed-loop fit (:mod:`mtcontrol.fitting.closed_loop`).

All of them reject (or shorten) any step that leaves the set where every
``-I + D_i W`` is Hurwitz (the objective is ``inf`` outside it), so every accepted
iterate, and the result, has finite cost.
"""

from __future__ import annotations

import time

import numpy as np
from threadpoolctl import threadpool_limits

from .._defaults import DEFAULT_METHOD, METHODS, Z_MAX
from .._progress import progress_callback, status
from .._validation import check_choice, check_positive_int, check_seed, check_weights, check_z_max
from ..activation import logit, sigmoid
from ..exceptions import InvalidInputError
from ..model.targets import as_targets
from ..objective.batched import MultiTaskObjective
from ..optimize.drivers import batch_bfgs, batch_gradient_descent
from ._memory import check_fit_memory, memory_limit
from .budgets import closed_loop_budget, default_budget
from .closed_loop import fit_closed_loop
from .results import FitResult, warn_unconverged
from .starts import initial_point, multistart_starts, random_starts, run_multistart

__all__ = ["fit", "PaperCoordinates"]


class PaperCoordinates:
    """The objective in the paper's coordinates ``(W, B, C, D_1..D_M)``.

    ``D`` is projected onto ``[sigmoid(-z_max), sigmoid(z_max)]``, so ``|z| <= z_max``
    holds for every iterate, as in the other method.
    """

    def __init__(self, objective: MultiTaskObjective):
        self.objective = objective
        self.n_params = objective.n_params
        zm = min(objective.z_max, 35.0)
        self.lo, self.hi = sigmoid(-zm), sigmoid(zm)
        self._d = slice(objective.n_params - objective.M * objective.N, None)

    def to_paper(self, theta):
        x = np.array(theta, dtype=float)
        x[..., self._d] = sigmoid(self.objective.z_from_zeta(theta[..., self._d]))
        return x

    def from_paper(self, x):
        theta = np.array(x, dtype=float)
        D = np.clip(x[..., self._d], self.lo, self.hi)
        theta[..., self._d] = self.objective.zeta_from_z(logit(D))
        return theta

    def evaluate(self, x):
        x = np.array(x, dtype=float)
        outside = np.any((x[:, self._d] < self.lo) | (x[:, self._d] > self.hi), axis=1)
        costs, grads = self.objective.evaluate(self.from_paper(x))
        # Chain back from zeta to D: dJ/dD = dJ/dzeta / (dzeta/dD).
        D = x[:, self._d]
        z = logit(np.clip(D, self.lo, self.hi))
        dzeta_dD = 1.0 / (D * (1 - D))
        if not np.isinf(self.objective.z_max):
            dzeta_dD = dzeta_dD / np.maximum(1 - (z / self.objective.z_max) ** 2, 1e-300)
        grads[:, self._d] = grads[:, self._d] / dzeta_dD
        costs = np.where(outside, np.inf, costs)
        return costs, grads


def fit(targets, N, *, seed=0, method=DEFAULT_METHOD, maxiter=None, restarts=None,
        weights=None, z_max=Z_MAX, gain_penalty=None, init=None, plants=None, progress=False,
        max_memory="auto", sign=None) -> FitResult:
    """Fit a neural controller of order ``N`` to the targets.

    Its linearizations about the tasks' equilibria are fitted to ``targets``.

    Parameters
    ----------
    targets : sequence
        ``M`` stable, strictly proper targets with common input/output sizes
        (control.StateSpace, scipy.signal.StateSpace or ``(A, B, C)`` tuples).
    N : int
        Controller order (number of neurons).
    seed : int
        Seed of the random starts; the result is deterministic for a given seed.
    method : {"multistart", "bfgs", "paper-gd"}
        See :mod:`mtcontrol.fitting`.
    maxiter : int, optional
        Iterations of the longest-running start (default:
        :func:`~mtcontrol.fitting.budgets.default_budget` for
        ``"multistart"``, 2000 for BFGS, 20000 for gradient descent).
    restarts : int, optional
        Number of starts, run as one batch (default:
        :func:`~mtcontrol.fitting.budgets.default_budget` for
        ``"multistart"``, 8 otherwise); the best result is kept.
    weights : None, "relative" or (M,) array_like
        Task weights (:func:`mtcontrol.objective.reference.resolve_weights`); ``None``
        is the paper's.
        ``"relative"`` divides each term by the squared H2 norm of the system it
        approximates: the target, or with ``plants`` the desired closed loop.
    z_max : float
        Bound on the pre-activations ``|z_i|`` (``inf`` for none).  Large ``z`` saturates
        ``D`` into 0/1 masks and makes ``x_eq = softplus(z)`` and the offset ``C x_eq``
        huge, which is bad for the nonlinear controller; 20 keeps ``D`` within 2e-9 of
        the open interval's ends.
    init : FitResult, mapping or list of them, optional
        Extra starting points (see :func:`~mtcontrol.fitting.starts.initial_point`), run beside
        the random ones
        (and never pruned before the random ones that do worse).
    gain_penalty : float, optional
        Weight of the conditioning term, the network's size that no diagonal rescaling
        can shrink (:meth:`mtcontrol.objective.coordinates.NetworkCoordinates.gain`).  Default: 0
        (the paper's objective as it stands), or with ``plants`` the closed-loop fit's
        measured default.
    plants : sequence of control.StateSpace, optional
        One plant per target: fit the closed loops instead of the controllers
        (:func:`mtcontrol.fit_closed_loop`, in one BLAS thread as every fit; ``method``
        must then be the default, and ``max_memory`` guards its open-loop stage).
    progress : bool or None
        Show a tqdm progress bar over iterations (``None``: only on a terminal).
    max_memory : "auto", float or None
        Refuse, before any work, a fit whose estimated memory
        (:func:`mtcontrol.fitting._memory.fit_memory_estimate`; with ``plants``, of its
        open-loop stage) exceeds this many bytes; ``"auto"`` is the memory available now,
        ``None`` skips the check.
    sign : {1, -1}, optional
        With ``plants``: the loop convention of the targets (default ``+1``,
        :func:`mtcontrol.fit_closed_loop`); without plants no loop is formed and it may
        not be given.

    Returns
    -------
    FitResult

    Examples
    --------
    >>> import mtcontrol
    >>> targets = mtcontrol.random_targets(3, n=2, seed=0)
    >>> result = mtcontrol.fit(targets, N=2, seed=0, restarts=4, maxiter=50)
    >>> result.pre_activation.shape
    (3, 2)
    """
    start_time = time.perf_counter()
    N = check_positive_int("N", N)
    seed = check_seed("seed", seed)
    check_choice("method", method, METHODS)
    if restarts is not None:
        restarts = check_positive_int("restarts", restarts)
    if maxiter is not None:
        maxiter = check_positive_int("maxiter", maxiter)
    z_max = check_z_max("z_max", z_max)
    memory_limit(max_memory)  # its value checked before any work
    check_weights(weights)
    if plants is None and sign is not None:
        raise InvalidInputError("sign= applies to closed-loop fits: give plants= as well (an "
                                "open-loop fit forms no loop; its loops take sign= where "
                                "they are formed, e.g. mtcontrol.loop_errors)")
    if plants is not None and method != DEFAULT_METHOD:
        raise InvalidInputError(f"method={method!r} applies to open-loop fits: with plants= "
                                "the closed-loop fit (mtcontrol.fit_closed_loop) runs")
    targets = as_targets(targets)
    inits = [] if init is None else list(init) if isinstance(init, (list, tuple)) else [init]
    # One BLAS thread: the matrices are small, and threads only add contention
    # (benchmarks/RESULTS.md, "Scaling").
    with threadpool_limits(limits=1, user_api="blas"):
        if plants is not None:
            return _closed_loop(targets, plants, N, seed=seed, maxiter=maxiter,
                                restarts=restarts, weights=weights, z_max=z_max,
                                gain_penalty=gain_penalty, inits=inits, progress=progress,
                                max_memory=max_memory, sign=1 if sign is None else sign)
        return _open_loop(targets, N, method=method, seed=seed, maxiter=maxiter,
                          restarts=restarts, weights=weights, z_max=z_max,
                          gain_penalty=gain_penalty, inits=inits, progress=progress,
                          max_memory=max_memory, start_time=start_time)


def _closed_loop(targets, plants, N, *, seed, maxiter, restarts, weights, z_max, gain_penalty,
                 inits, progress, max_memory, sign) -> FitResult:
    """``fit(..., plants=...)``: :func:`~mtcontrol.fitting.closed_loop.fit_closed_loop`,
    after the memory guard of its open-loop stage (a lower bound of the whole fit's)."""
    M, m, p = len(targets), targets[0].m, targets[0].p
    check_fit_memory([t.n for t in targets], N, m, p,
                     (restarts or closed_loop_budget(M, N, m, p)[0]) + len(inits),
                     DEFAULT_METHOD, max_memory)
    penalty = {} if gain_penalty is None else {"gain_penalty": gain_penalty}
    return fit_closed_loop(targets, plants, N, seed=seed, maxiter=maxiter,
                           restarts=restarts, weights=weights, z_max=z_max,
                           init=inits or None, progress=progress, sign=sign, **penalty)


def _open_loop(targets, N, *, method, seed, maxiter, restarts, weights, z_max, gain_penalty,
               inits, progress, max_memory, start_time) -> FitResult:
    """The open-loop fit: the method's budget and starts, its run (one private function
    per method, :data:`_METHODS`), the best run in the balanced gauge."""
    budget, make_starts, run_method = _METHODS[method]
    default_restarts, default_maxiter = budget(len(targets), N)
    restarts = restarts or default_restarts
    maxiter = maxiter or default_maxiter
    check_fit_memory([t.n for t in targets], N, targets[0].m, targets[0].p,
                     restarts + len(inits), method, max_memory)
    status(progress, f"fit: preparing {len(targets)} targets and {restarts} starts (N = {N})")
    objective = MultiTaskObjective(targets, N, weights=weights, z_max=z_max,
                                   gain_penalty=gain_penalty or 0.0)
    rng = np.random.default_rng(seed)
    x0 = make_starts(objective, restarts, rng)
    if inits:
        extra = np.vstack([initial_point(objective, i)[None] for i in inits])
        nonfinite = np.flatnonzero(~np.all(np.isfinite(extra), axis=1))
        if nonfinite.size:
            raise InvalidInputError(f"init {int(nonfinite[0])} has NaN or inf entries")
        bad = np.flatnonzero(~np.isfinite(objective.evaluate(extra)[0]))
        if bad.size:
            raise InvalidInputError(f"init {int(bad[0])}: some -I + D_i W is not Hurwitz, so "
                                    "its cost is infinite and it cannot start a fit")
        x0 = np.vstack([x0, extra])

    info = {"restarts": restarts, "maxiter": maxiter}
    with progress_callback(progress, f"fit N={N} M={objective.M}", maxiter) as callback:
        run, x_best_all, extra_info = run_method(objective, x0, maxiter, callback)
    info.update(extra_info)
    best = int(np.argmin(run.cost))
    info["restart_costs"] = run.cost.tolist()
    if objective.gain_penalty:
        info["gain_penalty"] = objective.gain_penalty
    # The network is returned in its balanced realization (the same linearizations).
    theta = objective.normalize(x_best_all[best])
    W, B, C, _ = objective.unpack(theta)
    # Its size; the per-loop figures need plants (mtcontrol.model.feedback.conditioning).
    info["conditioning"] = {"W_norm": float(np.linalg.norm(W)),
                            "gain": float(objective.coordinates.gain(W, B, C)[0])}
    result = FitResult.from_objective(objective, theta, method=method, seed=seed,
                                      converged=bool(run.converged[best]),
                                      nit=int(run.nit[best]), history=run.history,
                                      start_time=start_time, info=info,
                                      reason=run.reason[best])
    warn_unconverged(result)
    return result


def _run_multistart(objective, x0, maxiter, callback):
    """``"multistart"``: one batched trust-region run pruned by successive halving
    (:func:`~mtcontrol.fitting.starts.run_multistart`)."""
    run, x, schedule = run_multistart(objective, x0, maxiter, callback=callback)
    return run, x, {"schedule": schedule}


def _run_bfgs(objective, x0, maxiter, callback):
    """``"bfgs"``: batched BFGS from every start
    (:func:`~mtcontrol.optimize.drivers.batch_bfgs`)."""
    run = batch_bfgs(objective, x0, maxiter=maxiter, callback=callback)
    return run, run.x, {}


def _run_paper_gd(objective, x0, maxiter, callback):
    """``"paper-gd"``: gradient descent in the paper's coordinates (:class:`PaperCoordinates`)."""
    view = PaperCoordinates(objective)
    run = batch_gradient_descent(view, view.to_paper(x0), maxiter=maxiter, callback=callback)
    return run, view.from_paper(run.x), {}


#: Per method of :data:`~mtcontrol._defaults.METHODS`: its default ``(restarts,
#: maxiter)`` for ``(M, N)``, its starts ``(objective, restarts, rng) -> (K, P)`` and its
#: run ``(objective, x0, maxiter, callback) -> (BatchResult, final points, info)``.
_METHODS = {
    "multistart": (default_budget, multistart_starts, _run_multistart),
    "bfgs": (lambda M, N: (8, 2000), random_starts, _run_bfgs),
    "paper-gd": (lambda M, N: (8, 20000), random_starts, _run_paper_gd),
}
