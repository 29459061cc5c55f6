"""Theorem 4: a lower bound on the peak impulse-response error ``J_2``.

Theorem 4 of the paper: a lower bound on the peak impulse-response error
``J_2``, and ``J_2`` of a controller.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..exceptions import InvalidInputError
from ..lti import is_hurwitz, peak_norm
from ..model.controller import NeuralController
from ..model.targets import as_targets

__all__ = ["impulse_lower_bound", "impulse_peak_error", "PeakError"]


def impulse_lower_bound(targets) -> float:
    """Theorem 4: ``min J_2 >= sqrt(sum_i ||C_i B_i - mean_j C_j B_j||_F^2 / min(p, m))``.

    ``J_2 = sum_i sup_t ||g_i^D(t) - g_i^L(t)||_2``; the bound compares the impulse
    responses at ``t = 0`` only, where every linearization gives the same ``C B``.

    Parameters
    ----------
    targets : sequence
        Stable, strictly proper targets.

    Returns
    -------
    float
    """
    targets = as_targets(targets)
    G0 = np.array([t.C @ t.B for t in targets])
    spread = float(np.sum((G0 - G0.mean(axis=0)) ** 2))
    return math.sqrt(spread / min(targets[0].p, targets[0].m))


def _controller_and_gains(result_or_W, B, C, D, targets):
    """``(W, B, C, D, targets)`` from a FitResult-like object or explicit arrays."""
    if hasattr(result_or_W, "controller") and hasattr(result_or_W, "targets"):
        if any(v is not None for v in (B, C, D, targets)):
            raise InvalidInputError(
                "give either a FitResult or explicit W, B, C, D, targets, not both")
        c = result_or_W.controller
        D = np.asarray(result_or_W.D, dtype=float)
        return c.W, c.B, c.C, D, as_targets(result_or_W.targets)
    if any(v is None for v in (B, C, D, targets)):
        raise InvalidInputError("without a FitResult, W, B, C, D and targets are all needed")
    targets = as_targets(targets)
    ctrl = NeuralController(result_or_W, B, C)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape != (len(targets), ctrl.N):
        raise InvalidInputError(
            f"D must have shape ({len(targets)}, {ctrl.N}) (one row per target), "
            f"got {D.shape}")
    if (ctrl.m, ctrl.p) != (targets[0].m, targets[0].p):
        raise InvalidInputError(f"the controller has {ctrl.m} inputs and {ctrl.p} outputs, the "
                         f"targets {targets[0].m} and {targets[0].p}")
    return ctrl.W, ctrl.B, ctrl.C, D, targets


@dataclass(frozen=True)
class PeakError:
    """The peak impulse-response error ``J_2`` of a controller.

    Attributes
    ----------
    value : float
        ``J_2 = sum_i sup_t ||g_i^D(t) - g_i^L(t)||_2``; ``inf`` if some ``-I + D_i W``
        is not Hurwitz.
    sups : (M,) ndarray
        The per-task suprema.
    times : (M,) ndarray
        Where they occur (``nan`` for an unstable linearization).
    """

    value: float
    sups: np.ndarray
    times: np.ndarray


def impulse_peak_error(result_or_W, B=None, C=None, D=None, targets=None) -> PeakError:
    """The peak impulse-response error ``J_2`` of a controller.

    ``J_2 = sum_i sup_{t >= 0} ||g_i^D(t) - g_i^L(t)||_2``.

    ``g_i^D(t) = C_i e^{A_i t} B_i`` and ``g_i^L(t) = C e^{(-I + D_i W) t} B`` are the
    impulse responses of target ``i`` and of the controller's linearization ``i``;
    ``||.||_2`` is the induced 2-norm (largest singular value).  Each supremum is taken
    on an exact-exponential grid adapted to the modes of the error system, then
    refined around the largest local maxima (:func:`mtcontrol.lti.peak_norm`).

    Parameters
    ----------
    result_or_W : FitResult or (N, N) array_like
        A :class:`mtcontrol.FitResult` (its controller, gains and targets are used), or
        the connectivity ``W`` with ``B``, ``C``, ``D`` and ``targets`` given.
    B, C : array_like, optional
    D : (M, N) array_like, optional
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence, optional

    Returns
    -------
    PeakError
        ``value`` (``J_2``), the per-task ``sups`` and their ``times``.
    """
    W, B, C, D, targets = _controller_and_gains(result_or_W, B, C, D, targets)
    N = W.shape[0]
    sups, times = np.empty(len(targets)), np.empty(len(targets))
    for i, t in enumerate(targets):
        A_L = -np.eye(N) + D[i][:, None] * W
        if not is_hurwitz(A_L):
            sups[i], times[i] = math.inf, math.nan
            continue
        A_err = scipy.linalg.block_diag(t.A, A_L)
        B_err = np.vstack([t.B, B])
        C_err = np.hstack([t.C, -C])
        sups[i], times[i] = peak_norm(A_err, B_err, C_err)
    return PeakError(float(np.sum(sups)), sups, times)
