"""The paper's random-target experiments, Figures 3-5.

The paper's random-target experiments (Figures 3, 4 and 5) as sweeps of :class:`Task`.

Protocols (the paper's Section 5 and Figs. 3-5)
    ``fig3``: 17 sets of ``M = 5`` targets, ``N = 1..8``.
    ``fig4``: 100 sets of 10 targets; for each set the first ``M = 3..10``, ``N = 4``.
    ``fig5``: the fits of ``fig4`` (the same tasks, hence the same rows), each with the
    Theorem 3 upper bound; the figure is the mean over the sets of cost and bound.

Seeds
    Everything is drawn from one integer ``seed`` (``--seed``, default 0) through
    :class:`numpy.random.SeedSequence`, so that sets of different protocols and of
    different base seeds are independent streams:

    * set ``s`` of a protocol: ``set_seed = SeedSequence([seed, stream, s])
      .generate_state(1)[0]``, with ``stream`` 3 for ``fig3`` and 4 for ``fig4``; its
      targets are ``random_targets(M, 2, seed=set_seed)``, which are the first ``M`` of
      ``random_targets(10, 2, seed=set_seed)`` (the draw is sequential);
    * the fit of set ``s`` with ``M`` targets and order ``N``:
      ``seed = SeedSequence([seed, stream, s, M, N]).generate_state(1)[0]``.

    Both are recorded in every row, so any row can be refitted by hand.
    ``--quick`` keeps the first sets of the full protocol (same seeds), so its rows are
    a subset of the full run's.

Statistics
    Box statistics follow MATLAB's ``boxplot``, which drew the paper's figures:
    quartiles by MATLAB's ``prctile`` convention (numpy's ``method="hazen"``), whiskers
    to the most extreme values within 1.5 interquartile ranges of the box (the paper's
    "approximately 99.3 % of the data"), the rest outliers.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .._defaults import DEFAULT_METHOD, METHODS
from .._validation import check_integer
from ..bounds.upper import upper_bound
from ..exceptions import ConvergenceWarning, InvalidInputError
from ..fitting.dispatch import fit
from ..model.targets import as_targets, h2_norm_squared, random_targets
from ..sweeps.store import (
    TASK_FIELDS,
    row_key,
)
from .plots import box_stats

__all__ = ["Task", "Protocol", "PROTOCOLS", "FIGURES", "PAPER", "set_seed", "fit_seed",
           "protocol_tasks", "figure_tasks", "expand_figures", "box_summary",
           "mean_summary", "rows_for"]


@dataclass(frozen=True)
class Task:
    """One fit of a sweep.

    Parameters
    ----------
    experiment : str
        Name of the protocol the task belongs to (``"fig3"``, ``"fig4"``, ...).
    set_index : int
        Index of the target set within the protocol.
    M, N : int
        Number of targets and controller order.
    set_seed : int
        Seed of the target set: the targets are the first ``M`` systems drawn by
        ``mtcontrol.random_targets(M', n, seed=set_seed)`` for any ``M' >= M`` (the draw
        is sequential, so ``random_targets(M, ...)`` is exactly the first ``M`` of a larger
        draw with the same seed).
    seed : int
        Seed of the fit (``mtcontrol.fit(..., seed=seed)``).
    n : int
        State size of each target (2 in the paper).
    method : str
        Fit method (:data:`mtcontrol._defaults.METHODS`; default :data:`DEFAULT_METHOD`, that of
        :func:`mtcontrol.fit`).
    restarts, maxiter : int or None
        Passed to :func:`mtcontrol.fit`; ``None`` keeps its defaults.
    bound : bool
        Whether the row gets the Theorem 3 upper bound
        (``mtcontrol.bounds.upper.upper_bound(targets, N).value``); otherwise ``bound`` is
        ``None``.

    Notes
    -----
    To sweep another family of targets, subclass :class:`Task`, override
    :meth:`targets` and give the subclass another ``experiment`` name; the subclass must
    be importable by the workers.
    """

    experiment: str
    set_index: int
    M: int
    N: int
    set_seed: int
    seed: int
    n: int = 2
    method: str = DEFAULT_METHOD
    restarts: int | None = None
    maxiter: int | None = None
    bound: bool = True

    def __post_init__(self):
        label = f"task {self.experiment!r} set {self.set_index!r}"
        if not isinstance(self.experiment, str) or not self.experiment:
            raise InvalidInputError(f"{label}: experiment must be a nonempty string")
        # Kept as Python ints (numpy integers are accepted): rows are JSON.
        for name, minimum in (("set_index", 0), ("M", 1), ("N", 1), ("set_seed", 0),
                              ("seed", 0), ("n", 1)):
            object.__setattr__(self, name,
                               check_integer(name, getattr(self, name), minimum, label))
        for name in ("restarts", "maxiter"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, check_integer(name, getattr(self, name), 1, label))
        if self.method not in METHODS:
            raise InvalidInputError(
                f"{label}: method must be one of {METHODS}, got {self.method!r}")
        if not isinstance(self.bound, bool):
            raise InvalidInputError(f"{label}: bound must be True or False, got {self.bound!r}")

    @property
    def key(self) -> tuple:
        """The task fields as a tuple: what identifies the task's row."""
        return tuple(getattr(self, f) for f in TASK_FIELDS)

    def describe(self) -> str:
        return f"{self.experiment} set {self.set_index} M={self.M} N={self.N} {self.method}"

    def expected_cost(self) -> float:
        """A rough proxy of the fit's time, in arbitrary units: ``40 + M N (M + N)``.

        On the default fit of the paper's targets it is about proportional to the
        seconds (``benchmarks/RESULTS.md``).  The sweep
        submits the largest tasks first, so that the last to finish are short ones, and
        weighs its progress bar (and so its ETA) with it.
        """
        return 40.0 + self.M * self.N * (self.M + self.N)

    def targets(self) -> list:
        """The task's ``M`` targets (``control.StateSpace``)."""
        return random_targets(self.M, self.n, seed=self.set_seed)

    def run(self) -> dict:
        """Fit (and bound) the task; return its row (see :data:`ROW_FIELDS`)."""
        start = time.perf_counter()
        targets = as_targets(self.targets())
        options = {k: getattr(self, k) for k in ("restarts", "maxiter")
                   if getattr(self, k) is not None}
        with warnings.catch_warnings():
            # The row records it (success); thousands of fits at fixed budgets would
            # each say so.
            warnings.simplefilter("ignore", ConvergenceWarning)
            result = fit(targets, self.N, seed=self.seed, method=self.method, **options)
        bound = float(upper_bound(targets, self.N).value) if self.bound else None
        row = {f: getattr(self, f) for f in TASK_FIELDS if f != "bound"}
        row.update(
            cost=float(result.cost),
            bound=bound,
            trivial_cost=float(sum(h2_norm_squared(t) for t in targets)),
            task_costs=[float(c) for c in result.task_costs],
            success=bool(result.success),
            nit=int(result.nit),
            seconds=time.perf_counter() - start,
        )
        return row


@dataclass(frozen=True)
class Protocol:
    """A grid of fits over random target sets.

    Attributes
    ----------
    name : str
        The ``experiment`` name of its rows.
    sets, quick_sets : int
        Number of target sets at the paper's scale and with ``--quick``.
    sizes, orders : tuple of int
        The ``M`` and ``N`` values; every set is fitted for each pair.
    stream : int
        Seed stream of the protocol (see the module docstring).
    """

    name: str
    sets: int
    quick_sets: int
    sizes: tuple
    orders: tuple
    stream: int


PROTOCOLS = {
    "fig3": Protocol("fig3", sets=17, quick_sets=3, sizes=(5,), orders=tuple(range(1, 9)),
                     stream=3),
    "fig4": Protocol("fig4", sets=100, quick_sets=2, sizes=tuple(range(3, 11)), orders=(4,),
                     stream=4),
}

#: The protocol whose rows each figure shows.
FIGURES = {"fig3": "fig3", "fig4": "fig4", "fig5": "fig4"}

#: The paper's numbers, read off the figures' sources (the plotted data of Figs. 3-5).
#: ``fig3``: ``N -> (median, 25th, 75th percentile)``; ``fig4``: ``M -> (...)``;
#: ``fig5``: ``M -> (mean fitted cost, mean upper bound)``.
PAPER = {
    "fig3": {
        1: (451.237959839594, 36.134682154245, 983.287096373297),
        2: (62.714551715937, 6.33112110906495, 654.206132574768),
        3: (3.39832070399847, 1.32936578977201, 10.107047393407),
        4: (0.290681003938079, 0.177300886028807, 1.12390457797941),
        5: (0.111315103769115, 0.0368919744416013, 0.675901753441095),
        6: (0.0301751592043727, 0.00837752681398804, 0.0581744283438782),
        7: (0.0134706552691037, 0.00578898114750207, 0.0258909534693177),
        8: (0.00456917001463904, 0.00426322871783359, 0.0107216979483102),
    },
    "fig4": {
        3: (0.0153248510206488, 0.0053940079994554, 0.146072651905592),
        4: (0.0944567004338981, 0.0250668044977884, 0.708868244408245),
        5: (0.458786194775914, 0.104128024103513, 3.45514666043759),
        6: (0.923218297231139, 0.190019875163099, 8.52062257741646),
        7: (1.87224151095024, 0.410812161320697, 19.386369218122),
        8: (3.31771976787348, 0.807327539284634, 41.9854544944969),
        9: (4.93885663781861, 1.18747611927037, 99.417094397227),
        10: (27.0431741967785, 2.79138609728855, 191.772702328322),
    },
    "fig5": {
        3: (0.770046409013396, 581.539691929514),
        4: (8.42575964818023, 867.500432669749),
        5: (53.9848150787107, 2018.20182587778),
        6: (66.1468065503646, 9179.05519446779),
        7: (102.300970043218, 40417.9897348082),
        8: (122.463655276995, 46374.5766607261),
        9: (145.42432992666, 87582.5294219589),
        10: (235.789664375822, 179100.49820345),
    },
}


def _seed(entropy) -> int:
    return int(np.random.SeedSequence([int(e) for e in entropy]).generate_state(1)[0])


def set_seed(seed: int, protocol: Protocol, set_index: int) -> int:
    """Seed of target set ``set_index`` of ``protocol`` (see the module docstring)."""
    return _seed([seed, protocol.stream, set_index])


def fit_seed(seed: int, protocol: Protocol, set_index: int, M: int, N: int) -> int:
    """Seed of the fit of set ``set_index`` with ``M`` targets and order ``N``."""
    return _seed([seed, protocol.stream, set_index, M, N])


def _positive_ints(name, values) -> tuple:
    values = tuple(values)
    if not values:
        raise ValueError(f"{name} is empty")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must hold positive integers, got {v!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"{name} has repeated values: {list(values)}")
    return tuple(int(v) for v in values)


def protocol_tasks(protocol, *, seed: int = 0, quick: bool = False, sets: int | None = None,
                   sizes: Sequence[int] | None = None, orders: Sequence[int] | None = None,
                   n: int = 2, method: str = DEFAULT_METHOD, restarts: int | None = None,
                   maxiter: int | None = None, bound: bool = True) -> list[Task]:
    """The tasks of one protocol, set by set.

    Parameters
    ----------
    protocol : str or Protocol
        ``"fig3"`` or ``"fig4"`` (or a custom :class:`Protocol`).
    seed : int
        Base seed (see the module docstring).
    quick : bool
        Use ``protocol.quick_sets`` sets instead of ``protocol.sets``.
    sets : int, optional
        Number of sets, overriding both (larger than the paper's is fine).
    sizes, orders : sequence of int, optional
        Override the protocol's ``M`` and ``N`` values.
    n : int
        State size of the random targets (the paper's 2).
    method, restarts, maxiter
        Passed to :func:`mtcontrol.fit`.
    bound : bool
        Compute the Theorem 3 upper bound in every row.
    """
    if isinstance(protocol, str):
        if protocol not in PROTOCOLS:
            raise ValueError(f"unknown protocol {protocol!r}; choose from {sorted(PROTOCOLS)}")
        protocol = PROTOCOLS[protocol]
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a nonnegative integer, got {seed!r}")
    if sets is None:
        sets = protocol.quick_sets if quick else protocol.sets
    (sets,) = _positive_ints("sets", [sets])
    sizes = _positive_ints("sizes", protocol.sizes if sizes is None else sizes)
    orders = _positive_ints("orders", protocol.orders if orders is None else orders)
    return [
        Task(protocol.name, s, M, N, set_seed=set_seed(seed, protocol, s),
             seed=fit_seed(seed, protocol, s, M, N), n=n, method=method, restarts=restarts,
             maxiter=maxiter, bound=bound)
        for s in range(sets) for M in sizes for N in orders
    ]


def figure_tasks(figures: Iterable[str], **options) -> list[Task]:
    """The tasks behind a list of figures.

    The tasks behind a list of figures (``"fig3"``, ``"fig4"``, ``"fig5"``, ``"all"``).

    Figures that share a protocol (4 and 5) share its tasks; ``options`` go to
    :func:`protocol_tasks` (``sizes`` applies to ``fig4``'s protocol, ``orders`` to
    ``fig3``'s, as the other grid is fixed by the paper).
    """
    figures = expand_figures(figures)
    tasks = []
    for name in dict.fromkeys(FIGURES[f] for f in figures):
        opts = dict(options)
        # fig3 varies N at a fixed M = 5, fig4 varies M at a fixed N = 4.
        opts.pop("sizes" if name == "fig3" else "orders", None)
        tasks += protocol_tasks(name, **opts)
    return tasks


def expand_figures(figures) -> list[str]:
    """Figure names with ``"all"`` expanded, in order, without repeats."""
    figures = [figures] if isinstance(figures, str) else list(figures)
    out = []
    for f in figures:
        if f == "all":
            out += list(FIGURES)
        elif f in FIGURES:
            out.append(f)
        else:
            raise ValueError(f"unknown figure {f!r}; choose from {list(FIGURES)} or 'all'")
    return list(dict.fromkeys(out))


def rows_for(rows, tasks) -> list[dict]:
    """The rows of given tasks, in task order.

    The rows of ``tasks`` (``rows`` is what :func:`mtcontrol.sweeps.runner.run_sweep` returned
    or :func:`mtcontrol.sweeps.runner.read_rows` read), in task order; raises if one is missing.
    """
    index = {row_key(r): r for r in rows}
    missing = [t.describe() for t in tasks if t.key not in index]
    if missing:
        raise ValueError(f"no row for {len(missing)} task(s), first {missing[0]}")
    return [index[t.key] for t in tasks]


def _grouped(rows, experiment, by) -> dict:
    groups = {}
    for r in rows:
        if r["experiment"] == experiment:
            groups.setdefault(r[by], []).append(r)
    return dict(sorted(groups.items()))


def box_summary(rows, figure: str) -> list[dict]:
    """Box statistics per ``N`` or ``M``, ours and the paper's.

    Per ``N`` (``fig3``) or per ``M`` (``fig4``): our box statistics and the paper's.

    Returns
    -------
    list of dict
        Keys ``x`` (the ``N`` or ``M``), ``sets``, ``stats`` (:func:`box_stats` of the
        costs), ``success`` (fraction of fits that met their convergence test) and
        ``paper`` (``(median, 25th, 75th)`` or ``None`` where the paper has no value).
    """
    if figure not in ("fig3", "fig4"):
        raise ValueError(f"box_summary is for fig3 or fig4, got {figure!r}")
    by = "N" if figure == "fig3" else "M"
    out = []
    for x, group in _grouped(rows, FIGURES[figure], by).items():
        costs = [r["cost"] for r in group]
        out.append({"x": x, "sets": len(group), "stats": box_stats(costs),
                    "success": float(np.mean([r["success"] for r in group])),
                    "paper": PAPER[figure].get(x)})
    return out


def mean_summary(rows) -> list[dict]:
    """Figure 5: mean fitted cost and mean bound per ``M``.

    Figure 5: per ``M``, the mean fitted cost and the mean Theorem 3 bound over the sets.

    Returns
    -------
    list of dict
        Keys ``M``, ``sets``, ``cost`` and ``bound`` (the means), ``bound_above`` (the
        number of sets whose bound is at least their fitted cost; the fit starts from
        the bound's own construction, and on these sets the printed bound is mostly
        above the zero controller's cost too, so this is expected of every set and
        says little about the bound) and ``paper`` (``(cost, bound)`` or ``None``).

    Raises
    ------
    ValueError
        If a row has no bound (it was run with ``bound=False``).
    """
    out = []
    for M, group in _grouped(rows, FIGURES["fig5"], "M").items():
        if any(r["bound"] is None for r in group):
            raise ValueError(f"fig5 needs the Theorem 3 bound, but rows for M={M} have none")
        cost = np.array([r["cost"] for r in group])
        bound = np.array([r["bound"] for r in group])
        out.append({"M": M, "sets": len(group), "cost": float(cost.mean()),
                    "bound": float(bound.mean()),
                    "bound_above": int(np.sum(bound >= cost)),
                    "paper": PAPER["fig5"].get(M)})
    return out
