"""Trust-region model Hessians: dense, spectral and arrow.

Trust-region model Hessians: dense, spectral, and for Hessians with an arrow structure.

Problem-agnostic, like :mod:`mtcontrol.optimize` (which uses it): nothing here imports
from the package but :mod:`mtcontrol.optimize.subproblems`.  An :class:`Arrow` says that the
first ``shared`` parameters are coupled to all others while the rest form
``(P - shared) / block`` consecutive blocks of ``block`` parameters each, coupled only
to the shared ones and to themselves -- the Hessian of a sum of terms
``f_i(shared, block_i)``::

    H = [[H_ss,  H_s1, ..., H_sM],
         [H_1s,  H_11,          ],
         [ ...,        ...,     ],
         [H_Ms,             H_MM]]

(for a multi-task fit: ``W``, ``B``, ``C`` shared, one block of pre-activations per
task).  The trust region's model Hessians, each with the subproblem solver of
:mod:`mtcontrol.optimize.subproblems` that suits it: :class:`DenseModel` (finite-difference
Hessians, :func:`fd_hessian`, or on the arrow :func:`arrow_fd_hessian`, which needs
``s + b`` gradients instead of ``P``: the ``j``-th coordinate of every block is
perturbed at once; SR1 updates in place; Cholesky factorizations),
:class:`SpectralModel` (the same model kept in the eigenbasis of its last
finite-difference Hessian, with the SR1 terms since then; factorizations cost ``P k^2``
for ``k`` terms) and :class:`ArrowModel` (the blocks of the arrow and the SR1 terms as
a low-rank ``U diag(c) U^T`` -- the dense SR1 model exactly, in memory ``s^2 + M b s +
M b^2 + rank P`` per run instead of ``P^2``; structured factorizations, about ``M b s^2
+ s^3 / 3`` flops each, or Steihaug's truncated conjugate gradients, which need only
products with the model).  :func:`choose_solver` picks among them by their estimated
work (:func:`solver_work`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from mtcontrol.optimize.subproblems import (
    CG_MAXITER,
    ArrowFactor,
    SpectralFactor,
    dense_steps,
    eigen_steps,
    more_sorensen_step,
    steihaug_step,
)

__all__ = ["Arrow", "ArrowModel", "DenseModel", "SpectralModel", "SOLVERS",
           "ARROW_MIN_PARAMS", "ARROW_OVERHEAD", "SPECTRAL_OVERHEAD",
           "FACTORIZATIONS_PER_STEP", "solver_work", "choose_solver", "fd_hessian",
           "arrow_fd_hessian", "arrow_to_dense", "TrustRegionModel"]

#: Subproblem solvers of :func:`mtcontrol.optimize.drivers.batch_trust_region`.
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

#: Factorizations per More-Sorensen subproblem, on average (``benchmarks/RESULTS.md``):
#: the unit in which a Steihaug step's products are compared with them.
FACTORIZATIONS_PER_STEP = 3.5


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
    """The subproblem solver for a problem's size and structure.

    The subproblem solver for ``P`` parameters, an :class:`Arrow` (or ``None``) and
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
    """Arrow Hessians by forward differences of gradients.

    Arrow Hessians at ``x`` (R, P) by forward differences of gradients, in ``s + b``
    gradients per point instead of ``P``.

    Shared coordinate ``j`` is perturbed alone: the gradient change is column ``j`` of
    ``H``, which gives ``H_ss`` and every ``H_is``.  The ``c``-th coordinate of all blocks
    is perturbed at once: block ``i``'s part of the gradient change is column ``c`` of
    ``H_ii``, since no other block enters block ``i``'s gradient (the change of the
    shared part mixes all blocks and is not used).  Steps, the backward fallback at the
    edge of the feasible set and the symmetrization of ``H_ss`` and ``H_ii`` are those of
    :func:`fd_hessian`.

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


def _sr1_terms(model, rows, step, y):
    """SR1: ``H += r r^T / (r.s)``, ``r = y - H s``, for the runs ``rows``; returns the
    mask of the runs to update (``|r.s|`` not tiny), ``r`` and ``r.s``."""
    r = y - model.times(rows, step)
    den = np.einsum("kp,kp->k", r, step)
    upd = np.abs(den) > 1e-8 * np.linalg.norm(r, axis=1) * np.linalg.norm(step, axis=1)
    return upd, r, den


@runtime_checkable
class TrustRegionModel(Protocol):
    """The interface of the trust region's model Hessians.

    The models of :func:`~mtcontrol.optimize.drivers.batch_trust_region`:
    :class:`DenseModel`, :class:`SpectralModel` and :class:`ArrowModel` hold one model
    per run of a batch of ``K`` runs of ``P`` parameters, and the driver needs no more
    of them than this (a new model only implements it).
    """

    @property
    def full(self) -> np.ndarray:
        """(K,) bool: runs whose model must be refreshed before its next update."""

    def refresh(self, objective, rows, x, g, *, initial=False) -> None:
        """Rebuild the models of ``rows`` at ``x`` (finite-difference Hessians)."""

    def update(self, rows, step, y) -> None:
        """The SR1 update of the models of ``rows`` by ``step`` and gradient change ``y``."""

    def steps(self, rows, gs, sc, delta, shift):
        """Trust-region steps of ``rows`` (radii ``delta``): ``(steps, predicted)``."""


class _LowRankTerms:
    """The SR1 terms of each run since its last refresh, kept as at most ``rank``
    columns ``U`` (K, P, rank) with weights ``c``; :meth:`_column` maps ``r`` to the
    stored column.  A run whose columns are used up must be refreshed (:attr:`full`)."""

    def _init_terms(self, K, P, rank):
        self.U = np.zeros((K, P, rank))
        self.c = np.zeros((K, rank))
        self.k = np.zeros(K, dtype=int)

    @property
    def full(self):
        """Runs whose rank-one columns are all used."""
        return self.k >= self.U.shape[2]

    def _terms(self, k):
        """Run ``k``'s columns and weights in use."""
        return self.U[k][:, :self.k[k]], self.c[k][:self.k[k]]

    def _reset_terms(self, rows):
        self.k[rows] = 0
        self.c[rows] = 0.0

    def _column(self, rows, r):
        return r

    def update(self, rows, step, y):
        """SR1 (:func:`_sr1_terms`), skipped where the run's columns are used up."""
        upd, r, den = _sr1_terms(self, rows, step, y)
        upd &= ~self.full[rows]
        k = rows[upd]
        self.U[k, :, self.k[k]] = self._column(k, r[upd])
        self.c[k, self.k[k]] = 1.0 / den[upd]
        self.k[k] += 1


class ArrowModel(_LowRankTerms):
    """Arrow model Hessians with SR1 terms.

    Model Hessians ``A + U diag(c) U^T`` of ``K`` runs: an arrow ``A`` and SR1 terms.

    ``A`` (``A_ss`` (K, s, s), ``A_is`` (K, M, b, s), ``A_ii`` (K, M, b, b)) is the
    finite-difference Hessian of the last refresh (:func:`arrow_fd_hessian`); each
    symmetric rank-one update since then is kept as a column of ``U`` (K, P, rank) with
    its weight ``c``.  This is the dense SR1 model of
    :func:`mtcontrol.optimize.drivers.batch_trust_region` exactly (updates of the arrow
    alone, with the entries off the arrow dropped, ended at far higher costs), in memory
    ``s^2 + M b s + M b^2 + rank P`` per run instead of ``P^2``.  A run whose ``rank``
    columns are used up must be refreshed (:attr:`full`).  ``solver`` is ``"arrow"``
    (:func:`more_sorensen_step`, falling back to Steihaug's method in the hard case) or
    ``"cg"`` (:func:`steihaug_step`).
    """

    def __init__(self, arrow, K, P, solver, rank):
        self.arrow, self.solver = arrow, solver
        nb, s, b = arrow.blocks(P), arrow.shared, arrow.block
        self.ss = np.zeros((K, s, s))
        self.bs = np.zeros((K, nb, b, s))
        self.bb = np.zeros((K, nb, b, b))
        self._init_terms(K, P, rank)

    def refresh(self, objective, rows, x, g, *, initial=False):
        """Finite-difference arrows for some runs.

        Finite-difference arrows at ``x``, ``g`` for the runs ``rows`` (and no SR1 terms);
        where they fail, the identity (``initial``) or the previous model.
        """
        ss, bs, bb, ok = arrow_fd_hessian(objective, x, g, self.arrow)
        if initial:
            ss[~ok], bs[~ok], bb[~ok] = np.eye(self.arrow.shared), 0.0, np.eye(self.arrow.block)
            ok[:] = True
        rows = rows[ok]
        self.ss[rows], self.bs[rows], self.bb[rows] = ss[ok], bs[ok], bb[ok]
        self._reset_terms(rows)

    def factor(self, k, sc=None):
        """Run ``k``'s model as an :class:`ArrowFactor`, in the variable ``p / sc``."""
        ss, bs, bb = self.ss[k], self.bs[k], self.bb[k]
        U, c = self._terms(k)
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


def fd_hessian(objective, x, g, *, rel=1e-6):
    """Hessians by forward differences of gradients.

    Hessians at the points ``x`` (R, P) by forward differences of analytic gradients.

    All ``R * P`` perturbed points go to ``objective.evaluate`` in one batch.  The step
    in coordinate ``j`` is ``rel * (1 + |x_j|)``; a coordinate whose forward point is
    infeasible (the point sits at the edge of the Hurwitz set) is differenced backwards.
    The result is symmetrized.

    Returns
    -------
    H : (R, P, P) ndarray
    ok : (R,) bool ndarray
        False where some column could be differenced neither way (its ``H`` is not valid).
    """
    x = np.asarray(x, dtype=float)
    R, P = x.shape
    h = rel * (1.0 + np.abs(x))
    eye = np.eye(P)
    cols = np.empty((R, P, P))
    bad = np.ones((R, P), dtype=bool)
    for sign in (1.0, -1.0):
        r, j = np.nonzero(bad)
        if r.size == 0:
            break
        hj = sign * h[r, j]
        f_t, g_t = objective.evaluate(x[r] + hj[:, None] * eye[j])
        fine = np.isfinite(f_t)
        cols[r[fine], j[fine]] = (g_t[fine] - g[r[fine]]) / hj[fine, None]
        bad[r[fine], j[fine]] = False
    ok = ~bad.any(axis=1)
    H = 0.5 * (cols + np.swapaxes(cols, 1, 2))
    return H, ok


class DenseModel:
    """Dense model Hessians of the trust-region runs.

    Dense model Hessians (K, P, P) of :func:`batch_trust_region`'s runs; the interface
    of :class:`ArrowModel`.  Given an arrow structure, their
    finite differences take ``s + b`` gradients instead of ``P``.
    """

    def __init__(self, K, P, arrow=None):
        self.H = np.zeros((K, P, P))
        self.arrow = arrow

    def _fd(self, objective, x, g, initial):
        """Finite-difference Hessians at ``x`` and where they are valid (the identity
        where they are not, at the start)."""
        if self.arrow is None:
            H, ok = fd_hessian(objective, x, g)
        else:
            ss, bs, bb, ok = arrow_fd_hessian(objective, x, g, self.arrow)
            H = arrow_to_dense(ss, bs, bb)
        if initial:
            H[~ok] = np.eye(x.shape[1])
            ok[:] = True
        return H, ok

    def refresh(self, objective, rows, x, g, *, initial=False):
        H, ok = self._fd(objective, x, g, initial)
        self.H[rows[ok]] = H[ok]

    @property
    def full(self):
        return np.zeros(len(self.H), dtype=bool)

    def times(self, rows, v):
        return np.einsum("kpq,kq->kp", self.H[rows], v)

    def update(self, rows, step, y):
        upd, r, den = _sr1_terms(self, rows, step, y)
        for k, rk, dk in zip(rows[upd], r[upd], den[upd]):  # in place: no (R, P, P) copies
            self.H[k] += np.multiply.outer(rk, rk) / dk

    def steps(self, rows, gs, sc, delta, shift):
        Hs = self.H[rows] if sc is None else self.H[rows] * sc[:, :, None] * sc[:, None, :]
        return dense_steps(Hs, gs, delta, shift, rows)


class SpectralModel(_LowRankTerms, DenseModel):
    """Dense models kept in the eigenbasis of their Hessian.

    Dense models kept as ``Q (diag(lam) + U diag(c) U^T) Q^T``: the eigendecomposition
    of the last finite-difference Hessian and the SR1 terms since then, in its eigenbasis
    (``U`` holds ``Q^T r``; at most ``rank`` terms, :class:`_LowRankTerms`).  The same
    model as :class:`DenseModel`; its subproblems are solved in the eigenbasis
    (:class:`~mtcontrol.optimize.subproblems.SpectralFactor`), where a factorization costs
    ``P k^2`` instead of ``P^3 / 3``, for one eigendecomposition per refresh.
    """

    def __init__(self, K, P, arrow, rank):
        self.arrow = arrow
        self.Q = np.zeros((K, P, P))
        self.lam = np.zeros((K, P))
        self._init_terms(K, P, rank)

    def refresh(self, objective, rows, x, g, *, initial=False):
        H, ok = self._fd(objective, x, g, initial)
        rows = rows[ok]
        self.lam[rows], self.Q[rows] = np.linalg.eigh(H[ok])
        self._reset_terms(rows)

    def _column(self, rows, r):
        """``Q^T r`` for the runs ``rows``: the terms are kept in the eigenbasis."""
        return np.einsum("kpq,kp->kq", self.Q[rows], r)

    def times(self, rows, v):
        vq = self._column(rows, v)
        U = self.U[rows]
        out = self.lam[rows] * vq + np.einsum("kpj,kj->kp", U,
                                              self.c[rows] * np.einsum("kqj,kq->kj", U, vq))
        return np.einsum("kpq,kq->kp", self.Q[rows], out)

    def _dense(self, k):
        """Run ``k``'s model in its eigenbasis, as a dense matrix."""
        U, c = self._terms(k)
        return np.diag(self.lam[k]) + (U * c) @ U.T

    def steps(self, rows, gs, sc, delta, shift):
        if sc is not None:  # (scaled steps: not diagonal in the eigenbasis)
            Hs = np.stack([self.Q[k] @ self._dense(k) @ self.Q[k].T for k in rows])
            return dense_steps(Hs * sc[:, :, None] * sc[:, None, :], gs, delta, shift, rows)
        R, P = gs.shape
        gq = self._column(rows, gs)
        pq, predicted = np.empty((R, P)), np.empty(R)
        hard = []
        for j, k in enumerate(rows):
            F = SpectralFactor(self.lam[k], *self._terms(k))
            out = more_sorensen_step(F, gq[j], delta[j], shift[k])
            if out is None:
                hard.append(j)
            else:
                pq[j], predicted[j], shift[k] = out
        if hard:  # the hard case: an eigendecomposition of the model, as on the dense path
            ev, Qh = np.linalg.eigh(np.stack([self._dense(rows[j]) for j in hard]))
            ghat = np.einsum("rpq,rp->rq", Qh, gq[hard])
            pq[hard], predicted[hard] = eigen_steps(ev, Qh, ghat, delta[hard])
        return np.einsum("kpq,kq->kp", self.Q[rows], pq), predicted
