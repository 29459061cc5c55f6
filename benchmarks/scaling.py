"""How the default fit scales with the number of tasks M and the controller order N.

Two parts, both on ``random_targets(M, n=2, seed=...)`` (SISO):

``grid``
    For every (M, N) in ``--Ms`` x ``--Ns`` (default {3, 5, 10, 20, 50} x {2, 4, 8, 16,
    32}), one default ``mtcontrol.fit`` (seed 0, target set seed 1) in a fresh
    subprocess: fit time, final cost, the subproblem solver chosen
    (``mtcontrol.optimize.models.choose_solver``), the time of one objective evaluation (cost
    and gradient of one parameter vector, best of several) and the subprocess's peak
    resident memory (``ru_maxrss``).  A cell whose fit would take longer than
    ``--cell-seconds`` is stopped and reported as skipped; the cells of larger M at the
    same N are then skipped too (they take longer still).  Then the growth exponents:
    least-squares slopes of log(fit time) against log M at each N, and against log N
    at each M.
``naive``
    At (10, 8) and (5, 16), on unseen target sets (seeds 100 + j, the fit was never
    tuned on them), the naive multistart (``benchmarks/naive.py``: best of 8
    ``scipy.optimize.minimize`` BFGS runs, ``maxiter=3000``) and the default fit, one
    after the other in this process: cost ratio ``q = fit / naive`` and time ratio
    ``t = fit / naive``, with their medians over the sets (bar: median q <= 1, median
    t <= 1/20); ``--budgets default,4x250`` fits each set at several budgets (starts x
    iterations) after its one naive run.

Run single-threaded (as the other benchmarks)::

    OPENBLAS_NUM_THREADS=1 python benchmarks/scaling.py grid --json /tmp/grid.json
    OPENBLAS_NUM_THREADS=1 python benchmarks/scaling.py naive --sets 3 --json /tmp/naive.json
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mtcontrol import fit, random_targets  # noqa: E402
from mtcontrol.fitting.budgets import default_budget, halving_cuts, run_settings  # noqa: E402
from mtcontrol.fitting.starts import random_starts
from mtcontrol.model.targets import as_targets  # noqa: E402
from mtcontrol.objective.batched import MultiTaskObjective  # noqa: E402
from mtcontrol.optimize.drivers import halving_schedule
from mtcontrol.optimize.models import Arrow, choose_solver  # noqa: E402
from naive import naive_fit  # noqa: E402

MS = (3, 5, 10, 20, 50)
NS = (2, 4, 8, 16, 32)
NAIVE_CONFIGS = ((10, 8), (5, 16))
SET_SEED_BASE = 100


def cell(M, N, set_seed=1, seed=0):
    """One grid cell, measured in this process (run it in a fresh one)."""
    targets = random_targets(M, n=2, seed=set_seed)
    objective = MultiTaskObjective(targets, N)
    x = random_starts(objective, 1, np.random.default_rng(0))
    evals = []
    for _ in range(20):
        t0 = time.perf_counter()
        objective.evaluate(x)
        evals.append(time.perf_counter() - t0)
    t0 = time.perf_counter()
    result = fit(targets, N, seed=seed)
    seconds = time.perf_counter() - t0
    restarts, maxiter = default_budget(M, N)
    P = objective.n_params
    survivors, hessian_every = run_settings(P)
    return {"M": M, "N": N, "P": P, "fit_seconds": seconds,
            "cost": float(result.cost), "eval_ms": 1e3 * min(evals),
            "solver": choose_solver(P, Arrow(*objective.arrow), hessian_every),
            "restarts": restarts, "maxiter": maxiter,
            "run_iterations": run_iterations(restarts, maxiter, N, survivors),
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def run_iterations(restarts, maxiter, N, survivors):
    """Iterations summed over the starts under the default successive halving."""
    total, running, last = 0, restarts, 0
    for it, keep in halving_schedule(restarts, maxiter, halving_cuts(restarts, N), survivors):
        total += running * (it - last)
        running, last = keep, it
    return total + running * (maxiter - last)


def run_cell(M, N, limit):
    """:func:`cell` in a subprocess; ``None`` if it ran past ``limit`` seconds."""
    cmd = [sys.executable, __file__, "cell", str(M), str(N)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=limit, check=True)
    except subprocess.TimeoutExpired:
        return None
    return json.loads(out.stdout.strip().splitlines()[-1])


def slope(x, y):
    """Least-squares slope of log y against log x (None with fewer than 2 points)."""
    if len(x) < 2:
        return None
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def grid(Ms, Ns, limit, log=print):
    rows, skipped = [], []
    log(f"{'M':>3} {'N':>3} {'P':>5} {'solver':>8} {'fit s':>8} {'ms/run-it':>9} {'cost':>10} "
        f"{'eval ms':>8} {'RSS MB':>7}")
    for N in Ns:
        too_long = False
        for M in Ms:
            if too_long:
                skipped.append({"M": M, "N": N, "why": f"a smaller M at N={N} took over {limit} s"})
                log(f"{M:>3} {N:>3}  skipped (a smaller M took over {limit} s)")
                continue
            r = run_cell(M, N, limit)
            if r is None:
                too_long = True
                skipped.append({"M": M, "N": N, "why": f"stopped after {limit} s"})
                log(f"{M:>3} {N:>3}  skipped (stopped after {limit} s)")
                continue
            rows.append(r)
            per_iteration = 1e3 * r["fit_seconds"] / r["run_iterations"]
            log(f"{M:>3} {N:>3} {r['P']:>5} {r['solver']:>8} {r['fit_seconds']:>8.1f} "
                f"{per_iteration:>9.2f} {r['cost']:>10.3e} {r['eval_ms']:>8.3f} "
                f"{r['peak_rss_mb']:>7.0f}")
    exps = {"in_M": {}, "in_N": {}}
    log("\ngrowth exponents of fit time (slope of log time against log M at fixed N, "
        "over M = 5..50 where measured; against log N at fixed M)")
    for N in Ns:
        sel = [r for r in rows if r["N"] == N and r["M"] >= 5]
        e = slope([r["M"] for r in sel], [r["fit_seconds"] for r in sel])
        exps["in_M"][N] = e
        log(f"  N={N:>2}: time ~ M^{e:.2f}" if e is not None else f"  N={N:>2}: too few cells")
    for M in Ms:
        sel = [r for r in rows if r["M"] == M]
        e = slope([r["N"] for r in sel], [r["fit_seconds"] for r in sel])
        exps["in_N"][M] = e
        log(f"  M={M:>2}: time ~ N^{e:.2f}" if e is not None else f"  M={M:>2}: too few cells")
    return {"rows": rows, "skipped": skipped, "exponents": exps}


def _budget_name(budget):
    return "default" if budget is None else f"{budget[0]}x{budget[1]}"


def naive(configs, sets, restarts=8, maxiter=3000, first=0, budgets=(None,), log=print):
    """Naive multistart once per set, then the fit at each budget (``None``: the
    default; else ``(restarts, maxiter)``) right after it, in this process."""
    rows = []
    log(f"{'M':>2} {'N':>2} {'set':>3} {'budget':>8}  {'naive best':>11} {'fit':>11} "
        f"{'q':>7}  {'naive s':>8} {'fit s':>7} {'t':>7}")
    for M, N in configs:
        for j in range(first, first + sets):
            targets = as_targets(random_targets(M, seed=SET_SEED_BASE + j))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # SciPy's near-singular Lyapunov notes
                best, naive_s, _ = naive_fit(targets, N, restarts=restarts, maxiter=maxiter,
                                             seed=j)
            for budget in budgets:
                kw = {} if budget is None else {"restarts": budget[0], "maxiter": budget[1]}
                t0 = time.perf_counter()
                res = fit(targets, N, seed=j, **kw)
                fit_s = time.perf_counter() - t0
                row = {"M": M, "N": N, "set": j, "budget": _budget_name(budget),
                       "naive_cost": best, "fit_cost": res.cost, "q": res.cost / best,
                       "naive_seconds": naive_s, "fit_seconds": fit_s, "t": fit_s / naive_s}
                rows.append(row)
                log(f"{M:>2} {N:>2} {j:>3} {row['budget']:>8}  {best:>11.4e} "
                    f"{res.cost:>11.4e} {row['q']:>7.3f}  {naive_s:>8.1f} {fit_s:>7.2f} "
                    f"{row['t']:>7.4f}")
    summary = []
    log("\nper (M, N) and budget: median q (<= 1), median t (<= 1/20)")
    for M, N in configs:
        for budget in map(_budget_name, budgets):
            mine = [r for r in rows if (r["M"], r["N"], r["budget"]) == (M, N, budget)]
            q, t = np.array([r["q"] for r in mine]), np.array([r["t"] for r in mine])
            s = {"M": M, "N": N, "budget": budget, "sets": int(q.size),
                 "median_q": float(np.median(q)), "max_q": float(q.max()),
                 "median_t": float(np.median(t))}
            s["pass"] = bool(s["median_q"] <= 1 and s["median_t"] <= 0.05)
            summary.append(s)
            log(f"  M={M} N={N} {budget}: {q.size} sets  median q {s['median_q']:.3g} "
                f"(max {s['max_q']:.3g})  median t {s['median_t']:.4f} "
                f"(1/{1 / s['median_t']:.0f})  {'PASS' if s['pass'] else 'FAIL'}")
    return {"rows": rows, "summary": summary}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="part", required=True)
    g = sub.add_parser("grid", help="fit time, cost, evaluation time and memory per (M, N)")
    g.add_argument("--Ms", default=",".join(map(str, MS)))
    g.add_argument("--Ns", default=",".join(map(str, NS)))
    g.add_argument("--cell-seconds", type=float, default=300.0,
                   help="stop (and skip) a cell's fit after this long")
    g.add_argument("--json", metavar="PATH")
    n = sub.add_parser("naive", help="default fit against the best of 8 naive BFGS runs")
    n.add_argument("--sets", type=int, default=3)
    n.add_argument("--first-set", type=int, default=0,
                   help="index j of the first set (seed 100 + j)")
    n.add_argument("--configs", default=",".join(f"{M}x{N}" for M, N in NAIVE_CONFIGS))
    n.add_argument("--budgets", default="default",
                   help="comma-separated budgets to fit after each naive run: 'default' "
                        "or RESTARTSxMAXITER (e.g. default,4x250)")
    n.add_argument("--json", metavar="PATH")
    c = sub.add_parser("cell", help="one grid cell as JSON (used by grid)")
    c.add_argument("M", type=int)
    c.add_argument("N", type=int)
    args = p.parse_args(argv)
    if args.part == "cell":
        print(json.dumps(cell(args.M, args.N)))
        return
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}  "
          f"load average {os.getloadavg()[0]:.2f} at start", flush=True)
    if args.part == "grid":
        report = grid([int(v) for v in args.Ms.split(",")], [int(v) for v in args.Ns.split(",")],
                      args.cell_seconds)
    else:
        configs = [tuple(int(v) for v in c.split("x")) for c in args.configs.split(",")]
        budgets = [None if b == "default" else tuple(int(v) for v in b.split("x"))
                   for b in args.budgets.split(",")]
        report = naive(configs, args.sets, first=args.first_set, budgets=budgets)
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
