"""The activation function of the neural controller and its derivative.

The paper's (smooth) ReLU is the softplus ``phi(s) = log(1 + e^s)``; its
derivative is the logistic sigmoid ``phi_d(s) = 1 / (1 + e^-s)``, whose values
fill the diagonal of ``D`` in the linearization ``-I + D W``.  Both are applied
elementwise and evaluated in overflow-free forms.
"""

from __future__ import annotations

import numpy as np
from scipy.special import expit
from scipy.special import logit as _logit

__all__ = ["softplus", "sigmoid", "logit", "softplus_inverse", "softplus_increment"]


def softplus(s) -> np.ndarray:
    """``phi(s) = log(1 + exp(s))``, elementwise, without overflow.

    Parameters
    ----------
    s : float or array_like
        Pre-activations.

    Returns
    -------
    ndarray
        Same shape as ``s``.
    """
    return np.logaddexp(0.0, np.asarray(s, dtype=float))


def sigmoid(s) -> np.ndarray:
    """``phi_d(s) = 1 / (1 + exp(-s))``, the derivative of :func:`softplus`.

    Parameters
    ----------
    s : float or array_like
        Pre-activations.

    Returns
    -------
    ndarray
        Same shape as ``s``.
    """
    return expit(np.asarray(s, dtype=float))


def logit(p) -> np.ndarray:
    """Inverse of :func:`sigmoid`: ``log(p / (1 - p))`` for ``p`` in (0, 1).

    Parameters
    ----------
    p : float or array_like
        Values in (0, 1).

    Returns
    -------
    ndarray
        Same shape as ``p``.
    """
    return _logit(np.asarray(p, dtype=float))


def softplus_inverse(y) -> np.ndarray:
    """Inverse of :func:`softplus` for ``y > 0``: ``y + log(1 - exp(-y))``.

    Parameters
    ----------
    y : float or array_like
        Positive values.

    Returns
    -------
    ndarray
        Same shape as ``y``.
    """
    y = np.asarray(y, dtype=float)
    return y + np.log(-np.expm1(-y))


def softplus_increment(z, s, sig_z, phi_z) -> np.ndarray:
    """``softplus(z + s) - softplus(z)`` without cancellation for small ``s``:
    ``log1p(sigmoid(z) expm1(s))``; the plain difference where ``|s| > 1``.

    Parameters
    ----------
    z, s : ndarray
        The base point and the increment.
    sig_z, phi_z : ndarray
        ``sigmoid(z)`` and ``softplus(z)``, computed once by the caller.

    Returns
    -------
    ndarray
    """
    small = np.abs(s) <= 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        accurate = np.log1p(sig_z * np.expm1(np.where(small, s, 0.0)))
    return np.where(small, accurate, softplus(z + s) - phi_z)
