"""Theorem 5 of the paper: a lower bound on the L1 error ``J_1`` for ``N = 1``.

First-order SISO targets ``(a_i, b_i, c_i)`` with ``a_i < 0``, ``r_i = b_i c_i > 0`` and a
first-order controller; ``J_1`` is the sum of the L1 norms of the impulse-response
errors, evaluated in closed form by :func:`l1_error`.

Theorem 5 is a valid lower bound on the problem it relaxes (free poles ``x_i < 0``),
tight for ``M = 2`` except when ``r_l / r_j`` exceeds :data:`RHO_STAR` and ``A(j, l)``
is the smallest of its three terms; for the neural controller itself, whose poles
``-1 + D_i W`` all lie on one side of ``-1``, it is a lower bound and often strictly
below the infimum (see :class:`ScalarL1Bound`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw

from ..exceptions import InvalidInputError
from ..model.targets import as_targets

__all__ = ["LAMBERT_W", "RHO_STAR", "ScalarL1Bound", "scalar_l1_lower_bound", "l1_error",
           "L1Error"]


#: ``W_{-1}(-1/(2e))``, the Lambert W function on its lower branch (about -2.6783).
LAMBERT_W = float(lambertw(-1.0 / (2.0 * math.e), k=-1).real)

#: ``-2 W_{-1}(-1/(2e)) = e^{-(1 + W_{-1}(-1/(2e)))}`` (about 5.3566): the ratio
#: ``r_l / r_j`` beyond which the proof's stationary point leaves the domain for every
#: ``r`` in ``[r_j, r_l]``, so that ``A(j, l)`` is no longer attained (see :class:`ScalarL1Bound`).
RHO_STAR = -2.0 * LAMBERT_W


# ---------------------------------------------------------------------------------------
# Theorem 5 and the L1 error J_1 of a first-order controller
# ---------------------------------------------------------------------------------------

def _scalar_targets(targets):
    """``(a, r)`` arrays of first-order SISO targets with ``r = b c > 0``, validated."""
    targets = as_targets(targets)
    a, r = np.empty(len(targets)), np.empty(len(targets))
    for i, t in enumerate(targets):
        if (t.n, t.m, t.p) != (1, 1, 1):
            raise InvalidInputError(
                f"target {i}: Theorem 5 needs first-order SISO targets (n = m = p = 1); this "
                f"one has n={t.n}, m={t.m}, p={t.p}")
        a[i], r[i] = t.A[0, 0], t.B[0, 0] * t.C[0, 0]
        if not r[i] > 0:
            raise InvalidInputError(
                f"target {i}: r = b c = {r[i]:.6g} is not positive; Theorem 5 needs "
                "r_i = b_i c_i > 0 for every target")
    return a, r


def _A(j, l, a, r):
    """The paper's ``A(j, l) = r_j/a_j - (r_l/a_j) (ln(r_l/r_j) / W_{-1}(-1/2e) + 1)``."""
    return r[j] / a[j] - (r[l] / a[j]) * (math.log(r[l] / r[j]) / LAMBERT_W + 1.0)


@dataclass(frozen=True)
class ScalarL1Bound:
    """Theorem 5 evaluated on first-order SISO targets.

    Attributes
    ----------
    value : float
        The bound as printed, maximized over pairs:
        ``max_{j<l} min{A(j,l), -A(l,j), -r_j/a_j}`` with the targets sorted by ``r``.
    pair : (int, int) or None
        Indices ``(j, l)`` (into the given targets, ``r_j <= r_l``) that attain it;
        ``None`` when ``M = 1`` (an exact fit exists, the bound is 0).
    terms : (float, float, float)
        ``A(j,l)``, ``-A(l,j)``, ``-r_j/a_j`` at that pair.
    sharp_value : float
        The same with ``A(j,l)`` replaced by ``-r_j/a_j`` whenever
        ``r_l >= RHO_STAR r_j``, maximized over pairs.  It is ``>= value``, is the exact
        two-target optimum of the relaxed problem, and is a valid lower bound too.
    sharp_pair : (int, int) or None

    Notes
    -----
    ``A(j,l)`` is the value at ``r = r_l`` of the optimum over ``x_j``, which the proof's
    stationary point gives only while it lies in the domain, i.e. for
    ``r_l < RHO_STAR r_j`` (``RHO_STAR = -2 W_{-1}(-1/2e)``, about 5.357).  Beyond it the
    optimum is the limit ``x_j -> -inf``, ``-r_j/a_j``, while ``A(j,l)`` keeps
    decreasing (it reaches 0 at ``r_l/r_j = e^{-W}`` and is negative after).  So for
    ``M = 2`` the printed value is the optimum of the relaxed problem (free poles
    ``x_i < 0``) except when ``r_2/r_1 >= RHO_STAR`` and ``A(1,2)`` is the smallest of the
    three terms; where ``-A(2,1)`` is the smallest it stays exact beyond the threshold
    (``a = (-1, -10)``, ``r = (1, 6)``: 0.433102 both).  ``sharp_value`` is the optimum
    of the relaxed problem in every case.

    The neural controller cannot place its poles freely: ``x_i = -1 + D_i W`` with
    ``D_i`` in (0, 1), so all its poles lie in ``(-1, 0)`` or all below ``-1``.  Both
    values are lower bounds on its infimum of ``J_1``, but neither is its infimum in
    general: for ``a = (-0.396, -2.477)``, ``r = (0.214, 0.123)`` the printed (and
    sharp) value is 0.01887 and the infimum over the neural controller's poles is
    0.16434.
    """

    value: float
    pair: tuple | None
    terms: tuple
    sharp_value: float
    sharp_pair: tuple | None

    def __float__(self) -> float:
        return self.value


def scalar_l1_lower_bound(targets) -> ScalarL1Bound:
    """Theorem 5: a lower bound on ``inf J_1`` for ``N = 1``.

    Theorem 5: a lower bound on ``inf J_1`` for a first-order controller (``N = 1``).

    ``J_1 = sum_i ||Sigma_i^D - Sigma_i^L||_1`` (L1 norms of the impulse-response
    errors).  For targets ``(a_i, b_i, c_i)`` with ``a_i < 0`` and ``r_i = b_i c_i > 0``,
    sorted so that ``r_j <= r_l`` for ``j < l``, every pair gives
    ``inf J_1 >= min{A(j,l), -A(l,j), -r_j/a_j}`` (:func:`_A`, with
    ``W_{-1}(-1/(2e))`` = :data:`LAMBERT_W`); the bound returned is the largest over
    pairs, as the paper suggests.  It bounds the relaxed problem in which each task's
    pole is free, hence the neural controller too, but it is not the neural
    controller's infimum (see :class:`ScalarL1Bound`).

    Parameters
    ----------
    targets : sequence
        First-order SISO targets with ``b_i c_i > 0``.

    Returns
    -------
    ScalarL1Bound
        ``.value`` is the printed bound; ``.sharp_value`` its correction (see there).

    Raises
    ------
    ValueError
        If a target is not first-order SISO or has ``b c <= 0`` (it is named).
    """
    a, r = _scalar_targets(targets)
    order = np.argsort(r, kind="stable")
    best = (0.0, None, (0.0, 0.0, 0.0))
    sharp = (0.0, None)
    for jj in range(len(order)):
        for ll in range(jj + 1, len(order)):
            j, l = int(order[jj]), int(order[ll])
            terms = (_A(j, l, a, r), -_A(l, j, a, r), -r[j] / a[j])
            value = min(terms)
            if best[1] is None or value > best[0]:
                best = (value, (j, l), terms)
            first = terms[0] if r[l] < RHO_STAR * r[j] else terms[2]
            sharp_value = min(first, terms[1], terms[2])
            if sharp[1] is None or sharp_value > sharp[0]:
                sharp = (sharp_value, (j, l))
    return ScalarL1Bound(float(best[0]), best[1], tuple(float(v) for v in best[2]),
                         float(sharp[0]), sharp[1])


def _l1_terms(r_i, a_i, r, x):
    """``int_0^inf |r_i e^{a_i t} - r e^{x t}| dt`` in closed form, broadcasting.

    The difference of two exponentials changes sign at most once, at
    ``t* = ln(r / r_i) / (a_i - x)``; with ``F(t)`` its integral from 0, the L1 norm is
    ``|F(t*)| + |F(inf) - F(t*)|`` when ``0 < t* < inf`` and ``|F(inf)|`` otherwise.
    ``x >= 0`` (with ``r != 0``) gives ``inf``.
    """
    r_i, a_i, r, x = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (r_i, a_i, r, x)))
    out = np.full(r_i.shape, np.inf)
    stable = x < 0
    zero_r = (r == 0)
    out[zero_r] = r_i[zero_r] / -a_i[zero_r]
    ok = stable & ~zero_r
    ri, ai, rr, xx = r_i[ok], a_i[ok], r[ok], x[ok]
    F_inf = ri / -ai - rr / -xx
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.log(rr / ri) / (ai - xx)
    cross = (rr > 0) & (ai != xx) & np.isfinite(t_star) & (t_star > 0)
    ts = np.where(cross, t_star, 0.0)
    F_star = (ri / -ai) * -np.expm1(ai * ts) - (rr / -xx) * -np.expm1(xx * ts)
    out[ok] = np.where(cross, np.abs(F_star) + np.abs(F_inf - F_star), np.abs(F_inf))
    return out


@dataclass(frozen=True)
class L1Error:
    """The L1 error ``J_1`` of a first-order controller (:func:`l1_error`).

    Attributes
    ----------
    value : float
        ``J_1 = sum_i int_0^inf |r_i e^{a_i t} - r e^{x_i t}| dt``.
    terms : (M,) ndarray
        Its terms, one per task (``inf`` where ``x_i >= 0`` and ``r != 0``).
    """

    value: float
    terms: np.ndarray


def l1_error(targets, r=None, x=None) -> L1Error:
    """The L1 error ``J_1`` of a first-order controller, per task and summed.

    ``J_1 = sum_i int_0^inf |r_i e^{a_i t} - r e^{x_i t}| dt``.

    Parameters
    ----------
    targets : sequence or FitResult
        First-order SISO targets (``r_i = b_i c_i > 0``, :func:`scalar_l1_lower_bound`'s
        class); or a :class:`mtcontrol.FitResult` with ``N = 1`` fitted to such targets,
        whose ``r = B C`` and poles ``x_i = -1 + D_i W`` are used.
    r : float, optional
        ``B C`` of the controller.
    x : (M,) array_like, optional
        Its pole for each task, ``x_i = -1 + D_i W`` (any negative values: the relaxed
        problem of Theorem 5).

    Returns
    -------
    L1Error
        ``value`` (``J_1``) and its per-task ``terms``.
    """
    if hasattr(targets, "controller") and hasattr(targets, "targets"):
        if r is not None or x is not None:
            raise InvalidInputError("give either a FitResult or targets with r and x, not both")
        result = targets
        c = result.controller
        if c.N != 1:
            raise InvalidInputError(
                f"l1_error needs a first-order controller (N = 1), got N = {c.N}")
        targets = result.targets
        r = float(c.B[0, 0] * c.C[0, 0])
        x = -1.0 + np.asarray(result.D, dtype=float)[:, 0] * c.W[0, 0]
    a, r_i = _scalar_targets(targets)
    if r is None or x is None:
        raise InvalidInputError("l1_error needs the controller's r = B C and its poles x")
    r = float(r)
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if x.shape != a.shape:
        raise InvalidInputError(f"x must have one pole per target, shape {a.shape}, got {x.shape}")
    if not (math.isfinite(r) and np.all(np.isfinite(x))):
        raise InvalidInputError("r and x must be finite")
    terms = _l1_terms(r_i, a, r, x)
    return L1Error(float(np.sum(terms)), terms)
