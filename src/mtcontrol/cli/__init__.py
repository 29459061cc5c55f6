"""The ``mtcontrol`` command line.

Mod:`mtcontrol.cli.app` parses and dispatches, one
module per command (``fit``, ``adapt``, ``reproduce``, ``bounds``, ``demo``) registers
its options and calls the library.  The console script is :func:`mtcontrol.__main__.main`,
which answers ``--version`` without importing them.
"""
