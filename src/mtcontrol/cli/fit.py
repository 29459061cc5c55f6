"""``mtcontrol fit``: fit a neural controller to a set of targets."""

from __future__ import annotations

import argparse
import math
import textwrap

from .._defaults import Z_MAX
from .._memory import check_fit_memory
from .._validation import check_z_max
from ..fitting import DEFAULT_METHOD, METHODS, fit
from ..starts import budget_table
from ..targets import h2_norm_squared
from .common import (
    add_common_arguments,
    add_target_arguments,
    check_options,
    emit,
    format_table,
    input_files,
    max_memory,
    output_file,
    read_targets,
)


class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Defaults in the help, and the budget table kept as laid out."""


def register(sub) -> None:
    p = sub.add_parser(
        "fit", help="fit a neural controller to targets (multi-task H2)",
        formatter_class=_Formatter,
        description=textwrap.fill(
            "Fit W, B, C and one bias per task so that the linearizations "
            "(-I + D_i W, B, C) of the neural controller match the targets, minimizing "
            "sum_i w_i ||Sigma_i^D - Sigma_i^L||_H2^2. Prints the per-task H2 errors and "
            "the total; --out saves the result as JSON (mtcontrol.FitResult, version 1).",
            width=79),
        epilog="default budget of --method multistart (restarts, maxiter by M and N):\n"
               + budget_table(),
    )
    add_target_arguments(p)
    p.add_argument("--order", "-N", type=int, required=True, metavar="N",
                   help="controller order N (number of neurons)")
    p.add_argument("--seed", type=int, default=0, help="seed of the optimizer's random starts")
    p.add_argument("--method", choices=METHODS, default=DEFAULT_METHOD,
                   help="multistart: batched trust-region SR1 in arcsinh coordinates "
                        "from many starts, pruned by successive halving (the default, "
                        "near-best minima); "
                        "bfgs: batched quasi-Newton multistart; paper-gd: the paper's "
                        "plain gradient descent")
    p.add_argument("--restarts", type=int, default=None,
                   help="number of starts (default: the table below for multistart, 8 "
                        "otherwise)")
    p.add_argument("--maxiter", type=int, default=None,
                   help="iterations of the longest-running start (default: the table "
                        "below for multistart; 2000 bfgs, 20000 paper-gd)")
    p.add_argument("--weights", choices=["none", "relative"], default="none",
                   help="task weights: none (the paper's objective) or relative "
                        "(w_i = 1/||Sigma_i^D||^2)")
    p.add_argument("--z-max", type=float, default=Z_MAX,
                   help="bound on the pre-activations |z| (inf for none)")
    p.add_argument("--out", metavar="RESULT.json", help="write the FitResult here")
    p.add_argument("--max-memory", type=float, default=None, metavar="GIB",
                   help="refuse a fit whose estimated memory exceeds GIB gibibytes "
                        "(default: the memory available; inf: no check)%(default).0s")
    add_common_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    check_options(args)
    output_file(args.out, "--out", inputs=input_files(args))
    memory_limit = max_memory(args.max_memory)
    check_z_max("--z-max", args.z_max)

    def check_sizes(state_sizes, m, p):
        # Before the targets are built: a lower bound (one start) of the fit's needs.
        check_fit_memory(state_sizes, args.order, m, p, args.restarts or 1, args.method,
                         memory_limit)

    targets = read_targets(args, check_sizes)
    result = fit(targets, args.order, seed=args.seed, method=args.method,
                 restarts=args.restarts, maxiter=args.maxiter,
                 weights=None if args.weights == "none" else args.weights,
                 z_max=args.z_max, progress=args.progress,
                 max_memory=memory_limit)
    saved = [result.save(args.out)] if args.out else []
    emit(report(result) + "".join(f"\nsaved {path}" for path in saved), saved)
    return 0


def report(result) -> str:
    """The per-task table printed by ``mtcontrol fit``."""
    rows = []
    for i, (t, e) in enumerate(zip(result.targets, result.task_costs)):
        norm = h2_norm_squared(t)
        rows.append([i, t.A.shape[0], float(norm), float(e), float(e / norm) if norm else math.inf])
    text = format_table(["task", "n_i", "||target||^2", "H2 error^2", "relative"], rows)
    trivial = sum(r[2] for r in rows)
    return (f"{text}\n\ntotal cost J = {result.cost:.6g}   (trivial C = 0: {trivial:.6g};"
            f" N = {result.N}, M = {result.M}, method {result.method}, {result.nit} iterations,"
            f" {result.seconds:.2f} s)\n{result.message}")
