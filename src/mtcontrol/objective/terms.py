"""What the objectives share: prepared targets, weights, solves.

What the objectives share: targets with their Gramians, task weights, the checks
of a controller's parameters, and the reference solve of one task's H2 error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..exceptions import InvalidInputError, NotHurwitzError
from ..h2 import Gramian, gramian, h2_error
from ..lti import hurwitz

__all__ = ["PreparedTarget", "is_prepared", "prepare_targets", "resolve_weights",
           "check_parameters", "task_terms", "linearizations", "CostEvaluation",
           "reference_cost"]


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


def is_prepared(targets) -> bool:
    """Whether the targets are prepared already.

    Whether ``targets`` are :class:`PreparedTarget` s already (then nothing is redone).
    """
    return bool(targets) and all(isinstance(t, PreparedTarget) for t in targets)


def prepare_targets(targets) -> list[PreparedTarget]:
    """The Gramians of validated targets.

    ``targets`` are what :func:`mtcontrol.as_targets` returns (the entry points validate
    them there, once) or :class:`PreparedTarget` s, returned as they are.
    """
    if is_prepared(targets):
        return list(targets)
    return [PreparedTarget(A, B, C, gramian(A, B, C)) for A, B, C in targets]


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
    """Validate controller parameters against prepared targets.

    Validate controller parameters against prepared targets; return float64 copies.
    """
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


def task_terms(t: PreparedTarget, A_L, B, C):
    """The H2 error of one task and what Theorem 2 needs.

    H2 error of one task, its error estimate and the blocks that Theorem 2 needs.
    """
    e = h2_error(t.gramian, A_L, B, C, gradient=True)
    return e.value, e.error, *e.gradient


def linearizations(W, D):
    N = W.shape[0]
    A_L = -np.eye(N)[None] + D[:, :, None] * W[None]
    for i, A in enumerate(A_L):
        eig = np.linalg.eigvals(A)
        worst = eig[np.argmax(eig.real)]
        if not hurwitz(worst.real):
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


def reference_cost(W, B, C, D, targets, weights) -> CostEvaluation:
    """The reference evaluation on prepared targets.

    The reference evaluation (:func:`task_terms`, one task at a time) of checked
    parameters (:func:`check_parameters`) on prepared targets with weights (M,).

    Raises
    ------
    NotHurwitzError
        If some ``-I + D_i W`` is not Hurwitz.
    """
    A_L = linearizations(W, D)
    costs = np.empty(len(targets))
    accuracy = np.empty(len(targets))
    gW = np.zeros_like(W)
    gB = np.zeros_like(B)
    gC = np.zeros_like(C)
    gD = np.zeros_like(D)
    for i, t in enumerate(targets):
        costs[i], accuracy[i], G, dB, dC = task_terms(t, A_L[i], B, C)
        gW += 2.0 * weights[i] * D[i][:, None] * G
        gB += 2.0 * weights[i] * dB
        gC += 2.0 * weights[i] * dC
        gD[i] = 2.0 * weights[i] * np.einsum("hl,hl->h", G, W)
    return CostEvaluation(float(weights @ costs), {"W": gW, "B": gB, "C": gC, "D": gD},
                          costs, accuracy)
