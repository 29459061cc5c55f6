"""Wall time of ``mtcontrol demo`` with its defaults, in a fresh process each time.

Usage::

    python benchmarks/demo_time.py [--repeat 3] [--keep DIR]

Runs ``mtcontrol demo --out <tmp> --no-progress`` ``--repeat`` times (imports included),
prints each wall time with the load average before and after (the machine is shared),
and the closed-loop fit's per-loop results of the last run.  ``--keep`` copies the last
run's files to DIR.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--keep", metavar="DIR", help="copy the last run's output here")
    args = parser.parse_args(argv)
    times = []
    for k in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            load0 = os.getloadavg()
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "mtcontrol", "demo", "--out", tmp,
                            "--no-progress"], check=True, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - t0
            load1 = os.getloadavg()
            times.append(wall)
            summary = json.loads((Path(tmp) / "summary.json").read_text())
            print(f"run {k + 1}: {wall:.1f} s wall (load average {load0[0]:.2f} -> "
                  f"{load1[0]:.2f}); closed-loop fit "
                  f"{summary['closed_loop_fit']['seconds']:.1f} s, "
                  f"paper fit {summary['paper_fit']['seconds']:.1f} s", flush=True)
            if args.keep and k == args.repeat - 1:
                shutil.copytree(tmp, args.keep, dirs_exist_ok=True)
    print(f"min {min(times):.1f} s, max {max(times):.1f} s over {len(times)} runs "
          f"({os.cpu_count()} CPUs)")
    def num(v, fmt):
        return v if isinstance(v, str) else format(v, fmt)     # JSON writes inf as "inf"

    for fit_key in ("closed_loop_fit", "paper_fit"):
        print(fit_key)
        for r in summary[fit_key]["rows"]:
            print(f"  {r['plant']:18s} max Re {r['abscissa']:+.3f}  loop err^2 rel "
                  f"{num(r['loop_relative_error'], '.4g')}  peak |desired-neural| "
                  f"{100 * r['peak_diff_relative']:.3g}%  impulse {r['impulse_size']:.2g}")
    print("switching diverged at", summary["switching"]["diverged_at"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
