"""Accuracy of the H2 errors: mtcontrol 0.2.0 beside this checkout, against 50 digits.

    OPENBLAS_NUM_THREADS=1 python benchmarks/h2_accuracy.py [--json h2_accuracy.json]

Needs mpmath (``pip install ".[test]"``).  Three parts:

1. *The corpus* (``tests/data/h2_corpus.json``: error systems of this project's fits in
   several diagonal gauges, each with a 50-digit reference).  Per case the relative error
   of the baseline's own code (``prepare_targets`` and ``_task_terms`` of 0.2.0's
   objective: unbalanced Schur solves, float64 traces; in a subprocess) and of
   :func:`mtcontrol.h2.h2_error`, whether the latter's error estimate covers its actual
   error, and the time of one evaluation of each (best of 5, the baseline's including
   its target Gramians; their ratio).
2. *The issue's user case*: the closed-loop fit of three LQG-controlled plants (DC motor,
   mass-spring-damper, double integrator) made by the baseline commit (``git archive``,
   subprocess); its task costs as stored by that fit, as the baseline's
   ``evaluate_cost`` gives them, as this checkout's gives them, and at 50 digits.
3. *The gauge*: ``fit(random_targets(4, n=2, seed=3), 3, seed=0)`` of the baseline,
   ``rescaled(S)`` for the issue's gauges, then ``evaluate_cost`` of the baseline and of
   this checkout against the unscaled cost.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import timeit
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
import mpmath_reference  # noqa: E402
import mtcontrol  # noqa: E402
from closed_loop_quality import extract_baseline  # noqa: E402
from mtcontrol import h2  # noqa: E402

CORPUS_PATH = ROOT / "tests" / "data" / "h2_corpus.json"
CORPUS = json.loads(CORPUS_PATH.read_text())["cases"]
GAUGES = {"2^20": 2.0 ** 20, "[2^-10, 1, 2^10]": [2.0 ** -10, 1.0, 2.0 ** 10],
          "[1e-3, 1, 1e3]": [1e-3, 1.0, 1e3]}

BASELINE_CORPUS = r"""
import json, sys, timeit, warnings
import numpy as np
from mtcontrol.objective import _task_terms, prepare_targets
warnings.simplefilter("ignore")
out = []
for case in json.loads(open(sys.argv[1]).read())["cases"]:
    first = [np.array(X) for X in case["first"]]
    A2, B2, C2 = (np.array(X) for X in case["second"])
    run = lambda: _task_terms(prepare_targets([first])[0], A2, B2, C2)[0]
    out.append({"value": float(run()),
                "seconds": min(timeit.repeat(run, number=1, repeat=5))})
print(json.dumps(out))
"""

BASELINE = r"""
import json, sys, warnings
import numpy as np, control, mtcontrol
warnings.simplefilter("ignore")
P = [control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0),
     control.ss([[0, 1], [-2, -0.4]], [[0], [1]], [[1, 0]], 0),
     control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0)]
K = []
for p in P:
    Kx, _, _ = control.lqr(p, np.eye(2), 1)
    L, _, _ = control.lqe(p.A, np.eye(2), p.C, np.eye(2), 0.01)
    K.append(control.ss(p.A - p.B @ Kx - L @ p.C, L, -Kx, 0))
user = mtcontrol.fit_closed_loop(K, P, 3, weights="relative", z_max=5.0, seed=0)
c = user.controller
ev = mtcontrol.evaluate_cost(c.W, c.B, c.C, user.D, user.targets)
out = {"user": {"W": c.W.tolist(), "B": c.B.tolist(), "C": c.C.tolist(), "D": user.D.tolist(),
                "targets": [[np.asarray(t.A).tolist(), np.asarray(t.B).tolist(),
                             np.asarray(t.C).tolist()] for t in user.targets],
                "stored": user.task_costs.tolist(), "evaluate": ev.task_costs.tolist()}}
try:
    mtcontrol.FitResult.from_dict(user.to_dict())
    out["user"]["loads"] = "yes"
except Exception as exc:
    out["user"]["loads"] = str(exc).splitlines()[0][:200]
r = mtcontrol.fit(mtcontrol.random_targets(4, n=2, seed=3), 3, seed=0)
gauge = {}
for name, S in json.loads(sys.argv[1]).items():
    g = r.rescaled(S)
    gc = g.controller
    ev = mtcontrol.evaluate_cost(gc.W, gc.B, gc.C, g.D, g.targets)
    gauge[name] = {"evaluate": float(ev.cost),
                   "W": gc.W.tolist(), "B": gc.B.tolist(), "C": gc.C.tolist(), "D": g.D.tolist()}
out["gauge"] = {"cost": float(r.cost), "targets": [[np.asarray(t.A).tolist(),
                np.asarray(t.B).tolist(), np.asarray(t.C).tolist()] for t in r.targets],
                "rescaled": gauge}
print(json.dumps(out))
"""


def best_time(f, repeat=5):
    return min(timeit.repeat(f, number=1, repeat=repeat))


def corpus_part(baseline):
    rows = []
    for case, old in zip(CORPUS, baseline):
        first = [np.array(X) for X in case["first"]]
        second = [np.array(X) for X in case["second"]]
        ref = case["reference"]
        e = h2.h2_error(first, *second)
        rows.append({"name": case["name"], "baseline": abs(old["value"] / ref - 1),
                     "now": abs(e.value / ref - 1), "covered": abs(e.value - ref) <= e.error,
                     "t_baseline": old["seconds"],
                     "t_now": best_time(lambda f=first, s=second: h2.h2_error(f, *s))})
    old = np.array([r["baseline"] for r in rows])
    now = np.array([r["now"] for r in rows])
    ratio = np.array([r["t_now"] / r["t_baseline"] for r in rows])
    print(f"1. corpus, {len(rows)} cases: relative error against 50 digits")
    print(f"   baseline: median {np.median(old):.2g}, max {old.max():.3g}, "
          f"{int(np.sum(old > 1e-6))} cases off by more than 1e-6, "
          f"{int(np.sum(old > 1e-2))} by more than 1%")
    print(f"   now:      median {np.median(now):.2g}, max {now.max():.3g}; error estimate "
          f"covers the actual error in {sum(r['covered'] for r in rows)}/{len(rows)}")
    t_old = 1e3 * np.median([r["t_baseline"] for r in rows])
    t_now = 1e3 * np.median([r["t_now"] for r in rows])
    print(f"   time per evaluation: baseline median {t_old:.2f} ms, now {t_now:.2f} ms; "
          f"ratio now/baseline "
          f"median {np.median(ratio):.2f} [{ratio.min():.2f}, {ratio.max():.2f}]")
    return rows


def _targets(spec):
    return [tuple(np.array(X) for X in t) for t in spec]


def reference_costs(W, B, C, D, targets):
    return [mpmath_reference.h2_error(*t, -np.eye(len(W)) + np.diag(d) @ W, B, C)
            for t, d in zip(targets, D)]


def now_costs(W, B, C, D, targets):
    return mtcontrol.evaluate_cost(W, B, C, D, targets).task_costs


def user_part(data):
    u = data["user"]
    stored = ("stored", "evaluate", "loads")
    W, B, C, D = (np.array(u[k]) for k in "WBCD")
    targets = _targets(u["targets"])
    ref = reference_costs(W, B, C, D, targets)
    now = now_costs(W, B, C, D, targets)
    print(f"2. the user case (baseline's fit, |W| = {np.abs(W).max():.3g}, "
          f"|C| = {np.abs(C).max():.3g}): task costs")
    for name in ("stored", "evaluate"):
        vals = u[name]
        print(f"   baseline {name:9s} " + ", ".join(f"{v:.6g}" for v in vals) + "  (rel. error "
              + ", ".join(f"{abs(v / r - 1):.2g}" for v, r in zip(vals, ref)) + ")")
    print("   now      evaluate  " + ", ".join(f"{v:.6g}" for v in now) + "  (rel. error "
          + ", ".join(f"{abs(v / r - 1):.2g}" for v, r in zip(now, ref)) + ")")
    print("   50 digits          " + ", ".join(f"{v:.6g}" for v in ref))
    print(f"   baseline loads its own result: {u['loads']}")
    return {"reference": ref, "now": list(map(float, now)), **{k: u[k] for k in stored}}


def gauge_part(data):
    g = data["gauge"]
    targets = _targets(g["targets"])
    print(f"3. the gauge: the baseline's fit(random_targets(4, n=2, seed=3), 3, seed=0) "
          f"costs {g['cost']:.8g} (as stored by that fit)")
    out = {}
    for name, r in g["rescaled"].items():
        W, B, C, D = (np.array(r[k]) for k in "WBCD")
        now = float(mtcontrol.evaluate_cost(W, B, C, D, targets).cost)
        out[name] = {"baseline": r["evaluate"], "now": now}
        print(f"   rescaled({name}), |W| = {np.abs(W).max():.3g}: baseline evaluate_cost "
              f"{r['evaluate']:.8g} "
              f"(rel. {abs(r['evaluate'] / g['cost'] - 1):.2g}), now {now:.8g} "
              f"(rel. {abs(now / g['cost'] - 1):.2g})")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--baseline-commit", default="6d36c27")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        src = extract_baseline(args.baseline_commit, tmp)

        def baseline(script, arg):
            env = {"PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1",
                   "PATH": "/usr/bin:/bin"}
            proc = subprocess.run([sys.executable, "-c", script, arg], capture_output=True,
                                  text=True, env=env, check=True)
            return json.loads(proc.stdout.strip().splitlines()[-1])

        out = {"corpus": corpus_part(baseline(BASELINE_CORPUS, str(CORPUS_PATH)))}
        data = baseline(BASELINE, json.dumps(GAUGES))
    out["user"] = user_part(data)
    out["gauge"] = gauge_part(data)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
