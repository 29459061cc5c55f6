"""The table of benchmarks/RESULTS.md, "The nonlinear controller", from demo runs.

Run the demo once per seed, then print the Markdown table from the summaries:

    for s in 0 1 2 3 4; do mtcontrol demo --out /tmp/nl$s --seed $s --no-progress; done
    python benchmarks/nonlinear_controller.py /tmp/nl 0 1 2 3 4

Per seed: the default realization's scale s; per loop (aircraft, pendulum, pendulum with
friction, bicycle) the linear range as the plant-output peak, the dynamic range, the
closed-loop error and the peak impulse-response difference of the linearized loop; the
plant output caused by rounding the controller state to float64; and the switching run
per mechanism.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def _row(summary) -> str:
    cl = summary["closed_loop_fit"]
    rows, real = cl["rows"], cl["realization"]
    sw = summary["switching"]["mechanisms"]

    def per_loop(key, fmt="{:.2g}"):
        return " / ".join(fmt.format(r[key]) for r in rows)

    def outcome(f):
        if f["diverged_at"] is not None:
            return f"diverges at t = {f['diverged_at']:.4g} s"
        errs = " / ".join(f"{100 * e:.2g}%" for e in f["error"])
        return f"{errs} ; {f['peak_ratio']:.3g}"

    cells = [str(summary["seed"])]
    sel = cl.get("selection")
    if sel:
        cells.append(f"{sel['chosen_cost']:.3g} ({sel['best_cost']:.3g})")
    cells += [f"{real['scale']:.3g}", per_loop("linear_range_output"),
              per_loop("dynamic_range"), per_loop("loop_relative_error"),
              " / ".join(f"{100 * r['peak_diff_relative']:.2g}%" for r in rows),
              f"{max(real['rounding_output']):.2g}", outcome(sw["transfer"]),
              outcome(sw["bias"])]
    return "| " + " | ".join(cells) + " |"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("prefix", help="output folders are PREFIX<seed>")
    p.add_argument("seeds", nargs="+", type=int)
    args = p.parse_args(argv)
    summaries = [json.loads(Path(f"{args.prefix}{s}/summary.json").read_text())
                 for s in args.seeds]
    head = ["seed", "s", "linear range: plant-output peak (rad)", "dynamic range",
            "loop err^2 rel", "peak \\|desired - linearized\\|", "rounding output (rad)",
            "transfer: error per segment ; peak ratio", "bias alone"]
    if any(s["closed_loop_fit"].get("selection") for s in summaries):
        head.insert(1, "closed-loop cost (best)")
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for s in summaries:
        print(_row(s))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
