"""The batched objective, the trust-region optimizer and the default multistart fit."""

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mtcontrol.objective.batched as objective_module
from mtcontrol import fit
from mtcontrol.activation import sigmoid
from mtcontrol.bounds.upper import upper_bound
from mtcontrol.fitting.budgets import default_budget
from mtcontrol.fitting.starts import random_starts, structured_starts
from mtcontrol.model.targets import random_targets
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.objective.modal import terms_consistent
from mtcontrol.objective.reference import cost_and_gradient, evaluate_cost
from mtcontrol.optimize.drivers import (
    EARLY_HALVING_CUTS,
    HALVING_CUTS,
    SinhCoordinates,
    batch_trust_region,
    halving_schedule,
)
from mtcontrol.optimize.models import fd_hessian
from mtcontrol.optimize.subproblems import cholesky_step, dense_steps, eigen_steps


def mixed_targets(M, seed):
    """M SISO targets of state sizes 1, 2 and 3 (two eigenbasis groups and more)."""
    sizes = [1 + (i % 3) for i in range(M)]
    return [random_targets(1, n, seed=1000 * seed + i)[0] for i, n in enumerate(sizes)]


def reference_gradient(obj, theta):
    """Cost, gradient in theta and task costs from the reference cost_and_gradient."""
    W, B, C, z = obj.unpack(theta)
    D = sigmoid(z)
    ev = evaluate_cost(W, B, C, D, obj.targets, weights=obj.weights)
    J, g, task = ev.cost, ev.gradient, ev.task_costs
    gz = g["D"] * D * (1 - D)
    if np.isfinite(obj.z_max):
        gz = gz * (1 - (z / obj.z_max) ** 2)
    return J, np.concatenate([g["W"].ravel(), g["B"].ravel(), g["C"].ravel(), gz.ravel()]), task


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(1, 5), M=st.integers(1, 5),
       relative=st.booleans())
def test_batched_objective_matches_the_reference_to_1e10(seed, N, M, relative):
    targets = mixed_targets(M, seed)
    obj = MultiTaskObjective(targets, N, weights="relative" if relative else None)
    thetas = random_starts(obj, 4, np.random.default_rng(seed), self_inhibition=(0.5, 5.0),
                           z_scale=2.0)
    costs, grads, task = obj.evaluate_tasks(thetas)
    for k, theta in enumerate(thetas):
        J, g, t = reference_gradient(obj, theta)
        assert costs[k] == pytest.approx(J, rel=1e-10, abs=1e-14)
        np.testing.assert_allclose(task[k], t, rtol=1e-10, atol=1e-14)
        np.testing.assert_allclose(grads[k], g, rtol=1e-10, atol=1e-10 * np.abs(g).max())


def test_fallback_path_matches_the_reference(monkeypatch):
    # With a zero condition limit every task takes the Schur-based fallback.
    targets = mixed_targets(3, 7)
    obj = MultiTaskObjective(targets, 3)
    thetas = random_starts(obj, 3, np.random.default_rng(1))
    fast = obj.evaluate(thetas)
    monkeypatch.setattr(objective_module, "EIG_COND_LIMIT", 0.0)
    slow_obj = MultiTaskObjective(targets, 3)
    slow = slow_obj.evaluate(thetas)
    np.testing.assert_allclose(slow[0], fast[0], rtol=1e-10)
    np.testing.assert_allclose(slow[1], fast[1], rtol=1e-8, atol=1e-12)


def test_objective_flags_unstable_and_nonfinite_points():
    obj = MultiTaskObjective(random_targets(2, seed=3), 2)
    good = random_starts(obj, 1, np.random.default_rng(0))[0]
    W, B, C, z = obj.unpack(good)
    unstable = obj.pack(3.0 * np.eye(2), B, C, np.full_like(z, 5.0))  # -I + D W has +1.99
    bad = good.copy()
    bad[0] = np.nan
    costs, grads = obj.evaluate(np.vstack([good, unstable, bad]))
    assert np.isfinite(costs[0]) and np.all(np.isinf(costs[1:]))
    assert np.all(np.isnan(grads[1:])) and np.all(np.isfinite(grads[0]))


def test_consistency_test_of_the_h2_terms():
    h2 = np.array([1.0, 1.0, 1.0, 1.0])
    S22 = np.array([0.5, -0.2, 4.0, 0.0])
    S12 = np.array([0.6, 0.0, 2.5, 0.0])   # |S12| <= sqrt(h2 S22) fails in case 3 only
    assert terms_consistent(h2, S12, S22).tolist() == [True, False, False, True]


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(1, 4))
def test_costs_are_nonnegative_and_bounded_below_by_the_norm_gap(seed, N):
    # ||G_t - G_m||^2 >= (||G_t|| - ||G_m||)^2 >= 0 holds for every evaluated point.
    obj = MultiTaskObjective(mixed_targets(3, seed), N)
    thetas = random_starts(obj, 8, np.random.default_rng(seed), self_inhibition=(0.5, 50.0),
                           z_scale=3.0)
    costs, _, task = obj.evaluate_tasks(thetas)
    assert np.all(np.isfinite(costs)) and np.all(task >= -1e-12)


class Quadratic:
    """f(x) = x.A x / 2 + b.x, feasible only for |x| < 10 (to exercise rejection)."""

    def __init__(self, A, b):
        self.A, self.b = A, b

    def evaluate(self, X):
        X = np.atleast_2d(X)
        f = 0.5 * np.einsum("kp,pq,kq->k", X, self.A, X) + X @ self.b
        g = X @ self.A + self.b
        out = np.linalg.norm(X, axis=1) >= 10
        return np.where(out, np.inf, f), np.where(out[:, None], np.nan, g)


def test_fd_hessian_recovers_a_quadratic():
    rng = np.random.default_rng(0)
    R = rng.standard_normal((6, 6))
    q = Quadratic(R + R.T, rng.standard_normal(6))
    x = rng.standard_normal((3, 6))
    H, ok = fd_hessian(q, x, q.evaluate(x)[1])
    assert ok.all()
    np.testing.assert_allclose(H, np.broadcast_to(q.A, H.shape), atol=1e-6)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), P=st.integers(1, 8), radius=st.floats(1e-3, 1e3))
def testeigen_steps_satisfy_the_optimality_conditions(seed, P, radius):
    # p solves min g.p + p.H p/2, |p| <= radius iff (H + s I) p = -g, H + s I >= 0,
    # s >= 0 and s (radius - |p|) = 0 (More and Sorensen).
    rng = np.random.default_rng(seed)
    R = rng.standard_normal((2, P, P))
    H = R + np.swapaxes(R, 1, 2)
    g = rng.standard_normal((2, P))
    delta = np.full(2, radius)
    ev, Q = np.linalg.eigh(H)
    p, pred = eigen_steps(ev, Q, np.einsum("rpq,rp->rq", Q, g), delta)
    norm = np.linalg.norm(p, axis=1)
    assert np.all(norm <= radius * (1 + 2e-3))
    model = np.einsum("rp,rp->r", g, p) + 0.5 * np.einsum("rp,rpq,rq->r", p, H, p)
    np.testing.assert_allclose(pred, -model, rtol=1e-9, atol=1e-12)
    # Not worse than the Cauchy point (steepest descent to the boundary or the minimum).
    for r in range(2):
        gn = np.linalg.norm(g[r])
        curv = g[r] @ H[r] @ g[r]
        t = radius / gn if curv <= 0 else min(radius / gn, gn ** 2 / curv)
        cauchy = -(t * gn ** 2) + 0.5 * t * t * curv
        assert model[r] <= cauchy + 1e-9 * (1 + abs(cauchy))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), P=st.integers(1, 40), radius=st.floats(1e-3, 1e3),
       convex=st.booleans())
def test_cholesky_trust_region_step_is_nearly_optimal(seed, P, radius, convex):
    # The More-Sorensen iteration stops with | |p| - radius | <= rtol radius, so (their
    # Lemma) its model decrease is at least (1 - rtol)^2 of the exact one; where it
    # returns a step, (H + s I) p = -g with H + s I positive semidefinite, s >= 0.
    rng = np.random.default_rng(seed)
    R = rng.standard_normal((P, P))
    H = R @ R.T if convex else R + R.T
    g = rng.standard_normal(P)
    out = cholesky_step(H, g, radius, 0.0)
    if out is None:  # the hard case: the caller falls back to the eigendecomposition
        return
    p, pred, s = out
    assert s >= 0 and np.linalg.eigvalsh(H + s * np.eye(P)).min() >= -1e-10 * (1 + np.abs(H).max())
    np.testing.assert_allclose((H + s * np.eye(P)) @ p, -g, atol=1e-8 * (1 + np.abs(g).max()))
    norm = np.linalg.norm(p)
    assert norm <= radius * (1 + 1e-2 + 1e-12)
    assert s == 0 or abs(norm - radius) <= 1e-2 * radius
    np.testing.assert_allclose(pred, -(g @ p + 0.5 * p @ H @ p), rtol=1e-9, atol=1e-12)
    ev, Q = np.linalg.eigh(H[None])
    exact = eigen_steps(ev, Q, np.einsum("rpq,rp->rq", Q, g[None]),
                                np.array([radius]))[1][0]
    assert pred >= (1 - 1e-2) ** 2 * exact - 1e-9 * (1 + abs(exact))


def test_subproblem_hard_case_falls_back_to_the_eigendecomposition():
    # g orthogonal to the lowest eigenvector and a large radius: no shift above
    # -lambda_min reaches the boundary, so the Cholesky iteration gives up and the
    # eigendecomposition reaches it by adding a multiple of the lowest eigenvector.
    P = 32  # at CHOLESKY_MIN_PARAMS or above
    ev = np.concatenate([[-1.0], np.linspace(1.0, 3.0, P - 1)])
    Q = np.linalg.qr(np.random.default_rng(0).standard_normal((P, P)))[0]
    H = (Q * ev) @ Q.T
    g = Q[:, 1:] @ np.ones(P - 1)
    assert cholesky_step(H, g, 10.0) is None
    shift = np.zeros(1)
    p, pred = dense_steps(H[None], g[None], np.array([10.0]), shift, np.array([0]))
    np.testing.assert_allclose(np.linalg.norm(p), 10.0, rtol=1e-3)
    np.testing.assert_allclose((H + np.eye(P)) @ p[0], -g, atol=1e-8)  # shift = -lambda_min
    np.testing.assert_allclose(pred[0], -(g @ p[0] + 0.5 * p[0] @ H @ p[0]), rtol=1e-12)


def test_sinh_coordinates_chain_the_gradient_and_invert():
    obj = MultiTaskObjective(random_targets(3, seed=4), 3)
    view = SinhCoordinates(obj)
    theta = random_starts(obj, 2, np.random.default_rng(4), self_inhibition=(0.5, 50.0))
    theta[:, 0] = -300.0  # far out, where arcsinh is logarithmic
    u = view.from_theta(theta)
    np.testing.assert_allclose(view.to_theta(u), theta, rtol=1e-13)
    f, g = view.evaluate(u)
    np.testing.assert_allclose(f, obj.evaluate(theta)[0], rtol=1e-14)
    h = 1e-6
    for j in (0, 5, obj.n_params - 1):
        e = np.zeros(obj.n_params)
        e[j] = h
        fd = (view.evaluate(u + e)[0] - view.evaluate(u - e)[0]) / (2 * h)
        np.testing.assert_allclose(g[:, j], fd, rtol=1e-5, atol=1e-9)
    # Overflowing coordinates are infeasible, not an error.
    assert np.isinf(view.evaluate(np.full((1, obj.n_params), 800.0))[0]).all()


def test_trust_region_minimizes_a_convex_quadratic_and_stays_feasible():
    rng = np.random.default_rng(1)
    R = rng.standard_normal((5, 5))
    A = R @ R.T + 0.1 * np.eye(5)
    b = rng.standard_normal(5)
    q = Quadratic(A, b)
    x_star = -np.linalg.solve(A, b)
    costs = []
    run = batch_trust_region(q, 0.1 * rng.standard_normal((3, 5)), maxiter=200,
                             callback=lambda it, f: costs.append(f.copy()))
    np.testing.assert_allclose(run.x, np.broadcast_to(x_star, run.x.shape), atol=1e-6)
    assert np.all(np.isfinite(costs)) and np.all(np.diff(np.array(costs), axis=0) <= 1e-15)


@pytest.mark.parametrize("M, N, sinh", [(3, 3, False), (5, 4, False), (5, 4, True)])
def test_trust_region_keeps_every_iterate_hurwitz_on_the_objective(M, N, sinh):
    # (3, 3): 24 parameters, eigendecomposition subproblems; (5, 4): 44, Cholesky ones.
    obj = MultiTaskObjective(random_targets(M, seed=8), N)
    x0 = random_starts(obj, 4, np.random.default_rng(2), self_inhibition=(0.5, 50.0))
    view = SinhCoordinates(obj) if sinh else obj
    seen = []
    run = batch_trust_region(view, view.from_theta(x0) if sinh else x0, maxiter=60,
                             prune=[(20, 2)], scaled=not sinh,
                             callback=lambda it, f: seen.append(f.copy()))
    seen = np.array(seen)
    assert np.all(np.isfinite(seen))
    assert np.all(np.diff(seen, axis=0) <= 1e-12 * np.abs(seen[:-1]))
    assert seen[-1].min() < 0.5 * obj.evaluate(x0)[0].min()
    if sinh:
        run.x = view.to_theta(run.x)
    W, B, C, z = obj.unpack(run.x)
    A_L = -np.eye(N) + sigmoid(z)[..., :, None] * W[:, None]
    assert np.linalg.eigvals(A_L).real.max() < 0
    assert np.all(run.cost <= obj.evaluate(x0)[0])


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(1, 6), M=st.integers(1, 6))
def test_random_starts_with_self_inhibition_are_feasible(seed, N, M):
    obj = MultiTaskObjective(random_targets(M, seed=seed), N)
    x = random_starts(obj, 16, np.random.default_rng(seed), self_inhibition=(0.5, 50.0),
                      z_scale=3.0)
    assert np.all(np.isfinite(obj.evaluate(x)[0]))
    assert np.all(np.abs(obj.unpack(x)[3]) < obj.z_max)


def test_budget_and_schedule():
    for M in range(1, 12):
        for N in range(1, 9):
            K, iters = default_budget(M, N)
            assert 4 <= K <= 32 and 300 <= iters <= 1000
    schedule = halving_schedule(32, 500)
    assert [k for _, k in schedule] == [16, 8, 4, 2]
    assert [i for i, _ in schedule] == sorted(i for i, _ in schedule)
    assert halving_schedule(2, 100) == [] and halving_schedule(3, 100) == [(20, 2)]
    assert halving_schedule(24, 800, EARLY_HALVING_CUTS) == [(80, 12), (200, 6), (320, 3),
                                                             (480, 2)]


def test_fit_cuts_many_starts_early_for_n_above_2():
    targets = random_targets(3, seed=4)
    for N, cuts in ((3, EARLY_HALVING_CUTS), (2, HALVING_CUTS)):
        res = fit(targets, N, restarts=18, maxiter=40)
        assert res.info["schedule"] == halving_schedule(18, 40, cuts)
    res = fit(targets, 3, restarts=16, maxiter=40)
    assert res.info["schedule"] == halving_schedule(16, 40, HALVING_CUTS)


def test_structured_start_is_the_theorem_3_construction():
    targets = random_targets(4, seed=21)
    obj = MultiTaskObjective(targets, 3)
    x = structured_starts(obj)
    assert x.shape == (1, obj.n_params)
    assert obj.evaluate(x)[0][0] == pytest.approx(upper_bound(targets, 3).construction.cost,
                                                  rel=1e-9)


@pytest.fixture(scope="module")
def small_fit():
    targets = random_targets(4, seed=31)
    return targets, fit(targets, 3, seed=2, restarts=8, maxiter=150)


def test_multistart_fit_beats_its_starts_and_keeps_the_contract(small_fit):
    targets, res = small_fit
    assert res.method == "multistart"
    obj = MultiTaskObjective(targets, 3)
    construction = obj.evaluate(structured_starts(obj))[0][0]
    assert res.cost <= construction
    # The kept start is the best one, and the cost recomputed at the returned theta
    # (after the arcsinh coordinates' round trip) is the optimizer's own.
    assert res.cost == pytest.approx(min(res.info["restart_costs"]), rel=1e-9)
    # Each task cost is ||Sigma_i^D - Sigma_i^L||_H2^2, by python-control's H2 norm of
    # the error system; unit weights make the cost their sum.
    for t, lin, tc in zip(res.targets, res.linearized(), res.task_costs):
        err = control.ss(t.A, t.B, t.C, 0) - lin
        assert tc == pytest.approx(control.system_norm(err, 2) ** 2, rel=1e-7)
    assert res.cost == pytest.approx(float(np.sum(res.task_costs)), rel=1e-12)
    assert np.all(np.abs(res.pre_activation) < res.z_max)
    for lin in res.linearized():
        assert np.linalg.eigvals(lin.A).real.max() < 0
    J = cost_and_gradient(res.controller.W, res.controller.B, res.controller.C, res.D,
                          targets)[0]
    assert J == pytest.approx(res.cost, rel=1e-9)
    again = fit(targets, 3, seed=2, restarts=8, maxiter=150)
    assert again.cost == res.cost
    np.testing.assert_array_equal(again.controller.W, res.controller.W)


def test_multistart_fit_uses_an_init_and_rejects_an_infeasible_one(small_fit):
    targets, res = small_fit
    warm = fit(targets, 3, seed=9, restarts=2, maxiter=5, init=res)
    assert warm.cost <= res.cost
    bad = {"W": 5 * np.eye(3), "B": res.controller.B, "C": res.controller.C,
           "D": np.full((4, 3), 0.9)}
    with pytest.raises(ValueError, match="init 0"):
        fit(targets, 3, restarts=2, maxiter=5, init=bad)
