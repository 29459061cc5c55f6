"""How much memory a fit needs, estimated before it starts, and the guard on it.

The estimate (:func:`fit_memory_estimate`) adds up the dominant arrays of the batched
objective (:class:`~mtcontrol.multitask_objective.MultiTaskObjective`) and of the
optimizers, for the largest batch of parameter vectors one call evaluates:

* per group of ``G`` targets of state size ``n``, built once: the real map of the
  eigenvalue pairs, ``4 N^2 (n + N)`` floats;
* per parameter vector and task: the linearization, its eigenvectors and their
  inverse (about ``88 N^2`` bytes) and the complex Gramian blocks of the eigenbasis
  solve (about ``16 [(n + N)(6 N + 5 m) + 3 (N + p)(N + m)]`` bytes);
* per start: ``P x P`` matrices of the optimizer (``P`` parameters) at its peak:
  five for the trust region (its finite-difference Hessian) and for BFGS, one for
  gradient descent.

The trust region evaluates ``restarts * P`` points in one batch when it forms its
finite-difference Hessians on the dense path; the other methods evaluate about
``2 restarts``.  The coefficients were checked against the peak resident memory of real
fits (``benchmarks/memory_estimate.py``).  From 128 parameters on the fit takes
structured finite differences (``s + b`` gradients per point), keeps no ``P x P``
matrices on the arrow and CG paths, and the objective evaluates large batches in
chunks, none of which the estimate counts: there it overstates the need, by far
(6.2 GiB for (M, N) = (5, 32) with 4 starts, against 538 MB measured).
"""

from __future__ import annotations

import math
import os

from .exceptions import InvalidInputError

__all__ = ["fit_memory_estimate", "check_fit_memory", "available_memory", "format_bytes"]

_GIB = 2.0 ** 30


def format_bytes(size: float) -> str:
    """``size`` bytes as a short text (``"1.5 GiB"``)."""
    for unit, scale in (("GiB", _GIB), ("MiB", 2.0 ** 20), ("KiB", 2.0 ** 10)):
        if size >= scale:
            return f"{size / scale:.3g} {unit}"
    return f"{size:.0f} B"


def available_memory() -> float:
    """Bytes of memory available to a new allocation (Linux ``MemAvailable``; else the
    physical memory; ``inf`` where neither is known)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return math.inf


def fit_memory_estimate(state_sizes, N: int, m: int, p: int, restarts: int,
                        method: str) -> float:
    """Estimated peak bytes of the arrays of a fit (see the module docstring).

    Parameters
    ----------
    state_sizes : sequence of int
        The state size ``n_i`` of each target (``M`` of them).
    N : int
        Controller order.
    m, p : int
        Inputs and outputs of the targets.
    restarts : int
        Number of starts run as one batch.
    method : str
        ``"multistart"`` (trust region with finite-difference Hessians), ``"bfgs"`` or
        ``"paper-gd"``.

    Returns
    -------
    float
        Bytes.
    """
    M = len(state_sizes)
    P = N * N + N * m + p * N + M * N
    groups = set(state_sizes)
    fixed = 8.0 * 4 * N * N * sum(n + N for n in groups)
    per_point = sum(88.0 * N * N + 16.0 * ((n + N) * (6 * N + 5 * m) + 3 * (N + p) * (N + m))
                    for n in state_sizes) + 8.0 * 3 * P
    # Points per objective call, and P x P matrices per start at the peak.
    batch, matrices = {"multistart": (restarts * P, 5), "bfgs": (2 * restarts, 5)}.get(
        method, (2 * restarts, 1))
    return fixed + batch * per_point + matrices * 8.0 * restarts * P * P


def check_fit_memory(state_sizes, N, m, p, restarts, method, max_memory="auto") -> float:
    """Raise :class:`~mtcontrol.exceptions.InvalidInputError` if the estimate of
    :func:`fit_memory_estimate` exceeds ``max_memory``; return the estimate.

    Parameters
    ----------
    state_sizes, N, m, p, restarts, method
        As for :func:`fit_memory_estimate`.
    max_memory : "auto", float or None
        Limit in bytes; ``"auto"`` is the memory available now
        (:func:`available_memory`), ``None`` or ``inf`` skips the check.

    Returns
    -------
    float
        The estimate in bytes.
    """
    estimate = fit_memory_estimate(state_sizes, N, m, p, restarts, method)
    if max_memory is None:
        return estimate
    if max_memory == "auto":
        limit, what = available_memory(), "the memory available"
    elif (isinstance(max_memory, (int, float)) and not isinstance(max_memory, bool)
          and max_memory > 0):
        limit, what = float(max_memory), "max_memory"
    else:
        raise InvalidInputError(f"max_memory must be 'auto', a positive number of bytes or "
                                f"None, got {max_memory!r}")
    if estimate > limit:
        raise InvalidInputError(
            f"this fit (M = {len(state_sizes)}, N = {N}, {restarts} starts, {method}) needs "
            f"about {format_bytes(estimate)} of memory, more than {what} "
            f"({format_bytes(limit)}); use fewer targets, a smaller N or fewer restarts, "
            "or raise the limit (max_memory=BYTES, or --max-memory GIB on the command "
            "line; inf: no check)")
    return estimate
