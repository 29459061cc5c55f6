"""Helpers shared by the subcommands: reading targets, printing tables."""

from __future__ import annotations

import math

from ..io import load_targets
from ..targets import as_targets, random_targets


def add_target_arguments(parser) -> None:
    """``TARGETS.json`` positional or ``--random M`` (with ``--states`` and ``--target-seed``)."""
    parser.add_argument("targets", nargs="?", metavar="TARGETS.json",
                        help="JSON file: a list of {\"A\": [[..]], \"B\": [[..]], \"C\": [[..]]} "
                             "objects (row-major nested lists; strictly proper, stable)")
    parser.add_argument("--random", type=int, metavar="M",
                        help="instead of a file, draw M random stable SISO targets as "
                             "control.rss does (seeded by --target-seed)")
    parser.add_argument("--states", type=int, default=2, metavar="n",
                        help="state size of each random target (default 2, as in the paper)")
    parser.add_argument("--target-seed", type=int, default=0, metavar="S",
                        help="seed of the random targets (default 0)")


def read_targets(args):
    if (args.targets is None) == (args.random is None):
        raise ValueError("give either a TARGETS.json file or --random M (exactly one)")
    if args.random is not None:
        if args.random < 1:
            raise ValueError(f"--random must be a positive number of targets, got {args.random}")
        return as_targets(random_targets(args.random, args.states, seed=args.target_seed))
    return load_targets(args.targets)


def format_table(headers, rows) -> str:
    """A plain aligned text table; floats get 4 significant digits."""
    def cell(v):
        if isinstance(v, float):
            return "inf" if math.isinf(v) else f"{v:.4g}"
        return str(v)
    cells = [[cell(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[j]) for r in cells)) if cells else len(h)
              for j, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(headers, widths)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)
