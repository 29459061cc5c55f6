"""The ``mtcontrol`` console script and ``python -m mtcontrol``.

:func:`main` answers ``mtcontrol --version`` before importing anything heavy (NumPy,
SciPy and python-control take about a second); every other command runs
:func:`mtcontrol.cli.app.main`, which parses, calls the library and prints.
"""

from __future__ import annotations

import sys

from ._version import __version__

__all__ = ["main"]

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
    from .cli.app import main as run  # the commands: the package and its dependencies

    return run(argv)


if __name__ == "__main__":
    raise SystemExit(main())
