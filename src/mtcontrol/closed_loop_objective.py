"""The closed-loop objective: the multi-task H2 distance between desired and neural loops.

Side by side with :mod:`mtcontrol.multitask_objective` (the paper's objective on the
controllers), :class:`ClosedLoopObjective` compares the closed loops of each plant with
its desired controller and with the linearized neural controller, in the same
coordinates and with the same batched interface.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._defaults import HURWITZ_MARGIN, Z_MAX
from .activation import sigmoid
from .exceptions import InvalidInputError
from .loops import as_plants, loop_matrices
from .lti import h2_squared, kron_sum, solve_kron
from .multitask_objective import MultiTaskObjective
from .objective import resolve_weights

__all__ = ["ClosedLoopObjective"]


@dataclass(frozen=True)
class _Group:
    """Tasks whose loops have equal sizes, with their constant matrices stacked.

    ``tasks`` are the task indices; ``A_p`` (g, n_p, n_p), ``B_p``, ``C_p`` the plants;
    ``A_d`` (g, n_d, n_d, shifted), ``B_d``, ``C_d`` the desired loops, ``C_n`` the
    neural loops' output matrices; ``BnBn``, ``CnCn``, ``BdBn``, ``CdCn`` the
    right-hand sides of the Gramian equations; ``h2`` the desired loops' (shifted)
    squared norms.
    """

    tasks: np.ndarray
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    A_d: np.ndarray
    C_d: np.ndarray
    C_n: np.ndarray
    BnBn: np.ndarray
    CnCn: np.ndarray
    BdBn: np.ndarray
    CdCn: np.ndarray
    h2: np.ndarray


class ClosedLoopObjective(MultiTaskObjective):
    """The multi-task H2 distance between desired and neural closed loops.

    For task ``i`` with plant ``(A_p, B_p, C_p)`` and desired controller
    ``(A_i, B_i, C_i)`` the desired loop is ``A_d = [[A_p, B_p C_i], [B_i C_p, A_i]]``
    and the linearized neural loop ``A_n = [[A_p, B_p C], [B C_p, -I + D_i W]]``, both
    with input ``B_p`` into the plant and output ``C_p`` (the closed loop of Fig. 2).
    The cost is::

        J = sum_i w_i || (A_d - s I, B_d, C_d) - (A_n - s I, B_n, C_n) ||_H2^2
            + mu sum_i tr P_i

    with the *stability shift* ``s`` (0: the plain closed-loop H2 error; ``s > 0``
    discounts by ``e^{-2 s t}``, which makes the cost finite for loops whose poles lie
    left of ``s``) and an optional *barrier* ``mu >= 0`` (``P_i`` the Gramian of
    ``(A_n,i - s I, I, I)``, which grows without bound as any pole of loop ``i``
    approaches ``s``); the continuation of :func:`fit_closed_loop` uses both to reach
    the stable set from an unstable start.  The cost is ``inf`` where some neural loop
    has a pole with real part ``>= s`` or some ``-I + D_i W`` is not Hurwitz (the
    controller must stay stable on its own, as the desired controllers are).

    The error system is block diagonal as in Theorem 2, so with ``P12``, ``P22``,
    ``Q12``, ``Q22`` its Gramian blocks, ``G = Q12^T P12 + Q22 P22`` is
    ``(1/2) dJ_i/dA_n`` and the chain rule through ``A_n`` gives
    ``dJ/dC = 2 B_p^T G_12``, ``dJ/dB = 2 G_21 C_p^T``, ``dJ/dW = 2 D_i G_22`` and
    ``dJ/d(D_i)_h = 2 (G_22 W^T)_hh`` (``G_jk`` the plant/controller blocks).

    The coordinates (``theta = [W, B, C, zeta]``, ``z = z_max tanh(zeta / z_max)``)
    and the interface are those of :class:`~mtcontrol.multitask_objective.MultiTaskObjective`,
    so :func:`mtcontrol.optimize.batch_bfgs` drives it.  The Gramian blocks are solved in
    Kronecker form, vectorized over the batch and over tasks of equal loop size: the
    loops are small (plant plus controller states).

    Parameters
    ----------
    targets : sequence
        The desired controllers (stable, strictly proper).
    plants : sequence of control.StateSpace
        One plant per target, ``m`` outputs and ``p`` inputs.
    N : int
    weights : None, "relative" or (M,) array_like
        ``None``: ones; ``"relative"``: ``w_i = 1 / ||desired loop i||^2`` (at
        ``s = 0``), so that each term is a relative squared error -- the desired loops'
        norms differ by five orders of magnitude on the Fig. 2 plants.
    z_max : float
    shift : float
        The stability shift ``s``; must exceed every desired loop's spectral abscissa.
    barrier : float
        The barrier weight ``mu``.
    """

    def __init__(self, targets, plants, N, *, weights=None, z_max=Z_MAX, shift=0.0,
                 barrier=0.0):
        super().__init__(targets, N, weights=None, z_max=z_max)
        self.plants = as_plants(plants, self.M, m=self.m, p=self.p)
        self.shift = float(shift)
        self.barrier = float(barrier)
        if not np.isfinite(self.shift):
            raise InvalidInputError(f"shift must be finite, got {shift!r}")
        if not (self.barrier >= 0 and np.isfinite(self.barrier)):
            raise InvalidInputError(f"barrier must be a nonnegative number, got {barrier!r}")
        desired, norms0 = [], []
        for i, (P, t) in enumerate(zip(self.plants, self.targets)):
            A_d, B_d, C_d = loop_matrices(P, t.A, t.B, t.C)
            abscissa = np.linalg.eigvals(A_d).real.max()
            if abscissa >= min(0.0, self.shift):
                raise InvalidInputError(
                    f"desired loop {i} (plant {i} with target {i}) is not stable "
                    f"enough: largest pole real part {abscissa:.6g} "
                    f"(shift {self.shift:g})")
            norms0.append(h2_squared(A_d, B_d, C_d))
            desired.append((A_d - self.shift * np.eye(A_d.shape[0]), B_d, C_d))
        self.desired_h2_squared = np.array(norms0)
        if isinstance(weights, str) and weights == "relative":
            self.weights = 1.0 / self.desired_h2_squared
        elif isinstance(weights, str):
            raise InvalidInputError(
                f"weights must be None, 'relative' or an array, got {weights!r}")
        else:
            self.weights = resolve_weights(weights, self.targets)
        self._groups = self._make_groups(desired)

    def _make_groups(self, desired):
        keys = {}
        for i, (P, (A_d, _, _)) in enumerate(zip(self.plants, desired)):
            keys.setdefault((P.A.shape[0], A_d.shape[0]), []).append(i)
        groups = []
        for tasks in keys.values():
            def st(f, tasks=tasks):
                return np.stack([f(i) for i in tasks])

            B_n = st(lambda i: np.vstack([self.plants[i].B,
                                          np.zeros((self.N, self.plants[i].B.shape[1]))]))
            C_n = st(lambda i: np.hstack([self.plants[i].C,
                                          np.zeros((self.plants[i].C.shape[0], self.N))]))
            B_d = st(lambda i: desired[i][1])
            C_d = st(lambda i: desired[i][2])
            A_d = st(lambda i: desired[i][0])
            T = lambda X: np.swapaxes(X, -1, -2)  # noqa: E731
            groups.append(_Group(
                np.array(tasks), st(lambda i: self.plants[i].A), st(lambda i: self.plants[i].B),
                st(lambda i: self.plants[i].C), A_d, C_d, C_n,
                B_n @ T(B_n), T(C_n) @ C_n, B_d @ T(B_n), T(C_d) @ C_n,
                np.array([h2_squared(A_d[j], B_d[j], C_d[j]) for j in range(len(tasks))])))
        return groups

    def with_shift(self, shift, barrier=0.0) -> ClosedLoopObjective:
        """The same objective with another stability shift and barrier (weights kept)."""
        return ClosedLoopObjective(self.targets, self.plants, self.N, weights=self.weights,
                                   z_max=self.z_max, shift=shift, barrier=barrier)

    def _group_loops(self, g: _Group, W, B, C, A_L):
        """``A_n`` of the group's tasks, (K, g, n_p + N, n_p + N), unshifted."""
        K = W.shape[0]
        top = np.concatenate([np.broadcast_to(g.A_p, (K,) + g.A_p.shape),
                              np.einsum("gpm,kmn->kgpn", g.B_p, C)], axis=3)
        bottom = np.concatenate([np.einsum("knm,gma->kgna", B, g.C_p), A_L[:, g.tasks]], axis=3)
        return np.concatenate([top, bottom], axis=2)

    def neuralloop_matrices(self, thetas) -> list:
        """``A_n`` of every task's neural loop: a list of (K, n_p + N, n_p + N) arrays."""
        W, B, C, z = self.unpack(np.atleast_2d(thetas))
        A_L = -np.eye(self.N) + sigmoid(z)[..., :, None] * W[:, None]
        out = [None] * self.M
        for g in self._groups:
            A_n = self._group_loops(g, W, B, C, A_L)
            for j, i in enumerate(g.tasks):
                out[i] = A_n[:, j]
        return out

    def abscissae(self, thetas) -> np.ndarray:
        """Largest real part of each neural loop's poles, shape (K, M) (unshifted)."""
        return np.stack([np.linalg.eigvals(A).real.max(axis=-1)
                         for A in self.neuralloop_matrices(thetas)], axis=1)

    def evaluate_tasks(self, thetas):
        """Costs and gradients for a batch of parameter vectors (see the class docstring)
        and the unweighted per-loop errors.

        Returns ``(costs (K,), grads (K, P), errors (K, M))``; ``inf`` cost (``nan``
        gradient) where infeasible.  :meth:`evaluate` returns the first two.
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        K, N, M = thetas.shape[0], self.N, self.M
        finite = np.all(np.isfinite(thetas), axis=1)
        W, B, C, z = self.unpack(np.where(finite[:, None], thetas, 0.0))
        D = sigmoid(z)
        A_L = -np.eye(N) + D[..., :, None] * W[:, None]
        feasible = finite & np.all(np.linalg.eigvals(A_L).real.max(-1) < -HURWITZ_MARGIN, 1)
        loops = [self._group_loops(g, W, B, C, A_L) for g in self._groups]
        for A_n in loops:
            feasible &= np.all(np.linalg.eigvals(A_n).real.max(-1)
                               < self.shift - HURWITZ_MARGIN, axis=1)
        task = np.full((K, M), np.inf)
        grads = np.full((K, self.n_params), np.nan)
        extra = np.zeros(K)
        idx = np.flatnonzero(feasible)
        if idx.size:
            gW = np.zeros((idx.size, N, N))
            gB = np.zeros((idx.size, N, self.m))
            gC = np.zeros((idx.size, self.p, N))
            gD = np.zeros((idx.size, M, N))
            for g, A_n in zip(self._groups, loops):
                J, G, b = self._group_terms_safe(g, A_n[idx])
                task[idx[:, None], g.tasks] = J
                extra[idx] += self.barrier * b
                w2 = 2.0 * self.weights[g.tasks]
                n_p = g.A_p.shape[1]
                G22 = G[..., n_p:, n_p:]
                gC += np.einsum("g,gam,kgan->kmn", w2, g.B_p, G[..., :n_p, n_p:])
                gB += np.einsum("g,kgna,gpa->knp", w2, G[..., n_p:, :n_p], g.C_p)
                gW += np.einsum("g,kgh,kghl->khl", w2, D[idx][:, g.tasks], G22)
                gD[:, g.tasks] = w2[None, :, None] * np.einsum("kghl,khl->kgh", G22, W[idx])
            gz = gD * D[idx] * (1.0 - D[idx])
            if not np.isinf(self.z_max):
                gz = gz * (1.0 - (z[idx] / self.z_max) ** 2)
            k = idx.size
            grads[idx] = np.concatenate([gW.reshape(k, -1), gB.reshape(k, -1),
                                         gC.reshape(k, -1), gz.reshape(k, -1)], axis=1)
        costs = np.full(K, np.inf)
        costs[idx] = task[idx] @ self.weights + extra[idx]
        bad = ~np.isfinite(costs) | ~np.all(np.isfinite(grads), axis=1)
        costs[bad], grads[bad], task[bad] = np.inf, np.nan, np.inf
        if single:
            return costs[0], grads[0], task[0]
        return costs, grads, task

    def _group_terms_safe(self, g: _Group, A_n):
        """:meth:`_group_terms`, row by row where the batched solve hits a singular
        operator (possible in floating point for huge ``W``); such rows get ``nan``."""
        try:
            return self._group_terms(g, A_n)
        except np.linalg.LinAlgError:
            parts = []
            for k in range(A_n.shape[0]):
                try:
                    parts.append(self._group_terms(g, A_n[k:k + 1]))
                except np.linalg.LinAlgError:
                    n, G = len(g.tasks), A_n.shape[-1]
                    parts.append((np.full((1, n), np.nan), np.full((1, n, G, G), np.nan),
                                  np.full(1, np.nan)))
            return tuple(np.concatenate(x) for x in zip(*parts))

    def _group_terms(self, g: _Group, A_n):
        """Errors (k, g), ``G`` (k, g, n, n) with the barrier's part folded in, and the
        barrier's ``sum tr P`` (k,) for a batch of (unshifted) neural loops ``A_n``."""
        n, n_d = A_n.shape[-1], g.A_d.shape[-1]
        An = A_n - self.shift * np.eye(n)
        AnT = np.swapaxes(An, -1, -2)
        # P22: An X + X An^T = -Bn Bn^T;  Q22: An^T X + X An = -Cn^T Cn  (one batched solve,
        # with the barrier's identity right-hand sides as extra columns).
        op22 = kron_sum(np.stack([An, AnT]), np.stack([AnT, An]))
        rhs = [-g.BnBn, -g.CnCn]
        if self.barrier:
            eye = np.broadcast_to(-np.eye(n), g.BnBn.shape)
            rhs = [np.stack([r, eye], axis=-1) for r in rhs]
        else:
            rhs = [r[..., None] for r in rhs]
        X22 = solve_kron(op22, np.stack(rhs)[:, None], n, n)
        P22, Q22 = X22[0, ..., 0], X22[1, ..., 0]
        # P12: A_d X + X An^T = -B_d B_n^T;  Q12: A_d^T X + X An = C_d^T C_n.
        op12 = kron_sum(np.stack([g.A_d, np.swapaxes(g.A_d, -1, -2)])[:, None],
                         np.stack([AnT, An]))
        X12 = solve_kron(op12, np.stack([-g.BdBn, g.CdCn])[:, None, ..., None], n_d, n)
        P12, Q12 = X12[0, ..., 0], X12[1, ..., 0]
        J = (g.h2 - 2.0 * np.einsum("gpa,kgab,gpb->kg", g.C_d, P12, g.C_n)
             + np.einsum("gpa,kgab,gpb->kg", g.C_n, P22, g.C_n))
        G = np.swapaxes(Q12, -1, -2) @ P12 + Q22 @ P22
        b = np.zeros(A_n.shape[0])
        if self.barrier:
            PI, QI = X22[0, ..., 1], X22[1, ..., 1]
            b = np.trace(PI, axis1=-2, axis2=-1).sum(axis=1)
            G = G + (self.barrier / self.weights[g.tasks])[None, :, None, None] * (QI @ PI)
        return J, G, b
