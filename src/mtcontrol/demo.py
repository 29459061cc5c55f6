"""The paper's Fig. 2 example end to end (``mtcontrol demo``, :func:`run_demo`).

One neural controller of order ``N`` (3, as in the paper) for four plants -- an
aircraft, a pendulum, a pendulum with friction and a bicycle -- switched between them
by its bias alone.  The demo

1. builds the plants and their LQG controllers (:mod:`mtcontrol.plants`), the targets;
2. fits the neural controller twice: with the paper's objective (unweighted open-loop
   H2 error of the controllers) and with the closed-loop-aware fit
   (:func:`mtcontrol.fit_closed_loop`, relative weights), both with the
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
   ``result_paper.json`` and ``summary.json`` to ``out``.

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

import math
import time
from pathlib import Path

import numpy as np

from ._serialize import atomic_write_text, dumps
from .closed_loop_fit import fit_closed_loop
from .fitting import fit
from .loops import loop_errors, loops
from .lti import impulse_response
from .plants import PLANT_NAMES, benchmark_controllers, benchmark_plants
from .plots import impulse_grid_plot, switching_plot
from .simulation import nonlinear_impulse_response, pre_activation_peak, simulate_switching
from .targets import h2_norm_squared

__all__ = ["run_demo", "evaluate", "switching_run", "PLANT_LABELS",
           "SWITCH_SEQUENCE", "SEGMENT"]


PLANT_LABELS = {"aircraft": "aircraft", "pendulum": "pendulum",
                "pendulum_friction": "pendulum + friction", "bicycle": "bicycle"}


#: The switching experiment: task sequence and segment length (s).
SWITCH_SEQUENCE = ("pendulum", "bicycle", "pendulum_friction")


SEGMENT = 5.0


def run_demo(out, *, order=3, seed=0, restarts=16, maxiter=1500, z_max=5.0, delta=1e-2,
             horizon=10.0, progress=False, open_loop_maxiter=1000, max_extra_order=3,
             plots=True) -> dict:
    """Run the demo and write its files; returns the summary (also ``summary.json``).

    Parameters
    ----------
    out : path
        Output folder (created).
    order : int
        Controller order requested (the paper uses 3).
    seed : int
        Seed of the fits' random starts.
    restarts : int
        Random starts per fit.
    maxiter : int
        BFGS iterations of the closed-loop fit.
    z_max : float
        Bound on the pre-activations ``|z|`` for both fits.
    delta : float
        Pre-activation excursion that sets the nonlinear loops' impulse size.
    horizon : float
        Impulse-response horizon (s).
    progress : bool
        Show progress bars.
    open_loop_maxiter : int
        Iterations of the open-loop start of the closed-loop fit.
    max_extra_order : int
        How far ``N`` is raised when the closed-loop fit cannot stabilize every loop.
    plots : bool
        Draw the PNGs.

    Returns
    -------
    dict
        The summary, with ``out`` added.
    """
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
        labels = [PLANT_LABELS[n] for n in names]
        impulse_grid_plot(out / "impulse.png", T, labels, curves_closed, rows_closed,
                          f"closed-loop fit, N = {closed.N}")
        impulse_grid_plot(out / "impulse_paper.png", T, labels, curves_paper, rows_paper,
                          f"paper's objective, N = {paper.N}")
        switching_plot(out / "switching.png", switching,
                       [PLANT_LABELS[n] for n in switching["sequence"]], closed.N)

    summary = {
        "order_requested": order, "order_used": closed.N, "attempts": attempts,
        "seed": seed, "restarts": restarts, "maxiter": maxiter, "z_max": z_max,
        "delta": delta, "horizon": horizon, "plants": names,
        "closed_loop_fit": {"rows": rows_closed, "seconds": closed_seconds,
                            "message": closed.message,
                            "stable": bool(closed.info["closed_loop_stable"])},
        "paper_fit": {"rows": rows_paper, "seconds": paper_seconds, "message": paper.message,
                      "stable": all(r["stable"] for r in rows_paper)},
        "switching": {k: v for k, v in switching.items() if k != "run"},
        "seconds": time.perf_counter() - t_start,
        "files": sorted({p.name for p in out.iterdir() if p.suffix in (".png", ".json")}
                        | {"summary.json"}),
    }
    atomic_write_text(out / "summary.json", dumps(summary))
    summary["out"] = str(out)
    return summary


def evaluate(result, plants, names, T, delta):
    """Per-plant diagnostics and impulse-response curves of one fit.

    ``result`` is the fit, ``plants`` its plants (named ``names``), ``T`` the time grid
    and ``delta`` the pre-activation excursion that sets the first impulse size tried.
    Returns ``(rows, curves)``: a dict per plant (the loop table) and
    ``(y_desired, y_linearized, y_nonlinear)`` per plant.
    """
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
    """The switching experiment pendulum -> bicycle -> pendulum with friction.

    ``result`` is the fit, ``plants`` and ``targets`` its plants and desired controllers,
    ``names`` the plant names and ``rows`` the loop table of :func:`evaluate` (its
    impulse sizes).  Returns a dict of the run's figures, with the
    :class:`~mtcontrol.simulation.SwitchingRun` under ``"run"``.
    """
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
            "t_end": SEGMENT * len(tasks),
            "impulse_size": size, "diverged_at": run.diverged_at,
            "blowup": 10.0,
            "command_step_at_switch": steps,
            "peak_output_neural": float(np.max(np.abs(run.y))),
            "peak_output_desired": float(np.max(np.abs(run.y_desired))),
            "run": run}
