"""The optional Slycot paths against the SciPy ones, side by side in one process.

    OPENBLAS_NUM_THREADS=1 python benchmarks/slycot_paths.py [--sets 20]

Needs ``pip install ".[slycot]"``.  Measures, on the paper's Fig. 4/5 target sets
(``random_targets(10, seed=...)``, N = 4):

* the H-infinity norms of Theorem 3 (:func:`mtcontrol.lti.hinf_norm` on the auxiliary
  systems :func:`mtcontrol.upper_bound` forms), ``method="scipy"`` against
  ``method="slycot"``: time per norm, ratio, largest relative difference;
* :func:`mtcontrol.upper_bound` as a whole, which ``"auto"`` now runs on Slycot;
* the H2 errors (:func:`mtcontrol.h2.h2_error`) with ``solver="scipy"`` and
  ``solver="slycot"`` (the first solves only; the refinement is the same): time per
  error and the largest relative difference.
"""

from __future__ import annotations

import argparse
import time
from functools import partial

import numpy as np

from mtcontrol import h2, lti, random_targets, upper_bound
from mtcontrol.bounds import upper as bounds


def timed(fn, repeat):
    start = time.perf_counter()
    for _ in range(repeat):
        value = fn()
    return (time.perf_counter() - start) / repeat, value


def hinf_inputs(sets):
    """The systems whose H-infinity norms :func:`mtcontrol.upper_bound` takes (Theorem
    3's auxiliary systems), recorded on ``sets`` Fig. 4/5 target sets."""
    seen, original = [], bounds.hinf_norm

    def record(A, B, C, **options):
        seen.append((np.array(A), np.array(B), np.array(C)))
        return original(A, B, C, **options)

    bounds.hinf_norm = record
    try:
        for j in range(sets):
            upper_bound(random_targets(10, seed=300 + j), 4)
    finally:
        bounds.hinf_norm = original
    return seen


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sets", type=int, default=20)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    if lti.slycot is None:
        raise SystemExit("slycot is not installed: pip install '.[slycot]'")

    systems = hinf_inputs(args.sets)
    t = {"scipy": 0.0, "slycot": 0.0}
    worst = 0.0
    for A, B, C in systems:
        values = {}
        for method in t:
            seconds, values[method] = timed(partial(lti.hinf_norm, A, B, C, method=method),
                                            args.repeat)
            t[method] += seconds
        worst = max(worst, abs(values["slycot"] - values["scipy"]) / values["scipy"])
    n = len(systems)
    print(f"hinf_norm on Theorem 3's {n} auxiliary systems: scipy "
          f"{1e3 * t['scipy'] / n:.2f} ms, slycot {1e3 * t['slycot'] / n:.3f} ms per norm, "
          f"ratio {t['scipy'] / t['slycot']:.0f}; largest relative difference {worst:.1e}")

    targets = [random_targets(10, seed=300 + j) for j in range(args.sets)]
    upper_bound(targets[0], 4)                       # (warm caches: both runs alike)
    start = time.perf_counter()
    slycot_bounds = [upper_bound(ts, 4).value for ts in targets]
    with_slycot = time.perf_counter() - start
    saved, lti.slycot = lti.slycot, None
    try:
        start = time.perf_counter()
        scipy_bounds = [upper_bound(ts, 4).value for ts in targets]
        without = time.perf_counter() - start
    finally:
        lti.slycot = saved
    diff = max(abs(a - b) / abs(b) for a, b in zip(slycot_bounds, scipy_bounds))
    print(f"upper_bound(M = 10, N = 4) on {args.sets} sets: scipy {without / args.sets:.3f} s, "
          f"slycot {with_slycot / args.sets:.3f} s per set, ratio {without / with_slycot:.1f};"
          f" largest relative difference {diff:.1e}")

    rng = np.random.default_rng(0)
    t = {"scipy": 0.0, "slycot": 0.0}
    worst = 0.0
    for ts in targets:
        first = ts[0]
        A2 = -np.eye(4) + 0.3 * rng.standard_normal((4, 4))
        B2, C2 = rng.standard_normal((4, 1)), rng.standard_normal((1, 4))
        values = {}
        for solver in t:
            error = partial(h2.h2_error, (first.A, first.B, first.C), A2, B2, C2,
                            solver=solver)
            seconds, values[solver] = timed(lambda e=error: e().value, args.repeat)
            t[solver] += seconds
        worst = max(worst, abs(values["slycot"] - values["scipy"]) / abs(values["scipy"]))
    print(f"h2_error on {len(targets)} pairs: scipy {1e3 * t['scipy'] / len(targets):.2f} ms, "
          f"slycot {1e3 * t['slycot'] / len(targets):.2f} ms per error, ratio "
          f"{t['scipy'] / t['slycot']:.2f}; largest relative difference {worst:.1e}")


if __name__ == "__main__":
    main()
