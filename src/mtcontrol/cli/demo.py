"""``mtcontrol demo``: the paper's Figure 2 example end to end."""

from __future__ import annotations

import argparse
from pathlib import Path

from .._defaults import DEFAULT_OUTPUT
from .._validation import check_gain_penalty, check_positive_float, check_positive_int, check_z_max
from ..exceptions import InvalidInputError
from ..paper.demo import FILES, run_demo
from .common import HelpFormatter, add_common_arguments, emit, format_table, max_memory, output_dir


def register(sub) -> None:
    p = sub.add_parser(
        "demo", help="the Fig. 2 example: four plants, one neural controller, switching",
        formatter_class=HelpFormatter,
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
    p.add_argument("--restarts", type=int, default=argparse.SUPPRESS,
                   help="starts of each fit (default: the fits' budgets)")
    p.add_argument("--maxiter", type=int, default=argparse.SUPPRESS,
                   help="iterations of the closed-loop refinement (default: its budget)")
    p.add_argument("--z-max", type=float, default=5.0,
                   help="bound on the pre-activations |z| for both fits")
    p.add_argument("--gain-penalty", type=float, default=0.0, metavar="LAMBDA",
                   help="conditioning weight kept in the closed-loop fit's result: LAMBDA "
                        "times the network's balanced size (the search always starts with "
                        "one)")
    p.add_argument("--delta", type=float, default=1e-2,
                   help="pre-activation excursion of the first impulse the linear-range "
                        "search tries")
    p.add_argument("--output", type=float, default=DEFAULT_OUTPUT, metavar="RAD",
                   help="plant-output peak of the desired loops that every nonlinear loop's "
                        "linear range must cover (the default realization rescales the "
                        "network to reach it) and the switching run's disturbance")
    p.add_argument("--horizon", type=float, default=10.0, help="impulse-response horizon (s)")
    p.add_argument("--dynamic-range-slack", type=float, default=None, metavar="X",
                   help="trade loop error for dynamic range: among the fitted starts whose "
                        "closed-loop cost is within 1 + X of the best, keep the one with the "
                        "largest dynamic range; unset: the best cost")
    p.add_argument("--max-memory", type=float, default=None, metavar="GIB",
                   help="refuse fits whose estimated memory exceeds GIB gibibytes "
                        "(default: the memory available; inf: no check)")
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    output_dir(args.out, "--out", files=FILES)
    for name in ("order", "restarts", "maxiter"):
        if hasattr(args, name):
            check_positive_int(f"--{name}", getattr(args, name))
    check_gain_penalty(args.gain_penalty, "--gain-penalty")
    for name in ("delta", "horizon", "output"):
        check_positive_float(f"--{name.replace('_', '-')}", getattr(args, name))
    check_z_max("--z-max", args.z_max)
    memory_limit = max_memory(args.max_memory)
    if args.dynamic_range_slack is not None and not args.dynamic_range_slack >= 0:
        raise InvalidInputError("--dynamic-range-slack must be a number >= 0, got "
                                f"{args.dynamic_range_slack!r}")
    summary = run_demo(args.out, order=args.order, seed=args.seed,
                       restarts=getattr(args, "restarts", None),
                       maxiter=getattr(args, "maxiter", None), z_max=args.z_max,
                       gain_penalty=args.gain_penalty, delta=args.delta,
                       horizon=args.horizon, progress=args.progress,
                       output=args.output, dynamic_range_slack=args.dynamic_range_slack,
                       max_memory=memory_limit)
    emit(report(summary), [Path(args.out) / name for name in summary["files"]])
    return 0


def _table(rows):
    out = []
    for r in rows:
        stab = f"yes ({r['abscissa']:+.3g})" if r["stable"] else f"NO ({r['abscissa']:+.3g})"
        nl = ("diverges" if r["nonlinear_diverged"]
              else f"{100 * r['nonlinear_diff_relative']:.2g}%")
        out.append([r["plant"], r["h2_error"], r["h2_relative"], stab,
                    r["loop_relative_error"], f"{100 * r['peak_diff_relative']:.3g}%",
                    f"{r['linear_range_impulse']:.2g}", f"{r['linear_range_output']:.2g}",
                    f"{r['dynamic_range']:.2g}", nl])
    return format_table(["plant", "H2 err^2", "relative", "loop stable (max Re)",
                         "loop err^2 rel", "peak |desired-neural|", "linear impulse",
                         "linear y (rad)", "dyn. range", "peak |lin-nonlin|"], out)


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
    sel = cl.get("selection")
    if sel:
        lines.append(f"Dynamic-range selection (slack {sel['slack']:g}): kept a start of "
                     f"closed-loop cost {sel['chosen_cost']:.3g} against the best "
                     f"{sel['best_cost']:.3g}.")
    real = cl.get("realization")
    if real:
        lines.append(f"Realization: the closed-loop fit rescaled by s = {real['scale']:.4g} "
                     "((W, B, C) -> (W, B/s, C s), every loop unchanged) so that every linear "
                     f"range covers a desired output of {real['output']:g} rad (margin "
                     f"{real['margin']:g}); rounding the state to float64 moves the plant "
                     f"output by up to {max(real['rounding_output']):.2g} rad.")
    hardware = [r for r in cl["rows"] if "float32_absolute_error" in r]
    if hardware:
        lines.append("As implemented (absolute state, RK4 at dt = 1 ms, command offset "
                     "calibrated on the discrete equilibrium), deviation from the linearized "
                     "loop at the desired output: "
                     + "; ".join(f"{r['plant']} {100 * r['float64_absolute_error']:.2g}% in "
                                 f"float64, {100 * r['float32_absolute_error']:.3g}% in "
                                 f"float32, {r['state_digits']:.0f} digits needed"
                                 for r in hardware) + ".")
    lines.append("H2 err^2 = ||Sigma_i^D - Sigma_i^L||^2 of the controller (relative: over "
                 "||Sigma_i^D||^2); loop err^2 rel = closed-loop H2 error over the desired "
                 "loop's; peak differences are per unit impulse, relative to the desired "
                 "(resp. linearized) peak; linear impulse / linear y = the largest "
                 "plant-input impulse at which the nonlinear loop stays within 1% of its "
                 "linearization, and the plant-output peak it produces; dyn. range = that "
                 "peak over the output of a unit controller-state perturbation (unchanged "
                 "by rescaling).")
    sw = summary["switching"]
    seq = " -> ".join(sw["sequence"])
    lines.append(f"Switching {seq} (5 s each, plant state kept, impulse "
                 f"{sw['impulse_size']:.3g} at each segment start, desired peak "
                 f"{sw['peak_output_desired']:.3g} rad):")
    for mechanism, f in sw["mechanisms"].items():
        if f["diverged_at"] is not None:
            outcome = f"DIVERGES at t = {f['diverged_at']:.3g} s"
        else:
            errs = ", ".join(f"{100 * e:.2g}%" for e in f["error"])
            outcome = (f"bounded, peak {f['peak_output']:.3g} rad ({f['peak_ratio']:.3g} x "
                       f"desired); error per segment (from {f['settle']:g} s after each "
                       f"switch, relative to its desired peak) {errs}")
        lines.append(f"  {mechanism}: {outcome}")
        for reason in f["unsafe"]:
            lines.append(f"    known before the run: {reason}")
    lines.append(f"Wrote {', '.join(summary['files'])} to {summary['out']} "
                 f"({summary['seconds']:.1f} s in all).")
    return "\n".join(lines)
