"""``mtcontrol reproduce``: the paper's Figures 3, 4 and 5.

``mtcontrol reproduce``: the paper's Figures 3, 4 and 5 as a resumable parallel sweep.
"""

from __future__ import annotations

import time
from pathlib import Path

from .._defaults import DEFAULT_METHOD, METHODS
from .._validation import check_positive_float
from ..exceptions import InvalidInputError
from ..paper.experiments import (
    FIGURES,
    PAPER,
    PROTOCOLS,
    box_summary,
    expand_figures,
    figure_tasks,
    mean_summary,
    rows_for,
)
from ..paper.plots import box_plot, mean_plot
from ..sweeps._dask import DASK_TIMEOUT, check_address
from ..sweeps.runner import run_sweep
from ..sweeps.store import CSV_NAME, JSONL_NAME, STORE_FILES
from .common import (
    HelpFormatter,
    add_common_arguments,
    check_options,
    emit,
    format_table,
    output_dir,
)

DESCRIPTION = """\
Run the paper's random-target experiments and compare them with its numbers.
  fig3: 17 sets of M = 5 random SISO targets (n = 2), final cost for N = 1..8
  fig4: 100 sets of 10 targets, the first M = 3..10 of each, N = 4
  fig5: the fig4 fits with the Theorem 3 upper bound, both averaged over the sets
  all:  the three (fig4 and fig5 share their fits)
Every fit is appended to DIR/results.jsonl as soon as it ends; run the same command
again after an interruption and only the missing fits run (an incomplete last line
left by a kill is detected and redone). When the sweep completes, DIR gets
results.jsonl and results.csv in canonical order, figN.png, and the tables are printed.
Set and fit seeds derive from --seed (see mtcontrol.paper.experiments)."""


#: The protocol each grid option applies to, and what it sets.
SIZES = ("fig4", "the numbers of targets M of fig4 and fig5")
ORDERS = ("fig3", "the controller orders N of fig3")


def register(sub) -> None:
    p = sub.add_parser(
        "reproduce", help="reproduce the paper's Figs. 3-5 (resumable, parallel, Dask)",
        description=DESCRIPTION, formatter_class=HelpFormatter)
    p.add_argument("figure", choices=[*FIGURES, "all"], help="which figure(s)")
    p.add_argument("--quick", action="store_true",
                   help=f"fewer sets ({PROTOCOLS['fig3'].quick_sets} for fig3, "
                        f"{PROTOCOLS['fig4'].quick_sets} for fig4/5: about a minute); "
                        "the default is the paper's scale")
    p.add_argument("--out", default="mtcontrol-reproduce", metavar="DIR",
                   help="output and resume directory (default: %(default)s)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, metavar="K",
                       help="local worker processes (default: all cores; 0: fit in "
                            "this process)")
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on an existing Dask cluster, e.g. tcp://HOST:8786 "
                            "(needs mtcontrol[dask])")
    p.add_argument("--dask-timeout", type=float, default=DASK_TIMEOUT, metavar="S",
                   help="with --scheduler: seconds to wait for the scheduler to answer, "
                        "and for a worker while the cluster has none (default: %(default)s)")
    p.add_argument("--sets", type=int, metavar="S",
                   help="number of target sets per protocol (overrides --quick)")
    p.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    p.add_argument("--orders", type=int, nargs="+", metavar="N",
                   help="fig3's controller orders (default: 1..8)")
    p.add_argument("--sizes", type=int, nargs="+", metavar="M",
                   help="fig4/fig5's numbers of targets (default: 3..10)")
    p.add_argument("--states", type=int, default=2, metavar="n",
                   help="state size of the random targets (default: 2, the paper's)")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="fit method (default: %(default)s, mtcontrol.fit's)")
    p.add_argument("--restarts", type=int, metavar="R", help="fit restarts (default: fit's)")
    p.add_argument("--maxiter", type=int, metavar="I",
                   help="iterations per start (default: fit's)")
    p.add_argument("--no-bound", action="store_true",
                   help="skip the Theorem 3 bound (fig5 needs it)")
    p.add_argument("--no-plots", action="store_true", help="write no PNG")
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    check_options(args)
    figures = expand_figures(args.figure)
    pngs = [] if args.no_plots else [f"{figure}.png" for figure in figures]
    out = output_dir(args.out, "--out", files=[*STORE_FILES, *pngs])
    if args.scheduler is not None:
        check_address(args.scheduler)
    check_positive_float("--dask-timeout", args.dask_timeout)
    if args.no_bound and "fig5" in figures:
        raise ValueError("fig5 plots the Theorem 3 bound: drop --no-bound")
    for option, value, (protocol, what) in (("--sizes", args.sizes, SIZES),
                                            ("--orders", args.orders, ORDERS)):
        if value is not None and protocol not in {FIGURES[f] for f in figures}:
            raise InvalidInputError(f"{option} sets {what}, and {args.figure} does not run "
                                    f"it: drop {option} or run that figure")
    tasks = figure_tasks(figures, seed=args.seed, quick=args.quick, sets=args.sets,
                         sizes=args.sizes, orders=args.orders, n=args.states,
                         method=args.method, restarts=args.restarts, maxiter=args.maxiter,
                         bound=not args.no_bound)
    start = time.perf_counter()
    try:
        rows = run_sweep(tasks, out, workers=args.workers, scheduler=args.scheduler,
                         progress=args.progress, timeout=args.dask_timeout)
    except KeyboardInterrupt as exc:
        exc.add_note(f"finished fits are saved in {out / JSONL_NAME}; run the same command "
                     "again to resume")
        raise
    elapsed = time.perf_counter() - start
    # Files first, then the tables: a failure to print loses nothing.
    saved = [plot(figure, rows, out / png, args) for figure, png in zip(figures, pngs)]
    texts = [report(figure, rows_for(rows, [t for t in tasks
                                            if t.experiment == FIGURES[figure]]))
             for figure in figures]
    texts += [f"saved {path}" for path in saved]
    texts.append(f"{len(tasks)} fits in {out / JSONL_NAME} (and {CSV_NAME}); "
                 f"wall time {elapsed:.1f} s")
    emit("\n\n".join(texts), [out / JSONL_NAME, *saved])
    return 0


def _interval(lo, hi) -> str:
    return f"[{lo:.3g}, {hi:.3g}]"


def report(figure: str, rows) -> str:
    """The printed table of a figure: our statistics beside the paper's printed ones."""
    if figure == "fig5":
        summary = mean_summary(rows)
        table = [[s["M"], s["sets"], s["cost"], s["bound"], f"{s['bound_above']}/{s['sets']}",
                  *(s["paper"] if s["paper"] else ("-", "-"))] for s in summary]
        head = "Fig. 5: mean over the sets of the fitted cost and the Theorem 3 bound (N = 4)"
        return head + "\n" + format_table(
            ["M", "sets", "mean cost", "mean bound", "bound>=cost", "paper cost",
             "paper bound"], table)
    summary = box_summary(rows, figure)
    by = "N" if figure == "fig3" else "M"
    table = []
    for s in summary:
        st, paper = s["stats"], s["paper"]
        table.append([s["x"], s["sets"], st["med"], _interval(st["q1"], st["q3"]),
                      paper[0] if paper else "-",
                      _interval(paper[1], paper[2]) if paper else "-",
                      f"{s['success']:.0%}"])
    head = ("Fig. 3: final cost J per controller order N (M = 5)" if figure == "fig3"
            else "Fig. 4: final cost J per number of targets M (N = 4)")
    return head + "\n" + format_table(
        [by, "sets", "median", "[25th, 75th]", "paper median", "paper [25th, 75th]",
         "converged"], table)


def plot(figure: str, rows, path, args) -> Path:
    """Draw one figure from the sweep's rows; return the PNG's path."""
    own = [r for r in rows if r["experiment"] == FIGURES[figure]]
    sets = len({r["set_index"] for r in own})
    if figure == "fig5":
        s = mean_summary(own)
        mean_plot([x["M"] for x in s], [x["cost"] for x in s], [x["bound"] for x in s],
                  reference=PAPER["fig5"], path=path,
                  title=f"mean over {sets} sets, N = 4 (seed {args.seed})")
        return path
    by = "N" if figure == "fig3" else "M"
    groups = {}
    for r in own:
        groups.setdefault(r[by], []).append(r["cost"])
    label = ("$N$ (dimension of neural controller)" if figure == "fig3"
             else "$M$ (# of systems to be approximated)")
    fixed = "M = 5" if figure == "fig3" else "N = 4"
    box_plot(groups, xlabel=label, reference=PAPER[figure], path=path,
             title=f"{sets} sets, {fixed} (seed {args.seed})")
    return path
