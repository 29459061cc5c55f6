"""``mtcontrol demo``: the paper's Fig. 2 example end to end.

One neural controller of order ``N`` (3, as in the paper) for four plants -- an
aircraft, a pendulum, a pendulum with friction and a bicycle -- switched between them
by its bias alone.  The demo

1. builds the plants and their LQG controllers (:mod:`mtcontrol.plants`), the targets;
2. fits the neural controller twice: with the paper's objective (unweighted open-loop
   H2 error of the controllers) and with the closed-loop-aware fit
   (:func:`mtcontrol.closed_loop.fit_closed_loop`, relative weights), both with the
   same bound ``z_max`` on the pre-activations; if the closed-loop fit cannot stabilize
   every loop at ``N`` it says so and tries ``N + 1``, ``N + 2``, ... (up to ``N + 3``);
3. evaluates every closed loop: the controller's H2 error, the largest pole real part
   of the neural loop, the peak difference between the desired and the neural loops'
   impulse responses, and the peak difference between the linearized and the
   nonlinear neural loops at the impulse size used;
4. runs the switching experiment pendulum -> bicycle -> pendulum with friction, the
   controller's state carried over and only its bias switched;
5. writes ``impulse.png`` (closed-loop fit), ``impulse_paper.png`` (paper objective),
   ``switching.png``, ``result.json`` (the closed-loop fit's FitResult),
   ``result_paper.json`` and ``summary.json`` to ``--out``, and prints the tables.

Impulse size.  The neural controller's linear range is a property of the fitted
realization: the nonlinear loop is compared with its linearization at an impulse of
size ``delta / g`` per plant, ``g`` the peak pre-activation deviation ``|W dx(t)|`` per
unit impulse of the linearized loop, so that the pre-activations move by about
``delta`` (default 1e-2; the softplus bends over about one unit), divided by 10 until
the nonlinear loop stays within 1% of the linearized one (at most 6 tries).  The
sizes, and the plant outputs they produce, are reported: they say how small a
disturbance the fitted nonlinear controller tolerates.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from .common import format_table

#: Colours of the paper's figures (MATLAB's defaults).
BLUE = (0.0, 0.447, 0.741)
RED = (0.85, 0.325, 0.098)

PLANT_LABELS = {"aircraft": "aircraft", "pendulum": "pendulum",
                "pendulum_friction": "pendulum + friction", "bicycle": "bicycle"}

#: The switching experiment: task sequence and segment length (s).
SWITCH_SEQUENCE = ("pendulum", "bicycle", "pendulum_friction")
SEGMENT = 5.0


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="the Fig. 2 example: four plants, one neural controller, switching",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description=(
            "Design LQG controllers for the paper's aircraft, pendulum, pendulum with "
            "friction and bicycle, fit one neural controller to all four (the paper's "
            "objective, and the closed-loop-aware fit), simulate the closed loops "
            "(linearized and nonlinear) and a task-switching run, and write figures "
            "and JSON results to --out."),
    )
    p.add_argument("--out", default="mtcontrol-demo", metavar="DIR",
                   help="output folder (created)")
    p.add_argument("--order", "-N", type=int, default=3, metavar="N",
                   help="controller order (the paper uses 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fits' random starts")
    p.add_argument("--restarts", type=int, default=16,
                   help="random starts per fit (16: with 8, 2 of 5 seeds gave up one loop)")
    p.add_argument("--maxiter", type=int, default=1500,
                   help="BFGS iterations of the closed-loop fit")
    p.add_argument("--z-max", type=float, default=5.0,
                   help="bound on the pre-activations |z| for both fits")
    p.add_argument("--delta", type=float, default=1e-2,
                   help="pre-activation excursion that sets the nonlinear loops' impulse size")
    p.add_argument("--horizon", type=float, default=10.0, help="impulse-response horizon (s)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    p.set_defaults(func=run)


def run(args) -> int:
    for name in ("order", "restarts", "maxiter"):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name} must be a positive integer, got {getattr(args, name)}")
    for name in ("z_max", "delta", "horizon"):
        value = getattr(args, name)
        if not (value > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be positive, got {value}")
    summary = run_demo(args.out, order=args.order, seed=args.seed, restarts=args.restarts,
                       maxiter=args.maxiter, z_max=args.z_max, delta=args.delta,
                       horizon=args.horizon, progress=not args.no_progress)
    print(report(summary))
    return 0


# ---------------------------------------------------------------------------------------
# The experiment
# ---------------------------------------------------------------------------------------

def run_demo(out, *, order=3, seed=0, restarts=16, maxiter=1500, z_max=5.0, delta=1e-2,
             horizon=10.0, progress=False, open_loop_maxiter=1000, max_extra_order=3,
             plots=True) -> dict:
    """Run the demo and write its files; returns the summary (also ``summary.json``).

    Parameters are those of the command line; ``open_loop_maxiter`` bounds the open-loop
    start of the closed-loop fit, ``max_extra_order`` how far ``N`` is raised when the
    closed-loop fit cannot stabilize every loop, ``plots`` whether PNGs are drawn.
    """
    from ..closed_loop import fit_closed_loop
    from ..fit import fit
    from ..plants import PLANT_NAMES, benchmark_controllers, benchmark_plants

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plants = benchmark_plants()
    controllers = benchmark_controllers(plants)
    names = list(PLANT_NAMES)
    plant_list = [plants[n] for n in names]
    targets = [controllers[n] for n in names]
    T = np.linspace(0.0, horizon, int(round(100 * horizon)) + 1)

    t0 = time.perf_counter()
    paper = fit(targets, order, seed=seed, restarts=restarts, weights=None, z_max=z_max,
                progress=progress)
    paper_seconds = time.perf_counter() - t0

    attempts = []
    t0 = time.perf_counter()
    for N in range(order, order + max_extra_order + 1):
        closed = fit_closed_loop(targets, plant_list, N, seed=seed, maxiter=maxiter,
                                 restarts=restarts, weights="relative", z_max=z_max,
                                 progress=progress, open_loop_maxiter=open_loop_maxiter)
        attempts.append({"N": N, "stable": bool(closed.info["closed_loop_stable"]),
                         "abscissa": closed.info["closed_loop_abscissa"]})
        if closed.info["closed_loop_stable"]:
            break
    closed_seconds = time.perf_counter() - t0

    paper.save(out / "result_paper.json")
    closed.save(out / "result.json")
    rows_closed, curves_closed = evaluate(closed, plant_list, names, T, delta)
    rows_paper, curves_paper = evaluate(paper, plant_list, names, T, delta)
    switching = switching_run(closed, plant_list, targets, names, rows_closed)

    if plots:
        plot_impulse(out / "impulse.png", T, names, curves_closed, rows_closed,
                     f"closed-loop fit, N = {closed.N}")
        plot_impulse(out / "impulse_paper.png", T, names, curves_paper, rows_paper,
                     f"paper's objective, N = {paper.N}")
        plot_switching(out / "switching.png", switching, names, closed.N)

    summary = {
        "order_requested": order, "order_used": closed.N, "attempts": attempts,
        "seed": seed, "restarts": restarts, "maxiter": maxiter, "z_max": z_max,
        "delta": delta, "horizon": horizon, "plants": names,
        "closed_loop_fit": {"rows": rows_closed, "seconds": closed_seconds,
                            "message": closed.message,
                            "stable": bool(closed.info["closed_loop_stable"])},
        "paper_fit": {"rows": rows_paper, "seconds": paper_seconds, "message": paper.message,
                      "stable": all(r["stable"] for r in rows_paper)},
        "switching": {k: v for k, v in switching.items() if not isinstance(v, np.ndarray)},
        "seconds": time.perf_counter() - t_start,
        "files": sorted({p.name for p in out.iterdir() if p.suffix in (".png", ".json")}
                        | {"summary.json"}),
    }
    (out / "summary.json").write_text(json.dumps(_clean(summary), indent=1))
    summary["out"] = str(out)
    return summary


def evaluate(result, plants, names, T, delta):
    """Per-plant diagnostics and impulse-response curves of one fit."""
    from ..closed_loop import impulse_response, loop_errors, loops, pre_activation_peak
    from ..targets import h2_norm_squared

    errs = loop_errors(result, plants)
    rows, curves = [], []
    c = result.controller
    for i, (name, (desired, neural)) in enumerate(zip(names, loops(result, plants))):
        y_d = impulse_response(desired, T)[:, 0]
        y_l = impulse_response(neural, T)[:, 0]
        stable = errs["abscissa"][i] < 0
        gain = pre_activation_peak(plants[i], c, result.D[i], T)
        size, y_n = _linear_range(plants[i], c, result.bias[i], result.x_eq[i], T, y_l,
                                  delta / gain if gain > 0 else delta, stable)
        peak_d = float(np.max(np.abs(y_d)))
        diverged = bool(np.any(np.isnan(y_n)))
        nl_diff = float(np.nanmax(np.abs(y_n - y_l))) if not diverged else math.inf
        norm = h2_norm_squared(result.targets[i])
        rows.append({
            "plant": name,
            "h2_error": float(result.task_costs[i]),
            "h2_relative": float(result.task_costs[i] / norm),
            "loop_relative_error": float(errs["relative_errors"][i]),
            "abscissa": float(errs["abscissa"][i]),
            "stable": bool(stable),
            "peak_desired": peak_d,
            "peak_diff": float(np.max(np.abs(y_d - y_l))),
            "peak_diff_relative": float(np.max(np.abs(y_d - y_l)) / peak_d),
            "impulse_size": float(size),
            "impulse_output_peak": float(size * np.max(np.abs(y_l))) if stable else math.inf,
            "nonlinear_diff": nl_diff,
            "nonlinear_diff_relative": nl_diff / float(np.max(np.abs(y_l))),
            "nonlinear_diverged": diverged,
        })
        curves.append((y_d, y_l, y_n))
    return rows, curves


def _linear_range(plant, neural, d, x_eq, T, y_l, size, stable, tol=0.01, tries=6):
    """The largest impulse of ``size, size / 10, ...`` (``tries`` of them) at which the
    nonlinear loop's response stays within ``tol`` of the linearized loop's peak, and
    that response (the last one tried if none does; a single try for an unstable loop)."""
    from ..closed_loop import nonlinear_impulse_response

    peak = float(np.max(np.abs(y_l)))
    for _ in range(tries if stable else 1):
        y_n = nonlinear_impulse_response(plant, neural, d, T, size=size, x_eq=x_eq,
                                         blowup=1e6)[:, 0]
        if not np.any(np.isnan(y_n)) and np.max(np.abs(y_n - y_l)) <= tol * peak:
            break
        size /= 10.0
    else:
        size *= 10.0
    return size, y_n


def switching_run(result, plants, targets, names, rows):
    """The switching experiment pendulum -> bicycle -> pendulum with friction."""
    from ..closed_loop import simulate_switching

    tasks = [names.index(n) for n in SWITCH_SEQUENCE]
    switch_times = SEGMENT * np.arange(1, len(tasks))
    # One impulse size for every segment: the smallest of the segments' sizes.
    size = min(rows[k]["impulse_size"] for k in tasks)
    run = simulate_switching(result.controller, result.bias, plants, tasks, switch_times,
                             SEGMENT * len(tasks), impulse=size, controllers=targets,
                             blowup=10.0)
    steps = [float(np.max(np.abs(result.controller.C @ (result.x_eq[a] - result.x_eq[b]))))
             for a, b in zip(tasks[:-1], tasks[1:])]
    return {"sequence": list(SWITCH_SEQUENCE), "switch_times": switch_times.tolist(),
            "impulse_size": size, "diverged_at": run.diverged_at,
            "blowup": 10.0,
            "command_step_at_switch": steps,
            "peak_output_neural": float(np.max(np.abs(run.y))),
            "peak_output_desired": float(np.max(np.abs(run.y_desired))),
            "run": run}


def _clean(obj):
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items() if k != "run"}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None if math.isnan(obj) else ("inf" if obj > 0 else "-inf")
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return _clean(obj.item())
    return obj


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------

def plot_impulse(path, T, names, curves, rows, title):
    """2 x 2 grid: desired loop (blue), linearized neural (red), nonlinear neural
    (dashed), one panel per plant; unstable neural loops are clipped and labelled."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6.5))
    axes = fig.subplots(2, 2)
    for ax, name, (y_d, y_l, y_n), row in zip(axes.flat, names, curves, rows):
        ax.plot(T, y_d, color=BLUE, lw=2.2, label="desired controller")
        ax.plot(T, y_l, color=RED, lw=1.3, label="neural, linearized")
        ax.plot(T, y_n, color="k", lw=1.0, ls="--", label="neural, nonlinear")
        # Scale to the desired response, so that an unstable neural loop is clipped
        # rather than flattening the panel.
        lo, hi = np.min(y_d), np.max(y_d)
        pad = 0.15 * (hi - lo)
        ax.set_ylim(lo - pad, hi + pad)
        status = (f"loop error {100 * row['loop_relative_error']:.2g}%" if row["stable"]
                  else f"UNSTABLE (max Re = {row['abscissa']:+.3g})")
        ax.set_title(f"{PLANT_LABELS[name]}: {status}", fontsize=10,
                     color="k" if row["stable"] else "r")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("y (per unit impulse)")
        ax.grid(alpha=0.3)
    axes.flat[0].legend(fontsize=8, loc="best")
    fig.suptitle(f"Closed-loop impulse responses, {title}", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def plot_switching(path, sw, names, N):
    """Plant output over the switching run, per unit impulse, with the switch instants
    and the plant names marked; a diverging neural loop leaves the axes, annotated."""
    from matplotlib.figure import Figure

    run, size = sw["run"], sw["impulse_size"]
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    y_d = run.y_desired[:, 0] / size
    ax.plot(run.t_desired, y_d, color=BLUE, lw=2.2, label="desired controllers (switched)")
    ax.plot(run.t, run.y[:, 0] / size, color=RED, lw=1.3,
            label=f"nonlinear neural controller, N = {N}: bias switched, state kept")
    lo, hi = np.min(y_d), np.max(y_d)
    ax.set_ylim(lo - 0.15 * (hi - lo), hi + 0.3 * (hi - lo))
    edges = [0.0] + list(sw["switch_times"]) + [SEGMENT * len(sw["sequence"])]
    for k, name in enumerate(sw["sequence"]):
        if k:
            ax.axvline(edges[k], color="0.3", ls=":", lw=1.2)
        ax.text(0.5 * (edges[k] + edges[k + 1]), 0.96, PLANT_LABELS[name],
                transform=ax.get_xaxis_transform(), ha="center", va="top", fontsize=10)
    if sw["diverged_at"] is not None:
        t_div = sw["diverged_at"]
        ax.annotate(f"neural loop diverges at t = {t_div:.4g} s\n(command jumps by "
                    f"{sw['command_step_at_switch'][0]:.3g} at the switch)",
                    xy=(t_div, hi), xytext=(t_div + 0.4, 0.55 * hi), color=RED, fontsize=9,
                    arrowprops={"arrowstyle": "->", "color": RED})
    ax.set_xlim(edges[0], edges[-1])
    ax.set_xlabel("t (s)")
    ax.set_ylabel("plant output y / impulse size")
    ax.set_title(f"Task switching by bias alone: an impulse of size {size:.3g} into the plant "
                 "at the start of each segment", fontsize=10)
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=2,
              frameon=False)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


# ---------------------------------------------------------------------------------------
# Text report
# ---------------------------------------------------------------------------------------

def _table(rows):
    out = []
    for r in rows:
        stab = f"yes ({r['abscissa']:+.3g})" if r["stable"] else f"NO ({r['abscissa']:+.3g})"
        nl = ("diverges" if r["nonlinear_diverged"]
              else f"{100 * r['nonlinear_diff_relative']:.2g}%")
        size = f"{r['impulse_size']:.2g}"
        out.append([r["plant"], r["h2_error"], r["h2_relative"], stab,
                    r["loop_relative_error"], f"{100 * r['peak_diff_relative']:.3g}%",
                    size, nl])
    return format_table(["plant", "H2 err^2", "relative", "loop stable (max Re)",
                         "loop err^2 rel", "peak |desired-neural|", "impulse",
                         "peak |lin-nonlin|"], out)


def report(summary) -> str:
    """The text the command prints."""
    cl, pp = summary["closed_loop_fit"], summary["paper_fit"]
    lines = []
    N0, N = summary["order_requested"], summary["order_used"]
    if N != N0:
        lines.append(f"N = {N0}: the closed-loop fit could not stabilize every loop "
                     f"(largest pole real parts {summary['attempts'][0]['abscissa']}); "
                     f"the smallest order that stabilizes all four loops is N = {N}.")
    elif not cl["stable"]:
        lines.append(f"WARNING: no controller found up to N = {N} keeps every loop stable.")
    lines.append(f"Closed-loop-aware fit (relative weights, |z| <= {summary['z_max']:g}), "
                 f"N = {N}, {cl['seconds']:.1f} s:")
    lines.append(_table(cl["rows"]))
    lines.append("")
    lines.append(f"Paper's objective (unweighted open-loop H2, |z| <= {summary['z_max']:g}), "
                 f"N = {summary['order_requested']}, {pp['seconds']:.1f} s:")
    lines.append(_table(pp["rows"]))
    unstable = [r["plant"] for r in pp["rows"] if not r["stable"]]
    if unstable:
        lines.append(f"  -> the paper's objective leaves the {', '.join(unstable)} loop(s) "
                     "UNSTABLE: a small H2 error of the controller does not guarantee a "
                     "stable closed loop (the paper gives no such guarantee).")
    lines.append("")
    lines.append("H2 err^2 = ||Sigma_i^D - Sigma_i^L||^2 of the controller (relative: over "
                 "||Sigma_i^D||^2); loop err^2 rel = closed-loop H2 error over the desired "
                 "loop's; peak differences are per unit impulse, relative to the desired "
                 "(resp. linearized) peak; impulse = the largest impulse (from one that "
                 f"moves the pre-activations by about {summary['delta']:g}, down by "
                 "factors of 10) at which the nonlinear loop stays within 1% of its "
                 "linearization: the range in which the fitted nonlinear controller "
                 "behaves as fitted.")
    sw = summary["switching"]
    seq = " -> ".join(sw["sequence"])
    if sw["diverged_at"] is None:
        lines.append(f"Switching {seq} (bias switched, state kept): the nonlinear loop stays "
                     f"bounded; peak output {sw['peak_output_neural']:.3g} against "
                     f"{sw['peak_output_desired']:.3g} with the desired controllers.")
    else:
        lines.append(f"Switching {seq} (bias switched, state kept): the nonlinear neural "
                     f"loop DIVERGES at t = {sw['diverged_at']:.3g} s. At a switch the "
                     "controller sits at the old task's equilibrium, so its command jumps "
                     f"by {', '.join(f'{s:.3g}' for s in sw['command_step_at_switch'])}; "
                     "that kick is far outside the tiny range in which this fitted "
                     "realization behaves like its linearization (see the impulse sizes).")
    lines.append(f"Wrote {', '.join(summary['files'])} to {summary['out']} "
                 f"({summary['seconds']:.1f} s in all).")
    return "\n".join(lines)
