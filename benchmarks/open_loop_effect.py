"""The open-loop fit before and after the numerics work, on the same target sets.

    OPENBLAS_NUM_THREADS=1 python benchmarks/open_loop_effect.py --sets 16 [--json out.json]

For each (M, N) of ``fit_quality.py`` and target sets ``random_targets(M, seed=100 + j)``
(fit seed ``j``), runs the default ``mtcontrol.fit`` of this checkout and of a baseline
commit (``--baseline-commit``, mtcontrol 0.2.0 by default, unpacked with ``git archive``
and run in a subprocess), one after the other, and recomputes *both* results' costs on
the accurate path (``mtcontrol.evaluate_cost``), so that the comparison does not rest on
either version's own figures.  Printed per (M, N): the median and the range of
``cost(now) / cost(baseline)``, the median time ratio, the iterations of the kept run,
and how often the baseline's stored cost was off the accurate one by more than 1e-6
(relative).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import mtcontrol  # noqa: E402
from closed_loop_quality import extract_baseline  # noqa: E402

CONFIGS = [(5, 2), (5, 4), (5, 6), (8, 4)]

BASELINE = r"""
import json, sys, time, warnings
import numpy as np, mtcontrol
warnings.simplefilter("ignore")
M, N, j = (int(a) for a in sys.argv[1:4])
targets = mtcontrol.random_targets(M, seed=100 + j)
t0 = time.perf_counter()
r = mtcontrol.fit(targets, N, seed=j)
print(json.dumps({"seconds": time.perf_counter() - t0, "cost": r.cost, "nit": r.nit,
                  "W": r.controller.W.tolist(), "B": r.controller.B.tolist(),
                  "C": r.controller.C.tolist(), "z": r.pre_activation.tolist()}))
"""


def accurate(targets, W, B, C, z):
    from mtcontrol.activation import sigmoid
    return float(mtcontrol.evaluate_cost(W, B, C, sigmoid(np.asarray(z)), targets).cost)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sets", type=int, default=16)
    ap.add_argument("--baseline-commit", default="6d36c27")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        src = extract_baseline(args.baseline_commit, tmp)
        env = {"PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
        for M, N in CONFIGS:
            block = []
            for j in range(args.sets):
                targets = mtcontrol.random_targets(M, seed=100 + j)
                t0 = time.perf_counter()
                r = mtcontrol.fit(targets, N, seed=j)
                seconds = time.perf_counter() - t0
                out = subprocess.run([sys.executable, "-c", BASELINE, str(M), str(N), str(j)],
                                     capture_output=True, text=True, env=env, check=True)
                b = json.loads(out.stdout.strip().splitlines()[-1])
                b_acc = accurate(targets, b["W"], b["B"], b["C"], b["z"])
                row = {"M": M, "N": N, "set": j, "cost": r.cost, "seconds": seconds,
                       "nit": r.nit, "baseline_cost": b_acc,
                       "baseline_stored_cost": b["cost"], "baseline_seconds": b["seconds"],
                       "baseline_nit": b["nit"]}
                rows.append(row)
                block.append(row)
                print(f"({M}, {N}) set {j}: cost {r.cost:.4g} vs {b_acc:.4g} "
                      f"(ratio {r.cost / b_acc:.3g}), {seconds:.2f} s vs "
                      f"{b['seconds']:.2f} s", flush=True)
            q = np.array([r["cost"] / r["baseline_cost"] for r in block])
            t = np.array([r["seconds"] / r["baseline_seconds"] for r in block])
            off = sum(abs(r["baseline_stored_cost"] / r["baseline_cost"] - 1) > 1e-6
                      for r in block)
            print(f"== ({M}, {N}): cost ratio median {np.median(q):.3g} [{q.min():.3g}, "
                  f"{q.max():.3g}], better on {int(np.sum(q < 1 - 1e-9))}, worse on "
                  f"{int(np.sum(q > 1 + 1e-9))} of {len(q)}; time ratio median "
                  f"{np.median(t):.3g}; iterations {np.median([r['nit'] for r in block]):.0f} "
                  f"vs {np.median([r['baseline_nit'] for r in block]):.0f}; baseline's stored "
                  f"cost off the accurate one by > 1e-6 on {off}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
