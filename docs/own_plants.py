"""Your own plants, end to end: three plants with python-control LQG controllers.

Run from the repository root (about a minute on two cores):

    python docs/own_plants.py

The guide page ``docs/guide/own_plants.rst`` quotes each step (delimited by a
``# --- step:`` comment) and, after it, what the step printed
(``docs/_generated/own_plants/<step>.txt``); the figures are
``docs/_generated/own_plants_*.png``.  The documentation build runs this script when
its output is missing or older than the sources.
"""

import contextlib
import io
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

OUT = Path(__file__).resolve().parent / "_generated"
STEPS = OUT / "own_plants"


@contextlib.contextmanager
def step(name):
    """Capture what the step prints into ``_generated/own_plants/<name>.txt``."""
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        yield
    (STEPS / f"{name}.txt").write_text(buffer.getvalue())
    sys.stdout.write(buffer.getvalue())


def main():
    started = time.perf_counter()

    with step("imports"):
        # --- step: imports
        import textwrap
        import warnings

        import control
        import numpy as np

        import mtcontrol

    with step("plants"):
        # --- step: plants
        # A DC motor (angle), a mass-spring-damper (position) and a double
        # integrator: two states, one input, one output each.
        plants = [
            control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0, name="motor"),
            control.ss([[0, 1], [-2, -0.4]], [[0], [1]], [[1, 0]], 0,
                       name="spring"),
            control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0, name="double"),
        ]
        for P in plants:
            print(f"{P.name:>6}: open-loop poles {np.round(control.poles(P), 3)}")

    with step("controllers"):
        # --- step: controllers
        # LQG controllers the python-control way: the state feedback u = -K x_hat,
        # written as a controller with output +K x_hat for control.feedback(P, K),
        # whose default sign is -1.
        def lqg(P):
            K, _, _ = control.lqr(P, np.eye(2), 1)
            L, _, _ = control.lqe(P.A, np.eye(2), P.C, np.eye(2), 0.01)
            return control.ss(P.A - P.B @ K - L @ P.C, L, K, 0)

        controllers = [lqg(P) for P in plants]
        for P, K in zip(plants, controllers):
            poles = control.poles(control.feedback(P, K))
            print(f"{P.name:>6}: feedback(P, K) stable, largest pole real part "
                  f"{poles.real.max():.3f}")

    with step("sign"):
        # --- step: sign
        # mtcontrol closes its loops as u = +K(s) y unless told otherwise: these
        # controllers need sign=-1.  The error says so.
        try:
            mtcontrol.fit_closed_loop(controllers, plants, 3)
        except mtcontrol.InvalidInputError as error:
            print(textwrap.fill(str(error), 78))

    with step("fit"):
        # --- step: fit
        # One network of order N = 3 for all three loops: the closed-loop fit.
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
            result = mtcontrol.fit_closed_loop(controllers, plants, 3, sign=-1)
        print(f"{result.method} fit in {result.seconds:.1f} s, sign "
              f"{result.info['sign']:+d}, status {result.status}")
        print(textwrap.fill(result.message, 78))
        errors = mtcontrol.loop_errors(result, plants)
        for P, e, a in zip(plants, errors["relative_errors"], errors["abscissa"]):
            print(f"{P.name:>6}: loop error {e:.1e} (relative), largest pole "
                  f"{a:.3f}")

    with step("python_control"):
        # --- step: python_control
        # The linearized network stands in for each controller in python-control's
        # own loop, control.feedback(P, lin).
        T = np.linspace(0, 10, 501)
        figure_curves = []
        for P, K, lin in zip(plants, controllers, result.linearized()):
            desired = control.impulse_response(control.feedback(P, K), T)
            neural = control.impulse_response(control.feedback(P, lin), T)
            gap = np.max(np.abs(neural.outputs - desired.outputs))
            print(f"{P.name:>6}: peak |neural - desired| / peak |desired| = "
                  f"{gap / np.max(np.abs(desired.outputs)):.1e}")
            figure_curves.append((P.name, desired, neural))

    with step("realize"):
        # --- step: realize
        # The nonlinear network behaves like its linearization for small enough
        # disturbances.  realize rescales it, exactly, until every loop's linear
        # range covers a disturbance whose desired loop output peaks at 0.05.
        ranges = mtcontrol.linear_range(result, plants, digits=False, tries=6,
                                        ratio=1.5)
        usable = mtcontrol.realize(result, plants, controllers, ranges=ranges)
        scale = usable.info["realization"]["scale"]
        ranges = ranges.rescaled(scale)
        print(f"scale s = {scale:g}; loops linear up to plant outputs "
              f"{np.round(ranges.output_peak, 3)}")

    with step("nonlinear"):
        # --- step: nonlinear
        # The nonlinear network as a control.NonlinearIOSystem: input y[0], output
        # u[0] (the plant input, in either sign convention), the task a parameter.
        # control.ss names a plant's signals u[0] -> y[0]: they connect by name.
        nl = usable.to_nlsys()
        impulse = 0.5 * float(np.min(ranges.impulse))
        for j, P in enumerate(plants):
            loop = control.interconnect([control.ss(P, name="plant"), nl],
                                        inplist=[], outlist=["y[0]"])
            x0 = np.concatenate([impulse * np.ravel(P.B), usable.x_eq[j]])
            run = control.input_output_response(loop, T, 0, x0, params={"task": j},
                                                solve_ivp_method="Radau")
            lin = control.impulse_response(
                control.feedback(P, usable.linearized()[j]), T)
            gap = np.max(np.abs(run.outputs / impulse - lin.outputs))
            gap /= np.max(np.abs(lin.outputs))
            print(f"{P.name:>6}: nonlinear within {gap:.1%} of its linearization "
                  f"at an impulse of {impulse:.3g}")

    with step("switching"):
        # --- step: switching
        # The three plants have the same state: switch plant and task every 5 s,
        # an impulse at each switch, the network's state mapped to the new task.
        run = mtcontrol.simulate_switching(usable, plants, [0, 1, 2], [5.0, 10.0],
                                           15.0, impulse=impulse,
                                           controllers=controllers, ranges=ranges)
        track = mtcontrol.tracking(run)
        print(f"mechanism {run.mechanism!r}: within "
              f"{', '.join(f'{e:.1%}' for e in track['error'])} of the desired "
              f"switched loop")
        # A control.TimeResponseData: python-control plots it; add the LQG run.
        plot = run.plot(title="Switching motor -> spring -> double integrator")
        plot.axes[0, 0].plot(run.desired.time, run.desired.outputs, "k:",
                             label="LQG controllers, switched")
        plot.axes[0, 0].legend(frameon=False)
        # --- end

    import matplotlib.pyplot as plt

    plot.figure.set_size_inches(7.5, 4.5)
    plot.figure.tight_layout()
    plot.figure.savefig(OUT / "own_plants_switching.png", dpi=100)
    plt.close(plot.figure)
    fig, axes = plt.subplots(1, 3, figsize=(9, 2.8), sharex=True)
    for ax, (name, desired, neural) in zip(axes, figure_curves):
        ax.plot(T, desired.outputs, color="tab:blue", lw=2.2, label="LQG")
        ax.plot(T, neural.outputs, color="tab:red", ls="--", label="network")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("t (s)")
    axes[0].set_ylabel("impulse response")
    axes[0].legend(frameon=False, fontsize=8)
    fig.tight_layout()
    fig.savefig(OUT / "own_plants_loops.png", dpi=100)
    plt.close(fig)
    seconds = time.perf_counter() - started
    print(f"(own plants ran in {seconds:.1f} s)", file=sys.stderr)


if __name__ == "__main__":
    STEPS.mkdir(parents=True, exist_ok=True)
    main()
