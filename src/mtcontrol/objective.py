"""The multi-task H2 objective (paper eq. 5) and its gradient (Theorem 2).

For targets ``Sigma_i^D = (A_i, B_i, C_i)`` and linearizations
``Sigma_i^L = (-I + D_i W, B, C)`` the cost is::

    J = sum_i w_i || Sigma_i^D - Sigma_i^L ||_H2^2

with weights ``w_i = 1`` in the paper.  Each term is computed through the Gramians of
the error system ``A_err = blkdiag(A_i, A_L)``, ``B_err = [B_i; B]``,
``C_err = [C_i, -C]``.  Because ``A_err`` is block diagonal the Gramians split:

* ``P11``, ``Q11`` depend on the target only and are computed once;
* ``P12`` solves ``A_i P12 + P12 A_L^T + B_i B^T = 0`` (Sylvester),
  ``Q12`` solves ``A_i^T Q12 + Q12 A_L - C_i^T C = 0``;
* ``P22`` solves ``A_L P22 + P22 A_L^T + B B^T = 0`` (Lyapunov, N x N), likewise ``Q22``;

and ``J_i = tr(C_i P11 C_i^T) - 2 tr(C_i P12 C^T) + tr(C P22 C^T)``.  Theorem 2, with
``G_i = Q12^T P12 + Q22 P22``, gives::

    dJ/dW        = 2 sum_i w_i D_i G_i
    dJ/dB        = 2 sum_i w_i (Q12^T B_i + Q22 B)
    dJ/dC        = 2 sum_i w_i (C P22 - C_i P12)
    dJ/d(D_i)_hh = 2 w_i (G_i W^T)_hh

This module is the reference implementation, one task at a time with SciPy's solvers;
it is what every faster evaluation in the package is tested against.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .activation import sigmoid
from .targets import as_targets

__all__ = [
    "cost_and_gradient",
    "task_costs",
    "resolve_weights",
    "PreparedTarget",
    "prepare_targets",
    "NotHurwitzError",
    "MultiTaskObjective",
    "ProjectedObjective",
]

#: Linearizations whose spectral abscissa is above ``-HURWITZ_MARGIN`` count as unstable.
HURWITZ_MARGIN = 1e-9


class NotHurwitzError(ValueError):
    """A linearization ``-I + D_i W`` is not Hurwitz, so its H2 error is infinite."""


@dataclass(frozen=True)
class PreparedTarget:
    """A target with the Gramian blocks that do not depend on the controller.

    ``P11`` and ``Q11`` are the target's controllability and observability Gramians and
    ``h2_squared = tr(C P11 C^T)`` its squared H2 norm.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    P11: np.ndarray
    Q11: np.ndarray
    h2_squared: float


def prepare_targets(targets) -> list[PreparedTarget]:
    """Validate targets (:func:`mtcontrol.targets.as_targets`) and precompute P11, Q11."""
    if targets and all(isinstance(t, PreparedTarget) for t in targets):
        return list(targets)
    out = []
    for A, B, C in as_targets(targets):
        P11 = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
        Q11 = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
        out.append(PreparedTarget(A, B, C, P11, Q11, float(np.trace(C @ P11 @ C.T))))
    return out


def resolve_weights(weights, targets) -> np.ndarray:
    """Per-task weights ``w_i`` as an (M,) array.

    Parameters
    ----------
    weights : None, "relative" or (M,) array_like
        ``None``: all ones (the paper's objective).  ``"relative"``:
        ``w_i = 1 / ||Sigma_i^D||_H2^2``, so each term is a relative squared error and a
        target with a small norm is not ignored.  An array: positive finite weights.
    targets : sequence of PreparedTarget
    """
    M = len(targets)
    if weights is None:
        return np.ones(M)
    if isinstance(weights, str):
        if weights != "relative":
            raise ValueError(f"weights must be None, 'relative' or an array, got {weights!r}")
        norms = np.array([t.h2_squared for t in targets])
        zero = np.flatnonzero(norms <= 0)
        if zero.size:
            raise ValueError(f"weights='relative': target {zero[0]} has zero H2 norm")
        return 1.0 / norms
    w = np.asarray(weights, dtype=float)
    if w.shape != (M,):
        raise ValueError(f"weights must have shape ({M},) (one per target), got {w.shape}")
    bad = np.flatnonzero(~np.isfinite(w) | (w <= 0))
    if bad.size:
        raise ValueError(f"weights[{bad[0]}] = {float(w[bad[0]])!r} is not a positive finite number")
    return w


def check_parameters(W, B, C, D, targets):
    """Validate controller parameters against prepared targets; return float64 copies."""
    W = np.asarray(W, dtype=float)
    B = np.asarray(B, dtype=float)
    C = np.asarray(C, dtype=float)
    D = np.asarray(D, dtype=float)
    if W.ndim != 2 or W.shape[0] != W.shape[1]:
        raise ValueError(f"W must be square, got shape {W.shape}")
    N = W.shape[0]
    m, p = targets[0].B.shape[1], targets[0].C.shape[0]
    M = len(targets)
    for name, arr, shape in (("B", B, (N, m)), ("C", C, (p, N)), ("D", D, (M, N))):
        if arr.shape != shape:
            raise ValueError(f"{name} must have shape {shape} for these targets, got {arr.shape}")
    for name, arr in (("W", W), ("B", B), ("C", C), ("D", D)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} has NaN or inf entries")
    return W, B, C, D


def _task_terms(t: PreparedTarget, A_L, B, C):
    """H2 error of one task and the blocks that Theorem 2 needs."""
    P12 = scipy.linalg.solve_sylvester(t.A, A_L.T, -t.B @ B.T)
    Q12 = scipy.linalg.solve_sylvester(t.A.T, A_L, t.C.T @ C)
    P22 = scipy.linalg.solve_continuous_lyapunov(A_L, -B @ B.T)
    Q22 = scipy.linalg.solve_continuous_lyapunov(A_L.T, -C.T @ C)
    J = t.h2_squared - 2.0 * np.sum((t.C @ P12) * C) + np.sum((C @ P22) * C)
    G = Q12.T @ P12 + Q22 @ P22
    dB = Q12.T @ t.B + Q22 @ B
    dC = C @ P22 - t.C @ P12
    return J, G, dB, dC


def _linearizations(W, D):
    N = W.shape[0]
    A_L = -np.eye(N)[None] + D[:, :, None] * W[None]
    for i, A in enumerate(A_L):
        eig = np.linalg.eigvals(A)
        worst = eig[np.argmax(eig.real)]
        if worst.real >= -HURWITZ_MARGIN:
            raise NotHurwitzError(
                f"linearization {i} (-I + D_{i} W) is not Hurwitz: eigenvalue {worst:.6g}; "
                "its H2 error is infinite"
            )
    return A_L


def cost_and_gradient(W, B, C, D, targets, *, weights=None, return_task_costs=False):
    """Multi-task cost ``J`` (paper eq. 5) and its gradient (Theorem 2).

    Parameters
    ----------
    W : (N, N) array_like
    B : (N, m) array_like
    C : (p, N) array_like
    D : (M, N) array_like
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence
        ``M`` targets (control.StateSpace, scipy.signal.StateSpace or (A, B, C)); state
        sizes may differ.
    weights : None, "relative" or (M,) array_like
        See :func:`resolve_weights`.  ``None`` is the paper's objective.
    return_task_costs : bool
        Also return the unweighted per-task H2 errors ``||Sigma_i^D - Sigma_i^L||^2``.

    Returns
    -------
    J : float
    grads : dict
        ``"W"`` (N, N), ``"B"`` (N, m), ``"C"`` (p, N), ``"D"`` (M, N).
    task_costs : (M,) ndarray, only if ``return_task_costs``

    Raises
    ------
    NotHurwitzError
        If some ``-I + D_i W`` is not Hurwitz.
    """
    targets = prepare_targets(targets)
    W, B, C, D = check_parameters(W, B, C, D, targets)
    w = resolve_weights(weights, targets)
    A_L = _linearizations(W, D)
    costs = np.empty(len(targets))
    gW = np.zeros_like(W)
    gB = np.zeros_like(B)
    gC = np.zeros_like(C)
    gD = np.zeros_like(D)
    for i, t in enumerate(targets):
        J_i, G, dB, dC = _task_terms(t, A_L[i], B, C)
        costs[i] = J_i
        gW += 2.0 * w[i] * D[i][:, None] * G
        gB += 2.0 * w[i] * dB
        gC += 2.0 * w[i] * dC
        gD[i] = 2.0 * w[i] * np.einsum("hl,hl->h", G, W)
    grads = {"W": gW, "B": gB, "C": gC, "D": gD}
    J = float(w @ costs)
    if return_task_costs:
        return J, grads, costs
    return J, grads


def task_costs(W, B, C, D, targets) -> np.ndarray:
    """Unweighted per-task H2 errors ``||Sigma_i^D - Sigma_i^L||_H2^2``, shape (M,)."""
    return cost_and_gradient(W, B, C, D, targets, return_task_costs=True)[2]


# ---------------------------------------------------------------------------------------
# The objective in the optimizer's coordinates, batched over parameter sets.
# ---------------------------------------------------------------------------------------

#: Eigenvector matrices whose Frobenius condition number ``||V||_F ||V^-1||_F`` exceeds
#: this fall back to SciPy's Schur-based solvers (Bartels-Stewart), which do not need
#: diagonalizability.  Errors of the eigenbasis solve grow like ``cond(V)^2 * eps``.
EIG_COND_LIMIT = 1e5

#: Parameter vectors with an entry of at least this magnitude count as infeasible.
PARAMETER_LIMIT = 1e100

#: Relative tolerance of the consistency test on each task's H2 terms (see
#: :meth:`MultiTaskObjective.evaluate`).
CONSISTENCY_TOL = 1e-9


def _eig_with_inverse(A):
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


def _consistent(h2, S12, S22):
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
class _ModalGroup:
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


class MultiTaskObjective:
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
    terms fail the consistency test of :func:`_consistent` makes the cost ``inf``.
    """

    def __init__(self, targets, N, *, weights=None, z_max=20.0):
        if isinstance(N, bool) or int(N) != N or N < 1:
            raise ValueError(f"N (the controller order) must be a positive integer, got {N!r}")
        if not (z_max > 0):
            raise ValueError(f"z_max must be positive (or inf), got {z_max!r}")
        self.targets = prepare_targets(targets)
        self.N = int(N)
        self.M = len(self.targets)
        self.m = self.targets[0].B.shape[1]
        self.p = self.targets[0].C.shape[0]
        self.weights = resolve_weights(weights, self.targets)
        self.z_max = float(z_max)
        self._zeta_lim = self.z_max * np.arctanh(1 - 1e-12)
        N, m, p, M = self.N, self.m, self.p, self.M
        self._sizes = (N * N, N * m, p * N, M * N)
        self.n_params = sum(self._sizes)
        self._split = np.cumsum(self._sizes)[:-1]
        self._groups, self._slow_tasks = self._modal_groups()
        self._h2 = np.array([t.h2_squared for t in self.targets])

    def _modal_groups(self):
        """Targets with well-conditioned eigenbases as :class:`_ModalGroup` s (one per
        state size), and the indices of the targets that always take the reference path.
        """
        by_size, slow = {}, []
        for i, t in enumerate(self.targets):
            mu, U, Uinv, cond = _eig_with_inverse(t.A)
            if cond < EIG_COND_LIMIT:
                by_size.setdefault(t.A.shape[0], []).append((i, mu, Uinv @ t.B, t.C @ U))
            else:
                slow.append(i)
        groups = [_ModalGroup.build(*(np.stack(field) for field in zip(*items)), self.N)
                  for items in by_size.values()]
        return groups, np.array(slow, dtype=int)

    # -- coordinates -----------------------------------------------------------------
    def unpack(self, theta):
        """``theta`` (..., P) -> ``W`` (..., N, N), ``B``, ``C``, ``z`` (..., M, N)."""
        theta = np.asarray(theta, dtype=float)
        lead = theta.shape[:-1]
        s1, s2, s3 = self._split
        w, b, c, zeta = theta[..., :s1], theta[..., s1:s2], theta[..., s2:s3], theta[..., s3:]
        N, m, p, M = self.N, self.m, self.p, self.M
        return (w.reshape(lead + (N, N)), b.reshape(lead + (N, m)),
                c.reshape(lead + (p, N)), self.pre_activation(zeta.reshape(lead + (M, N))))

    def pre_activation(self, zeta):
        """``z = z_max tanh(zeta / z_max)`` (``zeta`` clipped so that ``|z| < z_max``)."""
        if np.isinf(self.z_max):
            return np.array(zeta, dtype=float)
        zeta = np.clip(np.asarray(zeta, dtype=float), -self._zeta_lim, self._zeta_lim)
        return self.z_max * np.tanh(zeta / self.z_max)

    def zeta_for(self, z):
        """Inverse of :meth:`pre_activation`; ``z`` is clipped just inside ``(-z_max, z_max)``."""
        z = np.asarray(z, dtype=float)
        if np.isinf(self.z_max):
            return z.copy()
        lim = self.z_max * (1 - 1e-12)
        return self.z_max * np.arctanh(np.clip(z, -lim, lim) / self.z_max)

    def pack(self, W, B, C, z):
        """Inverse of :meth:`unpack` (``z`` are pre-activations, ``|z| < z_max``)."""
        W, B, C, z = (np.asarray(a, dtype=float) for a in (W, B, C, z))
        lead = W.shape[:-2]
        parts = [W, B, C, self.zeta_for(z)]
        return np.concatenate([a.reshape(lead + (-1,)) for a in parts], axis=-1)

    # -- evaluation ------------------------------------------------------------------
    def evaluate(self, thetas, *, return_task_costs=False):
        """Costs and gradients for a batch of parameter vectors.

        Parameters
        ----------
        thetas : (K, P) or (P,) array_like

        Returns
        -------
        costs : (K,) ndarray
            ``inf`` where some linearization is not Hurwitz, the vector is not finite,
            or some task's terms are numerically inconsistent (see :func:`_consistent`).
        grads : (K, P) ndarray
            Gradient with respect to ``theta``; ``nan`` rows where the cost is ``inf``.
        task_costs : (K, M) ndarray, only with ``return_task_costs``
            Unweighted per-task H2 errors (``inf`` rows where the cost is ``inf``).
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        if thetas.shape[-1] != self.n_params:
            raise ValueError(f"parameter vectors must have length {self.n_params}, "
                             f"got {thetas.shape[-1]}")
        costs, grads, task, _ = self._evaluate(thetas)
        if single:
            costs, grads, task = costs[0], grads[0], task[0]
        if return_task_costs:
            return costs, grads, task
        return costs, grads

    def _evaluate(self, thetas, project=False):
        """:meth:`evaluate` for a (K, P) batch; with ``project`` the ``C`` in ``thetas`` is
        replaced by the optimal output matrix (:meth:`optimal_output`).  Also returns the
        ``C`` used, (K, p, N)."""
        K, N = thetas.shape[0], self.N
        # Entries beyond PARAMETER_LIMIT overflow in B B^T and the like: infeasible too.
        finite = np.all(np.abs(thetas) < PARAMETER_LIMIT, axis=1)
        if not finite.all():
            thetas = np.where(finite[:, None], thetas, 0.0)
        W, B, C, z = self.unpack(thetas)
        D = sigmoid(z)
        A_L = D[..., :, None] * W[:, None]                         # (K, M, N, N)
        A_L.reshape(A_L.shape[:-2] + (N * N,))[..., ::N + 1] -= 1.0  # the diagonal
        lam, V, Vinv, cond = _eig_with_inverse(A_L)
        feasible = finite & np.all(lam.real.max(axis=-1) < -HURWITZ_MARGIN, axis=1)
        slow = cond >= EIG_COND_LIMIT
        slow[:, self._slow_tasks] = True
        if project:
            C = self._optimal_output(feasible, slow, lam, V, Vinv, A_L, B)
        S12, S22, G, dB, dC = self._all_terms(feasible, lam, V, Vinv, B, C)
        for k, i in zip(*np.nonzero(slow & feasible[:, None])):
            try:
                with warnings.catch_warnings():
                    # SciPy notes nearly singular equations (trial points at the edge of
                    # the Hurwitz set); the consistency test below judges the result.
                    warnings.simplefilter("ignore", RuntimeWarning)
                    S12[k, i], S22[k, i], G[k, i], dB[k, i], dC[k, i] = \
                        self._reference_terms(i, A_L[k, i], B[k], C[k])
            except (ValueError, np.linalg.LinAlgError):  # overflow inside the solvers
                feasible[k] = False
        feasible &= np.all(_consistent(self._h2, S12, S22), axis=1)
        task = np.where(feasible[:, None], self._h2 - 2.0 * S12 + S22, np.inf)
        costs = np.where(feasible, np.where(feasible[:, None], task, 0.0) @ self.weights,
                         np.inf)
        w2 = 2.0 * self.weights
        grads = np.empty((K, self.n_params))
        gW, gB, gC, gz = (g.reshape((K,) + shape) for g, shape in zip(
            np.split(grads, self._split, axis=1), ((N, N), B.shape[1:], C.shape[1:], (self.M, N))))
        np.einsum("kia,kiab->kab", D * w2[:, None], G, out=gW)
        np.einsum("kiab,kab->kia", G, W, out=gz)
        gz *= w2[:, None] * D * (1.0 - D)
        if not np.isinf(self.z_max):
            gz *= 1.0 - (z / self.z_max) ** 2
        np.einsum("kimn,i->kmn", dB, w2, out=gB)
        np.einsum("kimn,i->kmn", dC, w2, out=gC)
        if not feasible.all():
            grads[~feasible] = np.nan
        return costs, grads, task, C

    def _optimal_output(self, feasible, slow, lam, V, Vinv, A_L, B):
        """The output matrix minimizing the cost for the given ``W``, ``B``, ``D``.

        The cost is quadratic in ``C``: ``dJ/dC = 2 sum_i w_i (C P22_i - C_i P12_i) = 0``
        gives ``C = (sum_i w_i C_i P12_i)(sum_i w_i P22_i)^-1``, with the Gramian blocks
        formed in the eigenbases (``P22 = V X V^T``, ``C_i P12 = c_i X12 V^T``).
        """
        K, M, N = lam.shape
        w = self.weights
        sum_P22 = np.zeros((K, N, N))
        sum_CP12 = np.zeros((K, self.p, N))
        rows = np.flatnonzero(feasible)
        with np.errstate(all="ignore"):
            for group in self._groups:
                sel = np.ix_(rows, group.tasks)
                Vs, n = V[sel], group.mu.shape[-1]
                VinvT = np.ascontiguousarray(np.swapaxes(Vinv[sel], -1, -2))
                _, X_all, _ = self._controllability_terms(group, lam[sel], VinvT, B[rows])
                c_i = np.broadcast_to(group.c_i, Vs.shape[:2] + group.c_i.shape[1:])
                # [C_i P12; P22] = Re([c_i X12; V X] V^T)
                T = np.concatenate([_times(c_i, X_all[..., :n, :]), _times(Vs, X_all[..., n:, :])],
                                   axis=-2)
                CP = T.view(float) @ _real_part_right(np.swapaxes(Vs, -1, -2))
                ok = ~slow[sel] * w[group.tasks]
                sum_CP12[rows] += np.einsum("kg,kgab->kab", ok, CP[..., :self.p, :])
                sum_P22[rows] += np.einsum("kg,kgab->kab", ok, CP[..., self.p:, :])
        for k, i in zip(*np.nonzero(slow & feasible[:, None])):
            t = self.targets[i]
            P12 = scipy.linalg.solve_sylvester(t.A, A_L[k, i].T, -t.B @ B[k].T)
            P22 = scipy.linalg.solve_continuous_lyapunov(A_L[k, i], -B[k] @ B[k].T)
            sum_P22[k] += w[i] * P22
            sum_CP12[k] += w[i] * t.C @ P12
        sum_P22[~feasible] = np.eye(N)
        sum_P22 = 0.5 * (sum_P22 + np.swapaxes(sum_P22, -1, -2))
        rhs = np.swapaxes(sum_CP12, -1, -2)
        try:
            C = np.linalg.solve(sum_P22, rhs)
        except np.linalg.LinAlgError:
            C = np.stack([np.linalg.lstsq(a, r, rcond=None)[0] for a, r in zip(sum_P22, rhs)])
        return np.swapaxes(C, -1, -2)

    def _all_terms(self, feasible, lam, V, Vinv, B, C):
        """``S12``, ``S22`` (K, M) and ``G``, ``dB``, ``dC`` of every task, by groups.

        Rows that are not feasible are left at zero; so are the tasks of
        ``_slow_tasks``, which :meth:`evaluate` fills in with the reference solvers.
        """
        K, M, N = lam.shape
        rows = np.flatnonzero(feasible)
        with np.errstate(all="ignore"):
            if rows.size == K and len(self._groups) == 1 and self._groups[0].tasks.size == M:
                # The common case: one group with every task, every row: no copies.
                return self._group_terms(self._groups[0], lam, V, Vinv, B, C)
            S12, S22 = np.zeros((K, M)), np.zeros((K, M))
            G = np.zeros((K, M, N, N))
            dB = np.zeros((K, M) + B.shape[1:])
            dC = np.zeros((K, M) + C.shape[1:])
            for group in self._groups:
                sel = np.ix_(rows, group.tasks)
                out = self._group_terms(group, lam[sel], V[sel], Vinv[sel], B[rows], C[rows])
                for arr, val in zip((S12, S22, G, dB, dC), out):
                    arr[sel] = val
        return S12, S22, G, dB, dC

    @staticmethod
    def _controllability_terms(group, lam, VinvT, B, out=None):
        """The controllability side of a group's terms in the eigenbases.

        ``lam`` (K, G, N), ``VinvT = V^-T`` (K, G, N, N, C-contiguous), ``B`` (K, N, m).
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
        rb[..., n:] = (np.swapaxes(B, -1, -2)[:, None] @ VinvT.view(float)).view(complex)
        X_all = _outer_sum(rb, rb[..., n:], out=out)
        X_all *= neg_inv
        return rb, X_all, neg_inv

    @staticmethod
    def _group_terms(group, lam, V, Vinv, B, C):
        """Terms of a group of same-size tasks for a batch, in the eigenbases.

        ``lam`` (K, G, N), ``V``, ``Vinv`` (K, G, N, N), ``B`` (K, N, m), ``C`` (K, p, N).
        Returns ``S12 = tr(C_i P12 C^T)``, ``S22 = tr(C P22 C^T)`` (K, G) and ``G``,
        ``dB = Q12^T B_i + Q22 B``, ``dC = C P22 - C_i P12`` (see the class docstring).
        """
        N, lead = lam.shape[-1], lam.shape[:-1]
        n, m, p = group.mu.shape[-1], B.shape[-1], C.shape[-2]
        # right = [[X12, b_i], [X, b]], left = [[Y12^T, Y], [-c_i, c]]: their product is
        # [[Ghat, dBhat], [dChat, *]] (class docstring).
        # V^-T is C-contiguous as _eig_with_inverse returns it (a copy only for subsets).
        VinvT = np.ascontiguousarray(np.swapaxes(Vinv, -1, -2))
        right = np.empty(lead + (n + N, N + m), dtype=complex)
        rb, X_all, neg_inv = MultiTaskObjective._controllability_terms(
            group, lam, VinvT, B, out=right[..., :N])
        right[..., N:] = np.swapaxes(rb, -1, -2)
        left = np.empty(lead + (N + p, n + N), dtype=complex)
        rc = left[..., N:, :]
        rc[..., :n] = -group.c_i
        rc[..., n:] = (C[:, None] @ np.ascontiguousarray(V).view(float)).view(complex)
        Y_raw = _outer_sum(rc, rc[..., n:])                       # [-c_i^T c; c^T c]
        # [Y12; Y] = Y_raw * neg_inv, and Y is symmetric: the top rows of left.
        np.multiply(Y_raw, neg_inv, out=np.swapaxes(left[..., :N, :], -1, -2))
        t = np.einsum("...ab,...ab->...a", X_all, Y_raw).real
        S12, S22 = -t[..., :n].sum(axis=-1), t[..., n:].sum(axis=-1)
        prod = _times(left, right)
        # G and dB share the left factor V^-T, G and dC the right factor V^T.
        prod[..., :N, :] = _times(VinvT, prod[..., :N, :])
        GdC = prod[..., :N].view(float) @ _real_part_right(np.swapaxes(V, -1, -2))
        return S12, S22, GdC[..., :N, :], prod[..., :N, N:].real, GdC[..., N:, :]

    def _reference_terms(self, i, A_L, B, C):
        """One task's terms with SciPy's Schur-based solvers (the fallback)."""
        t = self.targets[i]
        P12 = scipy.linalg.solve_sylvester(t.A, A_L.T, -t.B @ B.T)
        Q12 = scipy.linalg.solve_sylvester(t.A.T, A_L, t.C.T @ C)
        P22 = scipy.linalg.solve_continuous_lyapunov(A_L, -B @ B.T)
        Q22 = scipy.linalg.solve_continuous_lyapunov(A_L.T, -C.T @ C)
        return (np.sum((t.C @ P12) * C), np.sum((C @ P22) * C), Q12.T @ P12 + Q22 @ P22,
                Q12.T @ t.B + Q22 @ B, C @ P22 - t.C @ P12)


class ProjectedObjective:
    """The cost with ``C`` eliminated: ``J(W, B, z) = min_C J(W, B, C, z)``.

    The multi-task cost is a quadratic function of the output matrix ``C`` (for fixed
    ``W``, ``B`` and gains), minimized in closed form
    (:meth:`MultiTaskObjective._optimal_output`) -- the variable projection of separable
    least squares.  By the envelope theorem the gradient of the reduced cost is the
    gradient of the full cost in ``(W, B, zeta)`` at the optimal ``C``.  Parameter
    vectors are those of ``objective`` without the ``C`` block; :meth:`expand` returns
    the full vector.
    """

    def __init__(self, objective: MultiTaskObjective):
        self.objective = objective
        o = objective
        start = o.N * o.N + o.N * o.m
        self._c = slice(start, start + o.p * o.N)
        keep = np.ones(o.n_params, dtype=bool)
        keep[self._c] = False
        self._keep = np.flatnonzero(keep)
        self.n_params = self._keep.size

    def _full(self, thetas):
        thetas = np.atleast_2d(np.asarray(thetas, dtype=float))
        full = np.zeros((thetas.shape[0], self.objective.n_params))
        full[:, self._keep] = thetas
        return full

    def reduce(self, thetas):
        """Drop the ``C`` block of full parameter vectors."""
        return np.asarray(thetas, dtype=float)[..., self._keep]

    def expand(self, thetas):
        """Full parameter vectors with the optimal ``C``."""
        single = np.ndim(thetas) == 1
        full = self._full(thetas)
        C = self.objective._evaluate(full, project=True)[3]
        full[:, self._c] = C.reshape(full.shape[0], -1)
        return full[0] if single else full

    def evaluate(self, thetas):
        """Reduced costs (K,) and gradients (K, P - p N)."""
        single = np.ndim(thetas) == 1
        costs, grads, _, _ = self.objective._evaluate(self._full(thetas), project=True)
        grads = grads[:, self._keep]
        return (costs[0], grads[0]) if single else (costs, grads)
