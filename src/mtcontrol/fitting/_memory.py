"""How much memory a fit needs, estimated before it starts, and the guard on it.

The estimate (:func:`fit_memory_estimate`) adds up the dominant arrays of the batched
objective (:class:`~mtcontrol.objective.batched.MultiTaskObjective`) and of the
optimizers at their peak, for ``K`` starts, ``M`` targets, ``P`` parameters of which
``s = N^2 + N m + p N`` are shared and ``b = N`` per task:

* per group of targets of state size ``n``, built once: the real map of the
  eigenvalue pairs, ``4 N^2 (n + N)`` floats;
* the objective's working arrays per parameter vector and task -- the linearization,
  its eigenvectors and their inverse (about ``88 N^2`` bytes) and the complex Gramian
  blocks of the eigenbasis solve (about ``16 [(n + N)(6 N + 5 m) + 3 (N + p)(N + m)]``
  bytes) -- for at most one chunk of vectors: the objective evaluates a large batch
  in chunks of :data:`~mtcontrol.objective.batched.CHUNK_ENTRIES` entries
  ``K M N^2``; its outputs (cost, gradient, task costs) for the whole batch;
* the trust region's finite-difference Hessians, the largest batch: ``P`` gradients
  per start below :data:`~mtcontrol.optimize.models.ARROW_MIN_PARAMS` parameters, ``s + b``
  from there on (the arrow structure), with four arrays of that many gradients;
* its models, by the solver (:func:`~mtcontrol.optimize.models.choose_solver`): dense, five
  ``P x P`` matrices per start (the model, its finite-difference refresh and the
  subproblem's copies); spectral, three (the eigenvectors, the refresh and the
  eigendecomposition's output) and the SR1 terms, ``rank P`` (``rank`` the Hessian
  interval of :func:`~mtcontrol.fitting.budgets.run_settings`); arrow or CG, three times the
  ``s^2 + M b s + M b^2 + rank P`` numbers of an arrow model with its SR1 terms (the
  model and the block factorizations of a subproblem);
* the structured start (:func:`~mtcontrol.fitting.starts.structured_starts`, the default
  method only): the balanced truncation of the parallel system of all targets, of
  order ``sum n_i``, a few tens of dense matrices of that order at its peak
  (``benchmarks/memory_estimate.py``);
* BFGS: about ``2 K`` vectors per objective call and five ``P x P`` matrices per
  start (its inverse Hessian and the updates' temporaries); gradient descent one.

The coefficients were checked against the peak resident memory above the import of
real fits at sizes up to (M, N) = (50, 16) and (5, 32) (``benchmarks/memory_estimate.py``).
"""

from __future__ import annotations

import collections
import math
import os
from collections.abc import Mapping

from .._defaults import CHUNK_ENTRIES
from ..exceptions import InvalidInputError
from ..optimize.models import ARROW_MIN_PARAMS, Arrow, choose_solver
from .budgets import run_settings

__all__ = ["fit_memory_estimate", "check_fit_memory", "available_memory", "format_bytes",
           "memory_limit", "bounds_memory_estimate", "check_bounds_memory"]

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


def _size_counts(state_sizes) -> dict:
    """``{state size: number of targets}``."""
    if isinstance(state_sizes, Mapping):
        return dict(state_sizes)
    return dict(collections.Counter(state_sizes))


def fit_memory_estimate(state_sizes, N: int, m: int, p: int, restarts: int,
                        method: str) -> float:
    """Estimated peak bytes of the arrays of a fit (see the module docstring).

    Parameters
    ----------
    state_sizes : sequence of int or mapping
        The state size ``n_i`` of each target (``M`` of them), or a mapping from a
        state size to its number of targets (so that ``--random 100000000`` is
        estimated without a list of 10^8 sizes).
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
    counts = _size_counts(state_sizes)
    M = sum(counts.values())
    s, b = N * N + N * m + p * N, N
    P = s + M * b
    fixed = 8.0 * 4 * N * N * sum(n + N for n in counts)
    per_point = sum(k * (88.0 * N * N + 16.0 * ((n + N) * (6 * N + 5 * m)
                                                + 3 * (N + p) * (N + m)))
                    for n, k in counts.items())
    total_states = sum(n * k for n, k in counts.items())
    if method == "multistart":
        # The finite-difference Hessians of all starts form the largest batch.
        batch = restarts * (P if P < ARROW_MIN_PARAMS else s + b)
        rank = run_settings(P)[1]
        solver = choose_solver(P, Arrow(s, b), rank)
        if solver == "dense":
            models = 5.0 * P * P
        elif solver == "spectral":
            models = 3.0 * P * P + rank * P
        else:
            models = 3.0 * (s * s + M * b * s + M * b * b + rank * P)
        arrays = 4.0 * batch * P + restarts * models + 33.0 * float(total_states) ** 2
    else:
        batch = 2 * restarts
        arrays = (5.0 if method == "bfgs" else 1.0) * restarts * P * P
    chunk = min(batch, max(1, CHUNK_ENTRIES // (M * N * N)))
    return fixed + chunk * per_point + 8.0 * (batch * (P + M + 1) + arrays)


def memory_limit(max_memory="auto") -> tuple[float, str]:
    """``(bytes, what)``: the limit ``max_memory`` stands for and how to name it.

    Parameters
    ----------
    max_memory : "auto", float or None
        Limit in bytes; ``"auto"`` is the memory available now
        (:func:`available_memory`), ``None`` or ``inf`` no limit.

    Returns
    -------
    tuple
        ``(limit, what)``, ``limit`` ``inf`` for no limit.
    """
    if max_memory is None:
        return math.inf, "no limit"
    if isinstance(max_memory, str) and max_memory == "auto":
        return available_memory(), "the memory available"
    if (isinstance(max_memory, (int, float)) and not isinstance(max_memory, bool)
            and max_memory > 0):
        return float(max_memory), "max_memory"
    raise InvalidInputError(f"max_memory must be 'auto', a positive number of bytes or "
                            f"None, got {max_memory!r}")


def check_fit_memory(state_sizes, N, m, p, restarts, method, max_memory="auto") -> float:
    """Raise :class:`~mtcontrol.exceptions.InvalidInputError` if the estimate of
    :func:`fit_memory_estimate` exceeds ``max_memory``; return the estimate.

    Parameters
    ----------
    state_sizes, N, m, p, restarts, method
        As for :func:`fit_memory_estimate` (``state_sizes`` may be a mapping).
    max_memory : "auto", float or None
        Limit in bytes; ``"auto"`` is the memory available now
        (:func:`available_memory`), ``None`` or ``inf`` skips the check.

    Returns
    -------
    float
        The estimate in bytes.
    """
    limit, what = memory_limit(max_memory)
    estimate = fit_memory_estimate(state_sizes, N, m, p, restarts, method)
    if estimate > limit:
        raise InvalidInputError(
            f"this fit (M = {sum(_size_counts(state_sizes).values())}, N = {N}, {restarts} "
            f"start{'s' if restarts != 1 else ''}, {method}) needs "
            f"about {format_bytes(estimate)} of memory, more than {what} "
            f"({format_bytes(limit)}); use fewer targets, a smaller N or fewer restarts, "
            "or raise the limit (max_memory=BYTES, or --max-memory GIB on the command "
            "line; inf: no check)")
    return estimate


def bounds_memory_estimate(state_sizes) -> float:
    """Estimated peak bytes of the Theorem 3 bound of targets of these state sizes: the
    balanced truncation of their parallel system, of order ``sum n_i``, about 33 dense
    matrices of that order (as for the structured start, module docstring).

    Parameters
    ----------
    state_sizes : sequence of int or mapping
        The state size ``n_i`` of each target, or ``{size: number of targets}``.

    Returns
    -------
    float
        Bytes.
    """
    return 8.0 * 33.0 * float(_order(state_sizes)) ** 2


def _order(state_sizes) -> int:
    return sum(n * k for n, k in _size_counts(state_sizes).items())


def check_bounds_memory(state_sizes, max_memory="auto") -> float:
    """Raise :class:`~mtcontrol.exceptions.InvalidInputError` if
    :func:`bounds_memory_estimate` exceeds ``max_memory`` (as for
    :func:`check_fit_memory`); return the estimate.

    Parameters
    ----------
    state_sizes : sequence of int or mapping
        As for :func:`bounds_memory_estimate`.
    max_memory : "auto", float or None
        Limit in bytes (:func:`memory_limit`).

    Returns
    -------
    float
        The estimate in bytes.
    """
    limit, what = memory_limit(max_memory)
    estimate = bounds_memory_estimate(state_sizes)
    if estimate > limit:
        M = sum(_size_counts(state_sizes).values())
        raise InvalidInputError(
            f"the bounds of these {M} targets (a parallel system of order "
            f"{_order(state_sizes)}) need about {format_bytes(estimate)} of memory, more "
            f"than {what} ({format_bytes(limit)}); use fewer targets")
    return estimate
