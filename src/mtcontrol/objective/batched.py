"""The multi-task objective batched over parameter vectors.

The multi-task objective batched over parameter vectors, in the optimizer's coordinates.

:class:`MultiTaskObjective` evaluates the cost of paper eq. (5) and its Theorem 2
gradient (the reference implementation is :func:`mtcontrol.objective.reference.cost_and_gradient`)
for many parameter vectors and all tasks at once, through the eigenbases of the
linearizations and of the targets; its class docstring gives the formulas.
"""

from __future__ import annotations

import warnings

import numpy as np

from .._defaults import CHUNK_ENTRIES, Z_MAX
from .._validation import check_gain_penalty
from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..h2 import h2_error
from ..lti import hurwitz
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

__all__ = ["MultiTaskObjective", "PARAMETER_LIMIT"]


#: Parameter vectors with an entry of at least this magnitude count as infeasible.
PARAMETER_LIMIT = 1e100


class MultiTaskObjective(CoordinateViews):
    """The weighted multi-task cost for many parameter sets.

    The weighted multi-task cost in the optimizer's coordinates, for many parameter sets.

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
        self.targets = prepare_targets(targets if is_prepared(targets) else as_targets(targets))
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
        feasible = finite & np.all(hurwitz(lam.real.max(axis=-1)), axis=1)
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


