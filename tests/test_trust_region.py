"""The arrow-structured trust-region models and subproblems, and the budgets at any size."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mtcontrol
from mtcontrol.fitting.budgets import default_budget, halving_cuts, run_settings
from mtcontrol.fitting.starts import random_starts
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.optimize.drivers import SinhCoordinates, batch_trust_region, halving_schedule
from mtcontrol.optimize.models import (
    SOLVERS,
    Arrow,
    ArrowModel,
    DenseModel,
    SpectralModel,
    TrustRegionModel,
    arrow_fd_hessian,
    choose_solver,
    fd_hessian,
    solver_work,
)
from mtcontrol.optimize.subproblems import (
    ArrowFactor,
    DenseFactor,
    ShiftedFactor,
    SpectralFactor,
    eigen_steps,
    more_sorensen_step,
    steihaug_step,
)


def random_arrow(rng, s, b, nb, rank):
    """A random symmetric arrow ``A`` and rank-``rank`` SR1 terms, dense and in blocks."""
    P = s + b * nb
    A = rng.standard_normal((P, P))
    A = A + A.T
    mask = np.zeros((P, P), dtype=bool)
    mask[:s], mask[:, :s] = True, True
    for i in range(nb):
        mask[s + i * b:s + (i + 1) * b, s + i * b:s + (i + 1) * b] = True
    A = np.where(mask, A, 0.0)
    blocks = [slice(s + i * b, s + (i + 1) * b) for i in range(nb)]
    ss = A[:s, :s]
    bs = np.stack([A[sl, :s] for sl in blocks])
    bb = np.stack([A[sl, sl] for sl in blocks])
    U = rng.standard_normal((P, rank))
    c = rng.choice([-1.0, 1.0], rank) * rng.uniform(0.2, 2.0, rank)
    return A + (U * c) @ U.T, ArrowFactor(ss, bs, bb, U, c)


def random_spectral(rng, P, rank):
    """A random ``diag(lam) + V diag(c) V^T``, dense and as a :class:`SpectralFactor`;
    SR1-like weights spread over many orders of magnitude."""
    lam = 3.0 * rng.standard_normal(P)
    V = rng.standard_normal((P, rank))
    c = rng.choice([-1.0, 1.0], rank) * 10.0 ** rng.uniform(-3, 3, rank)
    return np.diag(lam) + (V * c) @ V.T, SpectralFactor(lam, V, c)


def random_factor(kind, rng, rank):
    return random_arrow(rng, 5, 3, 4, rank) if kind == "arrow" else random_spectral(rng, 17, rank)


def exact_step(H, g, delta):
    ev, Q = np.linalg.eigh(H[None])
    p, pred = eigen_steps(ev, Q, np.einsum("rpq,rp->rq", Q, g[None]), np.array([delta]))
    return p[0], pred[0]


@pytest.mark.parametrize("kind", ["arrow", "spectral"])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), rank=st.integers(0, 4),
       sigma=st.floats(-5.0, 30.0, allow_nan=False))
def test_structured_factors_match_the_dense_matrix(kind, seed, rank, sigma):
    rng = np.random.default_rng(seed)
    H, F = random_factor(kind, rng, rank)
    v = rng.standard_normal(H.shape[0])
    np.testing.assert_allclose(F.times(v), H @ v, atol=1e-12 * np.abs(H).max() * 10)
    np.testing.assert_allclose(F.diagonal(), H.diagonal(), atol=1e-12)
    ev = np.linalg.eigvalsh(H)
    assert F.norm_bound() >= np.abs(ev).max() - 1e-9
    shifted = ev + sigma
    if np.abs(shifted).min() < 1e-6 * np.abs(ev).max():
        return  # nearly singular: no sound inertia to compare
    # Haynsworth's inertia and the block factorization agree with the eigenvalues.
    assert F.factor(sigma) == bool(shifted.min() > 0)
    if shifted.min() > 0:
        x = F.solve(v)
        np.testing.assert_allclose((H + sigma * np.eye(len(v))) @ x, v,
                                   atol=1e-8 * np.linalg.norm(v) * np.abs(shifted).max()
                                   / np.abs(shifted).min())


@pytest.mark.parametrize("kind", ["arrow", "spectral"])
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), rank=st.integers(0, 3),
       radius=st.sampled_from([0.05, 0.5, 3.0]))
def test_structured_step_is_the_dense_trust_region_step(kind, seed, rank, radius):
    rng = np.random.default_rng(seed)
    H, F = random_factor(kind, rng, rank)
    g = rng.standard_normal(H.shape[0])
    out = more_sorensen_step(F, g, radius)
    p_exact, pred_exact = exact_step(H, g, radius)
    if out is None:  # the hard case: the caller falls back to another solver
        return
    p, pred, sigma = out
    assert np.linalg.norm(p) <= 1.01 * radius
    np.testing.assert_allclose(pred, -(g @ p + 0.5 * p @ H @ p), rtol=1e-9)
    # More-Sorensen to 1 % of the radius: nearly the exact model decrease.
    assert pred >= 0.97 * pred_exact
    assert sigma >= 0
    if sigma > 0:  # on the boundary, and H + sigma I is positive semidefinite
        assert np.linalg.eigvalsh(H + sigma * np.eye(len(g))).min() > -1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), radius=st.sampled_from([0.05, 0.5, 3.0, 100.0]))
def test_steihaug_step_stays_inside_and_beats_the_cauchy_point(seed, radius):
    rng = np.random.default_rng(seed)
    H, _ = random_arrow(rng, 4, 3, 3, 2)
    g = rng.standard_normal(H.shape[0])
    p, pred = steihaug_step(lambda v: H @ v, g, radius)
    assert np.linalg.norm(p) <= radius * (1 + 1e-12)
    np.testing.assert_allclose(pred, -(g @ p + 0.5 * p @ H @ p), rtol=1e-9, atol=1e-12)
    gHg = g @ H @ g
    gn = np.linalg.norm(g)
    tau = 1.0 if gHg <= 0 else min(1.0, gn ** 3 / (radius * gHg))
    pc = -tau * radius / gn * g
    assert pred >= -(g @ pc + 0.5 * pc @ H @ pc) - 1e-10


def test_steihaug_step_is_the_newton_step_for_a_convex_model_and_a_large_region():
    rng = np.random.default_rng(3)
    A = rng.standard_normal((12, 12))
    H = A @ A.T + 12 * np.eye(12)
    g = rng.standard_normal(12)
    p, _ = steihaug_step(lambda v: H @ v, g, 1e6, maxiter=50)
    np.testing.assert_allclose(H @ p, -g, atol=0.5 * np.linalg.norm(g) * np.sqrt(np.linalg.norm(g)))


def small_problem(M=4, N=3, K=2):
    objective = MultiTaskObjective(mtcontrol.random_targets(M, seed=1), N)
    view = SinhCoordinates(objective)
    x = view.from_theta(random_starts(objective, K, np.random.default_rng(0),
                                      self_inhibition=(0.5, 50.0)))
    return objective, view, x


class Counting:
    def __init__(self, objective):
        self.objective, self.n_params, self.points = objective, objective.n_params, 0

    def evaluate(self, x):
        self.points += len(x)
        return self.objective.evaluate(x)


def test_arrow_fd_hessian_matches_the_dense_one_in_s_plus_b_gradients():
    objective, view, x = small_problem()
    s, b = objective.arrow
    f, g = view.evaluate(x)
    H, ok = fd_hessian(view, x, g)
    counted = Counting(view)
    ss, bs, bb, ok2 = arrow_fd_hessian(counted, x, g, Arrow(s, b))
    assert ok.all() and ok2.all()
    assert counted.points == len(x) * (s + b)  # instead of len(x) * P
    scale = np.abs(H).max()
    np.testing.assert_allclose(ss, H[:, :s, :s], atol=1e-6 * scale)
    for i in range(objective.M):
        sl = slice(s + i * b, s + (i + 1) * b)
        np.testing.assert_allclose(bs[:, i], H[:, sl, :s], atol=1e-6 * scale)
        np.testing.assert_allclose(bb[:, i], H[:, sl, sl], atol=1e-6 * scale)
        # The dense Hessian is an arrow: nothing couples two tasks' blocks.
        other = slice(s + ((i + 1) % objective.M) * b, s + ((i + 1) % objective.M + 1) * b)
        assert np.all(H[:, sl, other] == 0.0)


def check_sr1_updates(model, view, x, g, H):
    """Three SR1 updates of ``model`` (rank 3) from random steps at ``x``: the secant
    condition holds and the model equals the dense SR1 update of ``H``, which it fills
    up; returns the updated dense ``H``."""
    rows = np.arange(len(x))
    rng = np.random.default_rng(1)
    for _ in range(3):
        step = 0.01 * rng.standard_normal(x.shape)
        y = view.evaluate(x + step)[1] - g
        model.update(rows, step, y)
        r = y - np.einsum("kpq,kq->kp", H, step)
        H = H + r[:, :, None] * r[:, None, :] / np.einsum("kp,kp->k", r, step)[:, None, None]
        np.testing.assert_allclose(model.times(rows, step), y, atol=1e-9 * np.abs(y).max())
        v = rng.standard_normal(x.shape)
        np.testing.assert_allclose(model.times(rows, v), np.einsum("kpq,kq->kp", H, v),
                                   rtol=1e-8, atol=1e-8 * np.abs(H).max())
    assert model.full.all()
    return H


def test_arrow_model_sr1_terms_are_the_dense_sr1_update():
    objective, view, x = small_problem()
    f, g = view.evaluate(x)
    P = x.shape[1]
    model = ArrowModel(Arrow(*objective.arrow), len(x), P, "arrow", rank=3)
    rows = np.arange(len(x))
    model.refresh(view, rows, x, g, initial=True)
    H = np.stack([model.factor(k).times(np.eye(P)[:, j]) for k in rows for j in range(P)])
    H = H.reshape(len(x), P, P).transpose(0, 2, 1)
    check_sr1_updates(model, view, x, g, H)


def test_spectral_model_is_the_dense_sr1_model():
    objective, view, x = small_problem()
    f, g = view.evaluate(x)
    P = x.shape[1]
    model = SpectralModel(len(x), P, Arrow(*objective.arrow), rank=3)
    rows = np.arange(len(x))
    model.refresh(view, rows, x, g, initial=True)
    H, _ = fd_hessian(view, x, g)
    np.testing.assert_allclose(model.times(rows, np.eye(P)[[0, 5]]),
                               H[rows, :, [0, 5]], atol=1e-6 * np.abs(H).max())
    H = np.stack([model.times(np.full(P, k), np.eye(P)) for k in rows])  # the model itself
    H = check_sr1_updates(model, view, x, g, H)
    # Its steps are trust-region steps of the dense model, in plain and scaled variables.
    delta = np.full(len(x), 0.3)
    for sc in (None, 1.0 + np.abs(x)):
        gs = g if sc is None else g * sc
        p, pred = model.steps(rows, gs, sc, delta, np.zeros(len(x)))
        for k in rows:
            Hk = H[k] if sc is None else H[k] * sc[k][:, None] * sc[k][None, :]
            _, pred_exact = exact_step(Hk, gs[k], delta[k])
            assert np.linalg.norm(p[k]) <= 1.01 * delta[k]
            np.testing.assert_allclose(pred[k], -(gs[k] @ p[k] + 0.5 * p[k] @ Hk @ p[k]),
                                       rtol=1e-7)
            assert pred[k] >= 0.97 * pred_exact


@pytest.mark.parametrize("solver", ["spectral", "arrow", "cg"])
def test_structured_trust_region_descends_keeps_feasibility_and_is_deterministic(solver):
    objective, view, x = small_problem(M=5, N=3, K=3)
    costs = []

    def record(it, f):
        costs.append(f.copy())

    run = batch_trust_region(view, x, maxiter=80, scaled=False, arrow=objective.arrow,
                             solver=solver, callback=record)
    again = batch_trust_region(view, x, maxiter=80, scaled=False, arrow=objective.arrow,
                               solver=solver)
    np.testing.assert_array_equal(run.x, again.x)
    f0 = view.evaluate(x)[0]
    assert np.all(run.cost < f0)
    assert np.all(np.diff(np.array(costs), axis=0) <= 0)  # accepted steps only descend
    W, B, C, z = objective.unpack(view.to_theta(run.x))
    D = 1 / (1 + np.exp(-z))
    for k in range(len(x)):
        for i in range(objective.M):
            assert np.linalg.eigvals(-np.eye(3) + D[k, i][:, None] * W[k]).real.max() < 0
    if solver != "cg":
        # The same model and subproblem (up to rounding; More-Sorensen steps are exact
        # only to 1 % of the radius, and the runs part after 20-80 iterations): comparable
        # final costs.  (The truncated CG steps are much weaker per iteration: up to 30x
        # higher costs here.)
        ends = [batch_trust_region(view, x, maxiter=200, scaled=False, arrow=objective.arrow,
                                   solver=name).cost.min() for name in (solver, "dense")]
        assert ends[0] <= 10 * ends[1]


def test_batch_trust_region_rejects_structured_solvers_without_a_structure():
    _, view, x = small_problem()
    with pytest.raises(ValueError, match="arrow structure"):
        batch_trust_region(view, x, maxiter=2, solver="arrow")
    batch_trust_region(view, x, maxiter=2, solver="spectral")  # needs none


def test_the_solver_rule():
    assert choose_solver(60, Arrow(24, 4)) == "dense"          # small: the tuned path
    assert choose_solver(160, Arrow(80, 8), 100) == "dense"    # (M, N) = (10, 8)
    assert choose_solver(368, Arrow(288, 16), 100) == "spectral"   # (5, 16)
    assert choose_solver(480, Arrow(80, 8), 100) == "spectral"     # (50, 8)
    assert choose_solver(240, Arrow(80, 8), 100) == "spectral"     # (20, 8)
    assert choose_solver(1248, Arrow(1088, 32), 100) == "spectral"  # (5, 32)
    assert choose_solver(2008, Arrow(8, 2), 100) == "arrow"        # (1000, 2)
    assert choose_solver(17280, Arrow(16640, 128), 100) == "cg"    # (5, 128)
    assert choose_solver(500, None) == "spectral"
    # The rule picks the least estimated work.
    work = solver_work(368, Arrow(288, 16), 100)
    assert work["spectral"] < min(work["dense"], work["arrow"], work["cg"])


def test_evaluation_in_chunks_equals_one_batch(monkeypatch):
    objective, _, _ = small_problem()
    X = random_starts(objective, 7, np.random.default_rng(2))
    whole = objective.evaluate_tasks(X)
    monkeypatch.setattr("mtcontrol.objective.batched.CHUNK_ENTRIES",
                        2 * objective.M * objective.N ** 2)
    for a, b in zip(objective.evaluate_tasks(X), whole):
        np.testing.assert_allclose(a, b, rtol=1e-13)  # batched products may round apart


@pytest.mark.parametrize("M", [1, 2, 3, 7, 12, 50, 200, 1000])
@pytest.mark.parametrize("N", [1, 2, 3, 5, 8, 16, 32, 64, 128])
def test_budgets_are_defined_at_every_size(M, N):
    restarts, maxiter = default_budget(M, N)
    assert isinstance(restarts, int) and isinstance(maxiter, int)
    assert restarts >= 1 and maxiter >= 1
    P = N * N + 2 * N + M * N
    survivors, hessian_every = run_settings(P)
    assert survivors >= 1 and hessian_every >= 1
    schedule = halving_schedule(restarts, maxiter, halving_cuts(restarts, N), survivors)
    its = [i for i, _ in schedule]
    keeps = [k for _, k in schedule]
    assert its == sorted(its) and all(1 <= i < maxiter for i in its)
    assert keeps == sorted(keeps, reverse=True) and all(k >= survivors for k in keeps)
    assert choose_solver(P, Arrow(N * N + 2 * N, N), hessian_every) in SOLVERS
    # The budget does not grow with the problem: larger fits get fewer or equal starts.
    bigger = default_budget(M + 1, N + 1)
    assert bigger[0] <= restarts or N + 1 <= 2


@pytest.mark.parametrize("M, N, solver", [(200, 2, "arrow"), (60, 4, "spectral")])
def test_a_fit_outside_the_tuned_sizes_takes_a_structured_path_and_finishes(M, N, solver):
    targets = mtcontrol.random_targets(M, seed=4)
    objective = MultiTaskObjective(targets, N)
    P = objective.n_params
    assert choose_solver(P, Arrow(*objective.arrow), run_settings(P)[1]) == solver
    result = mtcontrol.fit(targets, N, seed=0, restarts=2, maxiter=15)
    assert np.isfinite(result.cost)
    again = mtcontrol.fit(targets, N, seed=0, restarts=2, maxiter=15)
    assert again.cost == result.cost


def test_models_and_factors_have_their_one_interface():
    # The driver sees every model through TrustRegionModel, the subproblem solvers every
    # H through ShiftedFactor (as scipy's trust-region subproblems share one base).
    rng = np.random.default_rng(0)
    s, b, nb = 3, 2, 2
    P = s + b * nb
    for model in (DenseModel(2, P), SpectralModel(2, P, None, 4),
                  ArrowModel(Arrow(s, b), 2, P, "arrow", rank=4)):
        assert isinstance(model, TrustRegionModel), type(model).__name__
    H = rng.standard_normal((P, P))
    H = H + H.T
    lam = np.linalg.eigvalsh(H)
    for factor in (DenseFactor(H), SpectralFactor(lam, np.zeros((P, 0)), np.zeros(0))):
        assert isinstance(factor, ShiftedFactor), type(factor).__name__
