"""The four benchmark plants of the paper's Figure 2 example and their LQG controllers.

The plants (paper eq. 21, parameters from Astrom & Murray, *Feedback Systems*) are
second-order single-input single-output systems ``x' = A x + B u``, ``y = C x``:

``aircraft``
    Roll dynamics ``J theta'' = r u``: ``A = [[0, 1], [0, 0]]``, ``B = [0, r/J]``,
    ``C = [1, 0]``.  The paper prints ``A = 0`` and ``C = [0, 1]``, which is neither
    stabilizable nor detectable (no LQR exists); the double integrator is the model of
    the cited source.
``pendulum``
    Inverted pendulum ``A = [[0, 1], [m g l / J_t, 0]]``, ``B = [0, 1/J_t]``,
    ``C = [1, 0]`` with ``J_t = J_p + m l^2``.
``pendulum_friction``
    The same with friction: ``A[1, 1] = -gamma / J_t``.  The paper prints
    ``+gamma / J_t``, which would inject energy; friction dissipates it.
``bicycle``
    ``A = [[0, 1], [M g h / J_b, 0]]``, ``B = [D_b v0 / (b J_b), M v0^2 h / (b J_b)]``,
    ``C = [1, 0]``; the paper's ``m`` and ``J`` in this row are the table's ``M`` and
    ``J_b``, and its ``D`` (the bicycle's inertia product) is ``D_b`` here, so that
    ``D`` keeps its one meaning in this package: the gains.

The desired controllers of the example are "LQRs with identity cost matrices".  A
controller that is interconnected with the plant through its output must be dynamic,
so we use the observer-based LQG controller
``(A - B K - L C, L, -K)``: ``K`` the LQR gain with state weight ``I`` and input
weight ``1``, ``L`` the Kalman gain with identity process noise on every state and
unit measurement noise.  Its input is the plant output and its output the plant input.
"""

from __future__ import annotations

import control
import numpy as np

from .exceptions import InvalidInputError

__all__ = ["PARAMETERS", "PLANT_NAMES", "benchmark_plants", "benchmark_controllers",
           "lqg_controller"]

#: The parameters as printed in the paper (``g = 9.8`` m/s^2).
PARAMETERS = {
    "g": 9.8,
    # pendulum and aircraft
    "J_p": 0.006, "m": 0.2, "l": 0.3, "gamma": 0.01, "J": 0.0475, "r": 25.0,
    # bicycle
    "D_b": 4.8, "v0": 2.5, "M": 8.0, "h": 1.0, "b": 1.2, "J_b": 8.0,
}

#: Plant names in the order of the paper's figure.
PLANT_NAMES = ("aircraft", "pendulum", "pendulum_friction", "bicycle")


def _ss(A, B, C, name):
    return control.ss(np.array(A, dtype=float), np.array(B, dtype=float).reshape(-1, 1),
                      np.array(C, dtype=float).reshape(1, -1), [[0.0]], name=name)


def benchmark_plants(parameters=None) -> dict:
    """The four plants of the Figure 2 example (misprints fixed, see the module docstring).

    Parameters
    ----------
    parameters : dict, optional
        Overrides of :data:`PARAMETERS` (same keys).

    Returns
    -------
    dict
        ``{"aircraft", "pendulum", "pendulum_friction", "bicycle"}`` -> SISO
        ``control.StateSpace`` with two states, ``y = x_1`` (the angle), ``D = 0``.
    """
    p = dict(PARAMETERS)
    if parameters:
        unknown = sorted(set(parameters) - set(PARAMETERS))
        if unknown:
            raise InvalidInputError(
                f"unknown plant parameter(s) {unknown}; known: {sorted(PARAMETERS)}")
        p.update({k: float(v) for k, v in parameters.items()})
    g = p["g"]
    J_t = p["J_p"] + p["m"] * p["l"] ** 2
    return {
        "aircraft": _ss([[0, 1], [0, 0]], [0, p["r"] / p["J"]], [1, 0], "aircraft"),
        "pendulum": _ss([[0, 1], [p["m"] * g * p["l"] / J_t, 0]], [0, 1 / J_t], [1, 0],
                        "pendulum"),
        "pendulum_friction": _ss([[0, 1], [p["m"] * g * p["l"] / J_t, -p["gamma"] / J_t]],
                                 [0, 1 / J_t], [1, 0], "pendulum_friction"),
        "bicycle": _ss([[0, 1], [p["M"] * g * p["h"] / p["J_b"], 0]],
                       [p["D_b"] * p["v0"] / (p["b"] * p["J_b"]),
                        p["M"] * p["v0"] ** 2 * p["h"] / (p["b"] * p["J_b"])],
                       [1, 0], "bicycle"),
    }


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


def benchmark_controllers(plants=None) -> dict:
    """The LQG controller (:func:`lqg_controller`, identity weights) of every plant.

    Parameters
    ----------
    plants : dict, optional
        Name -> plant; default :func:`benchmark_plants`.

    Returns
    -------
    dict
        Same keys, ``control.StateSpace`` controllers (the targets of the fit).
    """
    plants = benchmark_plants() if plants is None else plants
    return {name: lqg_controller(P, name=f"lqg_{name}") for name, P in plants.items()}
