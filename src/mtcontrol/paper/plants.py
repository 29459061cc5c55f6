"""The paper's benchmark plants and their LQG controllers.

The four benchmark plants of the paper's Figure 2 example and their LQG controllers.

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

from ..exceptions import InvalidInputError
from ..model.lqg import lqg_controller

__all__ = ["PARAMETERS", "PLANT_NAMES", "benchmark_plants", "benchmark_controllers"]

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
    """The four plants of the Figure 2 example.

    The four plants of the Figure 2 example (misprints fixed, see the module docstring).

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


def benchmark_controllers(plants=None) -> dict:
    """The LQG controller of every benchmark plant.

    The LQG controller (:func:`lqg_controller`, identity weights) of every plant.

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
