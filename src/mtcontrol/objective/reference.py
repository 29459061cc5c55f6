"""The multi-task H2 objective and its gradient.

The multi-task H2 objective (paper, equation 5) and its gradient (Theorem 2).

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

import numpy as np

from ..model.targets import as_targets
from .terms import (
    CostEvaluation,
    check_parameters,
    is_prepared,
    prepare_targets,
    reference_cost,
    resolve_weights,
)

__all__ = ["cost_and_gradient", "evaluate_cost", "task_costs"]


def evaluate_cost(W, B, C, D, targets, *, weights=None) -> CostEvaluation:
    """The multi-task cost, its gradient and the task errors.

    Multi-task cost ``J`` (paper, equation 5), its gradient (Theorem 2) and the task errors.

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
    targets = prepare_targets(targets if is_prepared(targets) else as_targets(targets))
    W, B, C, D = check_parameters(W, B, C, D, targets)
    return reference_cost(W, B, C, D, targets, resolve_weights(weights, targets))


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
