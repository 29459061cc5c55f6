"""Check the memory estimate of a fit against the measured peak resident memory.

Each fit runs in a fresh process (``maxiter=2``: the first finite-difference Hessian,
the largest batch, is formed at the start); the script prints the estimate of
``mtcontrol._memory.fit_memory_estimate``, the peak RSS above the RSS after importing
mtcontrol, and their ratio.

    python benchmarks/memory_estimate.py
"""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import json, resource, sys
import mtcontrol
from mtcontrol._memory import fit_memory_estimate
M, N, R, method = json.loads(sys.argv[1])
targets = mtcontrol.random_targets(M, 2, seed=0)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
mtcontrol.fit(targets, N, restarts=R, maxiter=2, method=method, max_memory=None)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024.0
print(json.dumps([fit_memory_estimate([2] * M, N, 1, 1, R, method), peak - base]))
"""

# (M, N, restarts, method); (3, 60, 2, "multistart") measured 14.2 GiB against an
# estimate of 20.5 GiB: left out, it needs that much memory.
SIZES = [(5, 2, 32, "multistart"), (50, 2, 8, "multistart"), (200, 2, 4, "multistart"),
         (5, 20, 4, "multistart"), (20, 8, 4, "multistart"), (200, 2, 8, "bfgs"),
         (3, 40, 8, "bfgs")]


def main():
    print(f"{'M':>4} {'N':>4} {'R':>3} {'method':>10}  {'estimate MiB':>12}  "
          f"{'peak RSS MiB':>12}  ratio")
    for size in SIZES:
        out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(size)],
                             capture_output=True, text=True, check=True).stdout
        est, peak = json.loads(out.strip().splitlines()[-1])
        print(f"{size[0]:>4} {size[1]:>4} {size[2]:>3} {size[3]:>10}  {est / 2**20:12.1f}  "
              f"{peak / 2**20:12.1f}  {est / max(peak, 1):.2f}")


if __name__ == "__main__":
    main()
