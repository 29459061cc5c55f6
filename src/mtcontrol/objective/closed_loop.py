"""The closed-loop objective.

The closed-loop objective: the multi-task H2 distance between desired and neural loops.

Side by side with :mod:`mtcontrol.objective.batched` (the paper's objective on the
controllers), :class:`ClosedLoopObjective` compares the closed loops of each plant with
its desired controller and with the linearized neural controller, in the same
coordinates (:class:`~mtcontrol.objective.coordinates.NetworkCoordinates`, shared by composition)
and with the same batched interface.
"""

from __future__ import annotations

import copy
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .._defaults import Z_MAX
from .._validation import check_gain_penalty
from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..h2 import balancing_exponents, gramian, h2_error, scale_realization
from ..lti import hurwitz, is_hurwitz
from ..model.feedback import as_plants, loop_matrices
from ..model.targets import as_targets
from .coordinates import CoordinateViews, NetworkCoordinates
from .modal import (
    ACCURATE_RTOL,
    EIG_COND_LIMIT,
    FAST_RTOL,
    ModalGroup,
    eig_with_inverse,
    fast_doubt,
    modal_terms,
    stiffness,
    terms_consistent,
)
from .terms import is_prepared, prepare_targets, resolve_weights

__all__ = ["ClosedLoopObjective"]


@dataclass(frozen=True)
class _Group:
    """Tasks whose loops have equal sizes, with their constant matrices stacked.

    ``tasks`` are the task indices; ``A_p`` (g, n_p, n_p), ``B_p``, ``C_p`` the plants
    in their balanced realizations; ``B_n``, ``C_n`` the neural loops' input and output
    matrices; ``modal`` the desired loops (shifted, in their balanced realizations) in
    their eigenbases, as the batched objective keeps its targets
    (:class:`~mtcontrol.objective.batched.ModalGroup`), with ``desired_stiffness``
    their stiffness (:func:`~mtcontrol.objective.batched.stiffness`); ``h2`` the
    desired loops' (shifted) squared norms.
    """

    tasks: np.ndarray
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    B_n: np.ndarray
    C_n: np.ndarray
    modal: ModalGroup
    desired_stiffness: np.ndarray
    h2: np.ndarray


class ClosedLoopObjective(CoordinateViews):
    """The multi-task H2 distance between desired and neural closed loops.

    For task ``i`` with plant ``(A_p, B_p, C_p)`` and desired controller
    ``(A_i, B_i, C_i)`` the desired loop is ``A_d = [[A_p, B_p C_i], [B_i C_p, A_i]]``
    and the linearized neural loop ``A_n = [[A_p, B_p C], [B C_p, -I + D_i W]]``, both
    with input ``B_p`` into the plant and output ``C_p`` (the closed loop of Fig. 2).
    The cost is::

        J = sum_i w_i || (A_d - s I, B_d, C_d) - (A_n - s I, B_n, C_n) ||_H2^2
            + mu sum_i tr P_i + gain_penalty * gain(W, B, C)

    with the *stability shift* ``s`` (0: the plain closed-loop H2 error; ``s > 0``
    discounts by ``e^{-2 s t}``, which makes the cost finite for loops whose poles lie
    left of ``s``), an optional *barrier* ``mu >= 0`` (``P_i`` the Gramian of
    ``(A_n,i - s I, I, I)``, which grows without bound as any pole of loop ``i``
    approaches ``s``) and the conditioning term of
    :meth:`~mtcontrol.objective.coordinates.NetworkCoordinates.gain`; the continuation of
    :func:`fit_closed_loop` uses the shift and the barrier to reach the stable set from
    an unstable start.  The cost is ``inf`` where some neural loop has a pole with real
    part ``>= s`` or some ``-I + D_i W`` is not Hurwitz (the controller must stay stable
    on its own, as the desired controllers are).

    The error system is block diagonal as in Theorem 2, so with ``P12``, ``P22``,
    ``Q12``, ``Q22`` its Gramian blocks, ``G = Q12^T P12 + Q22 P22`` is
    ``(1/2) dJ_i/dA_n`` and the chain rule through ``A_n`` gives
    ``dJ/dC = 2 B_p^T G_12``, ``dJ/dB = 2 G_21 C_p^T``, ``dJ/dW = 2 D_i G_22`` and
    ``dJ/d(D_i)_h = 2 (G_22 W^T)_hh`` (``G_jk`` the plant/controller blocks).

    Numerics: the plants and the desired loops are taken in their balanced
    realizations (exact power-of-2 similarities,
    :func:`mtcontrol.h2.balancing_exponents`), and the fits hold the network in its
    balanced gauge (:meth:`~mtcontrol.objective.coordinates.NetworkCoordinates.balanced`).  The
    Gramian blocks are solved in Kronecker form, vectorized over the batch and over
    tasks of equal loop size (the loops are small); a task whose value fails the
    consistency test of the batched objective or its error estimate
    (:func:`~mtcontrol.objective.batched.fast_doubt`) is recomputed on the accurate
    path (:func:`mtcontrol.h2.h2_error`), never clipped, and a point the accurate path
    cannot resolve counts as infeasible.

    Parameters
    ----------
    targets : sequence
        The desired controllers (stable, strictly proper).
    plants : sequence of control.StateSpace
        One plant per target, ``m`` outputs and ``p`` inputs.
    N : int
        The controller order.
    weights : None, "relative" or (M,) array_like
        ``None``: ones; ``"relative"``: ``w_i = 1 / ||desired loop i||^2`` (at
        ``s = 0``), so that each term is a relative squared error -- the desired loops'
        norms differ by five orders of magnitude on the Fig. 2 plants.
    z_max : float
        Bound on the pre-activations.
    shift : float
        The stability shift ``s``; must exceed every desired loop's spectral abscissa.
    barrier : float
        The barrier weight ``mu``.
    gain_penalty : float
        Weight of the conditioning term (0: none).
    """

    def __init__(self, targets, plants, N, *, weights=None, z_max=Z_MAX, shift=0.0,
                 barrier=0.0, gain_penalty=0.0):
        self.targets = prepare_targets(targets if is_prepared(targets) else as_targets(targets))
        M, m, p = len(self.targets), self.targets[0].B.shape[1], self.targets[0].C.shape[0]
        self.coordinates = NetworkCoordinates(N, m, p, M, z_max=z_max)
        self.plants = as_plants(plants, M, m=m, p=p)
        self.gain_penalty = check_gain_penalty(gain_penalty)
        self.barrier = float(barrier)
        if not (self.barrier >= 0 and np.isfinite(self.barrier)):
            raise InvalidInputError(f"barrier must be a nonnegative number, got {barrier!r}")
        self._loops = [loop_matrices(P, t.A, t.B, t.C)
                       for P, t in zip(self.plants, self.targets)]
        self._abscissae = np.array([np.linalg.eigvals(A).real.max() for A, _, _ in self._loops])
        self.desired_h2_squared = np.array([gramian(*loop).h2 for loop in self._loops])
        if isinstance(weights, str) and weights == "relative":
            self.weights = 1.0 / self.desired_h2_squared
        elif isinstance(weights, str):
            raise InvalidInputError(
                f"weights must be None, 'relative' or an array, got {weights!r}")
        else:
            self.weights = resolve_weights(weights, self.targets)
        self._plant_gauge = [balancing_exponents(*P) for P in self.plants]
        self._set_shift(shift)

    def _set_shift(self, shift):
        self.shift = float(shift)
        if not np.isfinite(self.shift):
            raise InvalidInputError(f"shift must be finite, got {self.shift!r}")
        bad = np.flatnonzero(self._abscissae >= min(0.0, self.shift))
        if bad.size:
            i = int(bad[0])
            raise InvalidInputError(
                f"desired loop {i} (plant {i} with target {i}) is not stable "
                f"enough: largest pole real part {self._abscissae[i]:.6g} "
                f"(shift {self.shift:g})")
        self._desired = [gramian(A - self.shift * np.eye(A.shape[0]), B, C)
                         for A, B, C in self._loops]
        self._groups = self._make_groups()

    def _make_groups(self):
        keys = {}
        for i, (P, d) in enumerate(zip(self.plants, self._desired)):
            keys.setdefault((P.A.shape[0], d.A.shape[0]), []).append(i)
        groups = []
        for tasks in keys.values():
            plants = [scale_realization(*self.plants[i], self._plant_gauge[i]) for i in tasks]
            A_p, B_p, C_p = (np.stack(X) for X in zip(*plants))
            zeros_B = np.zeros((len(tasks), self.N, B_p.shape[-1]))
            zeros_C = np.zeros((len(tasks), C_p.shape[-2], self.N))
            B_n, C_n = np.concatenate([B_p, zeros_B], 1), np.concatenate([C_p, zeros_C], 2)
            desired = [self._desired[i] for i in tasks]
            eig = [eig_with_inverse(d.A) for d in desired]
            modal = ModalGroup.build(np.array(tasks), np.stack([e[0] for e in eig]),
                                     np.stack([e[2] @ d.B for e, d in zip(eig, desired)]),
                                     np.stack([d.C @ e[1] for e, d in zip(eig, desired)]),
                                     A_p.shape[-1] + self.N)
            groups.append(_Group(np.array(tasks), A_p, B_p, C_p, B_n, C_n, modal,
                                 np.array([stiffness(d.A, e[0]) for d, e in zip(desired, eig)]),
                                 np.array([d.h2 for d in desired])))
        return groups

    def with_shift(self, shift, barrier=0.0) -> ClosedLoopObjective:
        """The same objective with another stability shift and barrier (weights kept)."""
        other = copy.copy(self)
        other.barrier = float(barrier)
        if not (other.barrier >= 0 and np.isfinite(other.barrier)):
            raise InvalidInputError(f"barrier must be a nonnegative number, got {barrier!r}")
        if float(shift) != self.shift:
            other._set_shift(shift)
        return other

    def with_gain_penalty(self, gain_penalty) -> ClosedLoopObjective:
        """The same objective with another weight of the conditioning term."""
        other = copy.copy(self)
        other.gain_penalty = check_gain_penalty(gain_penalty)
        return other

    def _group_loops(self, g: _Group, W, B, C, A_L):
        """``A_n`` of the group's tasks, (K, g, n_p + N, n_p + N), unshifted."""
        K = W.shape[0]
        top = np.concatenate([np.broadcast_to(g.A_p, (K,) + g.A_p.shape),
                              np.einsum("gpm,kmn->kgpn", g.B_p, C)], axis=3)
        bottom = np.concatenate([np.einsum("knm,gma->kgna", B, g.C_p), A_L[:, g.tasks]], axis=3)
        return np.concatenate([top, bottom], axis=2)

    def _network(self, thetas):
        """``W``, ``B``, ``C``, ``z``, ``D`` and the linearizations ``A_L`` (K, M, N, N)."""
        W, B, C, z = self.unpack(thetas)
        D = sigmoid(z)
        return W, B, C, z, D, -np.eye(self.N) + D[..., :, None] * W[:, None]

    def neuralloop_matrices(self, thetas) -> list:
        """``A_n`` of every task's neural loop.

        A list of (K, n_p + N, n_p + N) arrays
        (the plants in their balanced realizations).
        """
        W, B, C, _, _, A_L = self._network(np.atleast_2d(thetas))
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

    def accurate_errors(self, theta):
        """Every loop's error on the accurate path.

        Every loop's error at one parameter vector on the accurate path
        (:func:`mtcontrol.h2.h2_error`), and its error estimate: (M,) arrays, ``inf``
        where a loop is unstable (its pole real part not below the shift).
        """
        errors, bounds = np.full(self.M, np.inf), np.full(self.M, np.inf)
        for i, A in enumerate(self.neuralloop_matrices(theta)):
            A = A[0] - self.shift * np.eye(A.shape[-1])
            if not is_hurwitz(A):
                continue
            g = next(g for g in self._groups if i in g.tasks)
            j = int(np.flatnonzero(g.tasks == i)[0])
            e = h2_error(self._desired[i], A, g.B_n[j], g.C_n[j])
            errors[i], bounds[i] = max(e.value, 0.0), e.error
        return errors, bounds

    def accurate_cost(self, theta) -> float:
        """The weighted loop errors on the accurate path.

        The weighted loop errors ``sum_i w_i J_i`` (the objective without the barrier
        and the conditioning term) at one parameter vector on the accurate path:
        ``inf`` where a loop is unstable or its value not resolved to ``ACCURATE_RTOL``
        of the desired loop's norm.
        """
        errors, bounds = self.accurate_errors(theta)
        if not np.all(bounds <= ACCURATE_RTOL * np.maximum(errors, self.desired_h2_squared)):
            return np.inf
        return float(self.weights @ errors)

    def evaluate(self, thetas):
        """Costs and gradients for a batch of parameter vectors.

        Costs (K,) and gradients (K, P) for a batch of parameter vectors (a single
        vector gives a scalar and a vector); ``inf`` and ``nan`` where infeasible.
        """
        return self.evaluate_tasks(thetas)[:2]

    def evaluate_tasks(self, thetas):
        """:meth:`evaluate` and the unweighted per-loop errors.

        Costs and gradients for a batch of parameter vectors (see the class docstring)
        and the unweighted per-loop errors.

        Returns ``(costs (K,), grads (K, P), errors (K, M))``; ``inf`` cost (``nan``
        gradient) where infeasible.  :meth:`evaluate` returns the first two.
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        K, N, M = thetas.shape[0], self.N, self.M
        finite = np.all(np.isfinite(thetas), axis=1)
        W, B, C, z, D, A_L = self._network(np.where(finite[:, None], thetas, 0.0))
        feasible = finite & np.all(hurwitz(np.linalg.eigvals(A_L).real.max(-1)), 1)
        loops = []
        for g in self._groups:
            A_n = self._group_loops(g, W, B, C, A_L)
            alpha = np.linalg.eigvals(A_n).real.max(-1)
            feasible &= np.all(hurwitz(alpha, self.shift), axis=1)
            loops.append(A_n)
        task = np.full((K, M), np.inf)
        extra = np.zeros(K)
        gW, gB, gC = np.zeros_like(W), np.zeros_like(B), np.zeros_like(C)
        gD = np.zeros((K, M, N))
        for g, A_n in zip(self._groups, loops):
            idx = np.flatnonzero(feasible)
            if not idx.size:
                break
            J, G, b, ok = self._terms(g, A_n[idx])
            feasible[idx[~ok]] = False
            task[idx[:, None], g.tasks] = J
            extra[idx] += self.barrier * b
            w2 = 2.0 * self.weights[g.tasks]
            n_p = g.A_p.shape[1]
            G22 = G[..., n_p:, n_p:]
            gC[idx] += np.einsum("g,gam,kgan->kmn", w2, g.B_p, G[..., :n_p, n_p:])
            gB[idx] += np.einsum("g,kgna,gpa->knp", w2, G[..., n_p:, :n_p], g.C_p)
            gW[idx] += np.einsum("g,kgh,kghl->khl", w2, D[idx][:, g.tasks], G22)
            gD[idx[:, None], g.tasks] = w2[None, :, None] * np.einsum("kghl,khl->kgh", G22,
                                                                      W[idx])
        costs = np.full(K, np.inf)
        idx = np.flatnonzero(feasible)
        costs[idx] = task[idx] @ self.weights + extra[idx]
        if self.gain_penalty:
            gain, (dW, dB, dC) = self.coordinates.gain(W, B, C)
            costs += self.gain_penalty * gain
            gW, gB, gC = (gW + self.gain_penalty * dW, gB + self.gain_penalty * dB,
                          gC + self.gain_penalty * dC)
        grads = self.coordinates.gradient(gW, gB, gC, gD, D, z)
        bad = ~feasible | ~np.isfinite(costs) | ~np.all(np.isfinite(grads), axis=1)
        costs[bad], grads[bad], task[bad] = np.inf, np.nan, np.inf
        if single:
            return costs[0], grads[0], task[0]
        return costs, grads, task

    def _terms(self, g: _Group, A_n):
        """Errors (k, g), ``G`` (k, g, n, n) with the barrier's part folded in, the
        barrier's ``sum tr P`` (k,) and which rows are resolved, for a batch of
        (unshifted) neural loops ``A_n``.

        The batched eigenbasis solves first; the tasks whose values fail their checks
        (an ill-conditioned eigenbasis, inconsistent terms, or an error estimate above
        ``FAST_RTOL`` of the value) then on the accurate path.
        """
        n = A_n.shape[-1]
        with np.errstate(all="ignore"):
            J, S12, S22, G, G_barrier, b, cond, size, stiff = self._group_terms(g, A_n)
            doubt = fast_doubt(g.h2 + size, np.maximum(stiff, g.desired_stiffness))
            trusted = ((cond < EIG_COND_LIMIT) & np.isfinite(J)
                       & terms_consistent(g.h2, S12, S22) & (doubt <= FAST_RTOL * J))
            if self.barrier:   # the barrier's solves share the eigenbasis
                trusted &= np.isfinite(b)
        ok = np.ones(A_n.shape[0], dtype=bool)
        for k, j in zip(*np.nonzero(~trusted)):
            i = g.tasks[j]
            An = A_n[k, j] - self.shift * np.eye(n)
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    e = h2_error(self._desired[i], An, g.B_n[j], g.C_n[j], gradient=True)
                    if self.barrier:
                        b[k, j], G_barrier[k, j] = self._barrier_terms(An, self.weights[i])
            except (ValueError, np.linalg.LinAlgError):
                ok[k] = False
                continue
            if not (np.isfinite(e.value) and e.error <= ACCURATE_RTOL * e.scale
                    and e.value >= -e.error):
                ok[k] = False       # not even the accurate path resolves this point
                continue
            J[k, j] = max(e.value, 0.0)    # within its error of zero is zero
            G[k, j] = e.gradient[0]
        return J, G + G_barrier, b.sum(axis=1), ok

    def _barrier_terms(self, An, weight):
        """``tr P_I`` and ``(mu / w) Q_I P_I`` of one (shifted) loop by SciPy's solvers."""
        P = scipy.linalg.solve_continuous_lyapunov(An, -np.eye(An.shape[0]))
        Q = scipy.linalg.solve_continuous_lyapunov(An.T, -np.eye(An.shape[0]))
        return np.trace(P), (self.barrier / weight) * (Q @ P)

    def _group_terms(self, g: _Group, A_n):
        """Errors and their terms ``S12``, ``S22`` (k, g), the matching part of ``G``
        and the barrier's part (k, g, n, n), the barrier's ``tr P_I`` (k, g) and the
        condition numbers of the eigenbases, the magnitudes of the modal sums and the
        loops' stiffness (k, g), for a batch of (unshifted) neural
        loops ``A_n``, in the eigenbases of the neural and the desired loops as in
        :class:`~mtcontrol.objective.batched.MultiTaskObjective`.

        With ``A_n - s I = V diag(lam) V^-1``, the barrier's Gramians are
        ``P_I = V X_I V^T``, ``X_I = -(V^-1 V^-T) / (lam_a + lam_b)``, and
        ``Q_I = V^-T Y_I V^-1``, ``Y_I = -(V^T V) / (lam_a + lam_b)``: ``tr P_I =
        sum(X_I * V^T V)`` and ``Q_I P_I = V^-T (Y_I X_I) V^T``.
        """
        n = A_n.shape[-1]
        An = A_n - self.shift * np.eye(n)
        lam, V, Vinv, cond = eig_with_inverse(An)
        S12, S22, G, _, _, size = modal_terms(g.modal, lam, V, Vinv, g.B_n, g.C_n)
        J = g.h2 - 2.0 * S12 + S22
        b = np.zeros(J.shape)
        G_barrier = np.zeros_like(G)
        if self.barrier:
            den = lam[..., :, None] + lam[..., None, :]
            VtV = np.swapaxes(V, -1, -2) @ V
            X_I = -(Vinv @ np.swapaxes(Vinv, -1, -2)) / den
            Y_I = -VtV / den
            b = np.sum(X_I * VtV, axis=(-2, -1)).real
            QP = (np.swapaxes(Vinv, -1, -2) @ (Y_I @ X_I) @ np.swapaxes(V, -1, -2)).real
            G_barrier = (self.barrier / self.weights[g.tasks])[None, :, None, None] * QP
        return J, S12, S22, G, G_barrier, b, cond, size, stiffness(An, lam)
