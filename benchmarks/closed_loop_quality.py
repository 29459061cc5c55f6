"""Quality, reliability and cost of the closed-loop fit over seeds and real plant families.

    OPENBLAS_NUM_THREADS=1 python benchmarks/closed_loop_quality.py --json closed_loop.json

Problems (plants with their LQG controllers, ``mtcontrol.lqg_controller``, identity
weights):

* ``demo``: the paper's Fig. 2 plants (aircraft, pendulum, pendulum with friction,
  bicycle; ``mtcontrol.benchmark_plants``), N = 3 as in the demo, and N = 2;
* ``user``: a DC motor, a mass-spring-damper and a double integrator with LQG
  controllers designed the python-control way (``lqr``, ``lqe``) and negated to this
  project's sign;
* ``aircraft``: COMPleib's AC3 (L-1011 in cruise), AC11 (CCV-type aircraft) and AC16
  (2 inputs, 4 measurements; LQG orders 5, 5 and 4);
* ``mimo``: COMPleib's HE2 (AH-64 helicopter), REA2 (chemical reactor) and DIS2
  (decentralized system), 2 inputs and 2 measurements (LQG orders 4, 4, 3).

COMPleib: F. Leibfritz, "COMPleib: COnstrained Matrix-optimization Problem library",
University of Trier, 2004; the matrices are in ``benchmarks/data/compleib.json``, which
says where they come from.

For each problem, order ``N`` (2 to the controllers' order) and seed, the default
``fit_closed_loop`` runs beside the baseline: the closed-loop fit of mtcontrol 0.2.0
(``--baseline-commit``, taken from this repository's history with ``git archive`` and
run in a subprocess; skipped with ``--no-baseline``).  Every loop error of every fit is
recomputed here independently of the Gramians, as ``(1/pi) int_0^inf
||G_d(jw) - G_n(jw)||_F^2 dw`` by adaptive quadrature, and compared with the recorded
one.  "best" is the lowest weighted loop error found for that problem and order by any
run, including a long search (four times the starts, twice the iterations).  Printed per
problem and order: the worst loop over seeds, the spread of the cost over seeds, the
stability count, the ratio to the best, the time, and the same for the baseline.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import control
import numpy as np
import scipy.integrate

import mtcontrol
from mtcontrol._defaults import Z_MAX
from mtcontrol.fitting.budgets import closed_loop_budget
from mtcontrol.model.feedback import loops
from mtcontrol.objective.batched import MultiTaskObjective

ROOT = Path(__file__).resolve().parents[1]
COMPLEIB = json.loads((ROOT / "benchmarks" / "data" / "compleib.json").read_text())["models"]
FAMILIES = {"aircraft": ("AC3", "AC11", "AC16"), "mimo": ("HE2", "REA2", "DIS2")}


def user_problem():
    """The three plants of a new user, their LQG controllers the python-control way."""
    P = [control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0, name="dc_motor"),
         control.ss([[0, 1], [-2, -0.4]], [[0], [1]], [[1, 0]], 0, name="mass_spring"),
         control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0, name="double_integrator")]
    K = []
    for p in P:
        Kx, _, _ = control.lqr(p, np.eye(2), 1)
        L, _, _ = control.lqe(p.A, np.eye(2), p.C, np.eye(2), 0.01)
        K.append(control.ss(p.A - p.B @ Kx - L @ p.C, L, -Kx, 0))   # u = +K(s) y
    return P, K


def problems():
    """``{name: (plants, controllers, orders, z_max)}``."""
    plants = mtcontrol.benchmark_plants()
    demo = list(plants.values())
    out = {"demo": (demo, [mtcontrol.lqg_controller(p) for p in demo], (3, 2), 5.0),
           "user": (*user_problem(), (2, 3), 5.0)}
    for name, members in FAMILIES.items():
        P = [control.ss(COMPLEIB[m]["A"], COMPLEIB[m]["B"], COMPLEIB[m]["C"], 0, name=m)
             for m in members]
        K = [mtcontrol.lqg_controller(p) for p in P]
        order = max(k.nstates for k in K)
        out[name] = (P, K, tuple(range(2, order + 1)), Z_MAX)
    return out


def _frequency_h2(response, poles):
    """``(1/pi) int_0^inf response(w) dw`` by adaptive quadrature, split at the poles'
    magnitudes (QUADPACK's notes on roundoff near its tolerance are silenced: the
    result is compared with the Gramian value, which is what judges it)."""
    mags = np.abs(poles)
    edges = np.unique(np.concatenate([[0.0], np.sort(mags[mags > 0]), [10 * mags.max()]]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", scipy.integrate.IntegrationWarning)
        total = sum(scipy.integrate.quad(response, a, b, limit=1000, epsabs=0,
                                         epsrel=1e-10)[0]
                    for a, b in zip(edges[:-1], edges[1:]))
        total += scipy.integrate.quad(response, edges[-1], np.inf, limit=1000, epsabs=0,
                                      epsrel=1e-10)[0]
    return total / math.pi


def _frequency_response(sys):
    A, B, C = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C))
    return lambda w: C @ np.linalg.solve(1j * w * np.eye(len(A)) - A, B)


def frequency_error(desired, neural=None):
    """``||desired - neural||_H2^2`` (``||desired||^2`` without ``neural``) from the
    frequency responses, independently of any Gramian."""
    Gd = _frequency_response(desired)
    poles = np.linalg.eigvals(np.asarray(desired.A))
    if neural is None:
        return _frequency_h2(lambda w: float(np.sum(np.abs(Gd(w)) ** 2)), poles)
    Gn = _frequency_response(neural)
    poles = np.concatenate([poles, np.linalg.eigvals(np.asarray(neural.A))])
    return _frequency_h2(lambda w: float(np.sum(np.abs(Gd(w) - Gn(w)) ** 2)), poles)


def judge(result, plants):
    """Loop errors recomputed independently, stability, and the recorded figures."""
    rows = []
    for desired, neural in loops(result, plants):
        alpha = float(np.linalg.eigvals(np.asarray(neural.A)).real.max())
        norm = frequency_error(desired)
        err = frequency_error(desired, neural) if alpha < 0 else math.inf
        rows.append({"abscissa": alpha, "error": err, "relative": err / norm})
    rel = [r["relative"] for r in rows]
    recorded = result.info.get("closed_loop_relative_errors", [math.nan] * len(rows))
    return {"relative_errors": rel, "recorded_relative_errors": recorded,
            "stable": all(r["abscissa"] < 0 for r in rows),
            "worst": max(rel), "sum": float(np.sum(rel)),
            "recorded_vs_independent": max(abs(a / b - 1) if b > 0 else abs(a - b)
                                           for a, b in zip(recorded, rel))}


def run_new(P, K, N, seed, z_max, **kw):
    t0 = time.perf_counter()
    r = mtcontrol.fit_closed_loop(K, P, N, seed=seed, z_max=z_max, **kw)
    seconds = time.perf_counter() - t0
    return r, seconds


BASELINE_SCRIPT = r"""
import json, sys, time, warnings
import numpy as np, control, mtcontrol
warnings.simplefilter("ignore")
spec = json.loads(sys.stdin.read())
P = [control.ss(*m, 0) for m in spec["plants"]]
K = [control.ss(*m, 0) for m in spec["targets"]]
t0 = time.perf_counter()
r = mtcontrol.fit_closed_loop(K, P, spec["N"], seed=spec["seed"], weights="relative",
                              z_max=spec["z_max"])
seconds = time.perf_counter() - t0
print(json.dumps({"seconds": seconds, "W": r.controller.W.tolist(), "B": r.controller.B.tolist(),
                  "C": r.controller.C.tolist(), "z": r.pre_activation.tolist(),
                  "cost": r.info["closed_loop_cost"]}))
"""


def run_baseline(src, P, K, N, seed, z_max):
    """The baseline's fit in a subprocess; its network judged here like ours."""
    spec = {"plants": [[np.asarray(p.A).tolist(), np.asarray(p.B).tolist(),
                        np.asarray(p.C).tolist()] for p in P],
            "targets": [[np.asarray(k.A).tolist(), np.asarray(k.B).tolist(),
                         np.asarray(k.C).tolist()] for k in K],
            "N": N, "seed": seed, "z_max": z_max}
    env = {"PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1", "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", BASELINE_SCRIPT], input=json.dumps(spec),
                         capture_output=True, text=True, env=env, check=True)
    data = json.loads(out.stdout.strip().splitlines()[-1])
    targets = [(np.asarray(k.A), np.asarray(k.B), np.asarray(k.C)) for k in K]
    W, B, C, z = (np.array(data[k]) for k in ("W", "B", "C", "z"))
    objective = MultiTaskObjective(targets, N, z_max=math.inf)
    result = mtcontrol.FitResult.from_objective(objective, objective.pack(W, B, C, z),
                                                method="closed-loop", seed=seed,
                                                converged=True, nit=0, history=[],
                                                start_time=time.perf_counter())
    result.info["closed_loop_relative_errors"] = mtcontrol.loop_errors(
        result, P)["relative_errors"]
    result.info["baseline_recorded_cost"] = data["cost"]
    return result, data["seconds"]


def extract_baseline(commit, where):
    """``src`` of ``commit`` of this repository, unpacked into ``where``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", commit, "src"],
                             capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(where)], input=archive, check=True)
    return Path(where) / "src"


def summarize(rows):
    worst = [r["judged"]["worst"] for r in rows]
    sums = [r["judged"]["sum"] for r in rows]
    return {"worst_loop_max": max(worst), "sum_median": float(np.median(sums)),
            "sum_min": min(sums), "sum_max": max(sums),
            "stable": sum(r["judged"]["stable"] for r in rows), "runs": len(rows),
            "seconds_median": float(np.median([r["seconds"] for r in rows])),
            "recorded_vs_independent_max": max(r["judged"]["recorded_vs_independent"]
                                               for r in rows)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--problems", default="demo,user,aircraft,mimo")
    ap.add_argument("--seeds", type=int, default=None,
                    help="seeds per problem and order (default: 10 for demo at N = 3, "
                         "5 otherwise)")
    ap.add_argument("--baseline-commit", default="6d36c27",
                    help="the commit whose closed-loop fit is the baseline (mtcontrol 0.2.0)")
    ap.add_argument("--orders", default=None,
                    help="comma-separated controller orders to run (default: every order "
                         "of each problem)")
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--no-long", action="store_true", help="skip the long searches")
    ap.add_argument("--json", default=None, help="write every row to this file")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)   # judged below instead
    todo = problems()
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        src = None if args.no_baseline else extract_baseline(args.baseline_commit, tmp)
        for name in args.problems.split(","):
            P, K, orders, z_max = todo[name]
            if args.orders:
                orders = [N for N in orders if str(N) in args.orders.split(",")]
            for N in orders:
                seeds = args.seeds or (10 if (name, N) == ("demo", 3) else 5)
                new, base = [], []
                for seed in range(seeds):
                    r, sec = run_new(P, K, N, seed, z_max)
                    new.append({"seed": seed, "seconds": sec, "judged": judge(r, P),
                                "verified_cost": r.info["closed_loop_cost"]})
                    if src is not None:
                        rb, secb = run_baseline(src, P, K, N, seed, z_max)
                        base.append({"seed": seed, "seconds": secb, "judged": judge(rb, P),
                                     "recorded_cost": rb.info["baseline_recorded_cost"]})
                    print(f"{name} N={N} seed {seed}: worst loop "
                          f"{new[-1]['judged']['worst']:.3g} ({sec:.1f} s)"
                          + (f", baseline {base[-1]['judged']['worst']:.3g} ({secb:.1f} s)"
                             if base else ""), flush=True)
                best = min([r["judged"]["sum"] for r in new + base])
                long = None
                if not args.no_long:
                    b = closed_loop_budget(len(P), N, K[0].ninputs, K[0].noutputs)
                    rl, secl = run_new(P, K, N, 1000, z_max, restarts=4 * b[0],
                                       open_loop_maxiter=2 * b[1], maxiter=2 * b[2])
                    long = {"seconds": secl, "judged": judge(rl, P)}
                    best = min(best, long["judged"]["sum"])
                rec = {"problem": name, "N": N, "new": new, "baseline": base, "long": long,
                       "best_sum": best, "summary": summarize(new),
                       "baseline_summary": summarize(base) if base else None}
                records.append(rec)
                s, sb = rec["summary"], rec["baseline_summary"]
                line = (f"== {name} N={N}: worst loop {s['worst_loop_max']:.3g}, sum median "
                        f"{s['sum_median']:.3g} [{s['sum_min']:.3g}, {s['sum_max']:.3g}], "
                        f"stable {s['stable']}/{s['runs']}, median/best "
                        f"{s['sum_median'] / best:.3g}, {s['seconds_median']:.1f} s, "
                        f"recorded vs independent {s['recorded_vs_independent_max']:.1e}")
                if sb:
                    line += (f" | baseline: worst {sb['worst_loop_max']:.3g}, median "
                             f"{sb['sum_median']:.3g} [{sb['sum_min']:.3g}, "
                             f"{sb['sum_max']:.3g}], stable {sb['stable']}/{sb['runs']}, "
                             f"{sb['seconds_median']:.1f} s; ratio of medians "
                             f"{s['sum_median'] / sb['sum_median']:.3g}, time ratio "
                             f"{s['seconds_median'] / sb['seconds_median']:.2f}")
                print(line, flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=1, default=float))


if __name__ == "__main__":
    main()
