"""Squared H2 norms and H2 errors that hold on every realization.

An H2 error is a difference of large terms computed from Gramians, and Lyapunov and
Sylvester solves are only normwise backward stable: on a realization whose entries span
many orders of magnitude (a network rescaled by ``2^20``, or one whose optimizer drifted
along its diagonal gauge) they lose every digit.  Here each realization is first
balanced by a diagonal similarity of powers of 2 (:func:`balancing_exponents`, exact),
every Gramian block is refined with residuals in double-double (:mod:`mtcontrol._dd`)
and the traces and their difference are formed in double-double: :func:`h2_squared`,
:func:`gramian`, :func:`h2_error`.  Nothing here is specific to the paper.

The first solve of each block is LAPACK's Bartels-Stewart (through SciPy) by default;
``solver="slycot"`` makes it SLICOT's (``sb03md`` on the same Schur form, ``sb04md``),
with the optional extra ``mtcontrol[slycot]``.  The refinement that follows is the
same, and so is the accuracy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.linalg.lapack import dtrsyl as _trsyl

from ._dd import Accumulator, two_sum
from .exceptions import InvalidInputError, MissingDependencyError

try:  # SLICOT, the optional extra mtcontrol[slycot]
    import slycot
except ImportError:  # pragma: no cover - depends on the installation
    slycot = None

__all__ = ["h2_squared", "balancing_exponents", "scale_realization",
           "Gramian", "gramian", "H2Error", "h2_error", "SOLVERS"]

#: The first solves of :func:`gramian` and :func:`h2_error` (module docstring).
SOLVERS = ("scipy", "slycot")

_EPS = np.finfo(float).eps


def h2_squared(A, B, C, *, solver="scipy") -> float:
    """The squared H2 norm of ``(A, B, C)``, accurate on any realization.

    ``||(A, B, C)||_H2^2 = tr(C P C^T)`` for a Hurwitz ``A`` (no validation: for
    internal realizations), accurate to about 1e-14 relative (:func:`gramian`).
    """
    return gramian(A, B, C, solver=solver).h2


def _check_solver(solver):
    if solver not in SOLVERS:
        raise InvalidInputError(f"solver must be one of {SOLVERS}, got {solver!r}")
    if solver == "slycot" and slycot is None:
        raise MissingDependencyError("solver='slycot' needs Slycot: pip install "
                                     "'mtcontrol[slycot]'")
    return solver


# -- well-scaled realizations -----------------------------------------------------------
#: Newton iterations of the balancing (each minimizes a convex quadratic model; a few
#: suffice from the log-magnitude start) and the accuracy they stop at: the exponents
#: are rounded to integers, and a stopping test on the (gauge-invariant) step keeps
#: the iteration equivariant, so a coarse minimizer suffices.
_BALANCE_ITERATIONS = 60
_BALANCE_TOL = 1e-3


def _balancing_log_scale(a, b, c, tol=_BALANCE_TOL):
    """The minimizer ``t`` of ``F(t) = sum_ij a_ij e^{2 (t_j - t_i)} + sum_i b_i e^{-2 t_i}
    + sum_j c_j e^{2 t_j}`` (nonnegative weights, batched over leading dimensions), to
    ``tol``.

    ``F`` is convex: damped Newton (steps of at most 2 in ``t``, i.e. a factor ``e^2``
    in a scale) from the log-magnitude balance of :func:`_log_balance`, its Hessian a
    weighted graph Laplacian plus the diagonal of the input and output terms.  The
    diagonal of ``a`` does not depend on ``t`` and is ignored; a state without inputs or
    without outputs leaves ``F`` flat along its own ``t`` beyond the couplings, and a
    tiny ridge keeps that ``t`` where it is.
    """
    n = a.shape[-1]
    off = 1.0 - np.eye(n)
    # A common factor changes no minimizer; it keeps the sums below overflow.
    top = np.maximum(np.maximum((a * off).max(axis=(-2, -1), initial=0.0),
                                np.maximum(b.max(axis=-1, initial=0.0),
                                           c.max(axis=-1, initial=0.0))), 1e-300)
    a, b, c = a * off / top[..., None, None], b / top[..., None], c / top[..., None]
    diag = (..., np.arange(n), np.arange(n))
    t = _log_balance(a, b, c, diag)
    with np.errstate(over="ignore", under="ignore", invalid="ignore", divide="ignore"):
        for _ in range(_BALANCE_ITERATIONS):
            e = np.exp(2.0 * t)
            u = a * e[..., None, :] / e[..., :, None]
            beta, gamma = b / e, c * e
            rows, cols = u.sum(axis=-1), u.sum(axis=-2)
            hess = -2.0 * (u + np.swapaxes(u, -1, -2))
            curv = 2.0 * (rows + cols + beta + gamma)
            hess[diag] += curv + 1e-12 * curv.max(axis=-1, keepdims=True) + 1e-300
            step = np.linalg.solve(hess, (cols - rows - beta + gamma)[..., None])[..., 0]
            step[~np.isfinite(step)] = 0.0
            big = np.abs(step).max(axis=-1, keepdims=True)
            t -= step * np.minimum(1.0, 2.0 / np.maximum(big, 1e-300))
            if big.max() < tol:
                break
    return np.clip(t, -300.0, 300.0)


def _log_balance(a, b, c, diag):
    """The start of the Newton iteration: ``t`` that makes the magnitudes of the nonzero
    entries equal in the least-squares sense of their logarithms (``log|A_ij| + t_j -
    t_i``, ``log|B_i| - t_i``, ``log|C_j| + t_j``), a linear solve with a graph
    Laplacian.  It moves with any rescaling exactly, and lands within a few Newton steps
    of the minimizer however badly the realization is scaled."""
    with np.errstate(divide="ignore"):
        la, lb, lc = (np.where(x > 0, 0.5 * np.log(np.where(x > 0, x, 1.0)), 0.0)
                      for x in (a, b, c))
    ma, mb, mc = (a > 0).astype(float), (b > 0).astype(float), (c > 0).astype(float)
    sym = ma + np.swapaxes(ma, -1, -2)
    lap = -sym
    deg = sym.sum(axis=-1) + mb + mc
    lap[diag] += deg + 1e-12 * np.maximum(deg.max(axis=-1, keepdims=True), 1.0)
    rhs = (np.sum(ma * la, axis=-1) - np.sum(ma * la, axis=-2)) + mb * lb - mc * lc
    return np.linalg.solve(lap, rhs[..., None])[..., 0]


def _balancing_weights(A, B, C):
    A, B, C = (np.asarray(X, dtype=float) for X in (A, B, C))
    n = A.shape[-1]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2], C.shape[:-2])
    return (np.broadcast_to(A * A, lead + (n, n)),
            np.broadcast_to(np.sum(B * B, axis=-1), lead + (n,)),
            np.broadcast_to(np.sum(C * C, axis=-2), lead + (n,)))


def balancing_exponents(A, B, C) -> np.ndarray:
    """Exponents of the power-of-2 similarity that balances a system.

    Integer exponents ``e`` of the diagonal similarity ``T = diag(2^e)`` that
    balances ``(A, B, C)``; leading dimensions are a batch.

    ``T`` minimizes the Frobenius norm of the realization ``(T^-1 A T, T^-1 B, C T)``,
    ``F(t) = sum_{i != j} A_ij^2 e^{2 (t_j - t_i)} + sum_i |B_i|^2 e^{-2 t_i} +
    sum_j |C_j|^2 e^{2 t_j}`` (``t = e ln 2``; the inputs and outputs keep their
    scale), a convex function of ``t`` (Osborne's balancing, extended to the input
    and output matrices, minimized by Newton's method).  Its minimizer moves with
    any diagonal rescaling of the realization, so the balanced realization does not
    depend on the coordinates it was given in: powers of 2 change no digit, and the
    Gramian solves of the balanced realization are as accurate in every gauge.
    Lyapunov and Sylvester solves are normwise backward stable, which is not enough
    for a realization whose entries span many orders of magnitude (a network rescaled
    by ``2^20``, or one whose optimizer drifted along its diagonal similarity); in the
    balanced one normwise is close to entrywise.

    Parameters
    ----------
    A : (..., n, n) array_like
        Only its off-diagonal entries matter (the diagonal is invariant).
    B : (..., n, m) array_like
    C : (..., p, n) array_like

    Returns
    -------
    (..., n) ndarray of int
    """
    t = _balancing_log_scale(*_balancing_weights(A, B, C))
    return np.rint(t / np.log(2.0)).astype(int)


def scale_realization(A, B, C, e):
    """``(T^-1 A T, T^-1 B, C T)`` for ``T = diag(2^e)`` (exact: powers of 2)."""
    e = np.asarray(e)
    return (np.ldexp(A, e[..., None, :] - e[..., :, None]), np.ldexp(B, -e[..., :, None]),
            np.ldexp(C, e[..., None, :]))


# -- accurate squared H2 norms and H2 errors --------------------------------------------
_EPS2 = _EPS * _EPS

#: Iterative-refinement steps of a Gramian solve (each with a double-double residual).
_REFINEMENTS = 3


class _Schur:
    """A real Schur form ``A = U T U^T``, kept for repeated Sylvester solves."""

    def __init__(self, A):
        self.A = A
        self.T, self.U = scipy.linalg.schur(A, output="real")


def _solve(left: _Schur, right: _Schur, Q, *, left_t=False, right_t=False):
    """``X`` with ``op(A) X + X op(B) = Q`` (``op`` the transpose where asked) from the
    Schur forms of ``A`` and ``B``: Bartels-Stewart with the decompositions done once
    (LAPACK ``trsyl`` on ``op(T) Y + Y op(S) = U^T Q V``, ``X = U Y V^T``)."""
    F = left.U.T @ Q @ right.U
    Y, scale, info = _trsyl(left.T, right.T, F, trana="T" if left_t else "N",
                            tranb="T" if right_t else "N")
    if info < 0:  # pragma: no cover - an argument error of the LAPACK call
        raise ValueError(f"trsyl argument {-info} is invalid")
    return left.U @ (Y / scale) @ right.U.T


def _first_solve(left: _Schur, right: _Schur, Q, solver):
    """``X`` with ``A X + X B^T = Q``: :func:`_solve`, or SLICOT's solvers (a Lyapunov
    equation on the Schur form already computed)."""
    if solver == "scipy":
        return _solve(left, right, Q, right_t=True)
    if left is right:   # SLICOT solves op(A)^T X + X op(A) = scale Q; op(A) = A^T here
        X, scale = slycot.sb03md57(left.T.copy(), left.U.copy(), Q.copy(), dico="C",
                                   fact="F", trana="T")[2:4]
        return X / scale
    return slycot.sb04md(Q.shape[0], Q.shape[1], left.A.copy(), right.A.T.copy(), Q.copy())


def _refined_sylvester(left: _Schur, right: _Schur, Q, solver="scipy"):
    """``X`` with ``A X + X B^T = Q`` as a double-double pair, and the size of the last
    correction relative to ``X`` (an estimate of what is left of the error).

    ``Q`` is a double-double pair (the products that form it are kept exactly).  The
    first solve is Bartels-Stewart (:func:`_solve`); each refinement solves for the
    residual ``Q - A X - X B^T``, formed without rounding error (:mod:`mtcontrol._dd`),
    so the solution gains the digits that the working precision would lose to the
    conditioning of the equation (Higham, "Accuracy and Stability of Numerical
    Algorithms", sec. 12.1, with a residual in twice the precision).
    """
    A, Bt = left.A, right.A.T
    hi = _first_solve(left, right, Q[0] + Q[1], solver)
    lo = np.zeros_like(hi)
    size = max(float(np.max(np.abs(hi), initial=0.0)), 1e-300)
    last = np.inf
    for _ in range(_REFINEMENTS):
        R = Accumulator(hi.shape)
        R.add(Q[0])
        R.add_small(Q[1])
        R.add_matmul(A, hi, -1.0)
        R.add_matmul(hi, Bt, -1.0)
        R.add_small(A @ lo + lo @ Bt, -1.0)
        r_hi, r_lo = R.value()
        corr = _solve(left, right, r_hi + r_lo, right_t=True)
        hi, e = two_sum(hi, corr)
        lo = lo + e
        rel = float(np.max(np.abs(corr), initial=0.0)) / size
        if not np.isfinite(rel) or rel >= last:  # not converging: keep what we have
            break
        last = rel
        if rel <= 4 * _EPS2:
            break
    return (hi, lo), last


def _outer_dd(L, R, sign=1.0):
    """``sign * L @ R^T`` as a double-double pair."""
    acc = Accumulator((L.shape[0], R.shape[0]))
    acc.add_matmul(L, R.T, sign)
    return acc.value()


def _trace_dd(L, X, R):
    """``tr(L X R^T)`` in double-double for float64 ``L``, ``R`` and a pair ``X``."""
    Y = Accumulator((L.shape[0], X[0].shape[1]))
    Y.add_matmul(L, X[0])
    Y.add_small(L @ X[1])
    y_hi, y_lo = Y.value()
    acc = Accumulator((1, 1))
    acc.add_matmul(y_hi.reshape(1, -1), R.reshape(-1, 1))
    acc.add_small(np.sum(y_lo * R))
    hi, lo = acc.value()
    return float(hi[0, 0]), float(lo[0, 0])


@dataclass(frozen=True)
class Gramian:
    """The refined controllability Gramian of a fixed system.

    The controllability Gramian of a fixed system, refined, and its squared H2 norm.

    Attributes
    ----------
    A, B, C : ndarray
        The balanced realization (:func:`balancing_exponents`) the Gramian belongs to.
    P : (ndarray, ndarray)
        ``A P + P A^T + B B^T = 0`` as a double-double pair ``(hi, lo)``.
    h2 : float
        ``tr(C P C^T)``.
    h2_dd : (float, float)
        The same in double-double.
    error : float
        An estimate of the absolute error of ``h2``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P: tuple
    h2: float
    h2_dd: tuple
    error: float
    schur: _Schur


def gramian(A, B, C, *, solver="scipy") -> Gramian:
    """The :class:`Gramian` of ``(A, B, C)``.

    :class:`Gramian` of ``(A, B, C)`` (Hurwitz ``A``), on its balanced realization.

    Parameters
    ----------
    A : (n, n) array_like
    B : (n, m) array_like
    C : (p, n) array_like
    solver : {"scipy", "slycot"}
        The first solve (module docstring).

    Returns
    -------
    Gramian
    """
    solver = _check_solver(solver)
    A, B, C = scale_realization(*(np.asarray(X, dtype=float) for X in (A, B, C)),
                                balancing_exponents(A, B, C))
    schur = _Schur(A)
    P, last = _refined_sylvester(schur, schur, _outer_dd(B, B, -1.0), solver)
    P = ((P[0] + P[0].T) / 2, (P[1] + P[1].T) / 2)
    h2 = _trace_dd(C, P, C)
    value = float(h2[0] + h2[1])
    error = (last * float(np.max(np.abs(P[0]), initial=0.0)) * np.sum(C * C)
             + 4 * _EPS2 * abs(value) + _EPS * abs(value))
    return Gramian(A, B, C, P, value, h2, float(error), schur)


@dataclass(frozen=True)
class H2Error:
    """``||Sigma_1 - Sigma_2||_H2^2`` and what it was computed from (:func:`h2_error`).

    Attributes
    ----------
    value : float
        The squared H2 norm of the error system, ``h2_1 - 2 S12 + S22``.
    error : float
        An estimate of the absolute error of ``value`` (refinement residue and the
        final rounding; it grows with the conditioning of the Gramian equations).
    scale : float
        ``h2_1 + 2 |S12| + S22``, the size of the terms whose difference is ``value``.
    gradient : tuple or None
        ``(G, dB, dC)`` of Theorem 2 for the second system, in the coordinates it was
        given in: ``dJ/dA_2 = 2 G``, ``dJ/dB_2 = 2 dB``, ``dJ/dC_2 = 2 dC``.
    """

    value: float
    error: float
    scale: float
    gradient: tuple | None = None


def h2_error(first, A2, B2, C2, *, gradient=False, solver="scipy") -> H2Error:
    """The squared H2 norm of ``Sigma_1 - Sigma_2``, accurate on any realization.

    With the error system ``A_e = blkdiag(A_1, A_2)``, ``B_e = [B_1; B_2]``,
    ``C_e = [C_1, -C_2]`` its Gramian splits into the blocks ``P11`` (of ``Sigma_1``
    alone, ``first``), ``P12`` (Sylvester) and ``P22`` (Lyapunov), and
    ``||Sigma_1 - Sigma_2||^2 = tr(C_1 P11 C_1^T) - 2 tr(C_1 P12 C_2^T) +
    tr(C_2 P22 C_2^T)``.  A small error is the difference of large terms, and each
    Gramian block carries the conditioning of its equation, so: both systems are
    balanced by a power-of-2 diagonal similarity (:func:`balancing_exponents`), every
    block is refined with double-double residuals (:func:`_refined_sylvester`) and the
    traces and their difference are formed in double-double.  The result is invariant
    under diagonal rescalings of either realization and carries an error estimate.

    Parameters
    ----------
    first : Gramian or (A_1, B_1, C_1)
        The first system (a target), with its Gramian if already computed.
    A2 : (N, N) array_like
        Hurwitz.
    B2 : (N, m) array_like
    C2 : (p, N) array_like
    gradient : bool
        Also return the Theorem 2 blocks for ``(A2, B2, C2)``.
    solver : {"scipy", "slycot"}
        The first solves (module docstring).

    Returns
    -------
    H2Error
    """
    solver = _check_solver(solver)
    if not isinstance(first, Gramian):
        first = gramian(*first, solver=solver)
    A2, B2, C2 = (np.asarray(X, dtype=float) for X in (A2, B2, C2))
    e = balancing_exponents(A2, B2, C2)
    A2, B2, C2 = scale_realization(A2, B2, C2, e)
    B1, C1 = first.B, first.C
    S1, S2 = first.schur, _Schur(A2)
    P12, last12 = _refined_sylvester(S1, S2, _outer_dd(B1, B2, -1.0), solver)
    P22, last22 = _refined_sylvester(S2, S2, _outer_dd(B2, B2, -1.0), solver)
    P22 = ((P22[0] + P22[0].T) / 2, (P22[1] + P22[1].T) / 2)
    S12 = _trace_dd(C1, P12, C2)
    S22 = _trace_dd(C2, P22, C2)
    acc = Accumulator(())
    for part, sign in ((first.h2_dd, 1.0), (S12, -2.0), (S22, 1.0)):
        acc.add(np.float64(part[0]), sign)
        acc.add_small(np.float64(part[1]), sign)
    hi, lo = acc.value()
    value = float(hi + lo)
    scale = first.h2 + 2 * abs(float(S12[0])) + abs(float(S22[0]))
    c1, c2 = np.sqrt(np.sum(C1 * C1)), np.sqrt(np.sum(C2 * C2))
    error = (first.error + 2 * c1 * c2 * last12 * np.max(np.abs(P12[0]), initial=0.0)
             + c2 * c2 * last22 * np.max(np.abs(P22[0]), initial=0.0)
             + 4 * _EPS2 * scale + _EPS * abs(value))
    blocks = None
    if gradient:
        P12f, P22f = P12[0] + P12[1], P22[0] + P22[1]
        Q12 = _solve(S1, S2, C1.T @ C2, left_t=True)
        Q22 = _solve(S2, S2, -C2.T @ C2, left_t=True)
        G = Q12.T @ P12f + Q22 @ P22f
        dB = Q12.T @ B1 + Q22 @ B2
        dC = C2 @ P22f - C1 @ P12f
        # Back to the given coordinates: A2' = T^-1 A2 T, B2' = T^-1 B2, C2' = C2 T.
        blocks = (np.ldexp(G, e[None, :] - e[:, None]), np.ldexp(dB, -e[:, None]),
                  np.ldexp(dC, e[None, :]))
    return H2Error(value, float(error), float(scale), blocks)


