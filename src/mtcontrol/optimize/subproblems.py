"""The trust-region subproblem ``min g.p + p.H p / 2`` subject to ``|p| <= delta``.

Problem-agnostic (nothing here imports from the package): the exact solution on an
eigendecomposition (:func:`eigen_steps`, batched, for small problems and the
hard case); More and Sorensen's iteration (:func:`more_sorensen_step`) on any
factorization of ``H + sigma I`` that says whether it is positive definite --
:class:`DenseFactor` (Cholesky), :class:`SpectralFactor` (a model ``diag(lam) + V
diag(c) V^T`` in the eigenbasis of its last finite-difference Hessian) and
:class:`ArrowFactor` (an arrow plus rank-one terms), the last two through the Woodbury
formula and Haynsworth's inertia formula (:class:`_LowRankFactor`); and Steihaug's
truncated conjugate gradients (:func:`steihaug_step`), which need only products with
``H``.  The models that feed them are in :mod:`mtcontrol.optimize.models`.
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf
from scipy.linalg.lapack import dpotrs as potrs
from scipy.linalg.lapack import dsytrf as sytrf
from scipy.linalg.lapack import dsytrs as sytrs
from scipy.linalg.lapack import dtrtrs as trtrs

__all__ = ["eigen_steps", "cholesky_step", "dense_steps", "ArrowFactor", "DenseFactor",
           "SpectralFactor", "more_sorensen_step", "steihaug_step", "CG_MAXITER",
           "CHOLESKY_MIN_PARAMS", "ShiftedFactor"]

#: Conjugate-gradient iterations per subproblem at most (Steihaug's method).
CG_MAXITER = 200


def eigen_steps(ev, Q, gt, delta):
    """Solve ``min g.p + p.H p / 2`` subject to ``|p| <= delta``, for each run.

    Takes the eigendecomposition ``H = Q diag(ev) Q^T`` (``np.linalg.eigh``) and
    ``gt = Q^T g``, so that several radii can be tried on one decomposition.  Exact
    solution: the Newton
    step if ``H`` is positive definite and the step fits, else ``p(s) = -(H + s I)^-1 g``
    on the boundary, with ``s > max(0, -ev_min)`` found by the safeguarded Newton
    iteration of More and Sorensen on ``1/delta - 1/|p(s)|``; in the "hard case" (``g``
    nearly orthogonal to the lowest eigenvector) the lowest eigenvector is added to
    reach the boundary.

    Returns
    -------
    p : (R, P) ndarray
    predicted : (R,) ndarray
        The model decrease ``-(g.p + p.H p / 2) >= 0``.
    """
    scale = np.abs(ev).max(axis=1) + 1e-300
    lo = np.maximum(0.0, -ev[:, 0]) + 1e-12 * scale
    gq2 = gt * gt
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        newton = ev[:, 0] > 1e-12 * scale
        newton &= np.sqrt(np.sum(gq2 / np.where(newton[:, None], ev, 1.0) ** 2, axis=1)) <= delta
        sig = np.where(newton, 0.0, lo)
        a, b = lo.copy(), np.sqrt(np.sum(gq2, axis=1)) / delta + scale
        for _ in range(30):
            inv = 1.0 / (ev + sig[:, None])
            t = gq2 * inv * inv
            norm2 = np.sum(t, axis=1)
            norm = np.sqrt(norm2)
            done = newton | (np.abs(norm - delta) <= 1e-3 * delta)
            if done.all():
                break
            big = norm > delta
            a = np.where(big, sig, a)
            b = np.where(big, b, sig)
            trial = sig + (norm - delta) * norm2 / (delta * np.sum(t * inv, axis=1))
            trial = np.where(np.isfinite(trial) & (trial > a) & (trial < b), trial, 0.5 * (a + b))
            sig = np.where(done, sig, trial)
        pt = -gt / (ev + sig[:, None])
    pt = np.where(np.isfinite(pt), pt, 0.0)
    # Hard case: even at the smallest admissible shift the step is inside the region.
    short = (~newton) & (ev[:, 0] < 0)
    norm = np.linalg.norm(pt, axis=1)
    hard = short & (norm < 0.999 * delta)
    if hard.any():
        pt[hard, 0] += np.sqrt(np.maximum(delta[hard] ** 2 - norm[hard] ** 2, 0.0))
    p = np.einsum("rpq,rq->rp", Q, pt)
    predicted = -(np.einsum("rq,rq->r", gt, pt) + 0.5 * np.einsum("rq,rq,rq->r", ev, pt, pt))
    return p, predicted


#: From this many parameters on, :func:`batch_trust_region` solves its subproblems by
#: Cholesky factorizations, one run at a time; below, by one batched eigendecomposition
#: (cheaper for small matrices, where the per-call overhead dominates).
CHOLESKY_MIN_PARAMS = 30


def cholesky_step(H, g, delta, sigma0=0.0, rtol=1e-2, maxit=12):
    """One run's trust-region step by Cholesky factorizations.

    One run's trust-region step on a dense ``H`` by Cholesky factorizations
    (:func:`more_sorensen_step`).

    Returns ``(p, predicted, sigma)``, or ``None`` where the iteration does not settle
    (the hard case, where ``g`` is nearly orthogonal to the lowest eigenvector), for
    which the caller falls back to the eigendecomposition.
    """
    return more_sorensen_step(DenseFactor(H), g, delta, sigma0, rtol, maxit)


def dense_steps(Hs, gs, delta, shift, idx):
    """Trust-region steps for a batch of dense models.

    Trust-region steps for the rows of ``Hs``, ``gs`` (runs ``idx``), radii ``delta``.

    By :func:`cholesky_step` from ``CHOLESKY_MIN_PARAMS`` parameters on
    (warm-started from, and updating, the shifts ``shift[idx]``); by one batched
    eigendecomposition (:func:`eigen_steps`) below that and for the runs where
    the Cholesky iteration does not settle.
    """
    R, P = gs.shape
    pt, predicted = np.empty((R, P)), np.empty(R)
    hard = []
    for r in range(R):
        out = (cholesky_step(Hs[r], gs[r], delta[r], shift[idx[r]])
               if P >= CHOLESKY_MIN_PARAMS else None)
        if out is None:
            hard.append(r)
        else:
            pt[r], predicted[r], shift[idx[r]] = out
    if hard:
        ev, Q = np.linalg.eigh(Hs[hard])
        gq = np.einsum("rpq,rp->rq", Q, gs[hard])
        pt[hard], predicted[hard] = eigen_steps(ev, Q, gq, delta[hard])
    return pt, predicted


def _capacitance(U, c, AU):
    """Bunch-Kaufman factorization (LAPACK ``sytrf``) of the Woodbury capacitance
    ``diag(1/c) + U^T A^-1 U`` (``AU = A^-1 U``) and its number of positive eigenvalues
    (Sylvester's law of inertia: those of its block-diagonal factor), or ``None`` where
    it is numerically singular.  (A factorization instead of an eigendecomposition: 15 and 11
    times cheaper at 50 and 100 terms, 12 us against 178 us and 60 us against 636 us.)"""
    cap = U.T @ AU
    cap[np.diag_indices_from(cap)] += 1.0 / c
    ldu, ipiv, info = sytrf(cap, lower=1)
    if info != 0:
        return None
    d, e = ldu.diagonal(), ldu.diagonal(-1)
    pair = np.flatnonzero(ipiv < 0)[::2]       # the 2 x 2 blocks start here (lower form)
    single = np.ones(d.size, dtype=bool)
    single[pair] = single[pair + 1] = False
    det = d[pair] * d[pair + 1] - e[pair] ** 2
    scale = 1.0 + np.abs(d).max()
    # A 2 x 2 block's smaller |eigenvalue| is about |det| / (its norm).
    block_norm = np.abs(d[pair]) + np.abs(d[pair + 1]) + 2.0 * np.abs(e[pair])
    if (np.any(np.abs(d[single]) <= 1e-14 * scale)
            or np.any(np.abs(det) <= 1e-14 * scale * block_norm)):
        return None
    trace = d[pair] + d[pair + 1]
    pos = int(np.sum(d[single] > 0) + np.sum(det < 0) + 2 * np.sum((det > 0) & (trace > 0)))
    return (ldu, ipiv), pos


def _shifted(lam, sigma):
    """``lam + sigma``, or ``None`` where some entry is numerically zero (a singular
    shifted diagonal, treated by the callers as not positive definite)."""
    w = lam + sigma
    return None if np.any(np.abs(w) <= 1e-14 * (1.0 + np.abs(lam))) else w


def _unit_weights(U, c):
    """``U diag(c) U^T`` as ``U' diag(sign(c)) U'^T``, ``U' = U |c|^(1/2)``: with unit
    weights the capacitance ``diag(1/c) + U^T A^-1 U`` has no entries of very different
    sizes to cancel (SR1 weights range over 1e-3..1e8, and the capacitance of the
    plain form came out numerically singular in a third of the factorizations)."""
    return U * np.sqrt(np.abs(c)), np.sign(c)


@runtime_checkable
class ShiftedFactor(Protocol):
    """The interface of a model ``H`` to the subproblem solvers.

    What :func:`more_sorensen_step` and :func:`steihaug_step` use:
    :class:`DenseFactor`, :class:`SpectralFactor` and :class:`ArrowFactor` keep ``H`` in
    their own form and factorize its shifts ``H + sigma I``; the subproblem solvers
    need no more of them than this.
    """

    def diagonal(self) -> np.ndarray:
        """The diagonal of ``H``."""

    def norm_bound(self) -> float:
        """An upper bound on every ``|eigenvalue|`` of ``H``."""

    def times(self, v) -> np.ndarray:
        """``H v``."""

    def factor(self, sigma) -> bool:
        """Factorize ``H + sigma I``; whether it is positive definite."""

    def solve(self, r) -> np.ndarray:
        """``(H + sigma I)^-1 r`` with the last factorization."""

    def inverse_quadratic(self, p) -> float:
        """``p^T (H + sigma I)^-1 p`` with the last factorization."""


class _LowRankFactor:
    """Factorizations of ``H + sigma I`` for ``H = A + U diag(c) U^T``, given those of
    ``A + sigma I`` (a subclass's ``_factor_base`` and ``_solve_base``): the
    Sherman-Morrison-Woodbury formula with the ``k x k`` capacitance
    ``diag(1/c) + U^T (A + sigma I)^-1 U`` (:func:`_capacitance`), and Haynsworth's
    inertia formula ``neg(H + sigma I) = neg(A + sigma I) + pos(capacitance) - pos(c)``
    for the definiteness test."""

    def _terms_diagonal(self):
        return (self.U * self.U) @ self.c

    def _terms_norm(self):
        # |u c u^T|_2 = |c| |u|^2 bounds each term's eigenvalues.
        return np.abs(self.c) @ np.einsum("pj,pj->j", self.U, self.U)

    def _plus_terms(self, out, v):
        """``out + U diag(c) U^T v``."""
        return out + self.U @ (self.c * (self.U.T @ v)) if self.c.size else out

    def factor(self, sigma):
        """Factorize ``H + sigma I``; returns whether it is positive definite."""
        neg = self._factor_base(sigma)
        if neg is None:
            return False   # singular: treated as not positive definite (bisected away)
        if self.c.size:
            AU = self._solve_base(self.U)
            cap = _capacitance(self.U, self.c, AU)
            if cap is None:
                return False
            self.AU, self.cap = AU, cap[0]
            neg += cap[1] - int(np.sum(self.c > 0))
        return neg == 0

    def solve(self, r):
        """``(H + sigma I)^-1 r`` at the factorized shift."""
        x = self._solve_base(r)
        if self.c.size:
            x = x - self.AU @ sytrs(*self.cap, self.U.T @ x, lower=1)[0]
        return x

    def inverse_quadratic(self, p):
        """``p^T (H + sigma I)^-1 p`` at the factorized shift."""
        return p @ self.solve(p)


class ArrowFactor(_LowRankFactor):
    """An arrow plus low-rank ``H`` and its factorizations.

    ``H = A + U diag(c) U^T``, ``A`` an arrow, and factorizations of ``H + sigma I``.

    ``A`` (``ss``, ``bs``, ``bb``: ``A_ss``, ``A_is``, ``A_ii``) is diagonalized block by
    block once, ``A_ii = Q_i diag(lam_i) Q_i^T``, so that for any shift the blocks
    invert for free and the Schur complement ``S = A_ss + sigma I - sum_i F_i^T diag(1 /
    (lam_i + sigma)) F_i`` (``F_i = Q_i^T A_is``) costs one product; ``neg(A + sigma I)``
    is the number of negative ``lam_i + sigma`` plus that of ``S``.  The SR1 terms are
    handled by :class:`_LowRankFactor`.
    """

    def __init__(self, ss, bs, bb, U, c):
        self.ss, self.bs, self.bb = ss, bs, bb
        self.U, self.c = _unit_weights(U, c)
        self.lam, self.Q = np.linalg.eigh(bb)                       # (M, b), (M, b, b)
        self.F = np.swapaxes(self.Q, 1, 2) @ bs                     # (M, b, s)
        self.s, (self.nb, self.b) = ss.shape[0], bb.shape[:2]

    def diagonal(self):
        """The diagonal of ``H``."""
        d_b = np.einsum("iaa->ia", self.bb).ravel()
        return np.concatenate([self.ss.diagonal(), d_b]) + self._terms_diagonal()

    def norm_bound(self):
        """An upper bound on every ``|eigenvalue|`` of ``H``.

        ``||A||_inf + sum_j |c_j|
        |u_j|^2``.
        """
        rows_s = np.abs(self.ss).sum(axis=1) + np.abs(self.bs).sum(axis=(0, 1))
        rows_b = np.abs(self.bs).sum(axis=2) + np.abs(self.bb).sum(axis=2)
        return max(rows_s.max(initial=0.0), rows_b.max(initial=0.0)) + self._terms_norm()

    def times(self, v):
        """``H v`` for one vector."""
        vs, vb = v[:self.s], v[self.s:].reshape(self.nb, self.b)
        out = np.concatenate([self.ss @ vs + self.bs.reshape(-1, self.s).T @ vb.ravel(),
                              (self.bs @ vs + (self.bb @ vb[:, :, None])[..., 0]).ravel()])
        return self._plus_terms(out, v)

    def _factor_base(self, sigma):
        w = _shifted(self.lam, sigma)
        if w is None:
            return None
        self.w = w
        F = self.F.reshape(-1, self.s)
        S = self.ss - (F / w.reshape(-1, 1)).T @ F
        S[np.diag_indices(self.s)] += sigma
        L, info = potrf(S, lower=1, clean=1)
        neg = int(np.sum(w < 0))
        if info == 0:
            self.S_solve = lambda r, L=L: potrs(L, r, lower=1)[0]
        else:
            ev, V = np.linalg.eigh(S)
            if np.any(np.abs(ev) <= 1e-14 * (1.0 + np.abs(ev).max())):
                return None
            neg += int(np.sum(ev < 0))
            self.S_solve = lambda r, ev=ev, V=V: V @ ((V.T @ r) / (ev[:, None] if r.ndim > 1
                                                                  else ev))
        return neg

    def _solve_base(self, r):
        """``(A + sigma I)^-1 r`` for ``r`` (P,) or (P, n), at the factorized shift."""
        vec = r.ndim == 1
        r = r[:, None] if vec else r
        n = r.shape[1]
        rs, rb = r[:self.s], r[self.s:].reshape(self.nb, self.b, n)
        tb = np.swapaxes(self.Q, 1, 2) @ rb / self.w[:, :, None]        # in the eigenbases
        xs = self.S_solve(rs - self.F.reshape(-1, self.s).T @ tb.reshape(-1, n))
        xb = self.Q @ (tb - (self.F @ xs) / self.w[:, :, None])
        out = np.concatenate([xs, xb.reshape(-1, n)])
        return out[:, 0] if vec else out


class SpectralFactor(_LowRankFactor):
    """A model in the eigenbasis of its Hessian, and its factorizations.

    ``H = diag(lam) + V diag(c) V^T`` -- a model in the eigenbasis of its last
    finite-difference Hessian, plus the SR1 terms since then -- and factorizations of
    ``H + sigma I``: the diagonal part inverts for free at any shift, so a factorization
    costs ``P k^2 + k^3 / 3`` flops for ``k`` terms instead of a dense ``P^3 / 3``.
    """

    def __init__(self, lam, V, c):
        self.lam = lam
        self.U, self.c = _unit_weights(V, c)

    def diagonal(self):
        """The diagonal of ``H``."""
        return self.lam + self._terms_diagonal()

    def norm_bound(self):
        """``max |lam| + sum_j |c_j| |v_j|^2``, an upper bound on every ``|eigenvalue|``."""
        return np.abs(self.lam).max() + self._terms_norm()

    def times(self, v):
        """``H v``."""
        return self._plus_terms(self.lam * v, v)

    def _factor_base(self, sigma):
        self.w = _shifted(self.lam, sigma)
        return None if self.w is None else int(np.sum(self.w < 0))

    def _solve_base(self, r):
        return r / (self.w if r.ndim == 1 else self.w[:, None])


class DenseFactor:
    """A dense symmetric ``H`` with the interface of ArrowFactor.

    A dense symmetric ``H`` with the interface of :class:`ArrowFactor`, for
    :func:`more_sorensen_step`: one Cholesky factorization of ``H + sigma I`` per shift.
    """

    def __init__(self, H):
        self.H, self.base = H, H.diagonal().copy()
        # Fortran order: LAPACK's own, so that each factorization copies it plainly
        # instead of transposing it (a third of a Cholesky's time at 160 parameters).
        self.shifted = np.array(H, order="F")
        self.shifted_diagonal = np.einsum("ii->i", self.shifted)  # a writable view

    def diagonal(self):
        """The diagonal of ``H``."""
        return self.base

    def norm_bound(self):
        """``||H||_1``, an upper bound on every ``|eigenvalue|`` of ``H``."""
        return np.abs(self.H).sum(axis=0).max()

    def times(self, v):
        """``H v``."""
        return self.H @ v

    def factor(self, sigma):
        """Factorize ``H + sigma I``; returns whether it is positive definite."""
        self.shifted_diagonal[:] = self.base + sigma
        # (Without clean, the upper triangle of L is left as it was: the solves below
        # read only the lower one.)
        self.L, info = potrf(self.shifted, lower=1, clean=0)
        return info == 0

    def solve(self, r):
        """``(H + sigma I)^-1 r`` at the factorized shift."""
        return potrs(self.L, r, lower=1)[0]

    def inverse_quadratic(self, p):
        """``p^T (H + sigma I)^-1 p = |L^-1 p|^2`` at the factorized shift."""
        q = trtrs(self.L, p, lower=1)[0]
        return q @ q


def more_sorensen_step(H, g, delta, sigma0=0.0, rtol=1e-2, maxit=16):
    """One run's trust-region step by More and Sorensen's iteration (1983).

    Solves ``min g.p + p.H p / 2`` subject to ``|p| <= delta``: the Newton step where
    ``H`` is positive definite and the step fits, else a shift ``sigma`` with
    ``| |p(sigma)| - delta | <= rtol delta`` by safeguarded Newton steps on
    ``1/delta - 1/|p(sigma)|``, bracketed by More and Sorensen's bounds and started from
    ``sigma0`` (the previous iteration's shift).  ``H`` brings its own factorization of
    ``H + sigma I``: on the arrow structure (:class:`ArrowFactor`) or dense
    (:class:`DenseFactor`, a few Cholesky factorizations: several times cheaper than an
    eigendecomposition for 30-100 parameters).

    Parameters
    ----------
    H : ArrowFactor or DenseFactor
    g : (P,) ndarray
    delta : float
    sigma0 : float
        Starting shift (the previous iteration's).
    rtol : float
    maxit : int

    Returns
    -------
    tuple or None
        ``(p, predicted, sigma)``, or ``None`` where the iteration does not settle (the
        hard case), for which the caller falls back to another solver (Steihaug's method
        on the arrow, an eigendecomposition when dense).
    """
    gnorm = math.sqrt(g @ g)
    hnorm = H.norm_bound()
    lo = max(0.0, -H.diagonal().min(), gnorm / delta - hnorm)
    hi = gnorm / delta + hnorm
    sigma = min(max(sigma0, lo), hi)

    def bisect(lo, hi):
        return max(math.sqrt(lo * hi), lo + 0.01 * (hi - lo))

    for _ in range(maxit):
        if not H.factor(sigma):  # not positive definite: the shift is below -lambda_min
            lo = sigma
            sigma = bisect(lo, hi)
            continue
        p = -H.solve(g)
        pnorm = math.sqrt(p @ p)
        if (sigma == 0.0 and pnorm <= delta) or abs(pnorm - delta) <= rtol * delta:
            return p, -(g @ p + 0.5 * p @ H.times(p)), sigma
        if pnorm < delta:
            hi = sigma
        else:
            lo = sigma
        trial = sigma + (pnorm * pnorm / H.inverse_quadratic(p)) * (pnorm - delta) / delta
        if not lo < trial < hi:
            trial = bisect(lo, hi)
        if hi - lo <= 1e-14 * max(hi, 1.0):
            break
        sigma = trial
    return None


def steihaug_step(matvec, g, delta, *, maxiter=CG_MAXITER):
    """One run's approximate trust-region step by Steihaug's truncated CG.

    Conjugate gradients on ``H p = -g`` from ``p = 0``, stopped at the boundary
    ``|p| = delta`` (or along a direction of negative curvature, to the boundary), at a
    relative residual ``min(0.5, sqrt|g|)`` (Nocedal and Wright, Algorithm 7.2), or after
    ``maxiter`` iterations.  Only products ``matvec(v) = H v`` are used.  The step's
    model decrease is at least the Cauchy point's.

    Returns
    -------
    p : (P,) ndarray
    predicted : float
        ``-(g.p + p.H p / 2)``.
    """
    p = np.zeros_like(g)
    r = g.copy()
    d = -r
    rr = r @ r
    tol = min(0.5, math.sqrt(math.sqrt(rr))) * math.sqrt(rr)

    def to_boundary(p, d):
        pd, dd, pp = p @ d, d @ d, p @ p
        return p + ((-pd + math.sqrt(max(pd * pd + dd * (delta * delta - pp), 0.0))) / dd) * d

    for _ in range(maxiter):
        if math.sqrt(rr) <= tol:
            break
        Hd = matvec(d)
        dHd = d @ Hd
        if dHd <= 0:
            p = to_boundary(p, d)
            break
        alpha = rr / dHd
        if math.sqrt((p + alpha * d) @ (p + alpha * d)) >= delta:
            p = to_boundary(p, d)
            break
        p = p + alpha * d
        r = r + alpha * Hd
        rr_new = r @ r
        d = -r + (rr_new / rr) * d
        rr = rr_new
    return p, -(g @ p + 0.5 * p @ matvec(p))
