"""``mtcontrol adapt``: fit only the bias of a new task."""

from __future__ import annotations

import warnings

from .._defaults import METHODS
from .._serialize import dumps
from ..exceptions import ConvergenceWarning
from ..fitting.adaptation import adapt
from ..fitting.dispatch import fit
from ..fitting.results import FitResult
from ..model.io import load_target
from .common import (
    HelpFormatter,
    add_common_arguments,
    check_options,
    finish,
    format_table,
    one_standard_output,
    output_file,
    save_documents,
)


def register(sub) -> None:
    p = sub.add_parser(
        "adapt", help="adapt a fitted controller to a new task by its bias alone",
        formatter_class=HelpFormatter,
        description=(
            "Keep W, B, C of a fitted controller and fit only the new task's bias d "
            "(through its pre-activation z, N numbers). Prints the adapted H2 error, the "
            "trivial value ||Sigma^D||^2 and, for comparison, the error the same target "
            "gets when it is trained jointly with the controller's tasks (a new fit of "
            "all M + 1 targets with the same N and seed): the price of a fixed W."),
    )
    p.add_argument("result", metavar="RESULT.json",
                   help="a FitResult written by 'mtcontrol fit --out'")
    p.add_argument("target", metavar="TARGET.json",
                   help='the new target: one {"A": [[..]], "B": [[..]], "C": [[..]]} object '
                        "or a one-element list of them")
    p.add_argument("--seed", type=int, default=0, help="seed of the bias search")
    p.add_argument("--restarts", type=int, default=64, help="starts of the bias search")
    p.add_argument("--no-joint", action="store_true",
                   help="skip the joint fit (it costs a full fit of M + 1 targets)")
    p.add_argument("--out", metavar="ADAPT.json",
                   help="write the result (mtcontrol.AdaptResult, version 1) here ('-': "
                        "to standard output)")
    p.add_argument("--json", metavar="OUT.json",
                   help="write the printed figures as JSON here ('-': to standard output)")
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    check_options(args)
    inputs = [("RESULT.json", args.result), ("TARGET.json", args.target)]
    one_standard_output(out=args.out, json=args.json)
    output_file(args.out, "--out", inputs=inputs)
    output_file(args.json, "--json", inputs=inputs)
    result = FitResult.load(args.result)
    target = load_target(args.target)
    with warnings.catch_warnings():
        # The report prints the message (the JSON holds it), which says it.
        warnings.simplefilter("ignore", ConvergenceWarning)
        adapted = adapt(result, target, restarts=args.restarts, seed=args.seed,
                        progress=args.progress)
    first = [(args.out, dumps(adapted.to_dict()))]
    saved = save_documents(first)           # before the joint fit
    joint = None
    if not args.no_joint:
        method = result.method if result.method in METHODS else "multistart"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            joint_fit = fit(list(result.targets) + [target], result.N,
                            seed=result.seed if result.seed is not None else 0,
                            method=method, z_max=result.z_max, progress=args.progress)
        joint = float(joint_fit.task_costs[-1])
    second = [(args.json, dumps(record(adapted, joint)))]
    saved += save_documents(second)
    finish(report(adapted, joint), first + second, saved)
    return 0


def record(adapted, joint=None) -> dict:
    """The figures ``mtcontrol adapt`` prints, as the JSON ``--json`` writes."""
    trivial = adapted.trivial
    return {"h2_error": float(adapted.h2_error), "trivial": float(trivial),
            "relative": float(adapted.h2_error / trivial) if trivial > 0 else float("inf"),
            "joint_h2_error": joint, "success": bool(adapted.success),
            "status": int(adapted.status), "message": adapted.message,
            "neurons": [{"z": float(z), "D": float(D), "bias": float(d), "x_eq": float(x)}
                        for z, D, d, x in zip(adapted.pre_activation, adapted.D,
                                              adapted.bias, adapted.x_eq)]}


def report(adapted, joint=None) -> str:
    """The text printed by ``mtcontrol adapt``."""
    trivial = adapted.trivial

    def rel(e):
        return float(e / trivial) if trivial > 0 else float("inf")

    rows = [["adapted bias (W, B, C fixed)", float(adapted.h2_error), rel(adapted.h2_error)],
            ["trivial (zero controller)", float(trivial), 1.0]]
    if joint is not None:
        rows.append(["trained jointly (new fit, M + 1 tasks)", joint, rel(joint)])
    text = format_table(["new task", "H2 error^2", "relative"], rows)
    neurons = format_table(["neuron", "z", "D", "bias d", "x_eq"],
                           [[h, float(z), float(D), float(d), float(x)] for h, (z, D, d, x)
                            in enumerate(zip(adapted.pre_activation, adapted.D, adapted.bias,
                                             adapted.x_eq))])
    lines = [text, "", neurons, "", adapted.message]
    if joint is not None and joint > 0:
        lines.append(f"a fixed W costs a factor {adapted.h2_error / joint:.3g} on this task "
                     f"(adapted over jointly trained)")
    return "\n".join(lines)
