"""The naive baseline: what a user would write without this library.

One ``scipy.linalg.solve_continuous_lyapunov`` call per task and Gramian on the full
``(n_i + N)`` error system of Theorem 2, the Theorem 2 gradient read off the Gramian
blocks, and ``scipy.optimize.minimize(method="BFGS", jac=True)`` from random starts,
keeping the best.

Choices (a naive user's, written reasonably, not deliberately slowly):

* Unknowns ``(W, B, C, z)`` with ``D_i = sigmoid(z_i)``, ``z`` unconstrained (Theorem 1's
  coordinate; BFGS is unconstrained, so ``D`` in (0, 1) needs a map).
* Starts: ``W`` Gaussian scaled to spectral norm 0.9 (every ``-I + D_i W`` is then
  Hurwitz), ``B``, ``C`` entries ``N(0, 1/N)``, ``z`` entries ``N(0, 1)`` -- the same
  distribution as :func:`mtcontrol.fitting.starts.random_starts`.
* Outside the Hurwitz set the cost is ``inf`` with a zero gradient: SciPy's Wolfe line
  searches back off from such a trial, and when they cannot find an acceptable step BFGS
  stops ("precision loss"), as most runs eventually do.
* Best of 20 runs, ``maxiter=3000`` each (the issue's baseline), SciPy's default
  tolerances.
"""

from __future__ import annotations

import time

import numpy as np
import scipy.linalg
import scipy.optimize
from scipy.special import expit


def naive_cost_and_gradient(theta, targets, N):
    """Cost and Theorem 2 gradient in ``theta = [W, B, C, z]`` (SISO or MIMO)."""
    m = targets[0][1].shape[1]
    p = targets[0][2].shape[0]
    M = len(targets)
    W = theta[:N * N].reshape(N, N)
    B = theta[N * N:N * N + N * m].reshape(N, m)
    C = theta[N * N + N * m:N * N + N * m + p * N].reshape(p, N)
    z = theta[N * N + N * m + p * N:].reshape(M, N)
    D = expit(z)
    J = 0.0
    gW = np.zeros_like(W)
    gB = np.zeros_like(B)
    gC = np.zeros_like(C)
    gz = np.zeros_like(z)
    for i, (Ai, Bi, Ci) in enumerate(targets):
        n = Ai.shape[0]
        AL = -np.eye(N) + D[i][:, None] * W
        if np.max(np.linalg.eigvals(AL).real) >= 0:
            return np.inf, np.zeros_like(theta)
        Ae = np.block([[Ai, np.zeros((n, N))], [np.zeros((N, n)), AL]])
        Be = np.vstack([Bi, B])
        Ce = np.hstack([Ci, -C])
        P = scipy.linalg.solve_continuous_lyapunov(Ae, -Be @ Be.T)
        Q = scipy.linalg.solve_continuous_lyapunov(Ae.T, -Ce.T @ Ce)
        J += np.trace(Ce @ P @ Ce.T)
        P12, P22 = P[:n, n:], P[n:, n:]
        Q12, Q22 = Q[:n, n:], Q[n:, n:]
        G = Q12.T @ P12 + Q22 @ P22
        gW += 2 * D[i][:, None] * G
        gB += 2 * (Q12.T @ Bi + Q22 @ B)
        gC += 2 * (C @ P22 - Ci @ P12)
        gz[i] = 2 * np.diag(G @ W.T) * D[i] * (1 - D[i])
    return J, np.concatenate([gW.ravel(), gB.ravel(), gC.ravel(), gz.ravel()])


def naive_start(targets, N, rng):
    m = targets[0][1].shape[1]
    p = targets[0][2].shape[0]
    M = len(targets)
    W = rng.standard_normal((N, N))
    W *= 0.9 / np.linalg.norm(W, 2)
    B = rng.standard_normal((N, m)) / np.sqrt(N)
    C = rng.standard_normal((p, N)) / np.sqrt(N)
    z = rng.standard_normal((M, N))
    return np.concatenate([W.ravel(), B.ravel(), C.ravel(), z.ravel()])


def naive_fit(targets, N, *, restarts=20, maxiter=3000, seed=0):
    """Best of ``restarts`` BFGS runs; returns ``(best_cost, seconds, all_costs)``."""
    targets = [tuple(np.asarray(a, dtype=float) for a in t[:3]) for t in targets]
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    costs = []
    for _ in range(restarts):
        x0 = naive_start(targets, N, rng)
        res = scipy.optimize.minimize(naive_cost_and_gradient, x0, args=(targets, N),
                                      jac=True, method="BFGS",
                                      options={"maxiter": maxiter})
        costs.append(float(res.fun))
    return min(costs), time.perf_counter() - t0, costs
