"""One network and a bias schedule for a plant family, against gain scheduling.

    OPENBLAS_NUM_THREADS=1 python benchmarks/family.py --json family.json \
        --figure docs/guide/family_errors.png

Families (``plant_of(theta)``, LQG designs with identity weights,
``mtcontrol.lqg_controller``):

* ``pendulum``: the Fig. 2 inverted pendulum (``mtcontrol.benchmark_plants``) with its
  length ``l`` from 0.2 to 0.6 m;
* ``bicycle``: the Fig. 2 bicycle at speed ``v0`` from 2 to 6 m/s;
* ``mass_spring_damper``: ``x'' = -k x - c x' + u / m``, ``y = x``, with ``m = 1``,
  ``c = 0.4`` and the stiffness ``k`` from 1 to 4.

For each family and seed: 9 evenly spaced members, the 5 of even index trained
(``mtcontrol.fit_family``, N = 3, affine schedule, defaults otherwise), the 4 others
held out; 81 evenly spaced evaluation parameters.  Printed per family: stable counts,
median and worst squared relative loop error over the 81 for the scheduled network,
the nearest training member's LQG used as is, and the LQG state-space matrices
interpolated between the training members (``mtcontrol.family_report``); the time of
``fit_family`` against ``fit_closed_loop`` of the 5 training members alone (same seed,
same process, one after the other).  Every network loop error is recomputed
independently (the loops built by ``control.feedback``, the H2 distance by adaptive
quadrature of the frequency responses) at every fourth evaluation parameter, and the
largest discrepancy printed.  Then, on the 4 held-out members: the closed-loop
bias-only adaptation (``mtcontrol.adapt(..., plants=P)``) of the family network and of
the closed-loop fit, and the open-loop adaptation of the latter for contrast (stable
counts and relative loop errors, judged by ``control.feedback``'s poles).  Last, a ramp
of ``theta`` over the whole range in 20 s (``mtcontrol.simulate_family``) after a small
impulse, against the same experiment with the ideal schedule (each instant's own LQG
design), with the three command offsets of ``simulate_family`` (the network's own unforced
trajectory, the moving equilibrium, the fixed initial one).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
import warnings
from pathlib import Path

import control
import numpy as np
import scipy.integrate

import mtcontrol
from mtcontrol.family.report import METHODS
from mtcontrol.family.simulation import OFFSETS, parameter_path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from closed_loop_quality import frequency_error  # noqa: E402

N = 3

#: The ramp's impulse: within the networks' linear range on every family (the pendulum
#: networks' loops at a fixed length leave it between 1e-5 and 1e-4 and diverge, as an
#: unstable plant does once the controller saturates).
RAMP_IMPULSE = 1e-6


def mass_spring_damper(k, m=1.0, c=0.4):
    """``x'' = -k x - c x' + u / m``, ``y = x`` (the user problem of
    ``closed_loop_quality.py`` at ``k = 2``)."""
    return control.ss([[0.0, 1.0], [-k / m, -c / m]], [[0.0], [1.0 / m]], [[1.0, 0.0]], 0.0)


FAMILIES = {
    "pendulum": (lambda l: mtcontrol.benchmark_plants({"l": l})["pendulum"], (0.2, 0.6),
                 "pendulum length l [m]"),
    "bicycle": (lambda v: mtcontrol.benchmark_plants({"v0": v})["bicycle"], (2.0, 6.0),
                "bicycle speed v0 [m/s]"),
    "mass_spring_damper": (mass_spring_damper, (1.0, 4.0), "stiffness k [N/m]"),
}


def independent_error(plant, own, controller):
    """The squared relative loop error from ``control.feedback`` loops and frequency-
    domain quadrature (``closed_loop_quality.frequency_error``); ``inf`` if unstable."""
    desired = control.feedback(plant, own, sign=1)
    loop = control.feedback(plant, controller, sign=1)
    if np.linalg.eigvals(np.asarray(loop.A)).real.max() >= 0:
        return math.inf
    return frequency_error(desired, loop) / frequency_error(desired)


def feedback_stable(plant, controller):
    return bool(np.linalg.eigvals(np.asarray(control.feedback(plant, controller,
                                                              sign=1).A)).real.max() < 0)


def adaptation(result, fit, plant_of, heldout):
    """Closed-loop adaptation of the family network and of the closed-loop fit, and the
    open-loop adaptation of the latter, on the held-out members."""
    out = {"family_closed_loop": [], "fit_closed_loop": [], "fit_open_loop": []}
    for theta in heldout:
        P = plant_of(theta)
        K = mtcontrol.lqg_controller(P)
        for key, source, plants in (("family_closed_loop", result, P),
                                    ("fit_closed_loop", fit, P), ("fit_open_loop", fit, None)):
            t0 = time.perf_counter()
            a = mtcontrol.adapt(source, K, plants=plants)
            seconds = time.perf_counter() - t0
            lin = a.controller.linearize(a.bias, a.x_eq)
            stable = feedback_stable(P, lin)
            error = independent_error(P, K, lin) if stable else math.inf
            out[key].append({"theta": float(theta), "stable": stable,
                             "relative_error": error, "status": a.status,
                             "seconds": seconds})
    return out


def ramp_run(result, plant_of, lo, hi, impulse=RAMP_IMPULSE, t_end=30.0):
    """``theta`` ramped from ``lo`` to ``hi`` between 5 s and 25 s after an impulse at 0,
    with the network and with the ideal schedule (the LQG design of every instant)."""
    times = np.linspace(0.0, t_end, 61)
    thetas = lo + (hi - lo) * np.clip((times - 5.0) / 20.0, 0.0, 1.0)
    path = (times, thetas)
    theta_of, _ = parameter_path(path, t_end)
    runs = {offset: mtcontrol.simulate_family(result, plant_of, path, t_end, impulse=impulse,
                                              points=601, offset=offset)
            for offset in OFFSETS}
    T = runs["trajectory"].t

    def rhs(t, s):
        P = plant_of(theta_of(t))
        K = mtcontrol.lqg_controller(P)
        A = np.block([[P.A, P.B @ K.C], [K.B @ P.C, K.A]])
        return A @ s
    n = plant_of(lo).nstates
    s0 = np.concatenate([impulse * np.asarray(plant_of(lo).B)[:, 0], np.zeros(n)])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, t_end), s0, t_eval=T, rtol=1e-9,
                                    atol=1e-12 * impulse, method="LSODA")
    y_ideal = (np.asarray(plant_of(lo).C) @ sol.y[:n]).T
    peak = float(np.max(np.abs(y_ideal)))
    out = {"impulse": impulse, "ideal_peak": peak}
    for key, run in runs.items():
        ok = run.diverged_at is None and run.t.size == T.size
        out[key] = {"diverged_at": run.diverged_at,
                    "deviation": float(np.max(np.abs(run.y.T - y_ideal))) / peak if ok
                    else math.inf,
                    "final_output": float(np.abs(run.y[:, -1]).max())}
    return out


def one(name, seed, figure_rows):
    plant_of, (lo, hi), _ = FAMILIES[name]
    members = np.linspace(lo, hi, 9)
    train, heldout = members[::2], members[1::2]
    sweep = np.linspace(lo, hi, 81)
    P = [plant_of(t) for t in train]
    K = [mtcontrol.lqg_controller(p) for p in P]
    t0 = time.perf_counter()
    fit = mtcontrol.fit_closed_loop(K, P, N, seed=seed)
    t_cl = time.perf_counter() - t0
    t0 = time.perf_counter()
    result = mtcontrol.fit_family(plant_of, train, N, seed=seed)
    t_fam = time.perf_counter() - t0
    report = mtcontrol.family_report(result, plant_of, sweep)
    checks = []
    for j in range(0, sweep.size, 4):
        p = plant_of(sweep[j])
        recorded = report["network"]["relative_error"][j]
        independent = independent_error(p, mtcontrol.lqg_controller(p),
                                        result.at(sweep[j]).linearized())
        checks.append(abs(independent / recorded - 1) if np.isfinite(recorded) else
                      (0.0 if not np.isfinite(independent) else math.inf))
    row = {"family": name, "seed": seed, "fit_family_seconds": t_fam,
           "fit_closed_loop_seconds": t_cl, "time_ratio": t_fam / t_cl,
           "summary": report["summary"], "independent_max_discrepancy": max(checks),
           "status": result.status, "W_norm": float(np.linalg.norm(result.controller.W)),
           "training_relative_errors": result.relative_loop_errors.tolist(),
           "closed_loop_fit_relative_errors": fit.info["closed_loop_relative_errors"],
           "adapt": adaptation(result, fit, plant_of, heldout),
           "ramp": ramp_run(result, plant_of, lo, hi),
           "report": report}
    if seed == figure_rows.get("seed", seed):
        figure_rows[name] = (report, train)
    return row


def print_row(row):
    s = row["summary"]
    cells = "  ".join(f"{m}: {s[m]['stable']}/{s[m]['points']} stable, median "
                      f"{s[m]['median']:.2e}, worst {s[m]['worst']:.2e}" for m in METHODS)
    print(f"{row['family']:<19} seed {row['seed']}  {cells}")
    print(f"{'':<19}         fit_family {row['fit_family_seconds']:.1f} s, fit_closed_loop "
          f"{row['fit_closed_loop_seconds']:.1f} s, ratio {row['time_ratio']:.2f}; "
          f"independent check max discrepancy {row['independent_max_discrepancy']:.1e}; "
          f"||W|| {row['W_norm']:.3g}")
    for key, items in row["adapt"].items():
        errs = [r["relative_error"] for r in items]
        print(f"{'':<19}         adapt {key}: {sum(r['stable'] for r in items)}/{len(items)} "
              f"stable, errors {', '.join(f'{e:.1e}' for e in errs)}")
    r = row["ramp"]
    parts = ", ".join(f"offset {k} {r[k]['deviation']:.2e}" for k in OFFSETS)
    print(f"{'':<19}         ramp (impulse {r['impulse']:g}): largest deviation from the "
          f"ideal schedule over its peak: {parts}")


def draw(rows, path):
    from matplotlib.figure import Figure

    from mtcontrol.paper.plots import BLUE, RED
    fig = Figure(figsize=(10.0, 3.5), layout="constrained")
    axes = fig.subplots(1, len(rows))
    styles = {"network": dict(color=BLUE, lw=1.5, label="scheduled network (N = 3)"),
              "interpolated": dict(color=RED, lw=1.2, label="LQG interpolation"),
              "nearest": dict(color="black", lw=0.9, ls="--", label="nearest member's LQG")}
    for ax, (name, (report, train)) in zip(np.atleast_1d(axes), rows.items()):
        theta = np.array(report["theta"])
        for method in ("nearest", "interpolated", "network"):
            e = np.array(report[method]["relative_error"], dtype=float)
            # At a training member interpolation is that member's design: its error is
            # rounding (1e-27 and below), left out rather than stretching the axis.
            ax.semilogy(theta, np.where(e > 1e-12, e, np.nan), **styles[method])
        for t in train:
            ax.axvline(t, color="0.55", lw=0.8, ls=":", zorder=0)
        ax.set_xlabel(FAMILIES[name][2])
        ax.set_title(name.replace("_", " "), fontsize=10)
        ax.grid(True, which="major", lw=0.3)
    np.atleast_1d(axes)[0].set_ylabel("squared relative loop error")
    handles, labels = np.atleast_1d(axes)[0].get_legend_handles_labels()
    fig.legend(handles[::-1], labels[::-1], loc="outside upper center", ncol=3, fontsize=8,
               frameon=False)
    fig.savefig(path, dpi=150)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--families", nargs="+", default=list(FAMILIES),
                        choices=list(FAMILIES))
    parser.add_argument("--json", type=Path, help="write every row here")
    parser.add_argument("--figure", type=Path, help="PNG of the loop errors (first seed)")
    args = parser.parse_args(argv)
    warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
    figure_rows = {"seed": args.seeds[0]}
    rows = []
    start = time.perf_counter()
    for name in args.families:
        for seed in args.seeds:
            row = one(name, seed, figure_rows)
            print_row(row)
            rows.append(row)
            if args.json:
                args.json.write_text(json.dumps(mtcontrol._serialize.jsonable(rows), indent=1))
    print(f"\ntotal {time.perf_counter() - start:.0f} s")
    print("\nper family over seeds: stable counts (least-most), median (median over seeds), "
          "worst (largest over seeds), time ratio (largest)")
    for name in args.families:
        mine = [r for r in rows if r["family"] == name]
        parts = []
        for m in METHODS:
            stable = [r["summary"][m]["stable"] for r in mine]
            med = np.median([r["summary"][m]["median"] for r in mine])
            worst = max(r["summary"][m]["worst"] for r in mine)
            parts.append(f"{m} {min(stable)}-{max(stable)}/81 {med:.2e} {worst:.2e}")
        print(f"{name:<19} " + " | ".join(parts)
              + f" | ratio {max(r['time_ratio'] for r in mine):.2f}")
    if args.figure:
        figure_rows.pop("seed")
        draw(figure_rows, args.figure)
        print(f"figure {args.figure}")


if __name__ == "__main__":
    main()
