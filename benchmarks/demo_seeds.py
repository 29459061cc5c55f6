"""``mtcontrol demo --seed s`` for several seeds, judged from the files it writes.

    OPENBLAS_NUM_THREADS=1 python benchmarks/demo_seeds.py --seeds 0-5 [--json out.json] \
        [--keep runs/seed]

For each seed the demo runs as a user would run it (a subprocess, its own output
folder).  Then every loop is rebuilt from ``result.json`` alone (plants from
``info["plants"]``, the network's ``W``, ``B``, ``C`` and the stored pre-activations) and
its squared relative H2 error recomputed by quadrature of the frequency responses
(``closed_loop_quality.frequency_error``, no Gramian); the switching figures are read
from ``summary.json``.  Printed per seed: stability, every loop's error, their sum, the
default mechanism's worst error from 1 s after each switch, and the demo's time; then
whether every seed meets the bars (every loop stable, each at most 2%, the sum at most
3%, switching within 10%).  With ``--keep PREFIX`` the demo folders stay as
``PREFIX<seed>`` (what ``nonlinear_controller.py`` reads).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from closed_loop_quality import frequency_error  # noqa: E402
from mtcontrol.activation import sigmoid  # noqa: E402


def seeds_arg(text):
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def judge(out: Path) -> dict:
    data = json.loads((out / "result.json").read_text())
    summary = json.loads((out / "summary.json").read_text())
    W, B, C = (np.array(data[k], dtype=float) for k in "WBC")
    D = sigmoid(np.array(data["pre_activation"], dtype=float))
    rel, stable = [], True
    for i, (p, t) in enumerate(zip(data["info"]["plants"], data["targets"])):
        P = control.ss(p["A"], p["B"], p["C"], 0)
        desired = control.feedback(P, control.ss(t["A"], t["B"], t["C"], 0), sign=1)
        neural = control.feedback(P, control.ss(-np.eye(len(W)) + D[i][:, None] * W, B, C,
                                                0), sign=1)
        alpha = np.linalg.eigvals(neural.A).real.max()
        stable &= bool(alpha < 0)
        rel.append(frequency_error(desired, neural) / frequency_error(desired)
                   if alpha < 0 else np.inf)
    sw = summary["switching"]["mechanisms"]
    default = next(iter(sw))
    return {"relative_errors": rel, "sum": float(np.sum(rel)), "stable": stable,
            "switching_mechanism": default, "switching_error": max(sw[default]["error"]),
            "recorded_relative_errors": data["info"]["closed_loop_relative_errors"],
            "seconds": summary["seconds"],
            "closed_loop_seconds": summary["closed_loop_fit"]["seconds"]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=seeds_arg, default=seeds_arg("0-5"), help="e.g. 0-9")
    ap.add_argument("--json", default=None)
    ap.add_argument("--keep", default=None, metavar="PREFIX",
                    help="keep each demo's folder as PREFIX<seed>")
    args = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in args.seeds:
            out = Path(f"{args.keep}{seed}" if args.keep else Path(tmp) / f"seed{seed}")
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mtcontrol", "demo", "--seed", str(seed),
                            "--out", str(out),
                            "--no-progress"], check=True, stdout=subprocess.DEVNULL)
            row = {"seed": seed, "wall": time.perf_counter() - t0, **judge(out)}
            rows.append(row)
            ok = (row["stable"] and max(row["relative_errors"]) <= 0.02 and row["sum"] <= 0.03
                  and row["switching_error"] <= 0.10)
            print(f"seed {seed}: stable {row['stable']}, loops "
                  + ", ".join(f"{e:.2e}" for e in row["relative_errors"])
                  + f", sum {row['sum']:.3g}, switching ({row['switching_mechanism']}) "
                  f"{100 * row['switching_error']:.2g}%, closed-loop fit "
                  f"{row['closed_loop_seconds']:.1f} s, demo {row['seconds']:.1f} s"
                  f" -> {'meets' if ok else 'MISSES'} the bars", flush=True)
    worst = max(max(r["relative_errors"]) for r in rows)
    print(f"{len(rows)} seeds: worst loop {worst:.3g}, worst sum "
          f"{max(r['sum'] for r in rows):.3g}, worst switching "
          f"{100 * max(r['switching_error'] for r in rows):.2g}%, median demo "
          f"{np.median([r['seconds'] for r in rows]):.1f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
