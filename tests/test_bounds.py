"""Theorems 3, 4 and 5 (mtcontrol.bounds), each checked against what it bounds."""

import json
import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.integrate import quad
from scipy.optimize import minimize_scalar

from mtcontrol import fit, random_targets
from mtcontrol.bounds.impulse import impulse_lower_bound, impulse_peak_error
from mtcontrol.bounds.l1 import RHO_STAR, _l1_terms, l1_error, scalar_l1_lower_bound
from mtcontrol.bounds.upper import parallel_system, trivial_bound, upper_bound
from mtcontrol.cli.app import main
from mtcontrol.lti import balanced_realization, hinf_norm
from mtcontrol.model.targets import as_targets, h2_norm_squared
from mtcontrol.objective.reference import cost_and_gradient

seeds = st.integers(0, 10_000)
few = settings(max_examples=20, deadline=None)


def transfer(A, B, C, s):
    return C @ np.linalg.solve(s * np.eye(A.shape[0]) - A, B)


# ---------------------------------------------------------------------------------------
# Balanced minimal realization and the H-infinity norm
# ---------------------------------------------------------------------------------------

def assert_same_transfer_function(system, bal):
    """The balanced realization has the transfer function of ``system``, to rounding."""
    A, B, C = system
    n_ext = A.shape[0]
    # A dropped direction has a Gramian eigenvalue at rounding level, hence a Hankel
    # singular value of at most sqrt(n eps ||P|| ||Q||); the error is at most twice their sum.
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    unresolved = math.sqrt(n_ext * np.finfo(float).eps * np.linalg.norm(P, 2)
                           * np.linalg.norm(Q, 2))
    # Rounding grows with the eigenvector condition number of the (random) realization.
    kappa = np.linalg.cond(np.linalg.eig(A)[1])
    for s in (0.0, 0.3j, 2.0j, 1.0 + 5.0j):
        G = transfer(A, B, C, s)
        tol = 2 * (n_ext - bal.R) * unresolved + (1e-9 + 1e-12 * kappa ** 2) * np.linalg.norm(G, 2)
        assert np.linalg.norm(G - transfer(bal.A, bal.B, bal.C, s), 2) <= tol


def test_parallel_system_stacks_inputs_and_splits_outputs():
    ts = as_targets(random_targets(3, 2, inputs=2, outputs=2, seed=1))
    A, B, C = parallel_system(ts)
    assert A.shape == (6, 6) and B.shape == (6, 2) and C.shape == (6, 6)
    s = 0.7j
    G = transfer(A, B, C, s)
    for i, t in enumerate(ts):
        np.testing.assert_allclose(G[2 * i:2 * i + 2], transfer(*t, s), rtol=1e-12, atol=1e-12)


@few
@given(seeds, st.integers(1, 4), st.integers(1, 3), st.integers(1, 2), st.integers(1, 2))
def test_balanced_realization_is_balanced_and_equivalent(seed, M, n, m, p):
    A, B, C = parallel_system(random_targets(M, n, inputs=m, outputs=p, seed=seed))
    bal = balanced_realization(A, B, C)
    sig = bal.hankel_singular_values
    assert 0 < bal.R <= A.shape[0] and np.all(np.diff(sig) <= 0) and np.all(sig > 0)
    P = scipy.linalg.solve_continuous_lyapunov(bal.A, -bal.B @ bal.B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(bal.A.T, -bal.C.T @ bal.C)
    assert np.max(np.abs(P - np.diag(sig))) <= 1e-8 * sig[0]
    assert np.max(np.abs(Q - np.diag(sig))) <= 1e-8 * sig[0]
    assert_same_transfer_function((A, B, C), bal)


@few
@given(seeds, st.integers(1, 4))
# The seeds named in the comment below, with the M at which each one's tiny or
# unresolvable Hankel singular values sit near the thresholds.
@example(seed=252, M=2)
@example(seed=252, M=4)
@example(seed=599, M=4)
@example(seed=1851, M=4)
@example(seed=2850, M=4)
def test_a_repeated_target_adds_no_state_to_the_minimal_realization(seed, M):
    ts = as_targets(random_targets(M, 2, seed=seed))
    k = seed % M
    plain = balanced_realization(*parallel_system(ts))
    doubled_sys = parallel_system(ts + [ts[k]])
    doubled = balanced_realization(*doubled_sys)

    def hsv(bal):
        return np.concatenate([bal.hankel_singular_values, bal.discarded]) / \
            bal.hankel_singular_values[0]

    def above(bal, level):
        return int(np.sum(hsv(bal) > level))

    # Doubling a channel moves each genuine Hankel singular value by a factor of at
    # most sqrt(2), so a count against one fixed threshold (R's included) can change
    # when a tiny genuine mode sits near it (seed 252: nearly cancelling poles, 5e-11),
    # and modes near what Gramians resolve (sqrt(n eps |P| |Q|), see
    # balanced_realization; up to 2e-7 sigma_1 here) come out anywhere from 0 to that
    # (seeds 599, 1851, 2850).  Modes clearly resolved (> 1e-6) correspond one to one.
    assert above(doubled, 1e-6) <= above(plain, 1e-13)
    assert above(plain, 1e-6) <= above(doubled, 1e-13)
    assert above(doubled, 1e-6) <= doubled.R
    # The copy's own directions are exact zeros up to rounding, far below the tolerance.
    n_copy = ts[k][0].shape[0]
    assert np.sum(hsv(doubled) <= 1e-13) >= n_copy
    assert_same_transfer_function(doubled_sys, doubled)


def test_same_target_twice_gives_the_order_of_one_target():
    t = as_targets(random_targets(1, 3, seed=4))[0]
    assert balanced_realization(*t).R == 3
    assert balanced_realization(*parallel_system([t, t])).R == 3


@few
@given(seeds, st.integers(1, 3), st.integers(1, 2), st.integers(1, 2))
def test_hinf_norm_matches_a_refined_frequency_sweep(seed, n, m, p):
    A, B, C = as_targets(random_targets(1, n, inputs=m, outputs=p, seed=seed))[0]
    value = hinf_norm(A, B, C)
    gain = lambda w: np.linalg.norm(transfer(A, B, C, 1j * w), 2)  # noqa: E731
    w = np.concatenate([[0.0], np.logspace(-4, 4, 4001)])
    G = C @ np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A,
                            np.broadcast_to(B.astype(complex), (w.size,) + B.shape))
    g = np.linalg.norm(G, 2, axis=(1, 2))
    k = int(np.argmax(g))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    peak = max(g[k], -minimize_scalar(lambda x: -gain(x), bounds=(lo, hi), method="bounded",
                                      options={"xatol": 1e-12}).fun)
    assert peak <= value * (1 + 1e-8)
    assert value <= peak * (1 + 1e-6)


def test_hinf_norm_of_a_zero_system_is_zero():
    assert hinf_norm(-np.eye(2), np.zeros((2, 1)), np.ones((1, 2))) == 0.0
    assert hinf_norm(np.diag([-1.0, -2.0]), np.array([[1.0], [0.0]]), np.array([[0.0, 1.0]])) == 0.0


# ---------------------------------------------------------------------------------------
# Theorem 3
# ---------------------------------------------------------------------------------------

def slack(ub):
    # Rounding of the H2 evaluations, relative to the scale of the problem.
    return 1e-9 * ub.trivial


@settings(max_examples=40, deadline=None)
@given(seeds, st.integers(1, 6), st.integers(1, 6), st.integers(1, 3))
def test_theorem3_construction_never_costs_more_than_the_bound(seed, M, N, n):
    targets = random_targets(M, n, seed=seed)
    ub = upper_bound(targets, N)
    con = ub.construction
    assert con.cost <= ub.value + slack(ub)
    assert ub.trivial == pytest.approx(sum(h2_norm_squared(t) for t in as_targets(targets)))
    # The construction is a valid start for fit: one D for every task, |z| < z_max.
    assert np.all(con.D == con.D[0]) and np.all(np.abs(con.pre_activation) < 20)
    A_L = -np.eye(N) + con.D[0][:, None] * con.W
    bal = ub.balanced
    if ub.case == "R>N":
        assert ub.R > N
        np.testing.assert_allclose(A_L, bal.A[:N, :N], atol=1e-12)
        # The rigorous form of the proof's inequality (triangle inequality).
        C1 = bal.C[:, :N]
        dC = C1 - np.tile(C1.reshape(M, 1, N).mean(axis=0), (M, 1))
        err = math.sqrt(np.trace(dC @ np.diag(ub.hankel_singular_values[:N]) @ dC.T))
        assert con.cost <= (ub.truncation_error + err) ** 2 + slack(ub)
    else:
        assert ub.R <= N and ub.J_B == 0
        R = ub.R
        np.testing.assert_allclose(A_L[:R, :R], bal.A, atol=1e-12)
        np.testing.assert_allclose(A_L[R:, R:], -np.eye(N - R), atol=1e-12)
        # Here the construction's error is exactly tr(Delta C S Delta C^T).
        dC = bal.C - np.tile(bal.C.reshape(M, 1, R).mean(axis=0), (M, 1))
        exact = np.trace(dC @ np.diag(ub.hankel_singular_values) @ dC.T)
        assert con.cost == pytest.approx(exact, rel=1e-7, abs=slack(ub))
    # The bias realizes D (Theorem 1): x_eq = Phi(W x_eq + d) and D = phi_d(W x_eq + d).
    z = con.x_eq @ con.W.T + con.bias
    np.testing.assert_allclose(z, con.pre_activation, atol=1e-12)


@pytest.mark.parametrize("seed,M,N", [(3, 5, 2), (11, 4, 3), (7, 3, 6)])
def test_a_fit_started_from_the_construction_ends_below_the_bound(seed, M, N):
    targets = random_targets(M, 2, seed=seed)
    ub = upper_bound(targets, N)
    result = fit(targets, N, seed=seed, restarts=1, maxiter=40, init=ub.construction.as_init())
    assert result.info["restart_costs"][-1] <= ub.construction.cost + slack(ub)
    assert result.cost <= ub.value + slack(ub)


def test_trivial_bound_is_the_cost_of_a_zero_output_matrix(rng):
    targets = random_targets(4, 2, seed=5)
    W = 0.5 * np.eye(3)
    J, _ = cost_and_gradient(W, rng.standard_normal((3, 1)), np.zeros((1, 3)),
                             np.full((4, 3), 0.5), targets)
    assert J == pytest.approx(trivial_bound(targets), rel=1e-12)


def test_printed_JB_can_be_below_the_balanced_truncation_error():
    # Found by a seeded search (SISO targets): (J^B)^2 is not an upper bound on
    # ||Sigma_ext - Sigma_ext,1||^2; here Delta C still absorbs it in the final bound.
    ub = upper_bound(random_targets(3, 4, seed=718), 1)
    assert ub.truncation_error ** 2 > 1.02 * ub.J_B ** 2
    assert ub.construction.cost <= ub.value


def test_printed_theorem3_fails_for_this_mimo_target():
    # M = 1 (Delta C = 0), 3 inputs, 2 outputs: the printed bound is (J^B)^2, below the
    # cost of the proof's own controller, which is the exact truncation error.
    ub = upper_bound(random_targets(1, 4, inputs=3, outputs=2, seed=906), 1)
    assert ub.delta_C_norm == 0
    assert ub.construction.cost == pytest.approx(ub.truncation_error ** 2, rel=1e-9)
    assert ub.construction.cost > 1.01 * ub.value


def test_targets_with_zero_transfer_function_give_a_zero_bound():
    # x2 is excited, x1 is read: G = 0, no Hankel singular value survives (R = 0).
    zero = (np.diag([-1.0, -2.0]), np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]))
    ub = upper_bound([zero, zero], 2)
    assert (ub.R, ub.case, ub.value, ub.trivial) == (0, "R<=N", 0.0, 0.0)
    assert ub.construction.cost == pytest.approx(0.0, abs=1e-15)


def test_upper_bound_rejects_bad_input():
    with pytest.raises(ValueError, match="target 1 is not stable"):
        upper_bound([([[-1.0]], [[1.0]], [[1.0]]), ([[0.5]], [[1.0]], [[1.0]])], 1)
    with pytest.raises(ValueError, match="positive integer"):
        upper_bound(random_targets(2, seed=0), 0)
    with pytest.raises(ValueError, match="gain"):
        upper_bound(random_targets(2, seed=0), 1, gain=1.0)


# ---------------------------------------------------------------------------------------
# Theorem 4 and J_2
# ---------------------------------------------------------------------------------------

def test_theorem4_formula_by_hand():
    # C_i B_i = 1, 3 (SISO): mean 2, spread 1 + 1, min(p, m) = 1.
    targets = [([[-1.0]], [[1.0]], [[1.0]]), ([[-2.0]], [[1.0]], [[3.0]])]
    assert impulse_lower_bound(targets) == pytest.approx(math.sqrt(2.0))
    # 2 x 2 identity gains against zero: ||I - I/2||_F^2 * 2 / min(p, m) = 1 / 2.
    I2 = np.eye(2)
    assert impulse_lower_bound([(-I2, I2, I2), (-I2, I2, 0 * I2)]) == pytest.approx(math.sqrt(0.5))


def first_order_peak(ri, a, r, x):
    """sup_t |r_i e^{a t} - r e^{x t}|: at t = 0 or where the derivative vanishes."""
    f = lambda t: abs(ri * math.exp(a * t) - r * math.exp(x * t))  # noqa: E731
    best = f(0.0)
    ratio = (r * x) / (ri * a)
    if ratio > 0 and a != x:
        t = math.log(ratio) / (a - x)
        if t > 0:
            best = max(best, f(t))
    return best


pos = st.floats(0.05, 20.0)
rate = st.floats(0.05, 20.0)


@settings(max_examples=30, deadline=None)
@given(rate, pos, rate, st.floats(-20.0, 20.0))
def test_peak_error_of_first_order_systems_matches_the_analytic_value(a, ri, x, r):
    a, x = -a, -x
    D = np.array([[0.5]])
    W = np.array([[2.0 * (x + 1.0)]])                       # -1 + D W = x
    peak = impulse_peak_error(W, [[1.0]], [[r]], D, [([[a]], [[1.0]], [[ri]])])
    assert peak.sups.shape == peak.times.shape == (1,) and peak.value == peak.sups[0]
    assert peak.value == pytest.approx(first_order_peak(ri, a, r, x), rel=1e-9, abs=1e-14)


def test_peak_error_of_a_mimo_fit_matches_a_dense_grid():
    targets = random_targets(2, 2, inputs=2, outputs=2, seed=8)
    result = fit(targets, 2, seed=0, restarts=1, maxiter=30)
    peak = impulse_peak_error(result)
    J2, sups = peak.value, peak.sups
    c = result.controller
    for i, t in enumerate(result.targets):
        A = scipy.linalg.block_diag(t.A, c.linearized_matrix(result.D[i]))
        B, C = np.vstack([t.B, c.B]), np.hstack([t.C, -c.C])
        grid = np.linspace(0.0, 40.0 / np.min(-np.linalg.eigvals(A).real), 20001)
        step = scipy.linalg.expm(A * grid[1])
        X, dense = B.copy(), 0.0
        for _ in grid:
            dense = max(dense, np.linalg.norm(C @ X, 2))
            X = step @ X
        assert dense <= sups[i] * (1 + 1e-10)
        assert sups[i] <= dense * (1 + 1e-4)
    # Explicit arrays give the same value as the FitResult.
    assert impulse_peak_error(c.W, c.B, c.C, result.D, targets).value == pytest.approx(
        J2, rel=1e-12)


@pytest.mark.parametrize("seed,M,N", [(1, 3, 1), (2, 4, 2), (3, 5, 3)])
def test_J2_of_fitted_controllers_is_above_theorem4(seed, M, N):
    targets = random_targets(M, 2, seed=seed)
    result = fit(targets, N, seed=seed, restarts=2, maxiter=60)
    assert impulse_peak_error(result).value >= impulse_lower_bound(targets)


@few
@given(seeds, st.integers(2, 4), st.integers(1, 3), st.integers(1, 2))
def test_J2_of_any_controller_is_above_theorem4(seed, M, N, m):
    rng = np.random.default_rng(seed)
    targets = random_targets(M, 2, inputs=m, outputs=m, seed=seed)
    W = rng.standard_normal((N, N))
    W *= 0.9 / np.linalg.norm(W, 2)
    J2 = impulse_peak_error(W, rng.standard_normal((N, m)), rng.standard_normal((m, N)),
                            rng.random((M, N)) * 0.98 + 0.01, targets).value
    assert J2 >= impulse_lower_bound(targets)


def test_peak_error_rejects_mismatched_input():
    targets = random_targets(2, seed=0)
    with pytest.raises(ValueError, match="D must have shape"):
        impulse_peak_error(np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.full((3, 2), .5),
                           targets)
    with pytest.raises(ValueError, match="all needed"):
        impulse_peak_error(np.eye(2))


# ---------------------------------------------------------------------------------------
# Theorem 5 and J_1
# ---------------------------------------------------------------------------------------

def scalar(a, r):
    return [([[ai]], [[1.0]], [[ri]]) for ai, ri in zip(a, r)]


@settings(max_examples=30, deadline=None)
@given(rate, pos, rate, st.floats(-20.0, 20.0))
@example(a=1.0, ri=2.0, x=2.0, r=5e-324)  # r / ri underflows to 0: no crossing
@example(a=1.515625, ri=1.0, x=1.5, r=6.499855473682415e-274)  # a crossing at t = 4e4
def test_l1_error_matches_quadrature_split_at_the_crossing(a, ri, x, r):
    a, x = -a, -x
    f = lambda t: abs(ri * math.exp(a * t) - r * math.exp(x * t))  # noqa: E731
    points = []
    if r / ri > 0 and a != x and 0 < math.log(r / ri) / (a - x) < math.inf:
        points = [math.log(r / ri) / (a - x)]
    # Also split where each exponential has decayed (e^-40): a crossing far out otherwise
    # leaves quad one long interval whose mass sits near 0, which it misses.
    points += [40.0 / abs(a), 40.0 / abs(x)]
    edges = [0.0] + sorted(set(points)) + [math.inf]
    numeric = sum(quad(f, lo, hi, epsabs=1e-13, epsrel=1e-12, limit=200)[0]
                  for lo, hi in zip(edges[:-1], edges[1:]))
    assert l1_error(scalar([a], [ri]), r, [x]).value == pytest.approx(numeric, rel=1e-8,
                                                                      abs=1e-12)


def zoom(f, centers, width, levels=16, points=21):
    """Vectorized nested-grid search (robust at kinks): f maps (k, points) to values."""
    c = np.array(centers, dtype=float)
    w = np.full_like(c, width)
    best = f(c[:, None])[:, 0]
    rows = np.arange(c.size)
    for _ in range(levels):
        cand = c[:, None] + w[:, None] * np.linspace(-1.0, 1.0, points)
        v = f(cand)
        k = np.argmin(v, axis=1)
        better = v[rows, k] < best
        best = np.where(better, v[rows, k], best)
        c = np.where(better, cand[rows, k], c)
        w = w / 8
    return best


S_GRID = np.linspace(-14.0, 14.0, 561)


def best_over_pole(ri, a, r):
    """inf over x < 0 of one task's L1 error, for each r (x = -e^s, and x -> -inf)."""
    r = np.asarray(r, dtype=float)
    v = _l1_terms(ri, a, r[:, None], -np.exp(S_GRID)[None, :])
    k = np.argmin(v, axis=1)
    refined = zoom(lambda s: _l1_terms(ri, a, np.broadcast_to(r[:, None], s.shape), -np.exp(s)),
                   S_GRID[k], S_GRID[1] - S_GRID[0])
    return np.minimum(np.minimum(refined, v[np.arange(r.size), k]), ri / -a)


def brute_force_J1(a, r_targets):
    """min over r > 0 and free poles x_i < 0 of J_1 (separable in x for fixed r)."""
    def total(q):
        return sum(best_over_pole(r_targets[i], a[i], np.exp(q.ravel())).reshape(q.shape)
                   for i in range(len(a)))
    q = np.linspace(np.log(min(r_targets)) - 1, np.log(max(r_targets)) + 1, 401)
    v = total(q)
    local = [k for k in range(q.size)
             if v[k] <= v[max(k - 1, 0)] and v[k] <= v[min(k + 1, q.size - 1)]]
    local = sorted(local, key=lambda k: v[k])[:3]
    return float(min(zoom(total, q[local], q[1] - q[0]).min(), v.min()))


rates = st.floats(-1.5, 1.5).map(lambda s: -math.exp(s))
gains = st.floats(-2.5, 2.5).map(math.exp)


@settings(max_examples=15, deadline=None)
@given(st.lists(rates, min_size=2, max_size=2), st.lists(gains, min_size=2, max_size=2))
def test_theorem5_for_two_targets_is_the_brute_force_minimum(a, r):
    bound = scalar_l1_lower_bound(scalar(a, r))
    best = brute_force_J1(a, r)
    assert bound.value <= bound.sharp_value + 1e-15
    # The corrected value is the optimum; the printed one is too while r_2/r_1 < RHO_STAR.
    assert bound.sharp_value == pytest.approx(best, rel=1e-6)
    if max(r) / min(r) < RHO_STAR:
        assert bound.value == pytest.approx(best, rel=1e-6)
    else:
        assert bound.value <= best * (1 + 1e-12)      # equal up to rounding when tight
        if bound.terms[1] <= bound.terms[0]:          # -A(l, j) the smallest: still exact
            assert bound.value == pytest.approx(best, rel=1e-6)


@settings(max_examples=8, deadline=None)
@given(st.lists(st.tuples(rates, gains), min_size=3, max_size=5))
@example(pairs=[(-1.0, 1.0), (-1.0, 1.0), (-math.e, 1 + 1.2e-7)])  # the comment's case
def test_theorem5_never_exceeds_the_brute_force_minimum(pairs):
    a, r = [p[0] for p in pairs], [p[1] for p in pairs]
    bound = scalar_l1_lower_bound(scalar(a, r))
    # Nearly equal targets make J_1 a difference of O(1) terms close to 0 (2.7e-8 for
    # [(-1, 1), (-1, 1), (-e, 1 + 1.2e-7)]), computed to about 1e-16 absolute.
    assert bound.value <= bound.sharp_value <= brute_force_J1(a, r) * (1 + 1e-9) + 1e-14


def test_printed_theorem5_is_not_attained_beyond_rho_star():
    # r_2 / r_1 = 20 > RHO_STAR: A(1, 2) < 0, the optimum is -r_1/a_1 (x_1 -> -inf).
    a, r = [-1.0, -1.0], [0.1, 2.0]
    bound = scalar_l1_lower_bound(scalar(a, r))
    assert bound.terms[0] < 0 and bound.value < 0
    assert bound.sharp_value == pytest.approx(0.1)
    assert brute_force_J1(a, r) == pytest.approx(0.1, rel=1e-9)


def test_theorem5_by_hand_and_pair_indices():
    # Equal r: an exact fit of both exists (x_i = a_i), the bound is 0.
    assert scalar_l1_lower_bound(scalar([-1.0, -3.0], [2.0, 2.0])).value == pytest.approx(0.0)
    b = scalar_l1_lower_bound(scalar([-1.0, -2.0, -0.5], [3.0, 1.0, 2.0]))
    r = {0: 3.0, 1: 1.0, 2: 2.0}
    assert r[b.pair[0]] <= r[b.pair[1]]
    assert scalar_l1_lower_bound(scalar([-1.0], [1.0])).value == 0.0


def test_theorem5_rejects_targets_outside_its_class():
    with pytest.raises(ValueError, match="target 1: Theorem 5 needs first-order SISO"):
        scalar_l1_lower_bound([([[-1.0]], [[1.0]], [[1.0]]),
                               (-np.eye(2), np.ones((2, 1)), np.ones((1, 2)))])
    with pytest.raises(ValueError, match=r"target 0: r = b c = -2 is not positive"):
        scalar_l1_lower_bound([([[-1.0]], [[1.0]], [[-2.0]])])
    with pytest.raises(ValueError, match="target 0 is not stable"):
        scalar_l1_lower_bound([([[1.0]], [[1.0]], [[1.0]])])
    with pytest.raises(ValueError, match="one pole per target"):
        l1_error(scalar([-1.0, -2.0], [1.0, 1.0]), 1.0, [-1.0])


def test_l1_error_of_a_first_order_fit():
    targets = scalar([-1.0, -0.5, -2.0], [1.0, 3.0, 0.5])
    result = fit(targets, 1, seed=0, restarts=2, maxiter=50)
    c = result.controller
    x = -1.0 + result.D[:, 0] * c.W[0, 0]
    J1 = l1_error(result)
    assert J1.value == pytest.approx(l1_error(targets, c.B[0, 0] * c.C[0, 0], x).value,
                                     rel=1e-14)
    assert J1.value == pytest.approx(J1.terms.sum(), rel=1e-15) and J1.terms.shape == (3,)
    J1 = J1.value
    assert J1 >= scalar_l1_lower_bound(targets).sharp_value


# ---------------------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------------------

def test_cli_bounds_prints_the_bounds(capsys, tmp_path):
    out = tmp_path / "b.json"
    assert main(["bounds", "--random", "3", "--order", "2", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Theorem 3 upper bound" in text and "trivial bound" in text
    assert "n/a" in text and "not first-order SISO with b c > 0" in text
    record = json.loads(out.read_text())
    ub = upper_bound(random_targets(3, 2, seed=0), 2)
    assert record["theorem3"]["value"] == pytest.approx(ub.value)
    assert record["theorem3"]["R"] == ub.R and record["theorem5"] is None


def test_cli_bounds_with_fit_on_first_order_targets(capsys, tmp_path):
    path = tmp_path / "t.json"
    path.write_text(json.dumps([{"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]]},
                                {"A": [[-0.5]], "B": [[2.0]], "C": [[1.5]]}]))
    out = tmp_path / "b.json"
    assert main(["bounds", str(path), "--order", "1", "--fit", "--restarts", "1",
                 "--maxiter", "30", "--no-progress", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "Theorem 5 lower bound on J_1" in text and "fitted J_2" in text and "fitted J_1" in text
    record = json.loads(out.read_text())
    assert record["fit"]["cost"] <= record["theorem3"]["construction_cost"] + 1e-12
    assert record["fit"]["J2"] >= record["theorem4_J2_lower_bound"]
    assert record["fit"]["J1"] >= record["theorem5"]["sharp_value"]


def test_cli_bounds_reports_unstable_targets(capsys, tmp_path):
    path = tmp_path / "t.json"
    path.write_text(json.dumps([{"A": [[0.5]], "B": [[1.0]], "C": [[1.0]]}]))
    assert main(["bounds", str(path), "--order", "1"]) == 2
    assert "target 0 is not stable" in capsys.readouterr().err
