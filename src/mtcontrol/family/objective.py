"""Bias schedules over a plant family and their objectives.

A plant family ``plant_of(theta)`` (a pendulum of length ``theta``, a vehicle at speed
``theta``) is served by one network ``W``, ``B``, ``C`` and a *bias schedule*: the
pre-activations at equilibrium as a function of the family parameter,

    zeta(theta) = sum_k c_k L_k(s(theta)),      z(theta) = z_max tanh(zeta(theta) / z_max),

with ``L_k`` the Legendre polynomials in ``s = (2 theta - lo - hi) / (hi - lo)`` (``s``
in [-1, 1] on the fitted range; the Legendre basis keeps the coefficients of different
degrees on one scale), ``c_k`` one coefficient per neuron and degree, and ``zeta`` the
optimizer's coordinate of :class:`~mtcontrol.objective.coordinates.NetworkCoordinates` -- so that
``|z(theta)| < z_max`` at every ``theta``, inside the range or out of it, and
everything else follows from Theorem 1 (``D = sigmoid(z)``, ``x_eq = softplus(z)``,
``d = z - W x_eq``).  "affine" is ``z0 + s z1`` per neuron (in ``zeta``; for
``|z| << z_max`` in ``z`` too), "quadratic" adds ``s^2``.

At the training members the schedule gives each task's ``zeta_i`` through a *linear*
map of the coefficients, so any objective of the network's coordinates composes with it:
:class:`ScheduledObjective` evaluates the base objective (the closed-loop objective of
the training members, or the open-loop one for the starts) at ``[W, B, C, Phi c]`` and
pulls its gradient back by ``Phi^T`` (``Phi`` the basis at the training members).
Between the members :class:`CollocationLoops` keeps the loops of the scheduled network
stable: the objective is ``inf`` where one is not, so that the optimizers' rejection of
infeasible steps keeps every collocation loop stable, and in the stability continuation
they carry the same shift and barrier as the training loops.
"""

from __future__ import annotations

import copy
import warnings

import numpy as np
import scipy.linalg
from numpy.polynomial import legendre

from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..h2 import balancing_exponents, scale_realization
from ..lti import hurwitz
from ..model.feedback import as_plants
from ..objective.modal import EIG_COND_LIMIT, eig_with_inverse

__all__ = ["SCHEDULES", "Schedule", "CollocationLoops", "ScheduledObjective",
           "lyapunov_trace"]

#: The kinds of schedule and their polynomial degree.
SCHEDULES = {"affine": 1, "quadratic": 2}


class Schedule:
    """A polynomial bias schedule's basis over a parameter range.

    Parameters
    ----------
    kind : {"affine", "quadratic"}
        The degree of the schedule (:data:`SCHEDULES`).
    lo, hi : float
        The range that maps to ``s`` in [-1, 1] (the training members' span).

    Attributes
    ----------
    degree, size : int
        The polynomial degree and the number of basis functions (``degree + 1``).
    """

    def __init__(self, kind, lo, hi):
        if kind not in SCHEDULES:
            raise InvalidInputError(f"schedule must be one of {tuple(SCHEDULES)}, got {kind!r}")
        lo, hi = float(lo), float(hi)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise InvalidInputError(f"the schedule's range needs lo < hi (finite), got "
                                    f"[{lo!r}, {hi!r}]")
        self.kind, self.lo, self.hi = kind, lo, hi
        self.degree = SCHEDULES[kind]
        self.size = self.degree + 1

    def __repr__(self) -> str:
        return f"Schedule({self.kind!r}, {self.lo:g}, {self.hi:g})"

    def _unit(self, thetas) -> np.ndarray:
        """``s``: the training range mapped onto [-1, 1], where the Legendre basis lives."""
        t = np.atleast_1d(np.asarray(thetas, dtype=float))
        return (2.0 * t - self.lo - self.hi) / (self.hi - self.lo)

    def basis(self, thetas) -> np.ndarray:
        """The basis functions at ``thetas``, (K, size).

        The Legendre polynomials in ``s`` (:meth:`_unit`).

        Parameters
        ----------
        thetas : float or (K,) array_like
            Family parameters.

        Returns
        -------
        (K, size) ndarray
        """
        s = self._unit(thetas)
        return legendre.legvander(s, self.degree)

    def basis_derivative(self, thetas) -> np.ndarray:
        """The basis functions' derivatives at ``thetas``.

        Parameters
        ----------
        thetas : float or (K,) array_like
            Family parameters.

        Returns
        -------
        (K, size) ndarray
        """
        s = self._unit(thetas)
        columns = [legendre.legval(s, legendre.legder(np.eye(self.size)[k]))
                   if k else np.zeros_like(s) for k in range(self.size)]
        return np.stack(columns, axis=-1) * (2.0 / (self.hi - self.lo))

    def fit(self, thetas, zetas) -> np.ndarray:
        """The coefficients whose schedule is closest to ``zetas``.

        The coefficients (size, N) whose schedule is closest to ``zetas`` (K, N) at
        ``thetas`` in the least-squares sense (exact when ``K <= size``).

        Parameters
        ----------
        thetas : (K,) array_like
            Family parameters.
        zetas : (K, N) array_like
            Coordinates ``zeta`` to match.

        Returns
        -------
        (size, N) ndarray
        """
        return np.linalg.lstsq(self.basis(thetas), np.asarray(zetas, dtype=float),
                               rcond=None)[0]


def lyapunov_trace(A):
    """``tr P`` and ``Q P`` for a batch of Hurwitz matrices.

    ``tr P`` and ``Q P`` for a batch of Hurwitz matrices ``A`` (..., n, n), where
    ``A P + P A^T = -I`` and ``A^T Q + Q A = -I``; ``d tr P / dA = 2 Q P``.

    In the eigenbasis ``A = V diag(lam) V^-1``: ``P = V X V^T``, ``X = -(V^-1 V^-T) /
    (lam_a + lam_b)``, ``Q = V^-T Y V^-1``, ``Y = -(V^T V) / (lam_a + lam_b)``, so
    ``tr P = sum(X * V^T V)`` and ``Q P = V^-T Y X V^T``; matrices whose eigenbasis is
    ill-conditioned (:data:`~mtcontrol.objective.batched.EIG_COND_LIMIT`) take SciPy's
    Schur-based solver.

    Parameters
    ----------
    A : (..., n, n) array_like
        Hurwitz matrices.

    Returns
    -------
    trace : (...) ndarray
    QP : (..., n, n) ndarray
    """
    A = np.asarray(A, dtype=float)
    n = A.shape[-1]
    with np.errstate(all="ignore"):
        lam, V, Vinv, cond = eig_with_inverse(A)
        den = lam[..., :, None] + lam[..., None, :]
        VtV = np.swapaxes(V, -1, -2) @ V
        X = -(Vinv @ np.swapaxes(Vinv, -1, -2)) / den
        Y = -VtV / den
        trace = np.sum(X * VtV, axis=(-2, -1)).real
        QP = (np.swapaxes(Vinv, -1, -2) @ (Y @ X) @ np.swapaxes(V, -1, -2)).real
    flat_A, flat_t, flat_QP = (A.reshape(-1, n, n), trace.reshape(-1), QP.reshape(-1, n, n))
    for k in np.flatnonzero(~(cond.reshape(-1) < EIG_COND_LIMIT) | ~np.isfinite(flat_t)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            P = scipy.linalg.solve_continuous_lyapunov(flat_A[k], -np.eye(n))
            Q = scipy.linalg.solve_continuous_lyapunov(flat_A[k].T, -np.eye(n))
        flat_t[k], flat_QP[k] = np.trace(P), Q @ P
    return flat_t.reshape(trace.shape), flat_QP.reshape(QP.shape)


class CollocationLoops:
    """The scheduled network's loops at collocation parameters.

    Loop ``j`` is ``A_n,j = [[A_p, B_p C], [B C_p, -I + D_j W]]`` (the plant in its
    balanced realization, :func:`mtcontrol.h2.balancing_exponents`), ``D_j =
    sigmoid(z(theta_j))``.  Only its stability enters the objectives (no desired
    controller is needed there): it must have every pole left of ``shift`` (else the
    cost is ``inf``), and with a barrier weight ``mu`` the term ``mu sum_j tr P_j``
    (``P_j`` the Gramian of ``(A_n,j - shift I, I, I)``, :func:`lyapunov_trace`) grows
    without bound as a pole approaches ``shift``.

    Parameters
    ----------
    plants : sequence of control.StateSpace or (A, B, C)
        The plants at the collocation parameters, ``m`` outputs and ``p`` inputs.
    basis : (J, size) array_like
        The schedule's basis at the collocation parameters.
    N, m, p : int
        The network's order, inputs and outputs.
    """

    def __init__(self, plants, basis, N, m, p):
        self.plants = as_plants(plants, m=m, p=p)
        self.basis = np.asarray(basis, dtype=float)
        if self.basis.shape[0] != len(self.plants):
            raise InvalidInputError(f"need one basis row per collocation plant: got "
                                    f"{self.basis.shape[0]} for {len(self.plants)}")
        self.N = int(N)
        self._groups = []
        by_size = {}
        for j, P in enumerate(self.plants):
            by_size.setdefault(P.A.shape[0], []).append(j)
        for idx in by_size.values():
            balanced = [scale_realization(*self.plants[j], balancing_exponents(*self.plants[j]))
                        for j in idx]
            self._groups.append((np.array(idx), *(np.stack(X) for X in zip(*balanced))))

    @property
    def J(self) -> int:
        """The number of collocation loops."""
        return len(self.plants)

    def matrices(self, W, B, C, z):
        """The collocation loops' ``A_n``, by groups.

        ``A_n`` by groups: a list of ``(indices, A_n (K, g, n, n))``, for the network
        ``W`` (K, N, N), ``B``, ``C`` and the pre-activations ``z`` (K, J, N).
        """
        D = sigmoid(z)
        A_L = -np.eye(self.N) + D[..., :, None] * W[:, None]
        out = []
        for idx, A_p, B_p, C_p in self._groups:
            K = W.shape[0]
            top = np.concatenate([np.broadcast_to(A_p, (K,) + A_p.shape),
                                  np.einsum("gpm,kmn->kgpn", B_p, C)], axis=3)
            bottom = np.concatenate([np.einsum("knm,gma->kgna", B, C_p), A_L[:, idx]], axis=3)
            out.append((idx, np.concatenate([top, bottom], axis=2)))
        return out

    def abscissae(self, W, B, C, z) -> np.ndarray:
        """Largest pole real part of each collocation loop, (K, J)."""
        out = np.empty((W.shape[0], self.J))
        for idx, A_n in self.matrices(W, B, C, z):
            out[:, idx] = np.linalg.eigvals(A_n).real.max(axis=-1)
        return out

    def barrier(self, W, B, C, z, shift):
        """The barrier ``sum_j tr P_j`` and its gradients.

        ``sum_j tr P_j`` (K,) and its gradients in ``W``, ``B``, ``C`` and the gains
        ``D`` (K, J, N), for loops all of whose poles lie left of ``shift``.
        """
        K, N = W.shape[0], self.N
        D = sigmoid(z)
        value = np.zeros(K)
        gW, gB, gC = np.zeros_like(W), np.zeros_like(B), np.zeros_like(C)
        gD = np.zeros(z.shape)
        for (idx, A_n), (_, _, B_p, C_p) in zip(self.matrices(W, B, C, z), self._groups):
            n = A_n.shape[-1]
            trace, QP = lyapunov_trace(A_n - shift * np.eye(n))
            G = 2.0 * QP                                     # d tr P / d A_n
            n_p = n - N
            value += trace.sum(axis=1)
            G22 = G[..., n_p:, n_p:]
            gC += np.einsum("gam,kgan->kmn", B_p, G[..., :n_p, n_p:])
            gB += np.einsum("kgna,gpa->knp", G[..., n_p:, :n_p], C_p)
            gW += np.einsum("kgh,kghl->khl", D[:, idx], G22)
            gD[:, idx] = np.einsum("kghl,khl->kgh", G22, W)
        return value, (gW, gB, gC, gD)


class ScheduledObjective:
    """An objective of the network's coordinates composed with a bias schedule.

    The parameter vector stacks ``W`` (N*N), ``B`` (N*m), ``C`` (p*N) and the schedule's
    coefficients ``c`` (size*N, row ``k`` of ``c`` the degree-``k`` coefficient of every
    neuron).  The base objective (a
    :class:`~mtcontrol.objective.closed_loop.ClosedLoopObjective` or a
    :class:`~mtcontrol.objective.batched.MultiTaskObjective` of the training members)
    is evaluated at ``[W, B, C, Phi c]`` and its gradient in ``zeta`` pulled back by
    ``Phi^T``; with ``collocation`` the cost is ``inf`` unless every collocation loop
    has its poles left of ``shift - HURWITZ_MARGIN``, and the barrier ``barrier * sum_j
    tr P_j`` of :class:`CollocationLoops` is added (its gradient chained through the
    schedule as well).  The methods that the closed-loop search uses
    (:mod:`mtcontrol.fitting.closed_loop`: ``normalize``, ``abscissae``, ``with_shift``,
    ``with_gain_penalty``, ``accurate_cost``) are those of the base, extended to the
    collocation loops.

    Parameters
    ----------
    base : ClosedLoopObjective or MultiTaskObjective
        The objective of the training members (its tasks in the order of ``basis``).
    basis : (M, size) array_like
        The schedule's basis at the training members.
    collocation : CollocationLoops, optional
        The loops that must stay stable between the members.
    shift : float
        The collocation loops' stability shift (the continuation moves it with the
        base's).
    barrier : float
        Weight of the collocation loops' barrier.
    """

    def __init__(self, base, basis, collocation=None, *, shift=0.0, barrier=0.0):
        self.base = base
        self.basis = np.asarray(basis, dtype=float)
        if self.basis.shape[0] != base.M:
            raise InvalidInputError(f"need one basis row per training task: got "
                                    f"{self.basis.shape[0]} for {base.M}")
        self.collocation = collocation
        self.shift, self.barrier = float(shift), float(barrier)
        N = base.N
        self.shared = N * N + N * base.m + base.p * N
        self.size = self.basis.shape[1]
        self.n_params = self.shared + self.size * N
        self.arrow = None     # every coefficient enters every task: no arrow

    @property
    def N(self) -> int:
        """The controller order."""
        return self.base.N

    @property
    def M(self) -> int:
        """The number of training tasks."""
        return self.base.M

    @property
    def coordinates(self):
        """The base objective's coordinates.

        The base objective's :class:`~mtcontrol.objective.coordinates.NetworkCoordinates`.
        """
        return self.base.coordinates

    def split(self, X):
        """``X`` (..., P) -> the network part (..., shared) and ``c`` (..., size, N)."""
        X = np.asarray(X, dtype=float)
        return X[..., :self.shared], X[..., self.shared:].reshape(
            X.shape[:-1] + (self.size, self.N))

    def join(self, network, c):
        """Inverse of :meth:`split`."""
        c = np.asarray(c, dtype=float)
        return np.concatenate([network, c.reshape(c.shape[:-2] + (-1,))], axis=-1)

    def to_base(self, X):
        """The base objective's parameter vectors: ``[W, B, C, Phi c]``."""
        network, c = self.split(X)
        zeta = np.einsum("ik,...kn->...in", self.basis, c)
        return np.concatenate([network, zeta.reshape(zeta.shape[:-2] + (-1,))], axis=-1)

    def from_base(self, thetas):
        """Parameter vectors from vectors of the base objective.

        Parameter vectors whose schedule is the least-squares fit of the base's
        ``zeta`` (exact for a base vector that came from :meth:`to_base`).
        """
        thetas = np.asarray(thetas, dtype=float)
        network = thetas[..., :self.shared]
        zeta = thetas[..., self.shared:].reshape(thetas.shape[:-1] + (self.M, self.N))
        pinv = np.linalg.pinv(self.basis)
        return self.join(network, np.einsum("ki,...in->...kn", pinv, zeta))

    def network(self, X, basis):
        """``W``, ``B``, ``C`` and the scheduled ``z`` at given parameters.

        ``W``, ``B``, ``C`` and the scheduled ``z`` (K, len(basis), N) at the
        parameters whose basis rows are ``basis``.
        """
        network, c = self.split(np.atleast_2d(X))
        zeta = np.einsum("jk,...kn->...jn", basis, c)
        W, B, C, _ = self.coordinates.unpack(
            np.concatenate([network, np.zeros(network.shape[:-1] + (self.M * self.N,))], -1))
        return W, B, C, self.coordinates.z_from_zeta(zeta), zeta

    def evaluate(self, X):
        """Costs and gradients for a batch of parameter vectors.

        Costs (K,) and gradients (K, P) (a single vector gives a scalar and a vector);
        ``inf`` and ``nan`` where infeasible.
        """
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        X = np.atleast_2d(X)
        costs, grads = self.base.evaluate(self.to_base(X))
        costs, grads = np.array(costs, dtype=float), np.array(grads, dtype=float)
        g_network = grads[:, :self.shared]
        g_zeta = grads[:, self.shared:].reshape(X.shape[0], self.M, self.N)
        g_c = np.einsum("ik,xin->xkn", self.basis, g_zeta)
        if self.collocation is not None:
            self._add_collocation(X, costs, g_network, g_c)
        grads = self.join(g_network, g_c)
        bad = ~np.isfinite(costs) | ~np.all(np.isfinite(grads), axis=1)
        costs[bad], grads[bad] = np.inf, np.nan
        return (costs[0], grads[0]) if single else (costs, grads)

    def _add_collocation(self, X, costs, g_network, g_c):
        """The collocation loops' feasibility and barrier, added in place."""
        col = self.collocation
        finite = np.isfinite(costs) & np.all(np.isfinite(X), axis=1)
        rows = np.flatnonzero(finite)
        if not rows.size:
            return
        W, B, C, z, _ = self.network(X[rows], col.basis)
        alpha = col.abscissae(W, B, C, z).max(axis=1)
        stable = hurwitz(alpha, self.shift)
        costs[rows[~stable]] = np.inf
        if not self.barrier:
            return
        keep = rows[stable]
        if not keep.size:
            return
        W, B, C, z = W[stable], B[stable], C[stable], z[stable]
        value, (gW, gB, gC, gD) = col.barrier(W, B, C, z, self.shift)
        costs[keep] += self.barrier * value
        D = sigmoid(z)
        gz = gD * D * (1.0 - D)
        if np.isfinite(self.coordinates.z_max):
            gz = gz * (1.0 - (z / self.coordinates.z_max) ** 2)
        K = keep.size
        g_network[keep] += self.barrier * np.concatenate(
            [g.reshape(K, -1) for g in (gW, gB, gC)], axis=1)
        g_c[keep] += self.barrier * np.einsum("jk,xjn->xkn", col.basis, gz)

    # -- what the closed-loop search uses --------------------------------------------------
    def normalize(self, X):
        """The balanced gauge of the network, the schedule kept.

        The balanced gauge of the network; the schedule is kept (the gauge commutes
        with the gains).
        """
        network, c = self.split(X)
        base = np.concatenate([network, np.zeros(network.shape[:-1] + (self.M * self.N,))],
                              axis=-1)
        balanced = self.coordinates.balanced(base)
        return self.join(balanced[..., :self.shared], c)

    def abscissae(self, X) -> np.ndarray:
        """Largest pole real part of every training and collocation loop.

        Largest pole real part of every training loop, then every collocation loop:
        (K, M + J).
        """
        X = np.atleast_2d(X)
        alpha = self.base.abscissae(self.to_base(X))
        if self.collocation is None:
            return alpha
        W, B, C, z, _ = self.network(X, self.collocation.basis)
        return np.hstack([alpha, self.collocation.abscissae(W, B, C, z)])

    def with_shift(self, shift, barrier=0.0) -> ScheduledObjective:
        """The same objective with shifted loops and weighted barriers.

        The same objective with the training and collocation loops shifted by
        ``shift`` and both barriers weighted by ``barrier``.
        """
        other = copy.copy(self)
        other.base = self.base.with_shift(shift, barrier)
        other.shift, other.barrier = float(shift), float(barrier)
        return other

    def with_gain_penalty(self, gain_penalty) -> ScheduledObjective:
        """The same objective with another weight of the conditioning term."""
        other = copy.copy(self)
        other.base = self.base.with_gain_penalty(gain_penalty)
        return other

    def with_collocation_barrier(self, barrier) -> ScheduledObjective:
        """The same objective with another collocation barrier weight.

        The same objective with another weight of the collocation loops' barrier
        (the training loops' is the base's).
        """
        other = copy.copy(self)
        other.barrier = float(barrier)
        return other

    def accurate_cost(self, X) -> float:
        """The accurate cost, ``inf`` unless every collocation loop is stable.

        The base's :meth:`accurate_cost` at one parameter vector, ``inf`` unless every
        collocation loop is stable.
        """
        if self.collocation is not None:
            W, B, C, z, _ = self.network(X, self.collocation.basis)
            if not np.all(hurwitz(self.collocation.abscissae(W, B, C, z))):
                return np.inf
        return self.base.accurate_cost(self.to_base(np.asarray(X, dtype=float)))
