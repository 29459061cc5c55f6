"""The batched objectives' solves in eigenbases.

The Gramian blocks of Theorem 2
as diagonal scalings, for stacks of linearizations and targets at once, and the
tests that decide when such a value is trusted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["EIG_COND_LIMIT", "FAST_RTOL", "FAST_ERROR", "ACCURATE_RTOL", "CONSISTENCY_TOL",
           "fast_doubt", "stiffness", "eig_with_inverse", "terms_consistent", "ModalGroup",
           "modal_controllability_terms", "modal_terms"]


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
#: ``lam_a + lam_b`` of the slow modes feel).  In the far-out valleys of open-loop fits
#: (where a neuron is many orders faster than the rest and the modal sums cancel to
#: many digits; the condition numbers of the eigenbases explain none of it) and around
#: closed-loop fits of COMPleib plants, the eigenbasis errors stay within a few times
#: this estimate (the measurements are in ``benchmarks/RESULTS.md``).  The optimizer
#: needs about one correct digit (a trust-region ratio), and reported costs always come
#: from the accurate path; a tighter test sent many more evaluations to the accurate
#: path for the same costs.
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

#: Relative tolerance of the consistency test on each task's H2 terms (see
#: :meth:`MultiTaskObjective.evaluate`).
CONSISTENCY_TOL = 1e-9


def eig_with_inverse(A):
    """Batched eigendecompositions with inverses and conditions.

    Batched eigendecomposition ``A = V diag(lam) V^-1`` and the condition of ``V``.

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
    """Targets of one state size in their eigenbases.

    Targets of one state size ``n`` in their eigenbases, for a controller of order N.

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
