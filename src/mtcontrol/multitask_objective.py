"""The multi-task objective batched over parameter vectors, in the optimizer's coordinates.

:class:`MultiTaskObjective` evaluates the cost of paper eq. (5) and its Theorem 2
gradient (the reference implementation is :func:`mtcontrol.objective.cost_and_gradient`)
for many parameter vectors and all tasks at once, through the eigenbases of the
linearizations and of the targets; its class docstring gives the formulas.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from ._defaults import HURWITZ_MARGIN, Z_MAX
from ._validation import check_gain_penalty
from .activation import sigmoid
from .coordinates import CoordinateViews, NetworkCoordinates
from .exceptions import InvalidInputError
from .h2 import h2_error
from .objective import prepare_targets, resolve_weights

__all__ = ["MultiTaskObjective", "EIG_COND_LIMIT", "PARAMETER_LIMIT", "CONSISTENCY_TOL",
           "FAST_RTOL", "ACCURATE_RTOL", "CHUNK_ENTRIES", "terms_consistent", "ModalGroup",
           "modal_terms", "eig_with_inverse", "fast_doubt", "stiffness"]

_EPS = np.finfo(float).eps


#: Eigenvector matrices whose Frobenius condition number ``||V||_F ||V^-1||_F`` exceeds
#: this fall back to SciPy's Schur-based solvers (Bartels-Stewart), which do not need
#: diagonalizability.  Errors of the eigenbasis solve grow like ``cond(V)^2 * eps``.
EIG_COND_LIMIT = 1e5


#: A task's eigenbasis value is trusted when its error estimate
#: ``FAST_ERROR * eps * (h2 + magnitude) * stiffness`` is at most ``FAST_RTOL`` times the
#: value; otherwise it is recomputed on the accurate path (:func:`mtcontrol.h2.h2_error`).
#: ``magnitude`` is that of the modal sums whose difference the value is
#: (:func:`modal_terms`), ``stiffness = ||A||_F / min |Re lambda|`` of the linearization
#: (an eigenvalue is known to about ``eps ||A||``, which the denominators
#: ``lam_a + lam_b`` of the slow modes feel).  Measured on 750 points in the far-out
#: valleys of five open-loop fits (where a neuron is 1e6 times faster than the rest and
#: the modal sums cancel to six digits; the condition numbers of the eigenbases explain
#: none of it), the eigenbasis errors stay below ``3.3 eps (h2 + magnitude) stiffness``
#: at the 99th percentile (13 at the worst); on 259 points around three closed-loop fits
#: of COMPleib plants below ``8 eps (h2 + magnitude)``.  The optimizer needs about one
#: correct digit (a trust-region ratio), and reported costs always come from the
#: accurate path; a tighter test (``FAST_RTOL = 1e-3``, or the worst case) sent up to a
#: third of the evaluations of a fit there, at 2 ms a task, for the same costs
#: (``benchmarks/RESULTS.md``).
FAST_RTOL = 0.1
FAST_ERROR = 4.0


def fast_doubt(magnitude, stiffness):
    """The error estimate of an eigenbasis value (:data:`FAST_ERROR`)."""
    return FAST_ERROR * _EPS * magnitude * stiffness


def stiffness(A, lam):
    """``||A||_F / min |Re lam|`` over the last two axes (``lam`` the eigenvalues)."""
    return np.linalg.norm(A, axis=(-2, -1)) / np.abs(lam.real).min(axis=-1)


#: A point whose accurate value is not resolved to this fraction of its terms
#: (:attr:`mtcontrol.h2.H2Error.error` over ``scale``: the Gramian equations are too
#: ill-conditioned for float64 even with refinement) counts as infeasible.
ACCURATE_RTOL = 1e-6


#: Parameter vectors with an entry of at least this magnitude count as infeasible.
PARAMETER_LIMIT = 1e100


#: Relative tolerance of the consistency test on each task's H2 terms (see
#: :meth:`MultiTaskObjective.evaluate`).
CONSISTENCY_TOL = 1e-9


#: :meth:`MultiTaskObjective.evaluate` works through a batch in chunks of at most this
#: many entries ``K * M * N^2`` of the linearizations: its temporaries (eigenvector
#: matrices, their inverses, the Gramian factors) take about 15 such arrays, so a chunk
#: needs about 15 MiB whatever the batch (a finite-difference Hessian of a large fit
#: sends thousands of vectors at once).  Chunks of this size stay in cache: a batch of
#: 1216 vectors at (M, N) = (5, 16) took 0.38 ms a vector against 0.54 ms in chunks of
#: 2^20 entries.  (Chunking changes no gradient; a cost by at most an ulp, as any batch
#: size does, through the product with the weights.)
CHUNK_ENTRIES = 2 ** 17


def eig_with_inverse(A):
    """Batched eigendecomposition ``A = V diag(lam) V^-1`` and the condition of ``V``.

    ``lam`` and ``V`` are complex; ``V^-1`` is returned as the transpose of the
    C-contiguous ``inv(V^T)`` (the back transformation of the gradient multiplies by
    ``V^-T``).  The condition number is the Frobenius one, ``||V||_F ||V^-1||_F`` (an
    upper bound on the 2-norm one, and far cheaper than an SVD); it is ``inf`` where
    ``V`` is numerically singular.
    """
    lam, V = np.linalg.eig(A)
    # numpy returns real arrays when every eigenvalue is real; the callers view the
    # complex ones as interleaved floats.
    lam, V = lam.astype(complex, copy=False), V.astype(complex, copy=False)
    VT = np.swapaxes(V, -1, -2)
    with np.errstate(all="ignore"):
        try:
            VinvT = np.linalg.inv(VT)
        except np.linalg.LinAlgError:
            # Some V is exactly singular (a defective matrix): invert one at a time.
            flat_VT = VT.reshape((-1,) + V.shape[-2:])
            flat = np.empty_like(flat_VT)
            for j, VTj in enumerate(flat_VT):
                try:
                    flat[j] = np.linalg.inv(VTj)
                except np.linalg.LinAlgError:
                    flat[j] = np.nan
            VinvT = flat.reshape(V.shape)
        # numpy's eigenvectors have unit norm, so ||V||_F^2 = N.
        Vi = VinvT.view(float)
        cond = np.sqrt(V.shape[-1] * np.einsum("...ij,...ij->...", Vi, Vi))
    return lam, V, np.swapaxes(VinvT, -1, -2), np.where(np.isfinite(cond), cond, np.inf)


def _embed(R):
    """The real matrix ``E`` (..., 2b, 2c) with ``Z.view(float) @ E = (Z @ R).view(float)``.

    For complex ``R`` (..., b, c): row ``2j`` of ``E`` is row ``j`` of ``R`` and row
    ``2j + 1`` that of ``1j * R``, both as interleaved real and imaginary parts.  A
    complex product of stacks of tiny matrices is then one real product, several times
    faster than numpy's complex one.
    """
    b, c = R.shape[-2:]
    E = np.empty(R.shape[:-1] + (2, c), dtype=complex)
    E[..., 0, :] = R
    np.multiply(R, 1j, out=E[..., 1, :])
    return E.view(float).reshape(R.shape[:-2] + (2 * b, 2 * c))


def _times(Z, R):
    """``Z @ R`` for complex stacks, through :func:`_embed`."""
    return (np.ascontiguousarray(Z).view(float) @ _embed(R)).view(complex)


def _real_part_right(R):
    """The real ``F`` (..., 2b, c) with ``Z.view(float) @ F = Re(Z @ R)``."""
    b, c = R.shape[-2:]
    F = np.empty(R.shape[:-1] + (2, c))
    F[..., 0, :] = R.real
    np.negative(R.imag, out=F[..., 1, :])
    return F.reshape(R.shape[:-2] + (2 * b, c))


def _outer_sum(a, b, out=None):
    """``a^T b`` for stacks whose first matrix dimension is small (``m`` or ``p``), as
    a sum of outer products (cheaper than a product for stacks of tiny matrices)."""
    out = np.multiply(a[..., 0, :, None], b[..., 0, None, :], out=out)
    for j in range(1, a.shape[-2]):
        out += a[..., j, :, None] * b[..., j, None, :]
    return out


def terms_consistent(h2, S12, S22):
    """Whether ``J = h2 - 2 S12 + S22`` is a trustworthy H2 error.

    Exactly, ``S22 = ||Sigma^L||^2 >= 0`` and ``|S12| = |<Sigma^D, Sigma^L>| <=
    sqrt(h2 S22)`` (Cauchy-Schwarz), so ``J >= (sqrt(S22) - sqrt(h2))^2 >= 0``.  Far
    outside the region where the solves are accurate (huge or nearly marginal
    linearizations) rounding breaks these relations, and an optimizer would happily
    descend into such points; they are treated as infeasible instead.
    """
    scale = h2 + np.abs(S22) + 2.0 * np.abs(S12)
    tol = CONSISTENCY_TOL * scale
    return (S22 >= -tol) & (S12 * S12 <= h2 * np.maximum(S22, 0.0) + tol * scale)


@dataclass(frozen=True)
class ModalGroup:
    """Targets of one state size ``n`` in their eigenbases, for a controller of order N.

    ``A_i = U diag(mu) U^-1``: ``mu`` (G, n), ``b_i = U^-1 B_i`` (G, n, m) and
    ``c_i = C_i U`` (G, p, n), for the targets ``tasks``.  The denominators of the
    class docstring, ``[mu, lam]_a + lam_b`` ((n + N) x N: the Sylvester rows, then the
    Lyapunov ones), are one real product of ``lam`` (as interleaved floats) with
    ``pair_map``, plus ``shift`` (``mu_a`` in the Sylvester rows) -- exact sums, and much
    cheaper than broadcasting for stacks of tiny matrices.
    """

    tasks: np.ndarray
    mu: np.ndarray
    b_i: np.ndarray
    c_i: np.ndarray
    pair_map: np.ndarray
    shift: np.ndarray

    @classmethod
    def build(cls, tasks, mu, b_i, c_i, N):
        G, n = mu.shape
        pair_map = np.zeros((N, 2, n + N, N, 2))
        for a in range(n + N):
            for b in range(N):
                for part in range(2):
                    pair_map[b, part, a, b, part] += 1.0
                    if a >= n:
                        pair_map[a - n, part, a, b, part] += 1.0
        shift = np.zeros((G, n + N, N), dtype=complex)
        shift[:, :n, :] = mu[:, :, None]
        return cls(np.asarray(tasks), mu, b_i, c_i,
                   pair_map.reshape(2 * N, 2 * (n + N) * N), shift)


class MultiTaskObjective(CoordinateViews):
    """The weighted multi-task cost in the optimizer's coordinates, for many parameter sets.

    A parameter vector ``theta`` stacks ``W`` (N*N, row major), ``B`` (N*m), ``C`` (p*N)
    and an (M, N) block ``zeta``.  The pre-activations are
    ``z = z_max * tanh(zeta / z_max)``, so ``|z| < z_max`` always, and the gains are
    ``D = sigmoid(z)`` -- Theorem 1's coordinate, in which every ``D`` in (0, 1)^N is
    reachable and ``x_eq = softplus(z)``, ``d = z - W x_eq`` follow in closed form.
    Bounding ``z`` keeps ``x_eq`` and the command offset ``C x_eq`` moderate; the
    paper leaves ``D`` free, which corresponds to ``z_max = inf``.  ``zeta`` is clipped
    to ``|zeta| <= z_max artanh(1 - 1e-12)`` (where the gradient in ``zeta`` is already
    about 1e-12), so that ``tanh`` never rounds to 1 and ``|z| < z_max`` holds strictly.

    :meth:`evaluate` computes cost and gradient for a batch of vectors at once, for all
    tasks together.  With ``-I + D_i W = V diag(lam) V^-1`` (one eigendecomposition per
    task and parameter set, shared by the P and Q solves) and ``A_i = U diag(mu) U^-1``
    (once per target), every Gramian block of Theorem 2 is diagonal-scaled in those
    bases: with ``b = V^-1 B``, ``c = C V``, ``b_i = U^-1 B_i``, ``c_i = C_i U``::

        X   = -(b b^T) / (lam_a + lam_b)          P22 = V X V^T
        Y   = -(c^T c) / (lam_a + lam_b)          Q22 = V^-T Y V^-1
        X12 = -(b_i b^T) / (mu_a + lam_b)         P12 = U X12 V^T
        Y12 =  (c_i^T c) / (mu_a + lam_b)         Q12 = U^-T Y12 V^-1

    so that, without forming any Gramian, ``J_i = h2_i - 2 sum(X12 * c_i^T c) +
    sum(X * c^T c)``, ``G_i = Q12^T P12 + Q22 P22 = V^-T (Y12^T X12 + Y X) V^T``,
    ``Q12^T B_i + Q22 B = V^-T (Y12^T b_i + Y b)`` and
    ``C P22 - C_i P12 = (c X - c_i X12) V^T``.  Where an eigenvector matrix is
    ill-conditioned (Frobenius condition above ``EIG_COND_LIMIT``) that task falls back
    to the reference solvers of :func:`cost_and_gradient`.  Either way a task whose
    terms fail the consistency test of :func:`terms_consistent` makes the cost ``inf``.
    """

    def __init__(self, targets, N, *, weights=None, z_max=Z_MAX, gain_penalty=0.0):
        self.targets = prepare_targets(targets)
        self.coordinates = NetworkCoordinates(N, self.targets[0].B.shape[1],
                                              self.targets[0].C.shape[0], len(self.targets),
                                              z_max=z_max)
        self.weights = resolve_weights(weights, self.targets)
        self.gain_penalty = check_gain_penalty(gain_penalty)
        self._groups, self._slow_tasks, self._target_cond = self._modal_groups()
        self._h2 = np.array([t.h2_squared for t in self.targets])

    def _modal_groups(self):
        """Targets with well-conditioned eigenbases as :class:`ModalGroup` s (one per
        state size), the indices of the targets that always take the accurate path, and
        the condition number of every target's eigenbasis.

        The eigenbases are those of the targets' balanced realizations (the Gramians'),
        which are better conditioned and give the same modal quantities.
        """
        by_size, slow, conds = {}, [], []
        for i, t in enumerate(self.targets):
            A, B, C = t.gramian.A, t.gramian.B, t.gramian.C
            mu, U, Uinv, cond = eig_with_inverse(A)
            conds.append(cond)
            if cond < EIG_COND_LIMIT:
                by_size.setdefault(A.shape[0], []).append((i, mu, Uinv @ B, C @ U))
            else:
                slow.append(i)
        groups = [ModalGroup.build(*(np.stack(field) for field in zip(*items)), self.N)
                  for items in by_size.values()]
        return groups, np.array(slow, dtype=int), np.array(conds)

    # -- evaluation ------------------------------------------------------------------
    def evaluate(self, thetas):
        """Costs and gradients for a batch of parameter vectors.

        Parameters
        ----------
        thetas : (K, P) or (P,) array_like

        Returns
        -------
        costs : (K,) ndarray
            ``inf`` where some linearization is not Hurwitz, the vector is not finite,
            or some task's terms are numerically inconsistent (see :func:`terms_consistent`).
        grads : (K, P) ndarray
            Gradient with respect to ``theta``; ``nan`` rows where the cost is ``inf``.
        """
        return self.evaluate_tasks(thetas)[:2]

    def evaluate_tasks(self, thetas):
        """:meth:`evaluate` and the unweighted per-task H2 errors.

        Returns
        -------
        costs : (K,) ndarray
        grads : (K, P) ndarray
        task_costs : (K, M) ndarray
            ``inf`` rows where the cost is ``inf``.
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        if thetas.shape[-1] != self.n_params:
            raise InvalidInputError(f"parameter vectors must have length {self.n_params}, "
                             f"got {thetas.shape[-1]}")
        out = self._chunked(thetas)
        return tuple(a[0] for a in out) if single else out

    def _chunked(self, thetas):
        """:meth:`_evaluate` in chunks of at most :data:`CHUNK_ENTRIES` entries."""
        rows = max(1, CHUNK_ENTRIES // (self.M * self.N * self.N))
        if len(thetas) <= rows:
            return self._evaluate(thetas)
        parts = [self._evaluate(thetas[i:i + rows])
                 for i in range(0, len(thetas), rows)]
        return tuple(np.concatenate(a) for a in zip(*parts))

    def _evaluate(self, thetas):
        """:meth:`evaluate_tasks` for a (K, P) batch."""
        N = self.N
        # Entries beyond PARAMETER_LIMIT overflow in B B^T and the like: infeasible too.
        finite = np.all(np.abs(thetas) < PARAMETER_LIMIT, axis=1)
        if not finite.all():
            thetas = np.where(finite[:, None], thetas, 0.0)
        W, B, C, z = self.unpack(thetas)
        D = sigmoid(z)
        A_L = D[..., :, None] * W[:, None]                         # (K, M, N, N)
        A_L.reshape(A_L.shape[:-2] + (N * N,))[..., ::N + 1] -= 1.0  # the diagonal
        lam, V, Vinv, cond = eig_with_inverse(A_L)
        feasible = finite & np.all(lam.real.max(axis=-1) < -HURWITZ_MARGIN, axis=1)
        S12, S22, G, dB, dC, size = self._all_terms(feasible, lam, V, Vinv, B, C)
        task = self._h2 - 2.0 * S12 + S22
        # A task whose value fails the error estimate, or is inconsistent, is recomputed
        # on the accurate path, never clipped.
        with np.errstate(all="ignore"):
            doubt = fast_doubt(self._h2 + size, stiffness(A_L, lam))
            trusted = (cond < EIG_COND_LIMIT) & terms_consistent(self._h2, S12, S22) & (
                doubt <= FAST_RTOL * task)
        trusted[:, self._slow_tasks] = False
        for k, i in zip(*np.nonzero(~trusted & feasible[:, None])):
            try:
                with warnings.catch_warnings():
                    # SciPy notes nearly singular equations (trial points at the edge of
                    # the Hurwitz set); the accuracy estimate judges the result.
                    warnings.simplefilter("ignore", RuntimeWarning)
                    e = h2_error(self.targets[i].gramian, A_L[k, i], B[k], C[k],
                                 gradient=True)
            except (ValueError, np.linalg.LinAlgError):  # overflow inside the solvers
                feasible[k] = False
                continue
            if not (np.isfinite(e.value) and e.error <= ACCURATE_RTOL * max(e.scale, 0.0)
                    and e.value >= -e.error):
                feasible[k] = False    # not even the accurate path resolves this point
                continue
            # A value within its error of zero is zero: the true error is >= 0.
            task[k, i] = max(e.value, 0.0)
            G[k, i], dB[k, i], dC[k, i] = e.gradient
        task = np.where(feasible[:, None], task, np.inf)
        costs = np.where(feasible, np.where(feasible[:, None], task, 0.0) @ self.weights,
                         np.inf)
        w2 = 2.0 * self.weights
        gW = np.einsum("kia,kiab->kab", D * w2[:, None], G)
        gD = w2[:, None] * np.einsum("kiab,kab->kia", G, W)
        gB = np.einsum("kimn,i->kmn", dB, w2)
        gC = np.einsum("kimn,i->kmn", dC, w2)
        if self.gain_penalty:
            gain, (dW, dBg, dCg) = self.coordinates.gain(W, B, C)
            costs = costs + self.gain_penalty * gain
            gW, gB, gC = (gW + self.gain_penalty * dW, gB + self.gain_penalty * dBg,
                          gC + self.gain_penalty * dCg)
        grads = self.coordinates.gradient(gW, gB, gC, gD, D, z)
        if not feasible.all():
            grads[~feasible] = np.nan
        return costs, grads, task

    def _all_terms(self, feasible, lam, V, Vinv, B, C):
        """``S12``, ``S22`` (K, M), ``G``, ``dB``, ``dC`` and the modal magnitudes (K, M)
        of every task, by groups (:func:`modal_terms`).

        Rows that are not feasible are left at zero; so are the tasks of
        ``_slow_tasks``, which :meth:`evaluate` fills in on the accurate path.
        """
        K, M, N = lam.shape
        rows = np.flatnonzero(feasible)
        with np.errstate(all="ignore"):
            if rows.size == K and len(self._groups) == 1 and self._groups[0].tasks.size == M:
                # The common case: one group with every task, every row: no copies.
                return modal_terms(self._groups[0], lam, V, Vinv, B[:, None], C[:, None])
            S12, S22, size = np.zeros((K, M)), np.zeros((K, M)), np.zeros((K, M))
            G = np.zeros((K, M, N, N))
            dB = np.zeros((K, M) + B.shape[1:])
            dC = np.zeros((K, M) + C.shape[1:])
            for group in self._groups:
                sel = np.ix_(rows, group.tasks)
                out = modal_terms(group, lam[sel], V[sel], Vinv[sel], B[rows, None],
                                  C[rows, None])
                for arr, val in zip((S12, S22, G, dB, dC, size), out):
                    arr[sel] = val
        return S12, S22, G, dB, dC, size


def modal_controllability_terms(group, lam, VinvT, B, out=None):
    """The controllability side of a group's terms in the eigenbases.

    ``lam`` (K, G, N), ``VinvT = V^-T`` (K, G, N, N, C-contiguous), ``B`` (..., N, m)
    broadcasting to (K, G, N, m) (one per row, or one per task).
    Returns the rows ``rb = [b_i^T, b^T]`` (K, G, m, n + N) with ``b = V^-1 B``, the
    stacked ``X_all = [X12; X]`` (K, G, n + N, N) of the class docstring (written
    into ``out`` if given), and ``neg_inv = -1 / ([mu, lam]_a + lam_b)``, same shape.
    """
    N, lead = lam.shape[-1], lam.shape[:-1]
    n, m = group.mu.shape[-1], B.shape[-1]
    den = (np.ascontiguousarray(lam).view(float) @ group.pair_map).view(complex)
    den = den.reshape(lead + (n + N, N))
    den += group.shift
    neg_inv = np.divide(-1.0, den, out=den)
    rb = np.empty(lead + (m, n + N), dtype=complex)
    rb[..., :n] = np.swapaxes(group.b_i, -1, -2)
    # b^T = B^T V^-T: a real factor times a complex one is one real product with
    # the complex factor's float view.
    rb[..., n:] = (np.swapaxes(B, -1, -2) @ VinvT.view(float)).view(complex)
    X_all = _outer_sum(rb, rb[..., n:], out=out)
    X_all *= neg_inv
    return rb, X_all, neg_inv

def modal_terms(group, lam, V, Vinv, B, C):
    """Terms of a group of same-size tasks for a batch, in the eigenbases.

    ``lam`` (K, G, N), ``V``, ``Vinv`` (K, G, N, N), ``B`` (..., N, m) and ``C``
    (..., p, N) broadcasting to (K, G, N, m) and (K, G, p, N).
    Returns ``S12 = tr(C_i P12 C^T)``, ``S22 = tr(C P22 C^T)`` (K, G), ``G``,
    ``dB = Q12^T B_i + Q22 B``, ``dC = C P22 - C_i P12`` (see the class docstring) and
    the magnitude of the modal sums ``2 sum |X12 * c_i^T c| + sum |X * c^T c|`` (K, G),
    the scale of the error estimate of :data:`FAST_ERROR`.
    """
    N, lead = lam.shape[-1], lam.shape[:-1]
    n, m, p = group.mu.shape[-1], B.shape[-1], C.shape[-2]
    # right = [[X12, b_i], [X, b]], left = [[Y12^T, Y], [-c_i, c]]: their product is
    # [[Ghat, dBhat], [dChat, *]] (class docstring).
    # V^-T is C-contiguous as eig_with_inverse returns it (a copy only for subsets).
    VinvT = np.ascontiguousarray(np.swapaxes(Vinv, -1, -2))
    right = np.empty(lead + (n + N, N + m), dtype=complex)
    rb, X_all, neg_inv = modal_controllability_terms(
        group, lam, VinvT, B, out=right[..., :N])
    right[..., N:] = np.swapaxes(rb, -1, -2)
    left = np.empty(lead + (N + p, n + N), dtype=complex)
    rc = left[..., N:, :]
    rc[..., :n] = -group.c_i
    rc[..., n:] = (C @ np.ascontiguousarray(V).view(float)).view(complex)
    Y_raw = _outer_sum(rc, rc[..., n:])                       # [-c_i^T c; c^T c]
    # [Y12; Y] = Y_raw * neg_inv, and Y is symmetric: the top rows of left.
    np.multiply(Y_raw, neg_inv, out=np.swapaxes(left[..., :N, :], -1, -2))
    terms = X_all * Y_raw
    t = terms.real.sum(axis=-1)
    S12, S22 = -t[..., :n].sum(axis=-1), t[..., n:].sum(axis=-1)
    # The size of the modal sums: far-out minima (a neuron 1e6 times faster than the
    # rest) make their terms cancel to many digits, which ``|S12|`` and ``|S22|`` hide.
    size = np.abs(terms)
    magnitude = 2.0 * size[..., :n, :].sum(axis=(-2, -1)) + size[..., n:, :].sum(axis=(-2, -1))
    prod = _times(left, right)
    # G and dB share the left factor V^-T, G and dC the right factor V^T.
    prod[..., :N, :] = _times(VinvT, prod[..., :N, :])
    GdC = prod[..., :N].view(float) @ _real_part_right(np.swapaxes(V, -1, -2))
    return S12, S22, GdC[..., :N, :], prod[..., :N, N:].real, GdC[..., N:, :], magnitude
