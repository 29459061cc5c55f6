"""Trust-region models and subproblems for Hessians with an arrow structure.

Problem-agnostic, like :mod:`mtcontrol.optimize` (which uses it): nothing here imports
from the package.  An :class:`Arrow` says that the first ``shared`` parameters are
coupled to all others while the rest form ``(P - shared) / block`` consecutive blocks of
``block`` parameters each, coupled only to the shared ones and to themselves -- the
Hessian of a sum of terms ``f_i(shared, block_i)``::

    H = [[H_ss,  H_s1, ..., H_sM],
         [H_1s,  H_11,          ],
         [ ...,        ...,     ],
         [H_Ms,             H_MM]]

(for a multi-task fit: ``W``, ``B``, ``C`` shared, one block of pre-activations per
task).  :class:`ArrowModel` keeps the blocks of the last finite-difference Hessian
(built in ``s + b`` gradients instead of ``P`` by :func:`arrow_fd_hessian`: the
``j``-th coordinate of every block is perturbed at once) and the symmetric rank-one
terms since then as a low-rank ``U diag(c) U^T`` -- the dense SR1 model exactly, in
memory ``s^2 + M b s + M b^2 + rank P`` per run instead of ``P^2`` -- and solves the
trust-region subproblem either by More and Sorensen's iteration on structured
factorizations (:class:`ArrowFactor`: block eigendecompositions, a Schur complement
on the shared block, Woodbury for the rank-one terms and Haynsworth's inertia formula;
:func:`more_sorensen_step`, about ``M b s^2 + s^3 / 3`` flops a factorization) or
approximately by Steihaug's truncated conjugate gradients, which need only products
with the model (:func:`steihaug_step`).  :func:`choose_solver` is the rule between
these and the dense path of :mod:`mtcontrol.optimize`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf
from scipy.linalg.lapack import dpotrs as potrs
from scipy.linalg.lapack import dsytrf as sytrf
from scipy.linalg.lapack import dsytrs as sytrs
from scipy.linalg.lapack import dtrtrs as trtrs

__all__ = ["Arrow", "ArrowModel", "SOLVERS", "ARROW_MIN_PARAMS", "ARROW_OVERHEAD",
           "SPECTRAL_OVERHEAD", "FACTORIZATIONS_PER_STEP", "CG_MIN_SHARED", "CG_MAXITER",
           "solver_work", "choose_solver", "arrow_fd_hessian",
           "arrow_to_dense", "ArrowFactor", "DenseFactor", "SpectralFactor", "more_sorensen_step",
           "steihaug_step"]

#: Subproblem solvers of :func:`mtcontrol.optimize.batch_trust_region`.
SOLVERS = ("dense", "spectral", "arrow", "cg")

#: Below this many parameters the dense path is used even with an arrow structure, with
#: plain finite differences: its factorizations cost microseconds there, and it is the
#: path the budgets were tuned on and the paper's figures made with (up to P = 120, at
#: (M, N) = (5, 8)), so their results stay bit for bit.
ARROW_MIN_PARAMS = 128

#: Work of one factorization beyond its flops, in flop equivalents: the per-call
#: overhead of its NumPy calls (about a dozen on the arrow, half as many on the
#: spectral path).  Read off single fits of (M, N) = (10, 8), (20, 8), (50, 4),
#: (50, 8), (5, 16) and (10, 16) by each solver (``benchmarks/RESULTS.md``, "Scaling").
ARROW_OVERHEAD = 3e6
SPECTRAL_OVERHEAD = 1.5e6

#: Factorizations per More-Sorensen subproblem, on average (3.5-3.7 measured): the unit
#: in which a Steihaug step's products are compared with them.
FACTORIZATIONS_PER_STEP = 3.5

#: The shared-parameter threshold of earlier versions' rule (Steihaug from this many
#: shared parameters on), kept for one release.
CG_MIN_SHARED = 1000

#: Conjugate-gradient iterations per subproblem at most (Steihaug's method).
CG_MAXITER = 200

@dataclass(frozen=True)
class Arrow:
    """An arrow structure: ``shared`` leading parameters, then blocks of ``block``."""

    shared: int
    block: int

    def blocks(self, P: int) -> int:
        """The number of blocks for ``P`` parameters (which must fit exactly)."""
        rest = P - self.shared
        if self.shared < 0 or self.block < 1 or rest < 0 or rest % self.block:
            raise ValueError(f"arrow structure {self} does not fit {P} parameters")
        return rest // self.block


def solver_work(P: int, arrow, rank: int = 50) -> dict:
    """Estimated work of each subproblem solver per factorization, in flops.

    For ``P`` parameters, an :class:`Arrow` of ``s`` shared parameters and ``M`` blocks
    of ``b``, and models refreshed after at most ``rank`` SR1 terms (``k = rank / 2`` on
    average):

    * ``"dense"``: a Cholesky factorization, ``P^3 / 3``;
    * ``"spectral"``: ``P k^2`` (the Woodbury capacitance in the model's eigenbasis),
      :data:`SPECTRAL_OVERHEAD`, and its share of one eigendecomposition (about
      ``7 P^3``, measured against Cholesky's ``P^3 / 3``) per refresh:
      ``7 P^3 / (rank * FACTORIZATIONS_PER_STEP) ~ 2 P^3 / rank``;
    * ``"arrow"``: the Schur complement's product ``M b s^2``, its eigendecomposition
      where it is not positive definite, ``3 s^3``, and :data:`ARROW_OVERHEAD`;
    * ``"cg"``: at most :data:`CG_MAXITER` products with the arrow model (``2 (s^2 + 2 M
      b s + M b^2 + P k)`` flops each) per subproblem, per
      :data:`FACTORIZATIONS_PER_STEP`.
    """
    k = rank / 2
    work = {"dense": P ** 3 / 3,
            "spectral": P * k * k + SPECTRAL_OVERHEAD + 2 * P ** 3 / rank}
    if arrow is not None:
        s, b, M = arrow.shared, arrow.block, arrow.blocks(P)
        work["arrow"] = M * b * s * s + 3 * s ** 3 + ARROW_OVERHEAD
        product = 2 * (s * s + 2 * M * b * s + M * b * b + P * k)
        work["cg"] = CG_MAXITER * product / FACTORIZATIONS_PER_STEP
    return work


def choose_solver(P: int, arrow, rank: int = 50) -> str:
    """The subproblem solver for ``P`` parameters, an :class:`Arrow` (or ``None``) and
    models of at most ``rank`` SR1 terms: ``"dense"`` below :data:`ARROW_MIN_PARAMS`
    parameters, else the one of least :func:`solver_work`.

    By that rule (``rank`` 100, as :func:`mtcontrol.fit` runs): dense up to about 180
    parameters ((M, N) = (10, 8): 160), spectral from there for the moderate sizes
    ((20, 8), (50, 8), (5, 16), (50, 16), (5, 32)), the arrow where many blocks meet a
    small shared block ((1000, 2), (200, 4)), and Steihaug's method only where even the
    spectral model's eigendecompositions would dominate (N of about 100 and more).
    """
    if P < ARROW_MIN_PARAMS:
        return "dense"
    work = solver_work(P, arrow, rank)
    return min(work, key=work.get)


def _split(arrow, v):
    """``v`` (R, P) -> shared part (R, s) and blocks (R, M, b) (views)."""
    s = arrow.shared
    return v[:, :s], v[:, s:].reshape(v.shape[0], -1, arrow.block)


def arrow_fd_hessian(objective, x, g, arrow, *, rel=1e-6):
    """Arrow Hessians at ``x`` (R, P) by forward differences of gradients, in ``s + b``
    gradients per point instead of ``P``.

    Shared coordinate ``j`` is perturbed alone: the gradient change is column ``j`` of
    ``H``, which gives ``H_ss`` and every ``H_is``.  The ``c``-th coordinate of all blocks
    is perturbed at once: block ``i``'s part of the gradient change is column ``c`` of
    ``H_ii``, since no other block enters block ``i``'s gradient (the change of the
    shared part mixes all blocks and is not used).  Steps, the backward fallback at the
    edge of the feasible set and the symmetrization of ``H_ss`` and ``H_ii`` are those of
    :func:`mtcontrol.optimize.fd_hessian`.

    Returns
    -------
    ss : (R, s, s) ndarray
    bs : (R, M, b, s) ndarray
        ``H_is``.
    bb : (R, M, b, b) ndarray
        ``H_ii``.
    ok : (R,) bool ndarray
        False where some direction could be differenced neither way.
    """
    x = np.asarray(x, dtype=float)
    R, P = x.shape
    s, b = arrow.shared, arrow.block
    nb = arrow.blocks(P)
    h = rel * (1.0 + np.abs(x))
    cols = s + np.arange(nb)[:, None] * b + np.arange(b)[None, :]     # (nb, b)
    steps = np.zeros((R, s + b, P))
    steps[:, np.arange(s), np.arange(s)] = h[:, :s]
    for c in range(b):
        steps[:, s + c, cols[:, c]] = h[:, cols[:, c]]
    diff = np.zeros((R, s + b, P))
    bad = np.ones((R, s + b), dtype=bool)
    for sign in (1.0, -1.0):
        r, j = np.nonzero(bad)
        if r.size == 0:
            break
        f_t, g_t = objective.evaluate(x[r] + sign * steps[r, j])
        fine = np.isfinite(f_t)
        rf, jf = r[fine], j[fine]
        steps[rf, jf] *= sign
        diff[rf, jf] = g_t[fine] - g[rf]
        bad[rf, jf] = False
    hs = np.where(bad[:, :s], 1.0, steps[:, np.arange(s), np.arange(s)])          # (R, s)
    hc = np.where(bad[:, s:, None], 1.0,
                  np.swapaxes(steps[:, s + np.arange(b)[None, :], cols], 1, 2))    # (R, b, nb)
    shared_cols = diff[:, :s] / hs[:, :, None]                                    # [r, j, :]
    ss = shared_cols[:, :, :s]
    bs = shared_cols[:, :, s:].reshape(R, s, nb, b).transpose(0, 2, 3, 1)          # [r, i, c, j]
    colour = diff[:, s:, s:].reshape(R, b, nb, b) / hc[..., None]                 # [r, c, i, a]
    bb = colour.transpose(0, 2, 3, 1)                                             # [r, i, a, c]
    return (0.5 * (ss + np.swapaxes(ss, 1, 2)), np.ascontiguousarray(bs),
            0.5 * (bb + np.swapaxes(bb, 2, 3)), ~bad.any(axis=1))


def arrow_to_dense(ss, bs, bb):
    """The dense (R, P, P) matrices of arrows given by their blocks (R, ...)."""
    R, nb, b, s = bs.shape
    H = np.zeros((R, s + nb * b, s + nb * b))
    H[:, :s, :s] = ss
    H[:, s:, :s] = bs.reshape(R, nb * b, s)
    H[:, :s, s:] = np.swapaxes(H[:, s:, :s], 1, 2)
    for i in range(nb):
        sl = slice(s + i * b, s + (i + 1) * b)
        H[:, sl, sl] = bb[:, i]
    return H


def _capacitance(U, c, AU):
    """Bunch-Kaufman factorization (LAPACK ``sytrf``) of the Woodbury capacitance
    ``diag(1/c) + U^T A^-1 U`` (``AU = A^-1 U``) and its number of positive eigenvalues
    (Sylvester's law of inertia: those of its block-diagonal factor), or ``None`` where
    it is numerically singular.  (A factorization instead of an eigendecomposition: at
    50-100 terms it is 5-20 times cheaper.)"""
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


def _unit_weights(U, c):
    """``U diag(c) U^T`` as ``U' diag(sign(c)) U'^T``, ``U' = U |c|^(1/2)``: with unit
    weights the capacitance ``diag(1/c) + U^T A^-1 U`` has no entries of very different
    sizes to cancel (SR1 weights range over 1e-3..1e8, and the capacitance of the
    plain form came out numerically singular in a third of the factorizations)."""
    return U * np.sqrt(np.abs(c)), np.sign(c)


class _LowRankFactor:
    """Factorizations of ``H + sigma I`` for ``H = A + U diag(c) U^T``, given those of
    ``A + sigma I`` (a subclass's ``_factor_base`` and ``_solve_base``): the
    Sherman-Morrison-Woodbury formula with the ``k x k`` capacitance
    ``diag(1/c) + U^T (A + sigma I)^-1 U`` (:func:`_capacitance`), and Haynsworth's
    inertia formula ``neg(H + sigma I) = neg(A + sigma I) + pos(capacitance) - pos(c)``
    for the definiteness test."""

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
    """``H = A + U diag(c) U^T``, ``A`` an arrow, and factorizations of ``H + sigma I``.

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
        return np.concatenate([self.ss.diagonal(), d_b]) + (self.U * self.U) @ self.c

    def norm_bound(self):
        """An upper bound on every ``|eigenvalue|`` of ``H``: ``||A||_inf + sum_j |c_j|
        |u_j|^2``."""
        rows_s = np.abs(self.ss).sum(axis=1) + np.abs(self.bs).sum(axis=(0, 1))
        rows_b = np.abs(self.bs).sum(axis=2) + np.abs(self.bb).sum(axis=2)
        # |u c u^T|_2 = |c| |u|^2 bounds each term's eigenvalues.
        low_rank = np.abs(self.c) @ np.einsum("pj,pj->j", self.U, self.U)
        return max(rows_s.max(initial=0.0), rows_b.max(initial=0.0)) + low_rank

    def times(self, v):
        """``H v`` for one vector."""
        vs, vb = v[:self.s], v[self.s:].reshape(self.nb, self.b)
        out = np.concatenate([self.ss @ vs + self.bs.reshape(-1, self.s).T @ vb.ravel(),
                              (self.bs @ vs + (self.bb @ vb[:, :, None])[..., 0]).ravel()])
        return out + self.U @ (self.c * (self.U.T @ v)) if self.c.size else out

    def _factor_base(self, sigma):
        w = self.lam + sigma
        if np.any(np.abs(w) <= 1e-14 * (1.0 + np.abs(self.lam))):
            return None
        self.sigma, self.w = sigma, w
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
    """``H = diag(lam) + V diag(c) V^T`` -- a model in the eigenbasis of its last
    finite-difference Hessian, plus the SR1 terms since then -- and factorizations of
    ``H + sigma I``: the diagonal part inverts for free at any shift, so a factorization
    costs ``P k^2 + k^3 / 3`` flops for ``k`` terms instead of a dense ``P^3 / 3``."""

    def __init__(self, lam, V, c):
        self.lam = lam
        self.U, self.c = _unit_weights(V, c)

    def diagonal(self):
        """The diagonal of ``H``."""
        return self.lam + (self.U * self.U) @ self.c

    def norm_bound(self):
        """``max |lam| + sum_j |c_j| |v_j|^2``, an upper bound on every ``|eigenvalue|``."""
        return np.abs(self.lam).max() + np.abs(self.c) @ np.einsum("pj,pj->j", self.U, self.U)

    def times(self, v):
        """``H v``."""
        out = self.lam * v
        return out + self.U @ (self.c * (self.U.T @ v)) if self.c.size else out

    def _factor_base(self, sigma):
        w = self.lam + sigma
        if np.any(np.abs(w) <= 1e-14 * (1.0 + np.abs(self.lam))):
            return None
        self.w = w
        return int(np.sum(w < 0))

    def _solve_base(self, r):
        return r / (self.w if r.ndim == 1 else self.w[:, None])


class DenseFactor:
    """A dense symmetric ``H`` with the interface of :class:`ArrowFactor`, for
    :func:`more_sorensen_step`: one Cholesky factorization of ``H + sigma I`` per shift."""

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


class ArrowModel:
    """Model Hessians ``A + U diag(c) U^T`` of ``K`` runs: an arrow ``A`` and SR1 terms.

    ``A`` (``A_ss`` (K, s, s), ``A_is`` (K, M, b, s), ``A_ii`` (K, M, b, b)) is the
    finite-difference Hessian of the last refresh (:func:`arrow_fd_hessian`); each
    symmetric rank-one update since then is kept as a column of ``U`` (K, P, rank) with
    its weight ``c``.  This is the dense SR1 model of
    :func:`mtcontrol.optimize.batch_trust_region` exactly (updates of the arrow alone,
    with the entries off the arrow dropped, were measured to end at costs up to a
    thousand times higher), in memory ``s^2 + M b s + M b^2 + rank P`` per run instead
    of ``P^2``.  A run whose ``rank`` columns are used up must be refreshed
    (:attr:`full`).  ``solver`` is ``"arrow"`` (:func:`more_sorensen_step`, falling
    back to Steihaug's method in the hard case) or ``"cg"`` (:func:`steihaug_step`).
    """

    def __init__(self, arrow, K, P, solver, rank):
        self.arrow, self.solver = arrow, solver
        nb, s, b = arrow.blocks(P), arrow.shared, arrow.block
        self.ss = np.zeros((K, s, s))
        self.bs = np.zeros((K, nb, b, s))
        self.bb = np.zeros((K, nb, b, b))
        self.U = np.zeros((K, P, rank))
        self.c = np.zeros((K, rank))
        self.k = np.zeros(K, dtype=int)

    @property
    def full(self):
        """Runs whose rank-one columns are all used."""
        return self.k >= self.U.shape[2]

    def refresh(self, objective, rows, x, g, *, initial=False):
        """Finite-difference arrows at ``x``, ``g`` for the runs ``rows`` (and no SR1 terms);
        where they fail, the identity (``initial``) or the previous model."""
        ss, bs, bb, ok = arrow_fd_hessian(objective, x, g, self.arrow)
        if initial:
            ss[~ok], bs[~ok], bb[~ok] = np.eye(self.arrow.shared), 0.0, np.eye(self.arrow.block)
            ok[:] = True
        rows = rows[ok]
        self.ss[rows], self.bs[rows], self.bb[rows] = ss[ok], bs[ok], bb[ok]
        self.k[rows] = 0
        self.c[rows] = 0.0

    def factor(self, k, sc=None):
        """Run ``k``'s model as an :class:`ArrowFactor`, in the variable ``p / sc``."""
        ss, bs, bb = self.ss[k], self.bs[k], self.bb[k]
        U, c = self.U[k][:, :self.k[k]], self.c[k][:self.k[k]]
        if sc is not None:
            scs, scb = sc[:self.arrow.shared], sc[self.arrow.shared:].reshape(bb.shape[:2])
            ss = ss * scs[:, None] * scs[None, :]
            bs = bs * scb[:, :, None] * scs[None, None, :]
            bb = bb * scb[:, :, None] * scb[:, None, :]
            U = U * sc[:, None]
        return ArrowFactor(ss, bs, bb, U, c)

    def times(self, rows, v):
        """``H v`` for the runs ``rows``, ``v`` (R, P)."""
        vs, vb = _split(self.arrow, v)
        ss, bs, bb = self.ss[rows], self.bs[rows], self.bb[rows]
        out_s = np.einsum("kst,kt->ks", ss, vs) + np.einsum("kias,kia->ks", bs, vb)
        out_b = np.einsum("kias,ks->kia", bs, vs) + np.einsum("kiac,kic->kia", bb, vb)
        out = np.concatenate([out_s, out_b.reshape(len(out_b), -1)], axis=1)
        U = self.U[rows]
        return out + np.einsum("kpj,kj->kp", U, self.c[rows] * np.einsum("kqj,kq->kj", U, v))

    def update(self, rows, step, y):
        """SR1: ``H += r r^T / (r.s)``, ``r = y - H s``, skipped where ``|r.s|`` is tiny
        (as in the dense model) or where the run's columns are used up."""
        r = y - self.times(rows, step)
        den = np.einsum("kp,kp->k", r, step)
        upd = np.abs(den) > 1e-8 * np.linalg.norm(r, axis=1) * np.linalg.norm(step, axis=1)
        upd &= ~self.full[rows]
        k = rows[upd]
        self.U[k, :, self.k[k]] = r[upd]
        self.c[k, self.k[k]] = 1.0 / den[upd]
        self.k[k] += 1

    def steps(self, rows, gs, sc, delta, shift):
        """Subproblem steps in the variable ``p / sc`` for the runs ``rows``."""
        R, P = gs.shape
        pt, predicted = np.empty((R, P)), np.empty(R)
        for j, k in enumerate(rows):
            H = self.factor(k, None if sc is None else sc[j])
            out = (more_sorensen_step(H, gs[j], delta[j], shift[k])
                   if self.solver == "arrow" else None)
            if out is None:
                pt[j], predicted[j] = steihaug_step(H.times, gs[j], delta[j])
            else:
                pt[j], predicted[j], shift[k] = out
        return pt, predicted
