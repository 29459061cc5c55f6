"""Independent high-precision references for the H2 numerics (mpmath; tests only).

Every float64 entry is converted exactly to an mpmath number, and the Gramian blocks of
the error system are solved in the eigenbases of their coefficient matrices at ``dps``
significant digits (50 digits leave about 30 for eigenvector matrices with condition
numbers up to 1e10): nothing is shared with :mod:`mtcontrol.lti`.
"""

from __future__ import annotations

import mpmath as mp
import numpy as np


def _mat(X):
    X = np.atleast_2d(np.asarray(X, dtype=float))
    return mp.matrix([[mp.mpf(float(v)) for v in row] for row in X])


def _sylvester(A, Bt, Q):
    """Solve ``A X + X Bt = Q``: with ``A = V diag(l) V^-1`` and ``Bt = U diag(u) U^-1``,
    ``X = V Y U^-1`` where ``Y_ij = (V^-1 Q U)_ij / (l_i + u_j)``."""
    lam, V = mp.eig(A)
    mu, U = mp.eig(Bt)
    Y = mp.inverse(V) * Q * U
    for i in range(Y.rows):
        for j in range(Y.cols):
            Y[i, j] /= lam[i] + mu[j]
    X = V * Y * mp.inverse(U)
    return mp.matrix([[mp.re(X[i, j]) for j in range(X.cols)] for i in range(X.rows)])


def _trace(X):
    return mp.fsum(X[i, i] for i in range(X.rows))


def h2_error(A1, B1, C1, A2, B2, C2, dps=50) -> float:
    """``||(A1, B1, C1) - (A2, B2, C2)||_H2^2`` from block Gramians at ``dps`` digits."""
    with mp.workdps(dps):
        A1, B1, C1, A2, B2, C2 = map(_mat, (A1, B1, C1, A2, B2, C2))
        P11 = _sylvester(A1, A1.T, -(B1 * B1.T))
        P12 = _sylvester(A1, A2.T, -(B1 * B2.T))
        P22 = _sylvester(A2, A2.T, -(B2 * B2.T))
        J = _trace(C1 * P11 * C1.T) - 2 * _trace(C1 * P12 * C2.T) + _trace(C2 * P22 * C2.T)
        return float(J)


def h2_squared(A, B, C, dps=50) -> float:
    """``||(A, B, C)||_H2^2`` at ``dps`` digits."""
    with mp.workdps(dps):
        A, B, C = map(_mat, (A, B, C))
        return float(_trace(C * _sylvester(A, A.T, -(B * B.T)) * C.T))
