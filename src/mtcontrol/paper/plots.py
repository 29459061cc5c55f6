"""Paper-style figures.

Paper-style figures (PNG), drawn on :class:`matplotlib.figure.Figure` objects.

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

import io

import numpy as np
from matplotlib.figure import Figure

from .._serialize import atomic_write_bytes

__all__ = ["BLUE", "RED", "box_plot", "mean_plot", "impulse_grid_plot", "switching_plot",
           "box_stats"]

BLUE = (0.0, 0.447, 0.741)
RED = (0.85, 0.325, 0.098)


def _save(fig: Figure, path, dpi=150) -> None:
    # Drawn in memory, then written as every file is (atomically, never over a
    # directory, a FIFO or a read-only file: mtcontrol._serialize).
    if path is not None:
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=dpi, format="png")
        atomic_write_bytes(path, buffer.getvalue())


def box_stats(values) -> dict:
    """Box-plot statistics in MATLAB ``boxplot``'s convention (module docstring).

    Returns
    -------
    dict
        ``med``, ``q1``, ``q3`` (25th, 50th, 75th percentiles), ``whislo``, ``whishi``
        (whisker ends: the most extreme values within 1.5 IQR of the box, or the box's
        edge if that is farther out), ``fliers`` (the values beyond 1.5 IQR), ``mean``
        and ``count``: the keys :meth:`matplotlib.axes.Axes.bxp` reads.
    """
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError("box_stats needs at least one value")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"box_stats needs finite values, got {x[~np.isfinite(x)][:3]}")
    q1, med, q3 = np.percentile(x, [25, 50, 75], method="hazen")
    lo, hi = q1 - 1.5 * (q3 - q1), q3 + 1.5 * (q3 - q1)
    inside = x[(x >= lo) & (x <= hi)]
    # With few values an interpolated quartile can lie beyond every inlier; the whisker
    # then ends at the box (as matplotlib's boxplot does), never inside it.
    return {"med": float(med), "q1": float(q1), "q3": float(q3),
            "whislo": float(min(inside.min(), q1)), "whishi": float(max(inside.max(), q3)),
            "fliers": np.sort(x[(x < lo) | (x > hi)]),
            "mean": float(x.mean()), "count": int(x.size)}


def box_plot(groups, *, xlabel: str, ylabel: str = r"$\mathcal{J}$", title: str | None = None,
             reference=None, path=None) -> Figure:
    """A box plot per group, in the format of the paper's Figures 3 and 4.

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
    """Figure 5: mean fitted cost and mean bound against ``M``.

    Figure 5: mean fitted cost (red) and mean Theorem 3 bound (blue) against ``M``.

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


def impulse_grid_plot(path, T, labels, curves, rows, title) -> Figure:
    """Closed-loop impulse responses, one panel per plant.

    Closed-loop impulse responses, one panel per plant (a 2 x 2 grid): desired loop
    (blue), linearized neural loop (red), nonlinear neural loop (dashed); unstable neural
    loops are clipped and labelled.

    ``labels`` name the plants; ``curves`` are ``(y_desired, y_linearized, y_nonlinear)``
    per plant on the times ``T``; ``rows`` hold ``stable``, ``abscissa`` and
    ``loop_relative_error`` per plant (:func:`mtcontrol.paper.demo.evaluate`).
    """

    fig = Figure(figsize=(10, 6.5))
    axes = fig.subplots(2, 2)
    for ax, label, (y_d, y_l, y_n), row in zip(axes.flat, labels, curves, rows):
        ax.plot(T, y_d, color=BLUE, lw=2.2, label="desired controller")
        ax.plot(T, y_l, color=RED, lw=1.3, label="neural, linearized")
        ax.plot(T, y_n, color="k", lw=1.0, ls="--", label="neural, nonlinear")
        # Scale to the desired response, so that an unstable neural loop is clipped
        # rather than flattening the panel.
        lo, hi = np.min(y_d), np.max(y_d)
        pad = 0.15 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        status = (f"loop error {100 * row['loop_relative_error']:.2g}%" if row["stable"]
                  else f"UNSTABLE (max Re = {row['abscissa']:+.3g})")
        ax.set_title(f"{label}: {status}", fontsize=10,
                     color="k" if row["stable"] else "r")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y (per unit impulse)")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"Closed-loop impulse responses, {title}", fontsize=11)
    fig.tight_layout()
    _save(fig, path, dpi=120)
    return fig


def switching_plot(path, sw, labels, N) -> Figure:
    """The plant output over a switching run, per mechanism.

    Plant output over the switching run (rad): the desired switched loop, the
    switching mechanisms of :mod:`mtcontrol.nonlinear.switching`, with the switch
    instants and the plant names (``labels``, one per segment) marked; a diverging
    run leaves the axes, annotated.  ``sw`` is :func:`mtcontrol.paper.demo.switching_run`'s
    dict.
    """

    runs, figs = sw["runs"], sw["mechanisms"]
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    first = next(iter(runs.values()))
    y_d = first.desired.y[0]
    ax.plot(first.desired.t, y_d, color=BLUE, lw=2.4, label="desired controllers (switched)")
    styles = {"matched": (RED, "-", "bias + state mapped to the new task (default)"),
              "transfer": ("#2ca02c", "-.", "bias + bumpless state transfer"),
              "ramp": ("#9467bd", ":", "bias alone, ramped, no reset"),
              "bias": ("k", "--", "bias alone, switched at once (paper)")}
    lo, hi = np.min(y_d), np.max(y_d)
    for mechanism, run in runs.items():
        color, ls, text = styles.get(mechanism, ("0.4", "-.", mechanism))
        f = figs[mechanism]
        worst = max(f["error"][1:]) if len(f["error"]) > 1 else f["error"][0]
        outcome = (f"diverges at t = {f['diverged_at']:.3g} s" if f["diverged_at"] is not None
                   else f"within {100 * worst:.2g}% from {sw['settle']:g} s after each switch")
        ax.plot(run.t, run.y[0], color=color, lw=1.3, ls=ls,
                label=f"neural, N = {N}, {text}: {outcome}")
        if f["diverged_at"] is not None:
            ax.annotate("diverges", xy=(f["diverged_at"], hi), color=color, fontsize=9,
                        xytext=(f["diverged_at"] + 0.4, 0.6 * hi),
                        arrowprops={"arrowstyle": "->", "color": color})
    ax.set_ylim(lo - 0.15 * (hi - lo), hi + 0.3 * (hi - lo))
    edges = [0.0] + list(sw["switch_times"]) + [sw["t_end"]]
    for k, label in enumerate(labels):
        if k:
            ax.axvline(edges[k], color="0.3", ls=":", lw=1.2)
        ax.text(0.5 * (edges[k] + edges[k + 1]), 0.96, label,
                transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=10)
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("plant output y (rad)")
    ax.set_title(f"Task switching, nonlinear network: an impulse of {sw['impulse_size']:.3g} "
                 f"into the plant at each segment start (first desired peak {sw['output']:g} rad)",
                 fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=1,
              frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(fig, path, dpi=120)
    return fig
