"""Paper-style figures (PNG), drawn on :class:`matplotlib.figure.Figure` objects.

Nothing here touches pyplot's global state, so the functions run headless and in
threads.  Colours are the paper's (MATLAB's defaults): blue ``(0, 0.447, 0.741)``,
red ``(0.85, 0.325, 0.098)``.

Functions
    :func:`box_plot` (Figs. 3 and 4): boxes from the 25th to the 75th percentile in blue,
    the median as a red line, black dashed whiskers with caps, outliers as red ``+``, on
    a log y axis; optionally the paper's medians as black diamonds.
    :func:`mean_plot` (Fig. 5): mean fitted cost (red) and mean upper bound (blue)
    against ``M`` on a log y axis; optionally the paper's curves, dashed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

__all__ = ["BLUE", "RED", "box_plot", "mean_plot"]

BLUE = (0.0, 0.447, 0.741)
RED = (0.85, 0.325, 0.098)


def _save(fig: Figure, path) -> None:
    if path is not None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=150)


def box_plot(groups, *, xlabel: str, ylabel: str = r"$\mathcal{J}$", title: str | None = None,
             reference=None, path=None) -> Figure:
    """A box plot per group, in the format of the paper's Figs. 3 and 4.

    Parameters
    ----------
    groups : mapping
        ``x -> values`` (for example ``N -> final costs``); the boxes are placed at
        their ``x`` in sorted order.
    xlabel, ylabel, title : str
        Axis labels and an optional title.
    reference : mapping, optional
        ``x -> median`` (or ``x -> (median, ...)``) from the paper, drawn as diamonds.
    path : path, optional
        Where to save the PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from .experiments import box_stats
    if not groups:
        raise ValueError("box_plot needs at least one group")
    xs = sorted(groups)
    for x in xs:
        if np.any(np.asarray(groups[x], dtype=float) <= 0):
            raise ValueError(f"box_plot draws on a log axis: group {x} has a value <= 0")
    stats = [box_stats(groups[x]) for x in xs]
    fig = Figure(figsize=(6.4, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.bxp(stats, positions=xs, widths=0.5, showfliers=True,
           boxprops={"color": BLUE}, medianprops={"color": RED, "linewidth": 1.5},
           whiskerprops={"color": "black", "linestyle": "--", "linewidth": 0.8},
           capprops={"color": "black", "linewidth": 0.8},
           flierprops={"marker": "+", "markeredgecolor": RED, "markersize": 6,
                       "linestyle": "none"})
    if reference:
        ref = [(x, np.ravel(reference[x])[0]) for x in xs if x in reference]
        if ref:
            ax.plot(*zip(*ref), linestyle="none", marker="D", markersize=4, color="black",
                    markerfacecolor="none", label="paper median")
            # Outside the axes: the four curves span the whole plot, any inside spot hides one.
    fig.legend(loc="outside right upper", fontsize="small")
    ax.set_yscale("log")
    ax.set_xlim(xs[0] - 0.5, xs[-1] + 0.5)
    ax.set_xticks(xs, [str(x) for x in xs])
    ax.grid(True, axis="y", which="major", linewidth=0.4, alpha=0.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title, fontsize="medium")
    _save(fig, path)
    return fig


def mean_plot(M, cost, bound, *, reference=None, title: str | None = None, path=None) -> Figure:
    """Fig. 5: mean fitted cost (red) and mean Theorem 3 bound (blue) against ``M``.

    Parameters
    ----------
    M, cost, bound : sequence
        The ``M`` values and the two means at each.
    reference : mapping, optional
        ``M -> (paper cost, paper bound)``, drawn dashed in the same colours.
    title : str, optional
    path : path, optional
        Where to save the PNG.

    Returns
    -------
    matplotlib.figure.Figure
    """
    M = np.asarray(M)
    cost = np.asarray(cost, dtype=float)
    bound = np.asarray(bound, dtype=float)
    if not (M.shape == cost.shape == bound.shape) or M.ndim != 1 or M.size == 0:
        raise ValueError(f"M, cost and bound must be nonempty 1-D arrays of one length, got "
                         f"shapes {M.shape}, {cost.shape}, {bound.shape}")
    fig = Figure(figsize=(8.0, 3.2), layout="constrained")
    ax = fig.subplots()
    ax.plot(M, cost, color=RED, marker="o", markersize=3, label="cost neural controller")
    ax.plot(M, bound, color=BLUE, marker="o", markersize=3, label="upper bound of Theorem 3")
    if reference:
        ref = sorted(reference.items())
        rM = [m for m, _ in ref]
        ax.plot(rM, [v[0] for _, v in ref], color=RED, linestyle="--", linewidth=0.8,
                alpha=0.7, label="paper: cost")
        ax.plot(rM, [v[1] for _, v in ref], color=BLUE, linestyle="--", linewidth=0.8,
                alpha=0.7, label="paper: upper bound")
    ax.set_yscale("log")
    ax.grid(True, which="both", linewidth=0.3, alpha=0.5)
    ax.set_xlabel(r"$M$ (# of systems to be approximated)")
    ax.set_xticks(M, [str(m) for m in M])
    # Outside the axes: the four curves span the whole plot, any inside spot hides one.
    fig.legend(loc="outside right upper", fontsize="small")
    if title:
        ax.set_title(title, fontsize="medium")
    _save(fig, path)
    return fig
