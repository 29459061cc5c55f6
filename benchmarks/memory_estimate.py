"""Check the memory estimate of a fit against the measured peak resident memory.

Each fit runs in a fresh process (``maxiter=2``: the first finite-difference Hessian,
the largest batch, is formed at the start, and the models are allocated) with the
default number of starts of ``mtcontrol.fitting.budgets.default_budget`` where ``R`` is
``None``; the script prints the estimate of ``mtcontrol.fitting._memory.fit_memory_estimate``,
the peak RSS above the RSS after importing mtcontrol, and their ratio.

    python benchmarks/memory_estimate.py
"""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import json, resource, sys
import mtcontrol
from mtcontrol.fitting._memory import fit_memory_estimate
from mtcontrol.fitting.budgets import default_budget
M, N, R, method = json.loads(sys.argv[1])
R = R or default_budget(M, N)[0]
targets = mtcontrol.random_targets(M, 2, seed=0)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
mtcontrol.fit(targets, N, restarts=R, maxiter=2, method=method, max_memory=None)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
print(json.dumps([fit_memory_estimate([2] * M, N, 1, 1, R, method), peak - base]))
"""

# (M, N, restarts, method); restarts None: the default.  Before the chunked objective
# and the structured finite differences, (3, 60, 2, "multistart") took 14.2 GiB and
# (5, 32) with its default 4 starts 4.6 GiB; (5, 32) now takes about 0.4 GiB.
SIZES = [(5, 2, None, "multistart"), (50, 2, None, "multistart"),
         (1000, 2, None, "multistart"), (20, 4, None, "multistart"),
         (50, 4, None, "multistart"), (10, 8, None, "multistart"),
         (50, 8, None, "multistart"), (5, 16, None, "multistart"),
         (50, 16, None, "multistart"), (5, 32, None, "multistart"),
         (3, 60, 2, "multistart"), (200, 2, 8, "bfgs"), (3, 40, 8, "bfgs")]


def main():
    print(f"{'M':>4} {'N':>4} {'R':>3} {'method':>10}  {'estimate MiB':>12}  "
          f"{'peak RSS MiB':>12}  ratio")
    for size in SIZES:
        out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(size)],
                             capture_output=True, text=True, check=True).stdout
        est, peak = json.loads(out.strip().splitlines()[-1])
        print(f"{size[0]:>4} {size[1]:>4} {str(size[2] or '-'):>3} {size[3]:>10}  "
              f"{est / 2**20:12.1f}  {peak / 2**20:12.1f}  {est / max(peak, 1):.2f}")


if __name__ == "__main__":
    main()
