"""Fit quality and speed: the default ``mtcontrol.fit`` against the naive multistart.

For each (M, N) and each seeded random target set (``random_targets``,
SISO, n = 2), runs

* the naive baseline (``benchmarks/naive.py``): best of 20 ``scipy.optimize.minimize``
  BFGS runs, ``maxiter=3000``, one ``solve_continuous_lyapunov`` per task and Gramian;
* the default ``mtcontrol.fit`` (method ``"multistart"``),

one after the other in this process, and prints both costs, both wall times and their
ratios: ``q = cost(fit) / cost(naive)`` and ``t = time(fit) / time(naive)``.  The bar
(the project's target): per (M, N), median q <= 1, 90th percentile of q <= 1.5, median t <= 1/20.

Then a throughput benchmark: cost-and-gradient evaluations per second for M = 5, N = 4
and 32 parameter sets, one batched ``MultiTaskObjective.evaluate`` call against a loop
of the naive function, interleaved over 8 seconds (best over best; bar: >= 20x).

Target sets are ``random_targets(M, seed=SET_SEED_BASE + j)`` (the fit method was tuned
on seeds 0-7, so the benchmark uses others), the fit seed and the naive seed are ``j``.
Run single-threaded for stable timings::

    OPENBLAS_NUM_THREADS=1 python benchmarks/fit_quality.py --sets 16

``--sets`` sets per (M, N) (the naive baseline takes 10-60 s a set, so 16 sets of the
four configurations take about 34 minutes; the recorded figures in
``benchmarks/RESULTS.md`` use 16); ``--json`` writes every row.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mtcontrol import fit, random_targets  # noqa: E402
from mtcontrol.fitting.starts import random_starts  # noqa: E402
from mtcontrol.model.targets import as_targets  # noqa: E402
from mtcontrol.objective.batched import MultiTaskObjective  # noqa: E402
from naive import naive_cost_and_gradient, naive_fit  # noqa: E402

CONFIGS = [(5, 2), (5, 4), (5, 6), (8, 4)]
SET_SEED_BASE = 100


def quality(configs, sets, *, naive_restarts=20, naive_maxiter=3000, log=print):
    rows = []
    log(f"{'M':>2} {'N':>2} {'set':>3}  {'naive best':>11} {'fit':>11} {'q':>7}  "
        f"{'naive s':>8} {'fit s':>7} {'t':>7}")
    for M, N in configs:
        for j in range(sets):
            targets = as_targets(random_targets(M, seed=SET_SEED_BASE + j))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # SciPy's near-singular Lyapunov notes
                best, naive_s, _ = naive_fit(targets, N, restarts=naive_restarts,
                                             maxiter=naive_maxiter, seed=j)
            t0 = time.perf_counter()
            res = fit(targets, N, seed=j)
            fit_s = time.perf_counter() - t0
            row = {"M": M, "N": N, "set": j, "set_seed": SET_SEED_BASE + j,
                   "naive_cost": best, "fit_cost": res.cost, "q": res.cost / best,
                   "naive_seconds": naive_s, "fit_seconds": fit_s, "t": fit_s / naive_s}
            rows.append(row)
            log(f"{M:>2} {N:>2} {j:>3}  {best:>11.4e} {res.cost:>11.4e} {row['q']:>7.3f}  "
                f"{naive_s:>8.1f} {fit_s:>7.2f} {row['t']:>7.4f}")
    return rows


def summary(rows, log=print):
    out = []
    log("\nper (M, N): median q (<= 1), 90th percentile q (<= 1.5), median t (<= 1/20)")
    for M, N in sorted({(r["M"], r["N"]) for r in rows}, key=lambda c: (c[0], c[1])):
        q = np.array([r["q"] for r in rows if (r["M"], r["N"]) == (M, N)])
        t = np.array([r["t"] for r in rows if (r["M"], r["N"]) == (M, N)])
        s = {"M": M, "N": N, "sets": int(q.size), "median_q": float(np.median(q)),
             "p90_q": float(np.percentile(q, 90)), "median_t": float(np.median(t))}
        s["pass"] = bool(s["median_q"] <= 1 and s["p90_q"] <= 1.5 and s["median_t"] <= 0.05)
        out.append(s)
        log(f"  M={M} N={N}: {q.size} sets  median q {s['median_q']:.3g}  p90 q "
            f"{s['p90_q']:.3g}  median t {s['median_t']:.4f} (1/{1 / s['median_t']:.0f})  "
            f"{'PASS' if s['pass'] else 'FAIL'}")
    return out


def throughput(M=5, N=4, K=32, seconds=8.0, batched_per_round=10, log=print):
    """Batched ``evaluate`` against the naive loop, interleaved for ``seconds``.

    Each round times one naive loop over the K vectors and ``batched_per_round``
    batched calls; the ratio is best over best (timeit's convention: the minimum is the
    run least disturbed by the machine).  Interleaving over several seconds matters on
    a shared VM whose speed drifts over seconds: 15 back-to-back repeats (0.4 s) could
    catch the two sides in different speed phases.  The per-round ratios (each round's
    naive time over its fastest batched call) are reported too, as a spread.
    """
    targets = as_targets(random_targets(M, seed=SET_SEED_BASE))
    obj = MultiTaskObjective(targets, N, z_max=np.inf)
    X = random_starts(obj, K, np.random.default_rng(0))
    costs, grads = obj.evaluate(X)
    ref = [naive_cost_and_gradient(x, targets, N) for x in X]
    err = max(max(abs(c - r[0]) / abs(r[0]), np.max(np.abs(g - r[1])) / np.max(np.abs(r[1])))
              for c, g, r in zip(costs, grads, ref))
    batched, naive, rounds = [], [], []
    end = time.perf_counter() + seconds
    while time.perf_counter() < end or len(naive) < 15:
        t0 = time.perf_counter()
        for x in X:
            naive_cost_and_gradient(x, targets, N)
        naive.append(time.perf_counter() - t0)
        this_round = []
        for _ in range(batched_per_round):
            t0 = time.perf_counter()
            obj.evaluate(X)
            this_round.append(time.perf_counter() - t0)
        batched.extend(this_round)
        rounds.append(naive[-1] / min(this_round))
    b, n = min(batched), min(naive)
    res = {"M": M, "N": N, "K": K, "batched_evals_per_s": K / b, "naive_evals_per_s": K / n,
           "ratio": n / b, "max_relative_difference": float(err),
           "batched_ms": 1e3 * b, "naive_ms": 1e3 * n, "rounds": len(rounds),
           "round_ratio_quantiles": [float(q) for q in np.quantile(rounds, [0, 0.1, 0.5, 0.9, 1])]}
    qs = res["round_ratio_quantiles"]
    log(f"\nthroughput M={M} N={N} K={K}: batched {res['batched_evals_per_s']:.0f} evals/s "
        f"({res['batched_ms']:.2f} ms a batch), naive loop {res['naive_evals_per_s']:.0f} "
        f"evals/s ({res['naive_ms']:.1f} ms); ratio {res['ratio']:.1f}x (>= 20: "
        f"{'PASS' if res['ratio'] >= 20 else 'FAIL'}); max relative difference {err:.1e}\n"
        f"  per-round ratios over {len(rounds)} rounds: min {qs[0]:.1f}, p10 {qs[1]:.1f}, "
        f"median {qs[2]:.1f}, p90 {qs[3]:.1f}, max {qs[4]:.1f}")
    return res


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sets", type=int, default=4, help="target sets per (M, N)")
    p.add_argument("--configs", default=",".join(f"{M}x{N}" for M, N in CONFIGS),
                   help="comma-separated MxN list")
    p.add_argument("--skip-quality", action="store_true")
    p.add_argument("--skip-throughput", action="store_true")
    p.add_argument("--throughput-seconds", type=float, default=8.0,
                   help="how long the throughput benchmark interleaves the two sides")
    p.add_argument("--json", metavar="PATH", help="write rows and summaries as JSON")
    args = p.parse_args(argv)
    configs = [tuple(int(v) for v in c.split("x")) for c in args.configs.split(",")]
    print(f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS', 'unset')}  "
          f"load average {os.getloadavg()[0]:.2f} at start")
    report = {}
    if not args.skip_quality:
        report["rows"] = quality(configs, args.sets)
        report["summary"] = summary(report["rows"])
    if not args.skip_throughput:
        report["throughput"] = throughput(seconds=args.throughput_seconds)
    print(f"load average {os.getloadavg()[0]:.2f} at end")
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
