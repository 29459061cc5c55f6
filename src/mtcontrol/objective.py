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

#: Eigenvector matrices with a condition number above this fall back to SciPy's
#: Schur-based solvers (Bartels-Stewart), which do not need diagonalizability.
EIG_COND_LIMIT = 1e5


def _eig_with_inverse(A):
    """Batched eigendecomposition ``A = V diag(lam) V^-1`` and the condition of ``V``."""
    lam, V = np.linalg.eig(A)
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(V)
        Vinv = np.linalg.inv(np.where(np.isfinite(cond)[..., None, None] & (cond < 1e15)[..., None, None], V, np.eye(V.shape[-1])))
    return lam, V, Vinv, np.where(np.isfinite(cond), cond, np.inf)


class MultiTaskObjective:
    """The weighted multi-task cost in the optimizer's coordinates, for many parameter sets.

    A parameter vector ``theta`` stacks ``W`` (N*N, row major), ``B`` (N*m), ``C`` (p*N)
    and an (M, N) block ``zeta``.  The pre-activations are
    ``z = z_max * tanh(zeta / z_max)``, so ``|z| < z_max`` always, and the gains are
    ``D = sigmoid(z)`` -- Theorem 1's coordinate, in which every ``D`` in (0, 1)^N is
    reachable and ``x_eq = softplus(z)``, ``d = z - W x_eq`` follow in closed form.
    Bounding ``z`` keeps ``x_eq`` and the command offset ``C x_eq`` moderate; the
    paper leaves ``D`` free, which corresponds to ``z_max = inf``.

    :meth:`evaluate` computes cost and gradient for a batch of vectors at once: each
    Lyapunov and Sylvester block is solved in the eigenbases of ``A_i`` (once per
    target) and of ``-I + D_i W`` (once per task and parameter set, shared by the P and
    Q solves), vectorized over the batch.  Where an eigenvector matrix is
    ill-conditioned (above ``EIG_COND_LIMIT``) that task falls back to the reference
    solvers of :func:`cost_and_gradient`.
    """

    def __init__(self, targets, N, *, weights=None, z_max=20.0):
        if int(N) != N or N < 1:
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
        N, m, p, M = self.N, self.m, self.p, self.M
        self._sizes = (N * N, N * m, p * N, M * N)
        self.n_params = sum(self._sizes)
        self._split = np.cumsum(self._sizes)[:-1]
        # Target eigenbases, computed once.
        self._modal = []
        for t in self.targets:
            mu, U, Uinv, cond = _eig_with_inverse(t.A)
            ok = cond < EIG_COND_LIMIT
            self._modal.append((mu, Uinv @ t.B, t.C @ U, U, Uinv) if ok else None)

    # -- coordinates -----------------------------------------------------------------
    def unpack(self, theta):
        """``theta`` (..., P) -> ``W`` (..., N, N), ``B``, ``C``, ``z`` (..., M, N)."""
        theta = np.asarray(theta, dtype=float)
        lead = theta.shape[:-1]
        w, b, c, zeta = np.split(theta, self._split, axis=-1)
        N, m, p, M = self.N, self.m, self.p, self.M
        return (w.reshape(lead + (N, N)), b.reshape(lead + (N, m)),
                c.reshape(lead + (p, N)), self.pre_activation(zeta.reshape(lead + (M, N))))

    def pre_activation(self, zeta):
        """``z = z_max tanh(zeta / z_max)``."""
        if np.isinf(self.z_max):
            return np.array(zeta, dtype=float)
        return self.z_max * np.tanh(np.asarray(zeta) / self.z_max)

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
            ``inf`` where some linearization is not Hurwitz (or the vector is not finite).
        grads : (K, P) ndarray
            Gradient with respect to ``theta``; ``nan`` rows where the cost is ``inf``.
        task_costs : (K, M) ndarray, only with ``return_task_costs``
            Unweighted per-task H2 errors.
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        K, N = thetas.shape[0], self.N
        W, B, C, z = self.unpack(thetas)
        D = sigmoid(z)
        A_L = -np.eye(N) + D[..., :, None] * W[:, None]          # (K, M, N, N)
        finite = np.all(np.isfinite(thetas), axis=1)
        A_L = np.where(finite[:, None, None, None], A_L, -np.eye(N))
        lam, V, Vinv, cond = _eig_with_inverse(A_L)
        feasible = finite & np.all(lam.real.max(axis=-1) < -HURWITZ_MARGIN, axis=1)
        task = np.zeros((K, self.M))
        G = np.zeros((K, self.M, N, N))
        gB = np.zeros_like(B)
        gC = np.zeros_like(C)
        BBt = B @ np.swapaxes(B, -1, -2)
        CtC = np.swapaxes(C, -1, -2) @ C
        for i, t in enumerate(self.targets):
            fast = feasible & (cond[:, i] < EIG_COND_LIMIT) & (self._modal[i] is not None)
            if fast.any():
                Ji, Gi, dBi, dCi = self._task_modal(i, lam[fast, i], V[fast, i], Vinv[fast, i],
                                                    B[fast], C[fast], BBt[fast], CtC[fast])
                task[fast, i], G[fast, i] = Ji, Gi
                gB[fast] += 2.0 * self.weights[i] * dBi
                gC[fast] += 2.0 * self.weights[i] * dCi
            for k in np.flatnonzero(feasible & ~fast):
                Ji, Gi, dBi, dCi = _task_terms(t, A_L[k, i], B[k], C[k])
                task[k, i], G[k, i] = Ji, Gi
                gB[k] += 2.0 * self.weights[i] * dBi
                gC[k] += 2.0 * self.weights[i] * dCi
        w = self.weights
        costs = np.where(feasible, task @ w, np.inf)
        gW = 2.0 * np.einsum("i,kih,kihl->khl", w, D, G)
        gD = 2.0 * w[None, :, None] * np.einsum("kihl,khl->kih", G, W)
        gz = gD * D * (1.0 - D)
        if not np.isinf(self.z_max):
            gz = gz * (1.0 - (z / self.z_max) ** 2)
        grads = np.concatenate([gW.reshape(K, -1), gB.reshape(K, -1), gC.reshape(K, -1),
                                gz.reshape(K, -1)], axis=1)
        grads[~feasible] = np.nan
        task[~feasible] = np.inf
        if single:
            costs, grads, task = costs[0], grads[0], task[0]
        if return_task_costs:
            return costs, grads, task
        return costs, grads

    def _task_modal(self, i, lam, V, Vinv, B, C, BBt, CtC):
        """One task's terms for a batch, in the eigenbases (see the module docstring)."""
        mu, Ub, Cu, U, Uinv = self._modal[i]
        t = self.targets[i]
        VB = Vinv @ B                                             # V^-1 B      (K, N, m)
        CV = C @ V                                                # C V         (K, p, N)
        lam_sum = lam[:, :, None] + lam[:, None, :]               # lam_a + lam_b
        mix = mu[None, :, None] + lam[:, None, :]                 # mu_a + lam_b
        # P22 = V X V^T,  X = -(V^-1 B)(V^-1 B)^T / (lam_a + lam_b)
        P22 = (V @ (-(VB @ np.swapaxes(VB, -1, -2)) / lam_sum) @ np.swapaxes(V, -1, -2)).real
        # Q22 = V^-T Y V^-1,  Y = -(C V)^T (C V) / (lam_a + lam_b)
        Q22 = (np.swapaxes(Vinv, -1, -2) @ (-(np.swapaxes(CV, -1, -2) @ CV) / lam_sum) @ Vinv).real
        # P12 = U X V^T,  X = -(U^-1 B_i)(V^-1 B)^T / (mu_a + lam_b)
        P12 = (U @ (-(Ub @ np.swapaxes(VB, -1, -2)) / mix) @ np.swapaxes(V, -1, -2)).real
        # Q12 = U^-T Y V^-1,  Y = (C_i U)^T (C V) / (mu_a + lam_b)
        Q12 = (Uinv.T @ ((Cu.T @ CV) / mix) @ Vinv).real
        J = t.h2_squared - 2.0 * np.einsum("pn,knq,kpq->k", t.C, P12, C) \
            + np.einsum("kpn,knq,kpq->k", C, P22, C)
        G = np.swapaxes(Q12, -1, -2) @ P12 + Q22 @ P22
        dB = np.swapaxes(Q12, -1, -2) @ t.B + Q22 @ B
        dC = C @ P22 - t.C @ P12
        return J, G, dB, dC
