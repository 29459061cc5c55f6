"""The ``mtcontrol`` command line.  Each subcommand lives in its own module of this
package and exposes ``register(subparsers)``; :data:`COMMANDS` lists them in the order
``mtcontrol --help`` shows them."""

from __future__ import annotations

import argparse
import importlib
import sys

from threadpoolctl import threadpool_limits

COMMANDS = ["fit", "adapt", "reproduce", "bounds", "demo"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mtcontrol",
        description=(
            "Multi-task control with one neural controller x' = -x + Phi(W x + d) + B u, "
            "y = C x: fit W, B, C and one bias d per task so that the controller's "
            "linearizations match a set of desired linear controllers (H2 error)."
        ),
    )
    from .. import __version__
    parser.add_argument("--version", action="version", version=f"mtcontrol {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        importlib.import_module(f".{name}", __name__).register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # The matrices are tiny: threaded BLAS only adds contention (measured 5 s
        # against 60-100 s for one fit on a loaded 2-core machine).
        with threadpool_limits(limits=1, user_api="blas"):
            return int(args.func(args) or 0)
    except (ValueError, FileNotFoundError) as exc:
        print(f"mtcontrol {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
