"""``mtcontrol fit``: fit a neural controller.

``mtcontrol fit``: fit a neural controller to a set of targets, or to closed loops.
"""

from __future__ import annotations

import math
import warnings

from .._defaults import DEFAULT_METHOD, METHODS, Z_MAX
from .._serialize import dumps
from .._validation import check_sign, check_z_max
from ..exceptions import ConvergenceWarning
from ..fitting._memory import check_fit_memory
from ..fitting.budgets import budget_table
from ..fitting.dispatch import fit
from ..model.io import load_plants
from ..model.targets import h2_norm_squared
from .common import (
    HelpFormatter,
    add_common_arguments,
    add_target_arguments,
    check_options,
    finish,
    format_table,
    input_files,
    max_memory,
    one_standard_output,
    output_file,
    read_targets,
    save_documents,
)

DESCRIPTION = """\
Fit W, B, C and one bias per task so that the linearizations (-I + D_i W, B, C) of
the neural controller match the targets, minimizing sum_i w_i ||Sigma_i^D -
Sigma_i^L||_H2^2.  With --plants, fit the closed loops instead: plant i with the
network against plant i with target i (the targets are then the desired
controllers; mtcontrol.fit_closed_loop), every loop kept stable.  Prints the
per-task errors and the total; --out saves the result (mtcontrol.FitResult,
version 1), --json the printed figures; '-' writes either to standard output
instead of the table."""


def register(sub) -> None:
    p = sub.add_parser(
        "fit", help="fit a neural controller to targets (multi-task H2), or to loops",
        formatter_class=HelpFormatter, description=DESCRIPTION,
        epilog="default budget of --method multistart (restarts, maxiter by M and N):\n"
               + budget_table()
               + "\n\nexamples:\n"
                 "  mtcontrol fit targets.json --order 4 --out result.json\n"
                 "  mtcontrol fit controllers.json --plants plants.json --order 3 "
                 "--sign -1 --json -",
    )
    add_target_arguments(p)
    p.add_argument("--order", "-N", type=int, required=True, metavar="N",
                   help="controller order N (number of neurons)")
    p.add_argument("--plants", metavar="PLANTS.json",
                   help="one plant per target (the targets file's schema; stable or "
                        "not): fit the closed loops")
    p.add_argument("--sign", type=int, choices=[1, -1], default=None,
                   help="with --plants, the loop convention u = sign K(s) y of the "
                        "targets: 1 mtcontrol's and the paper's (the default), -1 "
                        "python-control's feedback(P, K)")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimizer's random starts")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="multistart: batched trust-region SR1 in arcsinh coordinates "
                        "from many starts, pruned by successive halving (near-best "
                        "minima; the only method with --plants); bfgs: batched "
                        "quasi-Newton multistart; paper-gd: the paper's plain gradient "
                        "descent")
    p.add_argument("--restarts", type=int,
                   help="number of starts (default: the table below for multistart, 8 "
                        "otherwise)")
    p.add_argument("--maxiter", type=int,
                   help="iterations of the longest-running start (default: the table "
                        "below for multistart; 2000 bfgs, 20000 paper-gd)")
    p.add_argument("--weights", choices=["none", "relative"],
                   help="task weights: none (the paper's objective) or relative (w_i = "
                        "1/||Sigma_i^D||^2, of the desired loop with --plants) (default: "
                        "relative with --plants, none without)")
    p.add_argument("--z-max", type=float, default=Z_MAX,
                   help="bound on the pre-activations |z| (inf for none)")
    p.add_argument("--out", metavar="RESULT.json",
                   help="write the FitResult here ('-': to standard output)")
    p.add_argument("--json", metavar="OUT.json",
                   help="write the printed figures as JSON here ('-': to standard output)")
    p.add_argument("--max-memory", type=float, metavar="GIB",
                   help="refuse a fit whose estimated memory exceeds GIB gibibytes "
                        "(default: the memory available; inf: no check)")
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    check_options(args)
    inputs = input_files(args) + ([("PLANTS.json", args.plants)] if args.plants else [])
    one_standard_output(out=args.out, json=args.json)
    output_file(args.out, "--out", inputs=inputs)
    output_file(args.json, "--json", inputs=inputs)
    memory_limit = max_memory(args.max_memory)
    check_z_max("--z-max", args.z_max)
    if args.sign is not None and args.plants is None:
        raise ValueError("--sign applies to the closed-loop fit: give --plants as well")
    sign = None if args.sign is None else check_sign(args.sign, "--sign")
    weights = args.weights or ("relative" if args.plants else "none")

    def check_sizes(state_sizes, m, p):
        # Before the targets are built: a lower bound (one start) of the fit's needs.
        check_fit_memory(state_sizes, args.order, m, p, args.restarts or 1, args.method,
                         memory_limit)

    targets = read_targets(args, check_sizes)
    plants = load_plants(args.plants) if args.plants else None
    with warnings.catch_warnings():
        # The report ends with the fit's message (the JSON holds it), which says it.
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = fit(targets, args.order, seed=args.seed, method=args.method,
                     restarts=args.restarts, maxiter=args.maxiter,
                     weights=None if weights == "none" else weights,
                     z_max=args.z_max, progress=args.progress, max_memory=memory_limit,
                     plants=plants, sign=sign)
    documents = [(args.out, dumps(result.to_dict())), (args.json, dumps(record(result)))]
    finish(report(result), documents, save_documents(documents))
    return 0


def _rows(result):
    rows = []
    for i, (t, e) in enumerate(zip(result.targets, result.task_costs)):
        norm = float(h2_norm_squared(t))
        rows.append({"task": i, "states": t.A.shape[0], "target_h2_squared": norm,
                     "h2_error_squared": float(e),
                     "relative": float(e / norm) if norm else math.inf})
    return rows


def record(result) -> dict:
    """The figures ``mtcontrol fit`` prints, as the JSON ``--json`` writes."""
    rows = _rows(result)
    out = {"cost": float(result.cost), "trivial": sum(r["target_h2_squared"] for r in rows),
           "N": result.N, "M": result.M, "method": result.method, "nit": result.nit,
           "seconds": result.seconds, "success": bool(result.success),
           "status": int(result.status), "message": result.message, "tasks": rows}
    if result.method == "closed-loop":
        info = result.info
        out["closed_loop"] = {
            "sign": info["sign"], "cost": info["closed_loop_cost"],
            "errors": info["closed_loop_errors"],
            "relative_errors": info["closed_loop_relative_errors"],
            "abscissa": info["closed_loop_abscissa"], "stable": info["closed_loop_stable"]}
    return out


def report(result) -> str:
    """The per-task table printed by ``mtcontrol fit`` (and the loops' for a
    closed-loop fit)."""
    rows = _rows(result)
    text = format_table(["task", "n_i", "||target||^2", "H2 error^2", "relative"],
                        [[r["task"], r["states"], r["target_h2_squared"],
                          r["h2_error_squared"], r["relative"]] for r in rows])
    trivial = sum(r["target_h2_squared"] for r in rows)
    text = (f"{text}\n\ntotal cost J = {result.cost:.6g}   (trivial C = 0: {trivial:.6g};"
            f" N = {result.N}, M = {result.M}, method {result.method}, {result.nit} "
            f"iterations, {result.seconds:.2f} s)")
    if result.method == "closed-loop":
        info = result.info
        loops = format_table(["loop", "loop error^2", "relative", "max Re(pole)"],
                             [[i, float(e), float(r), float(a)] for i, (e, r, a) in
                              enumerate(zip(info["closed_loop_errors"],
                                            info["closed_loop_relative_errors"],
                                            info["closed_loop_abscissa"]))])
        text += (f"\n\nclosed loops (sign {info['sign']:+d}): cost "
                 f"{info['closed_loop_cost']:.6g}\n{loops}")
    return f"{text}\n{result.message}"
