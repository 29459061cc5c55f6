"""``mtcontrol demo``: the paper's Fig. 2 example end to end (:func:`mtcontrol.run_demo`)."""

from __future__ import annotations

import argparse

from .._validation import check_positive_float, check_positive_int
from ..demo import run_demo
from .common import add_common_arguments, format_table, output_dir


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
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    output_dir(args.out, "--out")
    for name in ("order", "restarts", "maxiter"):
        check_positive_int(f"--{name}", getattr(args, name))
    for name in ("z_max", "delta", "horizon"):
        check_positive_float(f"--{name.replace('_', '-')}", getattr(args, name))
    summary = run_demo(args.out, order=args.order, seed=args.seed, restarts=args.restarts,
                       maxiter=args.maxiter, z_max=args.z_max, delta=args.delta,
                       horizon=args.horizon, progress=args.progress)
    print(report(summary))
    return 0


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
