"""The multi-task H2 objective (paper, equation 5) and its gradient (Theorem 2).

For targets ``Sigma_i^D = (A_i, B_i, C_i)`` and linearizations
``Sigma_i^L = (-I + D_i W, B, C)`` the cost is::

    J = sum_i w_i || Sigma_i^D - Sigma_i^L ||_H2^2

with weights ``w_i = 1`` in the paper.  Each term is computed through the Gramians of
the error system ``A_err = blkdiag(A_i, A_L)``, ``B_err = [B_i; B]``,
``C_err = [C_i, -C]``.  Because ``A_err`` is block diagonal the Gramians split:

* ``P11``, ``Q11`` depend on the target only and are computed once;
* ``P12`` solves ``A_i P12 + P12 A_L^T + B_i B^T = 0`` (Sylvester),
  ``Q12`` solves ``A_i^T Q12 + Q12 A_L - C_i^T C = 0``;
* ``P22`` solves ``A_L P22 + P22 A_L^T + B B^T = 0`` (Lyapunov, N x N), likewise ``Q22``;

and ``J_i = tr(C_i P11 C_i^T) - 2 tr(C_i P12 C^T) + tr(C P22 C^T)``.  Theorem 2, with
``G_i = Q12^T P12 + Q22 P22``, gives::

    dJ/dW        = 2 sum_i w_i D_i G_i
    dJ/dB        = 2 sum_i w_i (Q12^T B_i + Q22 B)
    dJ/dC        = 2 sum_i w_i (C P22 - C_i P12)
    dJ/d(D_i)_hh = 2 w_i (G_i W^T)_hh

This module is the reference implementation, one task at a time
(:func:`mtcontrol.h2.h2_error`: each realization balanced by a power-of-2 diagonal
similarity, every Gramian block refined with double-double residuals, the traces and
their difference formed in double-double), accurate to about 1e-14 relative on any
realization of the network, and invariant under its diagonal rescalings; it is what
every faster evaluation in the package is tested against, and what every reported
cost is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._defaults import HURWITZ_MARGIN
from .exceptions import InvalidInputError, NotHurwitzError
from .h2 import Gramian, gramian, h2_error
from .targets import as_targets

__all__ = [
    "cost_and_gradient",
    "evaluate_cost",
    "CostEvaluation",
    "task_costs",
    "resolve_weights",
    "PreparedTarget",
    "prepare_targets",
    "NotHurwitzError",
    "HURWITZ_MARGIN",
]


@dataclass(frozen=True)
class PreparedTarget:
    """A target with what does not depend on the controller.

    ``A``, ``B``, ``C`` are the target as given; ``gramian`` holds its balanced
    realization and refined controllability Gramian (:func:`mtcontrol.h2.gramian`),
    ``h2_squared`` its squared H2 norm.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    gramian: Gramian

    @property
    def h2_squared(self) -> float:
        """``||Sigma^D||_H2^2``."""
        return self.gramian.h2


def prepare_targets(targets) -> list[PreparedTarget]:
    """Validate targets (:func:`mtcontrol.targets.as_targets`) and compute their Gramians."""
    if targets and all(isinstance(t, PreparedTarget) for t in targets):
        return list(targets)
    return [PreparedTarget(A, B, C, gramian(A, B, C)) for A, B, C in as_targets(targets)]


def resolve_weights(weights, targets) -> np.ndarray:
    """Per-task weights ``w_i`` as an (M,) array.

    Parameters
    ----------
    weights : None, "relative" or (M,) array_like
        ``None``: all ones (the paper's objective).  ``"relative"``:
        ``w_i = 1 / ||Sigma_i^D||_H2^2``, so each term is a relative squared error and a
        target with a small norm is not ignored.  An array: positive finite weights.
    targets : sequence of PreparedTarget
    """
    M = len(targets)
    if weights is None:
        return np.ones(M)
    if isinstance(weights, str):
        if weights != "relative":
            raise InvalidInputError(
                f"weights must be None, 'relative' or an array, got {weights!r}")
        norms = np.array([t.h2_squared for t in targets])
        zero = np.flatnonzero(norms <= 0)
        if zero.size:
            raise InvalidInputError(f"weights='relative': target {zero[0]} has zero H2 norm")
        return 1.0 / norms
    w = np.asarray(weights, dtype=float)
    if w.shape != (M,):
        raise InvalidInputError(f"weights must have shape ({M},) (one per target), got {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w) | (w <= 0))
    if bad.size:
        raise InvalidInputError(
            f"weights[{bad[0]}] = {float(w[bad[0]])!r} is not a positive finite number")
    return w


def check_parameters(W, B, C, D, targets):
    """Validate controller parameters against prepared targets; return float64 copies."""
    W = np.asarray(W, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise InvalidInputError(f"W must be square, got shape {W.shape}")
    N = W.shape[0]
    m, p = targets[0].B.shape[1], targets[0].C.shape[0]
    M = len(targets)
    for name, arr, shape in (("B", B, (N, m)), ("C", C, (p, N)), ("D", D, (M, N))):
        if arr.shape != shape:
            raise InvalidInputError(
                f"{name} must have shape {shape} for these targets, got {arr.shape}")
    for name, arr in (("W", W), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(arr)):
            raise InvalidInputError(f"{name} has NaN or inf entries")
    if np.any((D < 0) | (D > 1)):  # D_i = sigmoid(z_i), the slopes of the softplus
        raise InvalidInputError(f"D must hold gains in [0, 1] (D = sigmoid(z)), got an entry "
                                f"{float(D[(D < 0) | (D > 1)][0])!r}")
    return W, B, C, D


def _task_terms(t: PreparedTarget, A_L, B, C):
    """H2 error of one task, its error estimate and the blocks that Theorem 2 needs."""
    e = h2_error(t.gramian, A_L, B, C, gradient=True)
    return e.value, e.error, *e.gradient


def _linearizations(W, D):
    N = W.shape[0]
    A_L = -np.eye(N)[None] + D[:, :, None] * W[None]
    for i, A in enumerate(A_L):
        eig = np.linalg.eigvals(A)
        worst = eig[np.argmax(eig.real)]
        if worst.real >= -HURWITZ_MARGIN:
            raise NotHurwitzError(
                f"linearization {i} (-I + D_{i} W) is not Hurwitz: eigenvalue {worst:.6g}; "
                "its H2 error is infinite"
            )
    return A_L


@dataclass(frozen=True)
class CostEvaluation:
    """The multi-task cost at one controller, from :func:`evaluate_cost`.

    Attributes
    ----------
    cost : float
        ``J = sum_i w_i ||Sigma_i^D - Sigma_i^L||_H2^2``.
    gradient : dict
        ``"W"`` (N, N), ``"B"`` (N, m), ``"C"`` (p, N), ``"D"`` (M, N) (Theorem 2).
    task_costs : (M,) ndarray
        The unweighted per-task H2 errors.
    task_accuracy : (M,) ndarray
        An estimate of the absolute error of each of ``task_costs``
        (:attr:`mtcontrol.h2.H2Error.error`): it grows with the conditioning of the
        task's Gramian equations and with the size of the terms the error is the
        difference of.
    """

    cost: float
    gradient: dict
    task_costs: np.ndarray
    task_accuracy: np.ndarray


def evaluate_cost(W, B, C, D, targets, *, weights=None) -> CostEvaluation:
    """Multi-task cost ``J`` (paper, equation 5), its gradient (Theorem 2) and the task errors.

    Parameters
    ----------
    W : (N, N) array_like
    B : (N, m) array_like
    C : (p, N) array_like
    D : (M, N) array_like
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence
        ``M`` targets (control.StateSpace, scipy.signal.StateSpace or (A, B, C)); state
        sizes may differ.
    weights : None, "relative" or (M,) array_like
        See :func:`resolve_weights`.  ``None`` is the paper's objective.

    Returns
    -------
    CostEvaluation

    Raises
    ------
    NotHurwitzError
        If some ``-I + D_i W`` is not Hurwitz.
    """
    targets = prepare_targets(targets)
    W, B, C, D = check_parameters(W, B, C, D, targets)
    w = resolve_weights(weights, targets)
    A_L = _linearizations(W, D)
    costs = np.empty(len(targets))
    accuracy = np.empty(len(targets))
    gW = np.zeros_like(W)
    gB = np.zeros_like(B)
    gC = np.zeros_like(C)
    gD = np.zeros_like(D)
    for i, t in enumerate(targets):
        costs[i], accuracy[i], G, dB, dC = _task_terms(t, A_L[i], B, C)
        gW += 2.0 * w[i] * D[i][:, None] * G
        gB += 2.0 * w[i] * dB
        gC += 2.0 * w[i] * dC
        gD[i] = 2.0 * w[i] * np.einsum("hl,hl->h", G, W)
    return CostEvaluation(float(w @ costs), {"W": gW, "B": gB, "C": gC, "D": gD}, costs,
                          accuracy)


def cost_and_gradient(W, B, C, D, targets, *, weights=None) -> tuple[float, dict]:
    """Multi-task cost ``J`` (paper, equation 5) and its gradient (Theorem 2).

    Parameters
    ----------
    W : (N, N) array_like
    B : (N, m) array_like
    C : (p, N) array_like
    D : (M, N) array_like
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence
        ``M`` targets; see :func:`evaluate_cost`.
    weights : None, "relative" or (M,) array_like
        See :func:`resolve_weights`.  ``None`` is the paper's objective.

    Returns
    -------
    J : float
    grads : dict
        ``"W"`` (N, N), ``"B"`` (N, m), ``"C"`` (p, N), ``"D"`` (M, N).

    Raises
    ------
    NotHurwitzError
        If some ``-I + D_i W`` is not Hurwitz.

    Examples
    --------
    >>> import numpy as np, mtcontrol
    >>> targets = mtcontrol.random_targets(2, n=2, seed=0)
    >>> J, grads = mtcontrol.cost_and_gradient(-np.eye(2), np.ones((2, 1)),
    ...                                        np.ones((1, 2)), np.full((2, 2), 0.5), targets)
    >>> sorted(grads)
    ['B', 'C', 'D', 'W']
    """
    result = evaluate_cost(W, B, C, D, targets, weights=weights)
    return result.cost, result.gradient


def task_costs(W, B, C, D, targets) -> np.ndarray:
    """Unweighted per-task H2 errors ``||Sigma_i^D - Sigma_i^L||_H2^2``, shape (M,).

    Parameters
    ----------
    W : (N, N) array_like
        Connectivity.
    B : (N, m) array_like
        Input matrix.
    C : (p, N) array_like
        Output matrix.
    D : (M, N) array_like
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence
        The ``M`` targets.

    Returns
    -------
    (M,) ndarray
    """
    return evaluate_cost(W, B, C, D, targets).task_costs
