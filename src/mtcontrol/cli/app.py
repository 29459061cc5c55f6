"""The ``mtcontrol`` command line proper: parse, dispatch, report errors.

The ``mtcontrol`` command line proper (:func:`mtcontrol.__main__.main` imports it for
every command but ``--version``).  Each subcommand lives in its own module of this
package and exposes ``register(subparsers)``; :data:`MODULES` lists them in the order
``mtcontrol --help`` shows them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import warnings

from threadpoolctl import threadpool_limits

from .._serialize import check_current_directory
from .._version import __version__
from ..exceptions import MtcontrolError
from ..sweeps._processes import interruptions, signal_name
from . import adapt, bounds, demo, fit, reproduce
from .common import StandardOutputError, flush_stdout

#: The subcommands in the order ``mtcontrol --help`` lists them.
MODULES = {"fit": fit, "adapt": adapt, "reproduce": reproduce, "bounds": bounds, "demo": demo}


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
    # SIGTERM and SIGHUP end a command as Ctrl-C does (its workers stopped, a line
    # saying so); a second signal does not cut that cleanup short, nor, when this is
    # the program (no argv given), the interpreter's exit after it.
    with interruptions(exiting=argv is None), _one_line_warnings(args.command):
        try:
            check_current_directory()
            # The matrices are tiny: threaded BLAS only adds contention
            # (benchmarks/RESULTS.md, "Scaling").
            with threadpool_limits(limits=1, user_api="blas"):
                code = int(args.func(args) or 0)
            flush_stdout()
            return code
        except BrokenPipeError:
            # The reader of standard output went away (``| head``): what was saved is
            # saved; say nothing, as a Unix tool killed by SIGPIPE would.
            _silence_stdout()
            return 128 + signal.SIGPIPE
        except (MtcontrolError, ValueError, OSError, MemoryError) as exc:
            # Every failure the package anticipates (bad input, a file that cannot be
            # read or written, a task that failed, an unreachable cluster) is one line;
            # --debug shows where it came from.
            if args.debug:
                raise
            if isinstance(exc, StandardOutputError):
                _silence_stdout()
            _error(f"mtcontrol {args.command}: error: {_one_line(exc)}")
            return 2
        except KeyboardInterrupt as exc:
            if args.debug:
                raise
            signum = getattr(exc, "signum", signal.SIGINT)
            how = "" if signum == signal.SIGINT else f" by {signal_name(signum)}"
            notes = "".join(f"; {note}" for note in getattr(exc, "__notes__", []))
            _error(f"mtcontrol {args.command}: interrupted{how}{notes}")
            return 128 + signum


def _error(line: str) -> None:
    with contextlib.suppress(OSError, ValueError):  # a closed or broken stderr
        print(line, file=sys.stderr, flush=True)


def _silence_stdout() -> None:
    # Python flushes stdout once more at exit; its buffer would fail again there.
    with contextlib.suppress(OSError, ValueError, AttributeError):
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())


@contextlib.contextmanager
def _one_line_warnings(command):
    """Warnings as one line each, ``mtcontrol COMMAND: warning: ...`` (not Python's
    two lines with a file name and the source line)."""
    def show(message, category, filename, lineno, file=None, line=None):
        _error(f"mtcontrol {command}: warning: {' '.join(str(message).split())}")

    old = warnings.showwarning
    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = old


def _one_line(exc) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and exc.strerror:
        text = " ".join(f"{exc.filename}: {exc.strerror}".split())
    if isinstance(exc, MemoryError) and not str(exc):
        text = "out of memory"
    return text


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
