"""Fig. 3's protocol with the default fit: 17 sets of M = 5 targets, N = 1..8.

The target sets and fit seeds are those of ``mtcontrol reproduce`` (the ``fig3``
protocol of :mod:`mtcontrol.paper.experiments`, base seed 0).  For every N it prints the
median and quartiles (MATLAB's ``prctile`` convention, as the paper's box plots) of the
final cost over the sets beside the paper's (``mtcontrol.paper.experiments.PAPER``), and
whether our median is at or below the paper's.  Run::

    OPENBLAS_NUM_THREADS=1 python benchmarks/fig3_protocol.py [--sets 17] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from mtcontrol import fit, random_targets
from mtcontrol.paper.experiments import PAPER, PROTOCOLS, fit_seed, set_seed
from mtcontrol.paper.plots import box_stats


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--sets", type=int, default=17)
    p.add_argument("--orders", default="1,2,3,4,5,6,7,8")
    p.add_argument("--seed", type=int, default=0, help="base seed of the protocol")
    p.add_argument("--json", metavar="PATH")
    args = p.parse_args(argv)
    protocol = PROTOCOLS["fig3"]
    orders = [int(v) for v in args.orders.split(",")]
    print(f"load average {os.getloadavg()[0]:.2f} at start")
    rows = []
    t_all = time.perf_counter()
    for s in range(args.sets):
        targets = random_targets(5, seed=set_seed(args.seed, protocol, s))
        for N in orders:
            t0 = time.perf_counter()
            res = fit(targets, N, seed=fit_seed(args.seed, protocol, s, 5, N))
            rows.append({"set": s, "N": N, "cost": res.cost,
                         "seconds": time.perf_counter() - t0})
        print(f"set {s:2d}: " + " ".join(f"{r['cost']:.3g}" for r in rows[-len(orders):]),
              flush=True)
    print(f"\n{'N':>2}  {'median':>10} {'25th':>10} {'75th':>10}   {'paper median':>12} "
          f"{'25th':>9} {'75th':>9}  ok   mean s")
    summary = []
    for N in orders:
        costs = [r["cost"] for r in rows if r["N"] == N]
        b = box_stats(costs)
        pm, p25, p75 = PAPER["fig3"][N]
        ok = b["med"] <= pm
        secs = float(np.mean([r["seconds"] for r in rows if r["N"] == N]))
        summary.append({"N": N, "median": b["med"], "q1": b["q1"], "q3": b["q3"],
                        "paper_median": pm, "paper_q1": p25, "paper_q3": p75,
                        "at_or_below_paper": bool(ok), "mean_seconds": secs})
        print(f"{N:>2}  {b['med']:>10.3g} {b['q1']:>10.3g} {b['q3']:>10.3g}   {pm:>12.3g} "
              f"{p25:>9.3g} {p75:>9.3g}  {'yes' if ok else 'NO ':>3}  {secs:6.2f}")
    print(f"\ntotal {time.perf_counter() - t_all:.0f} s; load average "
          f"{os.getloadavg()[0]:.2f} at end")
    if args.json:
        Path(args.json).write_text(json.dumps({"rows": rows, "summary": summary}, indent=1))


if __name__ == "__main__":
    main()
