"""``mtcontrol bounds``: the bounds of Section 4 of the paper for a target set."""

from __future__ import annotations

import math
import warnings

from .._serialize import dumps
from .._validation import check_positive_int
from ..bounds.impulse import impulse_lower_bound, impulse_peak_error
from ..bounds.l1 import l1_error, scalar_l1_lower_bound
from ..bounds.upper import upper_bound
from ..exceptions import ConvergenceWarning
from ..fitting._memory import check_bounds_memory, check_fit_memory
from ..fitting.dispatch import fit
from .common import (
    HelpFormatter,
    add_common_arguments,
    add_target_arguments,
    check_options,
    finish,
    input_files,
    output_file,
    read_targets,
    save_documents,
)

NOT_SCALAR = "targets are not first-order SISO with b c > 0"


def register(sub) -> None:
    p = sub.add_parser(
        "bounds", help="upper and lower bounds on the multi-task cost (Theorems 3-5)",
        formatter_class=HelpFormatter,
        description=(
            "Evaluate the bounds of Section 4 of the paper for a target set and a\n"
            "controller order N:\n\n"
            "  trivial        sum_i ||Sigma_i^D||_H2^2, the cost of any controller with C = 0\n"
            "  Theorem 3      upper bound on min J (balanced truncation of the parallel\n"
            "                 system to order N), with the order R of its minimal\n"
            "                 realization, and the cost of the controller its proof builds;\n"
            "                 beside it this project's transposed reading (the printed\n"
            "                 form is not a bound for some MIMO targets) and the useful\n"
            "                 bound min(printed, trivial)\n"
            "  Theorem 4      lower bound on J_2 = sum_i sup_t ||g_i^D(t) - g_i^L(t)||_2\n"
            "  Theorem 5      lower bound on J_1 (sum of L1 impulse-response errors) of a\n"
            "                 first-order controller, for first-order SISO targets with\n"
            "                 b c > 0 only; printed as stated and corrected (sharp)\n\n"
            "With --fit, a controller is also fitted (started from Theorem 3's\n"
            "construction and --restarts random points) and its cost J and J_2 (and J_1\n"
            "when Theorem 5 applies and N = 1) are printed beside the bounds."),
        epilog=("examples:\n"
                "  mtcontrol bounds targets.json --order 4\n"
                "  mtcontrol bounds --random 5 --target-seed 3 --order 2 --fit --json out.json\n"
                "  mtcontrol bounds targets.json --order 2 --json - | python -m json.tool"),
    )
    add_target_arguments(p)
    p.add_argument("--order", "-N", type=int, required=True, metavar="N",
                   help="controller order N (number of neurons)")
    p.add_argument("--fit", action="store_true",
                   help="also fit a controller and print its cost and J_2 beside the bounds")
    p.add_argument("--seed", type=int, default=0, help="seed of the fit's random starts")
    p.add_argument("--restarts", type=int, default=4,
                   help="random starts of the fit besides the construction")
    p.add_argument("--maxiter", type=int, default=None,
                   help="iterations per start of the fit (default: the fit's budget)")
    p.add_argument("--json", metavar="OUT.json",
                   help="also write every figure to this JSON file ('-': to standard "
                        "output, instead of the table)")
    add_common_arguments(p)
    p.set_defaults(func=run)


def _theorem5(targets):
    try:
        return scalar_l1_lower_bound(targets)
    except ValueError:
        return None


def run(args) -> int:
    check_options(args)
    output_file(args.json, "--json", inputs=input_files(args))
    check_positive_int("--order", args.order)

    def check_sizes(state_sizes, m, p):
        check_bounds_memory(state_sizes)
        if args.fit:
            check_fit_memory(state_sizes, args.order, m, p, 1, "multistart")

    targets = read_targets(args, check_sizes)
    ub = upper_bound(targets, args.order)
    t4 = impulse_lower_bound(targets)
    t5 = _theorem5(targets)
    rows = [
        ["trivial bound (C = 0)", ub.trivial, "upper bound on min J"],
        ["Theorem 3 upper bound", ub.value,
         f"as printed; R = {ub.R} ({ub.case}), J^B = {ub.J_B:.4g}, "
         f"||Delta C||_F = {ub.delta_C_norm:.4g}"
         + ("; vacuous (not below the trivial bound)" if ub.vacuous else "")],
        ["Theorem 3, transposed reading", ub.transposed,
         "this project's correction (the printed form fails on some MIMO targets)"],
        ["useful upper bound", ub.useful, "min(Theorem 3 as printed, trivial bound)"],
        ["Theorem 3 construction cost", ub.construction.cost,
         "cost of the proof's controller (an upper bound on min J)"],
        ["Theorem 4 lower bound on J_2", t4, "J_2 = sum_i sup_t ||g_i^D - g_i^L||_2"],
    ]
    if t5 is None:
        rows.append(["Theorem 5 lower bound on J_1", "n/a", NOT_SCALAR])
    else:
        rows.append(["Theorem 5 lower bound on J_1", t5.value,
                     f"as printed, pair {t5.pair}, for N = 1 controllers"])
        rows.append(["Theorem 5, corrected (sharp)", t5.sharp_value,
                     f"pair {t5.sharp_pair}; free-pole optimum when M = 2"])
    record = {"N": ub.N, "M": ub.M, "trivial": ub.trivial, "theorem3": ub.summary(),
              "theorem4_J2_lower_bound": t4,
              "theorem5": None if t5 is None else {
                  "value": t5.value, "pair": t5.pair, "terms": t5.terms,
                  "sharp_value": t5.sharp_value, "sharp_pair": t5.sharp_pair}}
    if args.fit:
        rows += _fit_rows(args, targets, ub, t5, record)
    documents = [(args.json, dumps(record))]
    finish(f"M = {ub.M} targets, controller order N = {ub.N}\n\n{format_rows(rows)}\n",
           documents, save_documents(documents))
    return 0


def _fit_rows(args, targets, ub, t5, record):
    init = ub.construction.as_init() if math.isfinite(ub.construction.cost) else None
    with warnings.catch_warnings():
        # The table prints it: the fit's status and message are in the record.
        warnings.simplefilter("ignore", ConvergenceWarning)
        result = fit(targets, args.order, seed=args.seed, restarts=max(args.restarts, 1),
                     maxiter=args.maxiter, init=init, progress=args.progress)
    J2 = impulse_peak_error(result).value
    rows = [["fitted cost J", result.cost, f"{result.method}, {result.nit} iterations"],
            ["fitted J_2", J2, "peak impulse-response error of the fit"]]
    record["fit"] = {"cost": result.cost, "J2": J2, "nit": result.nit,
                     "success": result.success, "status": result.status,
                     "message": result.message, "seed": args.seed}
    if t5 is not None and args.order == 1:
        J1 = l1_error(result).value
        rows.append(["fitted J_1", J1, "L1 impulse-response error of the fit"])
        record["fit"]["J1"] = J1
    return rows


def format_rows(rows) -> str:
    """The table printed by ``mtcontrol bounds``: name, value (6 digits), note."""
    def cell(v):
        if isinstance(v, float):
            return "inf" if math.isinf(v) else f"{v:.6g}"
        return str(v)
    cells = [(str(a), cell(b), str(c)) for a, b, c in rows]
    w0 = max(len("quantity"), *(len(c[0]) for c in cells))
    w1 = max(len("value"), *(len(c[1]) for c in cells))
    lines = [f"{'quantity'.ljust(w0)}  {'value'.rjust(w1)}  note",
             f"{'-' * w0}  {'-' * w1}  ----"]
    lines += [f"{a.ljust(w0)}  {b.rjust(w1)}  {c}".rstrip() for a, b, c in cells]
    return "\n".join(lines)


