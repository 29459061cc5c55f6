"""The ``mtcontrol`` command line.  Each subcommand lives in its own module of this
package and exposes ``register(subparsers)``; :data:`COMMANDS` lists them in the order
``mtcontrol --help`` shows them."""

from __future__ import annotations

import argparse
import sys

from threadpoolctl import threadpool_limits

from .. import __version__
from ..exceptions import MtcontrolError
from . import adapt, bounds, demo, fit, reproduce

#: The subcommands in the order ``mtcontrol --help`` lists them.
MODULES = {"fit": fit, "adapt": adapt, "reproduce": reproduce, "bounds": bounds, "demo": demo}
COMMANDS = list(MODULES)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mtcontrol",
        description=(
            "Multi-task control with one neural controller x' = -x + Phi(W x + d) + B u, "
            "y = C x: fit W, B, C and one bias d per task so that the controller's "
            "linearizations match a set of desired linear controllers (H2 error)."
        ),
    )
    parser.add_argument("--version", action="version", version=f"mtcontrol {__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the Python traceback of an error (also accepted after "
                             "the command)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in MODULES.values():
        module.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        # The matrices are tiny: threaded BLAS only adds contention (measured 5 s
        # against 60-100 s for one fit on a loaded 2-core machine).
        with threadpool_limits(limits=1, user_api="blas"):
            return int(args.func(args) or 0)
    except (MtcontrolError, ValueError, OSError, MemoryError) as exc:
        # Every failure the package anticipates (bad input, a file that cannot be read or
        # written, a task that failed, an unreachable cluster) is one line; --debug
        # shows where it came from.
        if args.debug:
            raise
        print(f"mtcontrol {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        if args.debug:
            raise
        print(f"mtcontrol {args.command}: interrupted", file=sys.stderr)
        return 130


def _one_line(exc) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    if isinstance(exc, MemoryError) and not str(exc):
        text = "out of memory"
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
