"""The demo's network as an implementation runs it: precision, time constant, realization,
and switching by the bias alone.

    OPENBLAS_NUM_THREADS=1 python benchmarks/implementable.py [--taus 1,0.1,0.03,0.01] \
        [--json implementable.json]

The demo problem (the Fig. 2 plants with the paper's LQG controllers, N = 3, z_max = 5,
seed 0) is fitted for each time constant ``tau`` of the network ``tau x' = -x +
Phi(W x + d) + tau B u``.  Such a network is the unit-time-constant network of the
problem with every plant and target sped up by ``1/tau`` (``(tau A, tau B, C)``), so it
is fitted by the default ``fit_closed_loop`` of that problem and run on it, with the
sample time ``dt / tau``; deviations, being ratios of output peaks, do not change under
the time scaling.  ``tau = 1`` is the demo itself.

Per ``tau`` and realization -- the default scalar one (``mtcontrol.realize``) and a
per-neuron one (each neuron rescaled by a power of 2 so that all neurons reach the same
pre-activation excursion over the four loops, then realized) -- and per loop (aircraft /
pendulum / pendulum with friction / bicycle):

* ``float64`` and ``float32``: the sampled network holding its absolute state (RK4 at
  ``dt = 1e-3`` s, ``FitResult.discretize``; the plant exact and in float64) against its
  linearized loop, ``max |y - y_lin| / max |y_lin|`` at the impulse whose desired loop
  peaks at 0.05 rad (``mtcontrol.nonlinear.sampled.loop_deviation``);
* the significant digits its state needs for 1% (``mtcontrol.nonlinear.sampled.state_digits``).

Then, for switching by the bias alone (pendulum -> bicycle -> pendulum with friction as
in the demo): the stability of each desired controller with each plant (the loop that
any bias path starts from when the plant changes), and the ``"ramp"`` mechanism of the
``tau = 1`` fit for several ramp times (error per segment from 1 s after each switch,
relative to the segment's desired peak).
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import control
import numpy as np

import mtcontrol
from mtcontrol.activation import sigmoid
from mtcontrol.lti import impulse_response
from mtcontrol.model.feedback import feedback_loop
from mtcontrol.nonlinear.sampled import loop_deviation, state_digits
from mtcontrol.nonlinear.switching import tracking
from mtcontrol.paper.plants import PLANT_NAMES, benchmark_controllers, benchmark_plants

DT = 1e-3
OUTPUT = 0.05
SEQUENCE = ("pendulum", "bicycle", "pendulum_friction")
RAMPS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)


def problem(tau):
    plants = benchmark_plants()
    K = benchmark_controllers(plants)
    P = [control.ss(tau * plants[n].A, tau * plants[n].B, plants[n].C, 0) for n in PLANT_NAMES]
    T = [control.ss(tau * K[n].A, tau * K[n].B, K[n].C, 0) for n in PLANT_NAMES]
    return P, T


def impulse_for(P, K, t_end):
    T = np.linspace(0.0, t_end, 2001)
    return OUTPUT / float(np.max(np.abs(impulse_response(feedback_loop(P, K), T))))


def per_neuron_gauge(result, P, T, t_end):
    """Powers of 2 that equalize the neurons' largest pre-activation excursions (the
    linearized loops at the 0.05 rad impulses, over the four tasks)."""
    c = result.controller
    grid = np.linspace(0.0, t_end, 2001)
    peak = np.zeros(c.N)
    for i, (p, k) in enumerate(zip(P, T)):
        loop = mtcontrol.neural_loop(p, c, D=result.D[i])
        states = impulse_for(p, k, t_end) * _state_response(loop, grid)[:, -c.N:]
        peak = np.maximum(peak, np.max(np.abs(states @ c.W.T), axis=0)
                          * (1 - sigmoid(result.pre_activation[i])))
    return 2.0 ** np.round(np.log2(np.maximum(peak / peak.max(), 1e-6)))


def _state_response(loop, grid):
    A, B = np.asarray(loop.A), np.asarray(loop.B)
    full = control.ss(A, B, np.eye(len(A)), 0)
    return np.asarray(control.impulse_response(full, grid).outputs)[:, 0, :].T


def judge(result, P, T, tau):
    t_end = 10.0 / tau
    rows = []
    nets = {t: result.discretize(DT / tau, dtype=t) for t in (np.float64, np.float32)}
    digits = state_digits(result, P, output=OUTPUT, controllers=T, dt=DT / tau, t_end=t_end)
    for i, (p, k) in enumerate(zip(P, T)):
        size = impulse_for(p, k, t_end)
        rows.append({t.__name__: float(loop_deviation(result, p, i, net, size, t_end))
                     for t, net in nets.items()})
        rows[-1]["digits"] = float(digits[i])
    return rows


def cross_stability():
    plants = benchmark_plants()
    K = benchmark_controllers(plants)
    out = {}
    for a, b in zip(SEQUENCE[:-1], SEQUENCE[1:]):
        loop = control.feedback(plants[b], K[a], sign=1)
        out[f"K_{a} with P_{b}"] = float(np.linalg.eigvals(loop.A).real.max())
    return out


def ramps(result, P, T):
    tasks = [list(PLANT_NAMES).index(n) for n in SEQUENCE]
    size = impulse_for(P[tasks[0]], T[tasks[0]], 10.0)
    out = {}
    for ramp in RAMPS:
        run = mtcontrol.simulate_switching(result, P, tasks, [5.0, 10.0], 15.0, impulse=size,
                                           controllers=T, mechanism="ramp", ramp=ramp,
                                           warn=False)
        figures = tracking(run, settle=1.0)
        out[ramp] = {"diverged_at": figures["diverged_at"],
                     "error": [float(e) for e in figures["error"]]}
    return out


def fmt(rows, key, percent=True):
    return " / ".join((f"{100 * r[key]:.3g}%" if percent else f"{r[key]:.0f}") for r in rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--taus", default="1,0.1,0.03,0.01")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out = {"fits": [], "cross_stability": cross_stability()}
    print("| tau | realization | loop err^2 rel | float64, absolute state | float32, absolute "
          "state | state digits |")
    print("|---|---|---|---|---|---|")
    for tau in (float(t) for t in args.taus.split(",")):
        P, T = problem(tau)
        fit = mtcontrol.fit_closed_loop(T, P, 3, seed=0, z_max=5.0)
        grid = np.linspace(0.0, 10.0 / tau, 1001)
        gauges = {"scalar": fit, "per-neuron": fit.rescaled(per_neuron_gauge(fit, P, T,
                                                                            10.0 / tau))}
        for label, base in gauges.items():
            real = mtcontrol.realize(base, P, T, output=OUTPUT, T=grid)
            rows = judge(real, P, T, tau)
            errs = fit.info["closed_loop_relative_errors"]
            out["fits"].append({"tau": tau, "realization": label, "loops": rows,
                                "loop_errors": list(map(float, errs))})
            if tau == 1.0 and label == "scalar":
                out["ramps"] = ramps(real, P, T)
            print(f"| {tau:g} | {label} | " + " / ".join(f"{e:.2g}" for e in errs)
                  + f" | {fmt(rows, 'float64')} | {fmt(rows, 'float32')} | "
                  f"{fmt(rows, 'digits', False)} |", flush=True)
    print()
    for k, v in out["cross_stability"].items():
        print(f"{k}: largest pole real part {v:+.3f}")
    print()
    for ramp, r in out.get("ramps", {}).items():
        state = (f"diverges at {r['diverged_at']:.4g} s" if r["diverged_at"] is not None
                 else " / ".join(f"{100 * e:.3g}%" for e in r["error"]))
        print(f"ramp {ramp:g} s: {state}")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=float))


if __name__ == "__main__":
    main()
