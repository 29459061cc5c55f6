"""The observer-based (LQG) controller of a plant.

The observer-based (LQG) output-feedback controller of a plant: the desired
controllers of the examples.
"""

from __future__ import annotations

import control
import numpy as np

from ..exceptions import InvalidInputError

__all__ = ["lqg_controller"]


def _uncontrollable_mode(A, B, tol=1e-9):
    """An eigenvalue with Re >= 0 that fails the PBH rank test for ``(A, B)``, or None."""
    n = A.shape[0]
    for lam in np.linalg.eigvals(A):
        if lam.real < -tol:
            continue
        M = np.hstack([lam * np.eye(n) - A, B])
        s = np.linalg.svd(M, compute_uv=False)
        if s[-1] <= tol * max(1.0, s[0]):
            return lam
    return None


def lqg_controller(plant, *, Q=None, R=None, process_noise=None, measurement_noise=None,
                   name=None) -> control.StateSpace:
    """The observer-based (LQG) output-feedback controller of a plant.

    ``K`` minimizes ``int x^T Q x + u^T R u`` (LQR) and ``L`` is the Kalman gain for
    process noise of covariance ``process_noise`` entering every state (``G = I``) and
    measurement noise of covariance ``measurement_noise``.  The controller is
    ``x_K' = (A - B K - L C) x_K + L y``, ``u = -K x_K``: its input is the plant output
    ``y`` and its output the plant input ``u``.

    Parameters
    ----------
    plant : control.StateSpace
        Continuous-time, strictly proper.
    Q, R, process_noise, measurement_noise : array_like, optional
        Default identity matrices (the paper's "identity cost matrices").
    name : str, optional
        Name of the returned system (default ``"lqg_<plant name>"``).

    Returns
    -------
    control.StateSpace
        ``(A - B K - L C, L, -K, 0)``, with as many states as the plant.

    Raises
    ------
    ValueError
        If the plant is discrete time, not strictly proper, not stabilizable or not
        detectable (the message names the plant and the offending mode).
    """
    if not isinstance(plant, control.StateSpace):
        raise InvalidInputError(f"plant must be a control.StateSpace, got {type(plant).__name__}")
    label = f"plant {plant.name!r}"
    if not plant.isctime():
        raise InvalidInputError(
            f"{label} is discrete time (dt={plant.dt}); LQG needs continuous time")
    A, B, C = (np.asarray(M, dtype=float) for M in (plant.A, plant.B, plant.C))
    if np.any(np.asarray(plant.D) != 0):
        raise InvalidInputError(f"{label} has a nonzero feedthrough D; the loop needs a strictly "
                         "proper plant")
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    Q = np.eye(n) if Q is None else np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.eye(m) if R is None else np.atleast_2d(np.asarray(R, dtype=float))
    V = np.eye(n) if process_noise is None else np.atleast_2d(np.asarray(process_noise, float))
    Wn = np.eye(p) if measurement_noise is None else np.atleast_2d(
        np.asarray(measurement_noise, float))
    for key, arr, k in (("Q", Q, n), ("R", R, m), ("process_noise", V, n),
                        ("measurement_noise", Wn, p)):
        if arr.shape != (k, k):
            raise InvalidInputError(f"{label}: {key} must have shape ({k}, {k}), got {arr.shape}")
    lam = _uncontrollable_mode(A, B)
    if lam is not None:
        raise InvalidInputError(f"{label} is not stabilizable: mode {lam:.6g} cannot be moved "
                         "by the input, so no LQR gain exists")
    lam = _uncontrollable_mode(A.T, C.T)
    if lam is not None:
        raise InvalidInputError(f"{label} is not detectable: mode {lam:.6g} is not seen by the "
                         "output, so no Kalman gain exists")
    K, _, _ = control.lqr(A, B, Q, R)
    # The Kalman gain is the LQR gain of the dual system (A^T, C^T) with weights (V, W).
    L = control.lqr(A.T, C.T, V, Wn)[0].T
    A_K = A - B @ K - L @ C
    return control.ss(A_K, L, -K, np.zeros((m, p)),
                      name=name or f"lqg_{plant.name}")
