"""The paper's Figure 2 example end to end.

The paper's Figure 2 example end to end (``mtcontrol demo``, :func:`run_demo`).

One neural controller of order ``N`` (3, as in the paper) for four plants -- an
aircraft, a pendulum, a pendulum with friction and a bicycle -- switched between them
by its bias alone.  The demo

1. builds the plants and their LQG controllers (:mod:`mtcontrol.paper.plants`), the targets;
2. fits the neural controller twice: with the paper's objective (unweighted open-loop
   H2 error of the controllers) and with the closed-loop-aware fit
   (:func:`mtcontrol.fit_closed_loop`, relative weights), both with the
   same bound ``z_max`` on the pre-activations; if the closed-loop fit cannot stabilize
   every loop at ``N`` it says so and tries ``N + 1``, ``N + 2``, ... (up to ``N + 3``);
3. applies the default realization (:func:`mtcontrol.nonlinear.realization.realize`): the
   fit is rescaled, ``(W, B, C) -> (W, B / s, C s)``, with the smallest power of 2
   ``s`` for which every nonlinear loop stays within 1% of its linearization for an
   impulse whose desired loop output peaks at ``output`` (0.05 rad), with a margin;
   the linearizations, hence every loop, are unchanged;
4. evaluates every closed loop: the controller's H2 error, the largest pole real part
   of the neural loop, the peak difference between the desired and the neural loops'
   impulse responses, and the linear range (:func:`mtcontrol.linear_range`): the
   largest impulse at which the nonlinear loop stays within 1% of its linearization,
   the plant-output peak it produces and the dynamic range;
5. runs the switching experiment pendulum -> bicycle -> pendulum with friction (5 s
   each, plant state carried over, an impulse at the start of each segment sized so
   that the first desired segment peaks at ``output``) with every mechanism of
   :mod:`mtcontrol.nonlinear.switching`: the state mapped to the new task (the default),
   bumpless transfer and the bare bias
   switch;
6. writes ``impulse.png`` (closed-loop fit), ``impulse_paper.png`` (paper objective),
   ``switching.png``, ``result.json`` (the realized closed-loop fit's FitResult),
   ``result_paper.json`` and ``summary.json`` to ``out``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .._defaults import DEFAULT_OUTPUT
from .._serialize import atomic_write_text, check_output_dir, dumps
from ..fitting.closed_loop import fit_closed_loop
from ..fitting.dispatch import fit
from ..lti import hurwitz, impulse_response
from ..model.feedback import feedback_loop, loop_errors, loops
from ..model.targets import h2_norm_squared
from ..nonlinear.realization import linear_range, realize
from ..nonlinear.sampled import loop_deviation
from ..nonlinear.simulation import nonlinear_impulse_response, pre_activation_peak
from ..nonlinear.switching import MECHANISMS, simulate_switching, tracking
from .plants import PLANT_NAMES, benchmark_controllers, benchmark_plants
from .plots import impulse_grid_plot, switching_plot

__all__ = ["run_demo", "FILES", "evaluate", "switching_run", "PLANT_LABELS",
           "SWITCH_SEQUENCE", "SEGMENT", "SETTLE"]


PLANT_LABELS = {"aircraft": "aircraft", "pendulum": "pendulum",
                "pendulum_friction": "pendulum + friction", "bicycle": "bicycle"}


#: The switching experiment: task sequence and segment length (s).
SWITCH_SEQUENCE = ("pendulum", "bicycle", "pendulum_friction")


SEGMENT = 5.0

#: Seconds after a switch that the switching figures do not judge.
SETTLE = 1.0


#: The files the demo writes in its output folder (the PNGs only with ``plots``).
FILES = ("impulse.png", "impulse_paper.png", "switching.png", "result.json",
         "result_paper.json", "summary.json")


def run_demo(out, *, order=3, seed=0, restarts=None, maxiter=None, z_max=5.0,
             gain_penalty=0.0, delta=1e-2, horizon=10.0, progress=False,
             open_loop_maxiter=None, max_extra_order=3, plots=True, output=DEFAULT_OUTPUT,
             dynamic_range_slack=None, max_memory="auto") -> dict:
    """Run the demo and write its files; return its summary.

    Run the demo and write its files; returns the summary (also ``summary.json``).

    Parameters
    ----------
    out : path
        Output folder (created).
    order : int
        Controller order requested (the paper uses 3).
    seed : int
        Seed of the fits' random starts.
    restarts : int, optional
        Starts of each fit (default: the fits' budgets).
    maxiter : int, optional
        Iterations of the closed-loop refinement (default: its budget).
    z_max : float
        Bound on the pre-activations ``|z|`` for both fits.
    gain_penalty : float
        Conditioning weight of the closed-loop fit's result
        (:func:`mtcontrol.fit_closed_loop`).
    delta : float
        Pre-activation excursion of the first impulse the linear-range search tries.
    horizon : float
        Impulse-response horizon (s).
    progress : bool
        Show progress bars.
    open_loop_maxiter : int, optional
        Iterations of the open-loop stage of the closed-loop fit (default: its budget).
    max_extra_order : int
        How far ``N`` is raised when the closed-loop fit cannot stabilize every loop.
    plots : bool
        Draw the PNGs.
    output : float
        Plant-output peak (rad) of the desired loops that the default realization
        (:func:`mtcontrol.nonlinear.realization.realize`) makes every linear range cover; also
        the size of the switching experiment's disturbance.
    dynamic_range_slack : float, optional
        Passed to :func:`mtcontrol.fit_closed_loop`: trade loop error (cost up to
        ``1 + slack`` times the best) for dynamic range.
    max_memory : "auto", float or None
        Passed to :func:`mtcontrol.fit` (its memory guard).

    Returns
    -------
    dict
        The summary, with ``out`` added; ``files`` lists the files written (of
        :data:`FILES`), not what else the folder holds.

    Notes
    -----
    The folder is checked before any work (:func:`mtcontrol._serialize.check_output_dir`)
    and created only when the first file is written, so a run that fails early leaves
    nothing behind.
    """
    t_start = time.perf_counter()
    check_output_dir(out, "out", files=FILES if plots else FILES[3:])
    out = Path(out)
    plants = benchmark_plants()
    controllers = benchmark_controllers(plants)
    names = list(PLANT_NAMES)
    plant_list = [plants[n] for n in names]
    targets = [controllers[n] for n in names]
    T = np.linspace(0.0, horizon, int(round(100 * horizon)) + 1)

    t0 = time.perf_counter()
    paper = fit(targets, order, seed=seed, restarts=restarts, weights=None, z_max=z_max,
                progress=progress, max_memory=max_memory)
    paper_seconds = time.perf_counter() - t0
    paper.save(out / "result_paper.json")  # saved at once: the next fit takes longer

    attempts = []
    t0 = time.perf_counter()
    for N in range(order, order + max_extra_order + 1):
        closed = fit_closed_loop(targets, plant_list, N, seed=seed, maxiter=maxiter,
                                 restarts=restarts, weights="relative", z_max=z_max,
                                 gain_penalty=gain_penalty, progress=progress,
                                 open_loop_maxiter=open_loop_maxiter,
                                 dynamic_range_slack=dynamic_range_slack)
        attempts.append({"N": N, "stable": bool(closed.info["closed_loop_stable"]),
                         "abscissa": closed.info["closed_loop_abscissa"]})
        if closed.info["closed_loop_stable"]:
            break
    closed_seconds = time.perf_counter() - t0

    fitted = closed
    closed, ranges = _realized(fitted, plant_list, targets, T, delta, output)
    closed.save(out / "result.json")
    rows_closed, curves_closed = evaluate(closed, plant_list, names, T, delta, ranges=ranges)
    if ranges is not None:
        for row, hw in zip(rows_closed, hardware_figures(closed, plant_list, targets,
                                                         output=output, horizon=horizon)):
            row.update(hw)
    rows_paper, curves_paper = evaluate(paper, plant_list, names, T, delta)
    switching = switching_run(closed, plant_list, targets, names, output=output)

    written = ["result_paper.json", "result.json"]
    if plots:
        written += ["impulse.png", "impulse_paper.png", "switching.png"]
        labels = [PLANT_LABELS[n] for n in names]
        impulse_grid_plot(out / "impulse.png", T, labels, curves_closed, rows_closed,
                          f"closed-loop fit, N = {closed.N}")
        impulse_grid_plot(out / "impulse_paper.png", T, labels, curves_paper, rows_paper,
                          f"paper's objective, N = {paper.N}")
        switching_plot(out / "switching.png", switching,
                       [PLANT_LABELS[n] for n in switching["sequence"]], closed.N)

    summary = {
        "order_requested": order, "order_used": closed.N, "attempts": attempts,
        "seed": seed, "restarts": closed.info["restarts"], "maxiter": closed.info["maxiter"],
        "z_max": z_max, "gain_penalty": gain_penalty,
        "delta": delta, "horizon": horizon, "plants": names,
        "dynamic_range_slack": dynamic_range_slack,
        "closed_loop_fit": {"rows": rows_closed, "seconds": closed_seconds,
                            "message": closed.message,
                            "stable": bool(closed.info["closed_loop_stable"]),
                            "realization": closed.info.get("realization"),
                            "selection": closed.info.get("selection")},
        "paper_fit": {"rows": rows_paper, "seconds": paper_seconds, "message": paper.message,
                      "stable": all(r["stable"] for r in rows_paper)},
        "output": output,
        "switching": {k: v for k, v in switching.items() if k != "runs"},
        "seconds": time.perf_counter() - t_start,
        "files": sorted(written + ["summary.json"]),
    }
    atomic_write_text(out / "summary.json", dumps(summary))
    summary["out"] = str(out)
    return summary


def _realized(result, plants, targets, T, delta, output):
    """The default realization of the fit (:func:`mtcontrol.nonlinear.realization.realize`) and
    its linear range, or the fit itself and None if a loop is unstable (no rescaling
    gives it a linear range)."""
    if not result.info.get("closed_loop_stable", True):
        return result, None
    ranges = linear_range(result, plants, T=T, excursion=delta)
    new = realize(result, plants, targets, output=output, T=T, ranges=ranges)
    return new, ranges.rescaled(new.info["realization"]["scale"])


def evaluate(result, plants, names, T, delta, *, ranges=None):
    """Per-plant diagnostics and impulse-response curves of one fit.

    ``result`` is the fit, ``plants`` its plants (named ``names``), ``T`` the time grid
    and ``delta`` the pre-activation excursion of the first impulse the linear-range
    search tries (:func:`mtcontrol.linear_range`).  Returns ``(rows, curves)``: a dict
    per plant (the loop table, with the linear range and dynamic range) and
    ``(y_desired, y_linearized, y_nonlinear)`` per plant, the nonlinear response per
    unit impulse at the linear-range impulse.  ``ranges`` is the fit's
    :class:`~mtcontrol.nonlinear.realization.LinearRange` when already known.
    """
    errs = loop_errors(result, plants)
    if ranges is None:
        ranges = linear_range(result, plants, T=T, excursion=delta, digits=False)
    rows, curves = [], []
    c = result.controller
    for i, (name, (desired, neural)) in enumerate(zip(names, loops(result, plants))):
        y_d = impulse_response(desired, T)[:, 0]
        y_l = impulse_response(neural, T)[:, 0]
        stable = hurwitz(errs["abscissa"][i])
        size = float(ranges.impulse[i])
        if not size > 0:        # an unstable loop: one impulse moving z by about delta
            gain = pre_activation_peak(plants[i], c, result.D[i], T)
            size = delta / gain if gain > 0 else delta
        y_n = nonlinear_impulse_response(plants[i], c, result.bias[i], T, size=size,
                                         x_eq=result.x_eq[i], blowup=1e6).y[0]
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
            "impulse_size": size,
            "impulse_output_peak": float(ranges.output_peak[i]) if stable else math.inf,
            "linear_range_impulse": float(ranges.impulse[i]),
            "linear_range_output": float(ranges.output_peak[i]),
            "dynamic_range": float(ranges.dynamic_range[i]),
            "nonlinear_diff": nl_diff,
            "nonlinear_diff_relative": nl_diff / float(np.max(np.abs(y_l))),
            "nonlinear_diverged": diverged,
            "state_digits": (None if ranges.digits is None else float(ranges.digits[i])),
        })
        curves.append((y_d, y_l, y_n))
    return rows, curves


#: Sample time of the demo's sampled-data runs of the network (absolute state, RK4).
HARDWARE_DT = 1e-3


def hardware_figures(result, plants, targets, *, output=DEFAULT_OUTPUT, dt=HARDWARE_DT,
                     horizon=10.0) -> list:
    """The network as an implementation runs it, per plant: the sampled loop with the
    *absolute* state (:meth:`mtcontrol.FitResult.discretize`, RK4 at ``dt``, command
    offset calibrated on the discrete equilibrium) at the impulse whose desired loop
    peaks at ``output``, in float64 and in float32, each as its largest deviation from
    the linearized loop over the latter's peak (:func:`mtcontrol.nonlinear.sampled.loop_deviation`).
    """
    T = np.linspace(0.0, horizon, 1001)
    rows = []
    networks = {t: result.discretize(dt, dtype=t) for t in (np.float64, np.float32)}
    for i, (P, K) in enumerate(zip(plants, targets)):
        size = output / float(np.max(np.abs(impulse_response(feedback_loop(P, K), T))))
        rows.append({f"{t.__name__}_absolute_error": loop_deviation(result, P, i, net, size,
                                                                    horizon)
                     for t, net in networks.items()})
    return rows


def switching_run(result, plants, targets, names, *, output=DEFAULT_OUTPUT):
    """The switching experiment pendulum -> bicycle -> pendulum with friction.

    ``result`` is the fit, ``plants`` and ``targets`` its plants and desired controllers,
    ``names`` the plant names.  An impulse at the start of every segment (5 s each)
    is sized so that the first segment's desired loop peaks at ``output``; the run is
    made with every mechanism of :mod:`mtcontrol.nonlinear.switching`.  Returns a dict of the
    figures per mechanism (:func:`mtcontrol.nonlinear.switching.tracking`, the warnings known
    before the run), with the :class:`~mtcontrol.nonlinear.switching.SwitchingRun` objects
    under ``"runs"``.
    """
    tasks = [names.index(n) for n in SWITCH_SEQUENCE]
    switch_times = SEGMENT * np.arange(1, len(tasks))
    T = np.linspace(0.0, 10.0, 1001)
    first = np.max(np.abs(impulse_response(feedback_loop(plants[tasks[0]], targets[tasks[0]]),
                                           T)))
    size = float(output / first)
    runs, figures = {}, {}
    for mechanism in MECHANISMS:
        run = simulate_switching(result, plants, tasks, switch_times, SEGMENT * len(tasks),
                                 impulse=size, controllers=targets, mechanism=mechanism,
                                 warn=False)
        runs[mechanism] = run
        figures[mechanism] = {
            **tracking(run, settle=SETTLE),
            "peak_output": float(np.max(np.abs(run.y))),
            "unsafe": [reason for r in run.risks for reason in r["unsafe"][mechanism]]}
    risks = runs[MECHANISMS[0]].risks
    return {"sequence": list(SWITCH_SEQUENCE), "switch_times": switch_times.tolist(),
            "t_end": SEGMENT * len(tasks), "output": output, "impulse_size": size,
            "settle": SETTLE,
            "peak_output_desired": float(np.max(np.abs(runs[MECHANISMS[0]].desired.y))),
            "command_step_at_switch": [r.get("command_step") for r in risks[1:]],
            "mechanisms": figures, "runs": runs}
