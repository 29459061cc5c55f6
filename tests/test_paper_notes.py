"""Every finding of the documentation's "Notes on the paper", pinned.

Each test computes what the printed statement is compared with independently of the
bound's own code path (exact optima by one-dimensional searches, the truncation error
by its Lyapunov equation), then checks the statement against it.
"""

import math

import control
import numpy as np
import pytest
import scipy.linalg
from scipy.optimize import minimize_scalar

from mtcontrol import random_targets, trivial_bound
from mtcontrol.bounds.l1 import RHO_STAR, _l1_terms, scalar_l1_lower_bound
from mtcontrol.bounds.upper import upper_bound
from mtcontrol.fitting.starts import structured_starts
from mtcontrol.model.targets import as_targets
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.paper.experiments import protocol_tasks


def slack(ub):
    return 1e-9 * ub.trivial


# ---------------------------------------------------------------------------------------
# Theorem 3
# ---------------------------------------------------------------------------------------

def exact_optimum_first_order(target):
    """min over every first-order controller (M = 1, N = 1) of ||G - K / (s - a)||_H2^2.

    For a fixed pole a < 0 the cross term is tr(G(-a)^T K) and the model's norm is
    ||K||_F^2 / (-2a) with K = C B of rank one, so the best K leaves
    ||G||^2 + 2 a sigma_max(G(-a))^2; a controller's pole -1 + D W reaches every a < 0.
    """
    (t,) = as_targets([target])
    P = scipy.linalg.solve_continuous_lyapunov(t.A, -t.B @ t.B.T)
    g2 = float(np.trace(t.C @ P @ t.C.T))

    def f(u):
        a = -math.exp(u)
        G = t.C @ np.linalg.solve(-a * np.eye(t.n) - t.A, t.B)
        return g2 + 2 * a * np.linalg.norm(G, 2) ** 2

    u = np.linspace(-8, 8, 1601)
    k = int(np.argmin([f(x) for x in u]))
    res = minimize_scalar(f, bounds=(u[k - 1], u[k + 1]), method="bounded",
                          options={"xatol": 1e-12})
    return min(res.fun, f(u[k]))


def rss_simo_target():
    np.random.seed(7000321)
    return control.rss(3, 2, 1, strictly_proper=True)


@pytest.mark.parametrize("target, optimum, printed", [
    (random_targets(1, 4, inputs=3, outputs=2, seed=906)[0], 0.733932, 0.731061),
    (rss_simo_target(), 0.009230, 0.009196),
], ids=["mimo-seed-906", "simo-rss-7000321"])
def test_printed_theorem3_is_below_the_optimum(target, optimum, printed):
    ub = upper_bound([target], 1)
    best = exact_optimum_first_order(target)
    assert best == pytest.approx(optimum, abs=2e-6)
    assert ub.printed == pytest.approx(printed, abs=2e-6)
    assert best > ub.printed * 1.003            # the inequality itself fails
    assert ub.delta_C_norm == 0 and ub.construction.cost >= best - slack(ub)
    # This project's readings hold, and the construction is within them.
    for value in (ub.transposed, ub.rigorous):
        assert ub.construction.cost <= value + slack(ub)
    assert ub.value == ub.printed and not ub.vacuous


def test_truncation_error_identity():
    # ||Sigma - Sigma_1||^2 = tr(B2^T S2 B2) + 2 tr(C_aux E), A^T E + E A11 = B_aux: the
    # auxiliary system that governs the error is built on A^T, not on A.
    for seed, M, N, m, p in [(906, 1, 1, 3, 2), (3, 4, 2, 1, 1), (11, 3, 3, 2, 2)]:
        ub = upper_bound(random_targets(M, 4, inputs=m, outputs=p, seed=seed), N)
        bal, sig = ub.balanced, ub.hankel_singular_values
        A = bal.A
        S2 = np.diag(sig[N:])
        B2 = bal.B[N:]
        B_aux = np.vstack([np.zeros((N, N)), S2 @ A[N:, :N]])
        C_aux = np.hstack([np.zeros((N, N)), A[:N, N:] @ S2])
        E = scipy.linalg.solve_sylvester(A.T, A[:N, :N], B_aux)
        identity = np.trace(B2.T @ S2 @ B2) + 2 * np.trace(C_aux @ E)
        assert identity == pytest.approx(ub.truncation_error ** 2, rel=1e-7)


def random_mimo_sets(count, seed):
    rng = np.random.default_rng(seed)
    for s in range(count):
        M, N, n = (int(v) for v in (rng.integers(1, 4), rng.integers(1, 4), rng.integers(2, 5)))
        m, p = int(rng.integers(1, 4)), int(rng.integers(1, 4))
        if m == p == 1:
            m = 2
        yield random_targets(M, n, inputs=m, outputs=p, seed=seed * 100_000 + s), N


def check_corrected_readings(count, seed):
    cases = 0
    for targets, N in random_mimo_sets(count, seed):
        ub = upper_bound(targets, N, reading="transposed")
        if ub.case != "R>N":
            continue
        cases += 1
        cost = ub.construction.cost
        assert cost <= ub.transposed + slack(ub), (seed, N, ub.summary())
        assert cost <= ub.rigorous + slack(ub)
        assert ub.kappa >= N - 1e-9 and ub.rigorous >= ub.transposed - slack(ub)
        assert ub.value == ub.transposed and ub.useful == min(ub.transposed, ub.trivial)
    return cases


def test_corrected_theorem3_holds_on_random_mimo_sets():
    assert check_corrected_readings(150, seed=1) > 100


@pytest.mark.slow
def test_corrected_theorem3_holds_on_hundreds_of_random_mimo_sets():
    # 300 sets here (about 15 s); benchmarks/paper_checks.py runs 2,500 with independent
    # balancing and H-infinity code.
    assert check_corrected_readings(300, seed=2) > 225


def test_printed_theorem3_is_mostly_vacuous_on_the_fig4_sets():
    # The paper's protocol for Figs. 4 and 5 (N = 4, M = 3..10): the printed bound lies
    # above the zero controller's cost in 742 of the 800 rows of the first 100 sets.
    vacuous = []
    for task in protocol_tasks("fig4", sets=10):
        ub = upper_bound(task.targets(), task.N)
        assert ub.useful == min(ub.value, ub.trivial)
        assert ub.trivial == pytest.approx(trivial_bound(task.targets()))
        vacuous.append(ub.vacuous)
    assert sum(vacuous) >= 60       # of 80 rows


def test_the_fit_starts_from_the_construction():
    # A fitted cost below the bound says little: the construction is one of the starts.
    targets = random_targets(4, 2, seed=5)
    con = upper_bound(targets, 3).construction
    objective = MultiTaskObjective(targets, 3)
    starts = structured_starts(objective)
    assert starts.shape[0] == 1
    assert objective.evaluate(starts)[0][0] == pytest.approx(con.cost, rel=1e-9)


# ---------------------------------------------------------------------------------------
# Theorem 5
# ---------------------------------------------------------------------------------------

def scalar(a, r):
    return [([[ai]], [[1.0]], [[ri]]) for ai, ri in zip(a, r)]


S_MAX = 14.0


def best_pole(ri, ai, rc, lo, hi):
    """min over s = ln(-x) in [lo, hi] of one task's L1 error: a grid, then Brent."""
    s = np.linspace(lo, hi, 561)
    v = _l1_terms(ri, ai, rc, -np.exp(s))
    k = int(np.argmin(v))
    res = minimize_scalar(lambda q: float(_l1_terms(ri, ai, rc, -math.exp(q))),
                          bounds=(s[max(k - 1, 0)], s[min(k + 1, s.size - 1)]),
                          method="bounded", options={"xatol": 1e-12})
    # x -> -inf (only in a region unbounded below): the task costs r_i / -a_i.
    return min(res.fun, v[k], ri / -ai if hi >= S_MAX else math.inf)


def min_J1(a, r, regions):
    """min over r_c > 0 and poles x_i in one region (the same for all i) of J_1.

    A region is a range of s = ln(-x); separable in the poles for fixed r_c, so the
    poles are minimized per task inside a one-dimensional search over ln r_c.
    """
    best = math.inf
    for lo, hi in regions:
        def total(q, lo=lo, hi=hi):
            return sum(best_pole(ri, ai, math.exp(q), lo, hi) for ai, ri in zip(a, r))
        q = np.linspace(math.log(min(r)) - 3, math.log(max(r)) + 3, 121)
        v = [total(x) for x in q]
        k = int(np.argmin(v))
        res = minimize_scalar(total, bounds=(q[max(k - 1, 0)], q[min(k + 1, q.size - 1)]),
                              method="bounded", options={"xatol": 1e-10})
        best = min(best, res.fun, v[k])
    return best


FREE = [(-14.0, S_MAX)]
NEURAL = [(-14.0, 0.0), (0.0, S_MAX)]     # x = -1 + D W: all in (-1, 0) or all below -1


def test_theorem5_is_exact_beyond_the_threshold_when_the_second_term_is_smallest():
    a, r = [-1.0, -10.0], [1.0, 6.0]
    assert r[1] / r[0] > RHO_STAR
    b = scalar_l1_lower_bound(scalar(a, r))
    assert b.terms[1] < b.terms[0]
    assert b.value == pytest.approx(0.433102, abs=1e-6)
    assert min_J1(a, r, FREE) == pytest.approx(b.value, rel=1e-6)


def test_theorem5_is_not_the_neural_controllers_infimum():
    a, r = [-0.396, -2.477], [0.214, 0.123]
    assert max(r) / min(r) < RHO_STAR
    b = scalar_l1_lower_bound(scalar(a, r))
    assert b.value == pytest.approx(0.018868, abs=1e-5)
    assert min_J1(a, r, FREE) == pytest.approx(b.value, rel=1e-5)
    neural = min_J1(a, r, NEURAL)
    assert neural == pytest.approx(0.16434, abs=1e-4)
    assert neural > 8 * b.value


def test_upper_bound_readings_are_named_and_checked():
    targets = random_targets(3, 2, seed=1)
    values = {r: upper_bound(targets, 1, reading=r) for r in ("printed", "transposed",
                                                               "rigorous")}
    for reading, ub in values.items():
        assert ub.reading == reading and ub.value == getattr(ub, reading)
        assert ub.summary()["useful"] == min(ub.value, ub.trivial)
    with pytest.raises(ValueError, match="reading must be one of"):
        upper_bound(targets, 1, reading="transpose")
