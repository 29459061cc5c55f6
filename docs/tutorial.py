"""The tutorial: fit, inspect and simulate a neural controller, end to end.

Run from the repository root (about 10-30 s on two cores):

    python docs/tutorial.py

It prints what the tutorial page shows and writes
``docs/_generated/tutorial_output.txt`` and ``docs/_generated/tutorial.png``; the
documentation build includes both, and runs this script itself when they are missing
or older than the sources.  Each step is delimited by a ``# --- step:`` comment, which
the page quotes (code lines of at most 84 characters: 80 on the page).
"""

import contextlib
import io
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

OUT = Path(__file__).resolve().parent / "_generated"


def main():
    started = time.perf_counter()

    # --- step: imports
    import control
    import numpy as np

    import mtcontrol

    # --- step: targets
    # Three desired linear controllers: random stable SISO systems of order 2 (the
    # distribution of control.rss, drawn from an explicit seed).
    targets = mtcontrol.random_targets(3, n=2, seed=4)
    for i, t in enumerate(targets):
        print(f"target {i}: poles {np.round(control.poles(t), 3)}")

    # --- step: fit
    # One controller of order N = 3 for all three: W, B, C shared, one bias per
    # task.  z_max bounds the pre-activations |z_i| (default 20); the default
    # reaches a lower cost with entries of W in the millions, whose nonlinear
    # controller stays linear only for minute inputs, so this tutorial (like the
    # demo) keeps z_max = 5.
    loose = mtcontrol.fit(targets, N=3, seed=0)
    result = mtcontrol.fit(targets, N=3, seed=0, z_max=5.0)
    for label, r in (("z_max = 20", loose), ("z_max = 5 ", result)):
        big = np.abs(r.controller.W).max()
        print(f"{label}: J = {r.cost:.3e}, max |W| = {big:.3g}, "
              f"{r.method}, {r.nit} iterations")
    errors = np.array2string(result.task_costs, precision=2)
    print(f"per-task H2 errors (z_max = 5): {errors}")

    # --- step: inspect
    # The fixed connectivity, the biases that select each task, and each task's
    # linearization -I + D_i W (Theorem 1: the bias realizes the gains D_i).
    c = result.controller
    print("W =\n", np.array2string(c.W, precision=3))
    for i, (d, lin) in enumerate(zip(result.bias, result.linearized())):
        print(f"task {i}: d = {np.array2string(d, precision=2)}")
        print(f"        poles of -I + D W: {np.round(control.poles(lin), 3)}")
    ub = mtcontrol.upper_bound(targets, N=3)
    print(f"trivial bound {ub.trivial:.3g}; Theorem 3 as printed {ub.printed:.3g} "
          f"(vacuous: {ub.vacuous});")
    print(f"the proof's controller costs {ub.construction.cost:.3g}")

    # --- step: check
    # Theorem 2's gradient is exact: compare it with a central difference in one
    # entry.
    J, grads = mtcontrol.cost_and_gradient(c.W, c.B, c.C, result.D, targets)
    h = 1e-6 * max(1.0, abs(c.B[0, 0]))
    Bp, Bm = c.B.copy(), c.B.copy()
    Bp[0, 0] += h
    Bm[0, 0] -= h
    plus = mtcontrol.cost_and_gradient(c.W, Bp, c.C, result.D, targets)[0]
    minus = mtcontrol.cost_and_gradient(c.W, Bm, c.C, result.D, targets)[0]
    fd = (plus - minus) / (2 * h)
    print(f"dJ/dB[0,0]: Theorem 2 {grads['B'][0, 0]:.6e}, central difference "
          f"{fd:.6e}")

    # --- step: simulate
    # The nonlinear controller for task 0, driven by a small input pulse, against
    # its linearization and the target: close for small inputs (the linear range).
    T = np.linspace(0.0, 10.0, 501)
    u = np.where(T < 0.1, 1e-2 / 0.1, 0.0)             # a pulse of area 1e-2
    nl = c.to_nlsys(result.bias[0], result.x_eq[0])
    # The network is stiff (fast neurons): an implicit integrator.
    y_nl = control.input_output_response(
        nl, T, u, X0=result.x_eq[0], solve_ivp_method="Radau",
        solve_ivp_kwargs={"rtol": 1e-8, "atol": 1e-10}).outputs
    y_lin = control.forced_response(result.linearized()[0], T, u).outputs
    y_tgt = control.forced_response(targets[0], T, u).outputs
    print(f"max |nonlinear - linearized| / max |linearized| = "
          f"{np.max(np.abs(y_nl - y_lin)) / np.max(np.abs(y_lin)):.2e}")

    # --- step: save
    # Everything is strict JSON; a saved result loads back to the same controller.
    path = OUT / "tutorial_result.json"
    result.save(path)
    again = mtcontrol.FitResult.load(path)
    same = np.array_equal(again.controller.W, c.W)
    print(f"reloaded: same W {same}, cost {again.cost:.3e}")
    print()
    # --- end

    fig, ax = plt.subplots(figsize=(6.4, 3.2))
    ax.plot(T, y_tgt / 1e-2, color="tab:blue", label="target")
    ax.plot(T, y_lin / 1e-2, color="tab:red", label="linearization")
    ax.plot(T, y_nl / 1e-2, "k--", label="nonlinear controller")
    ax.set_xlabel("time")
    ax.set_ylabel("response / pulse area")
    ax.set_title("task 0: response to a small input pulse")
    ax.legend(frameon=False)
    fig.tight_layout()
    fig.savefig(OUT / "tutorial.png", dpi=110)
    plt.close(fig)
    seconds = time.perf_counter() - started
    print(f"(tutorial ran in {seconds:.1f} s)", file=sys.stderr)


if __name__ == "__main__":
    OUT.mkdir(exist_ok=True)
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        main()
    sys.stdout.write(buffer.getvalue())
    (OUT / "tutorial_output.txt").write_text(buffer.getvalue())
