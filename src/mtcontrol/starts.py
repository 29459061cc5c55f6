"""Where fits start and how long they run: starting points and budgets.

:func:`random_starts` draws feasible random starts, :func:`structured_starts` the
controller of Theorem 3's construction, :func:`initial_point` turns a user's start into
a parameter vector; :data:`BUDGETS` (one table) fixes the default number of starts and
iterations of the ``"multistart"`` method for every ``(M, N)``, :func:`default_budget`
reads it, and :func:`halving_cuts` chooses the successive-halving schedule.
"""

from __future__ import annotations

import numpy as np

from .activation import logit
from .bounds import upper_bound
from .exceptions import InvalidInputError
from .multitask_objective import MultiTaskObjective
from .optimize import (
    ARROW_MIN_PARAMS,
    EARLY_HALVING_CUTS,
    HALVING_CUTS,
    SinhCoordinates,
    batch_trust_region,
    halving_schedule,
)
from .results import FitResult
from .targets import Target

__all__ = ["random_starts", "structured_starts", "multistart_starts", "initial_point",
           "BUDGETS", "default_budget", "budget_table", "halving_cuts", "SURVIVORS",
           "HESSIAN_EVERY", "run_settings", "run_multistart", "CLOSED_LOOP_BUDGETS",
           "closed_loop_budget"]


def random_starts(objective: MultiTaskObjective, count: int, rng: np.random.Generator,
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


def structured_starts(objective: MultiTaskObjective) -> np.ndarray:
    """Starts built from the targets, shape (k, P), k in {0, 1}.

    The controller of the proof of Theorem 3 (:func:`mtcontrol.bounds.upper_bound`): the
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
    """The starts of the ``"multistart"`` method, shape (restarts, P): the Theorem 3
    construction (:func:`structured_starts`) and random starts with self-inhibited
    neurons and spread gains, which reach the deep minima far more often than small
    random ones (``benchmarks/RESULTS.md``)."""
    return np.vstack([structured_starts(objective),
                      random_starts(objective, restarts, rng, self_inhibition=(0.5, 50.0),
                                    z_scale=3.0)])[:restarts]


def initial_point(objective: MultiTaskObjective, init) -> np.ndarray:
    """A user-supplied start as a parameter vector.

    ``init`` is a :class:`FitResult` or a mapping with ``W``, ``B``, ``C`` and either the
    gains ``D`` ((M, N), in (0, 1)) or the pre-activations ``pre_activation`` ((M, N));
    pre-activations beyond ``z_max`` are clipped to it.
    """
    if isinstance(init, FitResult):
        W, B, C, z = init.controller.W, init.controller.B, init.controller.C, init.pre_activation
    else:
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


#: The default budget of the ``"multistart"`` method: rows ``(N_max, M_max, restarts,
#: maxiter)``, the first row with ``N <= N_max`` and ``M <= M_max`` applies (``None``:
#: no limit).  Small controllers have genuine local minima and cheap iterations, so many
#: starts pay; larger ones need long runs into far-out valleys (the final cost falls
#: much faster than linearly with the iterations of the surviving runs) while an
#: iteration costs up to ``O(P^3)`` per run (``P`` parameters), so few starts and long
#: runs pay.  The last row holds for every larger size: a fit's cost then grows with
#: that of an iteration alone (``benchmarks/RESULTS.md``, "Scaling"; checked at sizes
#: up to (M, N) = (1000, 128) in ``tests/test_trust_region.py``).  The rows for
#: (M, N) = (5, 2), (5, 4), (5, 6) and (8, 4) were set on seeded
#: target sets so that a fit takes at most about 1/20 of the naive multistart's time
#: (``benchmarks/fit_quality.py``, ``benchmarks/RESULTS.md``); the others follow them.
#: With the settings of :func:`run_settings` this last row reaches, on 15 unseen sets
#: each, a median cost 0.31 (10, 8) and 0.045 (5, 16) times the best of 8 naive BFGS
#: runs in 1/32 and 1/27 of their time; cheaper budgets were measured to lose the cost
#: faster than they save time (``benchmarks/scaling.py``, ``benchmarks/RESULTS.md``).
BUDGETS = (
    (2, None, 32, 600),
    (4, 6, 8, 600),
    (4, 8, 20, 800),
    (4, None, 16, 700),
    (6, None, 6, 500),
    (None, None, 4, 400),
)


def _range(previous, limit) -> str:
    lo = 1 if previous is None else previous + 1
    if limit is None:
        return f">= {lo}"
    return str(lo) if lo == limit else f"{lo}-{limit}"


def budget_table() -> str:
    """:data:`BUDGETS` as a text table (used by the docs and ``mtcontrol fit --help``)."""
    lines = ["N       M       restarts  maxiter"]
    prev_n, prev_m = None, {}
    for n_max, m_max, restarts, maxiter in BUDGETS:
        n_text = _range(prev_n, n_max)
        m_text = _range(prev_m.get(n_max), m_max)
        lines.append(f"{n_text:<8}{m_text:<8}{restarts:<10}{maxiter}")
        prev_m[n_max] = m_max
        if m_max is None:
            prev_n = n_max
    return "\n".join(lines)


def default_budget(M: int, N: int) -> tuple[int, int]:
    """Default ``(restarts, maxiter)`` of the ``"multistart"`` method, from :data:`BUDGETS`.

    ::

{table}
    """
    for n_max, m_max, restarts, maxiter in BUDGETS:
        if (n_max is None or N <= n_max) and (m_max is None or M <= m_max):
            return restarts, maxiter
    raise AssertionError("the last row of BUDGETS has no limits")  # pragma: no cover


default_budget.__doc__ = default_budget.__doc__.format(
    table="\n".join("        " + line for line in budget_table().splitlines()))


def halving_cuts(starts: int, N: int) -> tuple:
    """The fractions of ``maxiter`` at which :func:`mtcontrol.fit` halves the running starts.

    With more than 16 starts and ``N > 2`` the first cut comes after 10 % of the
    iterations (:data:`~mtcontrol.optimize.EARLY_HALVING_CUTS`), else after 20 %
    (:data:`~mtcontrol.optimize.HALVING_CUTS`): many starts are cheap to screen early,
    while a few need the time to separate, and so do the genuinely different local
    minima of ``N <= 2``.  For (8, 4), 20 starts cut early cost about what 12 to 16 cost
    with the later cuts, and remove most of the sets where 12 starts all missed the
    naive multistart's basin (32 benchmark sets: 90th percentile of the cost ratio 2.05
    -> 0.92, worst 4.2 -> 1.3); for ``N <= 2`` early cuts made the median worse.
    """
    return EARLY_HALVING_CUTS if starts > 16 and N > 2 else HALVING_CUTS


#: How many starts the successive halving keeps to run on to ``maxiter``, and how many
#: iterations lie between two finite-difference Hessians: ``(survivors, hessian_every)``
#: below :data:`~mtcontrol.optimize.ARROW_MIN_PARAMS` parameters (every size of the
#: paper's figures and of the tuned budgets, whose results stay bit for bit) and from
#: there on.  Past those sizes a Hessian costs ``s + b`` gradients a run and an
#: iteration up to ``O(P^3)``, and the surviving runs need their iterations: on 10
#: seeded (M, N) = (10, 8) sets, Hessians every 100 iterations ended at half the cost
#: of every 50 (geometric mean) in 0.9 of the time, and with one survivor (from 35 %
#: of the iterations on) at 0.59 of it in 0.72 of the time (``benchmarks/RESULTS.md``,
#: "Scaling").
SURVIVORS = (2, 1)
HESSIAN_EVERY = (50, 100)


def run_settings(P: int) -> tuple[int, int]:
    """``(survivors, hessian_every)`` of the ``"multistart"`` method for ``P`` parameters
    (:data:`SURVIVORS`, :data:`HESSIAN_EVERY`)."""
    large = P >= ARROW_MIN_PARAMS
    return SURVIVORS[large], HESSIAN_EVERY[large]


def run_multistart(objective, x0, maxiter: int, *, callback=None):
    """Run starts ``x0`` (K, P) by the ``"multistart"`` method: one batched trust-region
    SR1 run in the coordinates ``arcsinh(theta)``, pruned by successive halving
    (:func:`halving_cuts`, :func:`run_settings`).

    The network's gauge is not held during the run: in these coordinates the runs that
    moved to the balanced gauge at every model refresh ended higher on three of four
    measured sets (up to 40 times; ``benchmarks/RESULTS.md``), so only the result is
    balanced (by the callers).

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


#: The default budget of :func:`mtcontrol.fit_closed_loop`: rows ``(P_max, restarts,
#: open_loop_maxiter, maxiter)`` (``P`` the parameters; the first row with ``P <= P_max``
#: applies, ``None``: no limit): the open-loop stage's starts and iterations, and the
#: iterations of the closed-loop refinement and of the last polishing stage, measured in
#: ``benchmarks/closed_loop_quality.py``.  Small networks get twice the starts: the
#: demo's four plants at N = 2 (16 parameters) have a wide basin at loop errors near 1,
#: which 16 starts left on 2 of 5 seeds and 32 starts on none, at a few seconds.
CLOSED_LOOP_BUDGETS = (
    (20, 32, 400, 300),
    (None, 16, 400, 300),
)


def closed_loop_budget(M: int, N: int, m: int = 1, p: int = 1) -> tuple[int, int, int]:
    """Default ``(restarts, open_loop_maxiter, maxiter)`` of :func:`mtcontrol.fit_closed_loop`
    for ``M`` tasks, order ``N``, ``m`` inputs and ``p`` outputs (:data:`CLOSED_LOOP_BUDGETS`)."""
    P = N * N + N * m + p * N + M * N
    for p_max, restarts, open_loop_maxiter, maxiter in CLOSED_LOOP_BUDGETS:
        if p_max is None or P <= p_max:
            return restarts, open_loop_maxiter, maxiter
    raise AssertionError("the last row of CLOSED_LOOP_BUDGETS has no limit")  # pragma: no cover
