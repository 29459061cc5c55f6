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


def softplus_increment(z, s, sigmoid_z=None, softplus_z=None) -> np.ndarray:
    """``phi(z + s) - phi(z)`` without cancellation for small ``s``.

    ``log1p(sigmoid(z) expm1(s))`` where ``|s| <= 1``, the plain difference elsewhere.

    Parameters
    ----------
    z : array_like
        Pre-activations.
    s : array_like
        Increments, broadcasting with ``z``.
    sigmoid_z, softplus_z : array_like, optional
        ``sigmoid(z)`` and ``softplus(z)``, if known (an integrator calls this with one
        ``z`` many times).

    Returns
    -------
    ndarray
    """
    z, s = np.asarray(z, dtype=float), np.asarray(s, dtype=float)
    sig_z = sigmoid(z) if sigmoid_z is None else sigmoid_z
    phi_z = softplus(z) if softplus_z is None else softplus_z
    small = np.abs(s) <= 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        accurate = np.log1p(sig_z * np.expm1(np.where(small, s, 0.0)))
    return np.where(small, accurate, softplus(z + s) - phi_z)
