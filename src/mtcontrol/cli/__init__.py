"""The ``mtcontrol`` command line (the console script and ``python -m mtcontrol``).

:func:`main` answers ``mtcontrol --version`` before importing anything heavy (the
package defers its imports too: NumPy, SciPy and python-control take about a second);
every other command runs :func:`mtcontrol.cli.app.main`, which parses, calls the
library and prints.
"""

from __future__ import annotations

import sys

from .. import __version__

__all__ = ["main", "COMMANDS"]

#: The subcommands, in the order ``mtcontrol --help`` lists them
#: (:data:`mtcontrol.cli.app.MODULES`).
COMMANDS = ["fit", "adapt", "reproduce", "bounds", "demo"]

#: Options that may stand beside ``--version`` without changing its answer.
_BESIDE_VERSION = {"--version", "--debug"}


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        The arguments after the program name.

    Returns
    -------
    int
    """
    args = sys.argv[1:] if argv is None else list(argv)
    if "--version" in args and set(args) <= _BESIDE_VERSION:
        print(f"mtcontrol {__version__}")
        return 0
    from .app import main as run  # the commands: the package and its dependencies

    return run(argv)
