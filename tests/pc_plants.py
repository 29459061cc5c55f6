"""Shared by the tests of issue 23 (mtcontrol as a python-control citizen): the plants
of the issue and their LQG controllers written the python-control way (output
``+K x_hat``, for ``control.feedback(P, K)`` with its default ``sign=-1``)."""

import control
import numpy as np

MOTOR = control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0)
SPRING = control.ss([[0, 1], [-2, -0.4]], [[0], [1]], [[1, 0]], 0)
DOUBLE = control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0)


def python_control_lqg(P):
    """LQG the python-control way: ``lqr(P, I, 1)``, ``lqe(A, I, C, I, 0.01)``."""
    K, _, _ = control.lqr(P, np.eye(2), 1)
    L, _, _ = control.lqe(P.A, np.eye(2), P.C, np.eye(2), 0.01)
    return control.ss(P.A - P.B @ K - L @ P.C, L, K, 0)
