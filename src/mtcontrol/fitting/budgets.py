"""How long fits run: budget tables and successive-halving settings.

How long fits run: the budget tables of the fits and the successive-halving
settings.
"""

from __future__ import annotations

from ..optimize.drivers import (
    EARLY_HALVING_CUTS,
    HALVING_CUTS,
)
from ..optimize.models import ARROW_MIN_PARAMS

__all__ = ["BUDGETS", "budget_table", "default_budget", "halving_cuts", "SURVIVORS",
           "HESSIAN_EVERY", "run_settings", "CLOSED_LOOP_BUDGETS", "closed_loop_budget"]


#: The default budget of the ``"multistart"`` method: rows ``(N_max, M_max, restarts,
#: maxiter)``, the first row with ``N <= N_max`` and ``M <= M_max`` applies (``None``:
#: no limit).  Small controllers have genuine local minima and cheap iterations, so many
#: starts pay; larger ones need long runs into far-out valleys (the final cost falls
#: much faster than linearly with the iterations of the surviving runs) while an
#: iteration costs up to ``O(P^3)`` per run (``P`` parameters), so few starts and long
#: runs pay.  The last row holds for every larger size: a fit's cost then grows with
#: that of an iteration alone (``benchmarks/RESULTS.md``, "Scaling"; checked at sizes
#: up to (M, N) = (1000, 128) in ``tests/test_trust_region.py``).  The rows for
#: (M, N) = (5, 2), (5, 4), (5, 6) and (8, 4) were set on seeded target sets so that a
#: fit takes a small fraction of the naive multistart's time
#: (``benchmarks/fit_quality.py``); the others follow them.  The last row, with the
#: settings of :func:`run_settings`, beats the best of several naive BFGS runs in a
#: fraction of their time, and cheaper budgets lose the cost faster than they save time
#: (``benchmarks/scaling.py``; the figures are in ``benchmarks/RESULTS.md``).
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
    """:data:`BUDGETS` as a text table.

    :data:`BUDGETS` as a text table (used by the docs and ``mtcontrol fit --help``).
    """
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
    """Default ``(restarts, maxiter)`` of the multistart method.

    Default ``(restarts, maxiter)`` of the ``"multistart"`` method, from :data:`BUDGETS`.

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
    """The fractions of ``maxiter`` at which starts are halved.

    The fractions of ``maxiter`` at which :func:`mtcontrol.fit` halves the running starts.

    With more than 16 starts and ``N > 2`` the first cut comes after 10 % of the
    iterations (:data:`~mtcontrol.optimize.drivers.EARLY_HALVING_CUTS`), else after 20 %
    (:data:`~mtcontrol.optimize.drivers.HALVING_CUTS`): many starts are cheap to screen early,
    while a few need the time to separate, and so do the genuinely different local
    minima of ``N <= 2``.  For (8, 4), 20 starts cut early cost about what fewer starts
    cost with the later cuts, and remove most of the sets where those all missed the
    naive multistart's basin; for ``N <= 2`` early cuts made the median worse
    (``benchmarks/RESULTS.md``).
    """
    return EARLY_HALVING_CUTS if starts > 16 and N > 2 else HALVING_CUTS

#: How many starts the successive halving keeps to run on to ``maxiter``, and how many
#: iterations lie between two finite-difference Hessians: ``(survivors, hessian_every)``
#: below :data:`~mtcontrol.optimize.models.ARROW_MIN_PARAMS` parameters (every size of the
#: paper's figures and of the tuned budgets, whose results stay bit for bit) and from
#: there on.  Past those sizes a Hessian costs ``s + b`` gradients a run and an
#: iteration up to ``O(P^3)``, and the surviving runs need their iterations: there,
#: sparser Hessians and one survivor end at lower costs in less time
#: (``benchmarks/RESULTS.md``, "Scaling").
SURVIVORS = (2, 1)

HESSIAN_EVERY = (50, 100)


def run_settings(P: int) -> tuple[int, int]:
    """``(survivors, hessian_every)`` of the multistart method.

    ``(survivors, hessian_every)`` of the ``"multistart"`` method for ``P`` parameters
    (:data:`SURVIVORS`, :data:`HESSIAN_EVERY`).
    """
    large = P >= ARROW_MIN_PARAMS
    return SURVIVORS[large], HESSIAN_EVERY[large]

#: The default budget of :func:`mtcontrol.fit_closed_loop`: rows ``(P_max, restarts,
#: open_loop_maxiter, maxiter)`` (``P`` the parameters; the first row with ``P <= P_max``
#: applies, ``None``: no limit): the open-loop stage's starts and iterations, and the
#: iterations of the closed-loop refinement and of the last polishing stage, measured in
#: ``benchmarks/closed_loop_quality.py``.  Small networks get twice the starts: the
#: demo's four plants at N = 2 (16 parameters) have a wide basin at loop errors near 1,
#: which half as many starts fail to leave on some seeds (``benchmarks/RESULTS.md``).
CLOSED_LOOP_BUDGETS = (
    (20, 32, 400, 300),
    (None, 16, 400, 300),
)


def closed_loop_budget(M: int, N: int, m: int = 1, p: int = 1) -> tuple[int, int, int]:
    """Default budget of :func:`mtcontrol.fit_closed_loop`.

    Default ``(restarts, open_loop_maxiter, maxiter)`` of :func:`mtcontrol.fit_closed_loop`
    for ``M`` tasks, order ``N``, ``m`` inputs and ``p`` outputs (:data:`CLOSED_LOOP_BUDGETS`).
    """
    P = N * N + N * m + p * N + M * N
    for p_max, restarts, open_loop_maxiter, maxiter in CLOSED_LOOP_BUDGETS:
        if p_max is None or P <= p_max:
            return restarts, open_loop_maxiter, maxiter
    raise AssertionError("the last row of CLOSED_LOOP_BUDGETS has no limit")  # pragma: no cover
