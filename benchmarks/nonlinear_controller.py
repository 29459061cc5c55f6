"""The tables of benchmarks/RESULTS.md, "The nonlinear controller", from demo runs.

Run the demo once per seed, then print the Markdown tables from the summaries:

    for s in 0 1 2 3 4; do mtcontrol demo --out /tmp/nl$s --seed $s --no-progress; done
    python benchmarks/nonlinear_controller.py /tmp/nl 0 1 2 3 4

Per seed, first table (the fit and its realization): the default realization's scale s;
per loop (aircraft / pendulum / pendulum with friction / bicycle) the squared relative
H2 error of the linearized loop, the peak impulse-response difference, the linear range
as the plant-output peak and the state digits an implementation needs.  Second table
(as an implementation runs it): per loop the sampled-data network with the absolute
state (RK4, dt = 1e-3) in float64 and float32, as its largest deviation from the
linearized loop over that loop's peak; then the switching run, one column per
mechanism (error per segment from 1 s after each switch, relative to the segment's
desired peak; "diverges" where it did).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

MECHANISMS = ("matched", "transfer", "ramp", "bias")


def _per_loop(rows, key, fmt="{:.2g}"):
    return " / ".join("-" if r.get(key) is None else fmt.format(float(r[key]))
                      for r in rows)


def _percent(rows, key):
    return " / ".join(f"{100 * float(r[key]):.2g}%" for r in rows)


def _outcome(run):
    if run["diverged_at"] is not None:
        return f"diverges at t = {run['diverged_at']:.4g} s"
    return " / ".join(f"{100 * float(e):.2g}%" for e in run["error"])


def fit_row(summary) -> str:
    cl = summary["closed_loop_fit"]
    rows = cl["rows"]
    cells = [str(summary["seed"]), f"{cl['realization']['scale']:.3g}",
             _per_loop(rows, "loop_relative_error"), _percent(rows, "peak_diff_relative"),
             _per_loop(rows, "linear_range_output"), _per_loop(rows, "state_digits", "{:.0f}")]
    return "| " + " | ".join(cells) + " |"


def hardware_row(summary) -> str:
    rows = summary["closed_loop_fit"]["rows"]
    sw = summary["switching"]["mechanisms"]
    cells = [str(summary["seed"]), _percent(rows, "float64_absolute_error"),
             _percent(rows, "float32_absolute_error")]
    cells += [_outcome(sw[m]) for m in MECHANISMS]
    return "| " + " | ".join(cells) + " |"


def table(head, lines):
    return "\n".join(["| " + " | ".join(head) + " |", "|" + "---|" * len(head), *lines])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("prefix", help="output folders are PREFIX<seed>")
    p.add_argument("seeds", nargs="+", type=int)
    args = p.parse_args(argv)
    summaries = [json.loads(Path(f"{args.prefix}{s}/summary.json").read_text())
                 for s in args.seeds]
    print(table(["seed", "s", "loop err^2 rel", "peak \\|desired - linearized\\|",
                 "linear range: plant-output peak (rad)", "state digits"],
                [fit_row(s) for s in summaries]))
    print()
    print(table(["seed", "float64, absolute state", "float32, absolute state",
                 *(f"switching: {m}" for m in MECHANISMS)],
                [hardware_row(s) for s in summaries]))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
