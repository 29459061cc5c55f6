"""The package's exception and warning classes.

Every error that mtcontrol raises on purpose derives from :class:`MtcontrolError` and,
where it means a wrong argument, also from the built-in class a caller would expect:
``TypeError`` for an argument of the wrong type, ``ValueError`` for a wrong value.
Catching ``MtcontrolError`` catches exactly what this package raises.
"""

from __future__ import annotations

__all__ = ["MtcontrolError", "InvalidInputError", "NotHurwitzError", "EquilibriumError",
           "TaskError", "ClusterError", "MissingDependencyError", "ConvergenceWarning",
           "UnsafeSwitchWarning"]


class MtcontrolError(Exception):
    """Base class of the errors raised by mtcontrol."""


class InvalidInputError(MtcontrolError, ValueError):
    """An argument, a file or a field of a file has a value that cannot be used."""


class NotHurwitzError(MtcontrolError, ValueError):
    """A linearization ``-I + D_i W`` is not Hurwitz, so its H2 error is infinite."""


class EquilibriumError(MtcontrolError, RuntimeError):
    """No equilibrium ``x = Phi(W x + d)`` could be found."""


class TaskError(MtcontrolError, RuntimeError):
    """A task of a sweep failed (the message names the task and the cause)."""


class ClusterError(MtcontrolError, RuntimeError):
    """A Dask cluster failed the sweep.

    A Dask cluster cannot be reached, has no workers left, or lost its scheduler.
    """


class MissingDependencyError(MtcontrolError, ImportError):
    """An optional dependency (such as ``dask.distributed``) is not installed."""


class ConvergenceWarning(UserWarning):
    """An optimizer stopped before its convergence test was met."""


class UnsafeSwitchWarning(UserWarning):
    """A requested task switch is known to be unsafe.

    A requested task switch is known to take the nonlinear loop out of the range in
    which it behaves like its linearizations (:func:`mtcontrol.simulate_switching`).
    """
