"""The H2 numerics: accurate on every realization, invariant under the network's gauge.

The corpus (``data/h2_corpus.json``, made by ``data/make_h2_corpus.py``) holds error
systems of this project's own fits -- those where plain Gramian solves lost every digit
-- in several diagonal gauges, each with its reference value from a 50-digit mpmath
solve (:mod:`mpmath_reference`, which shares no code with the package).
"""

import json
import warnings
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

import mpmath_reference
import mtcontrol
from mtcontrol import h2 as lti
from mtcontrol._dd import Accumulator, two_prod, two_sum
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.objective.closed_loop import ClosedLoopObjective
from mtcontrol.objective.coordinates import NetworkCoordinates
from mtcontrol.objective.modal import FAST_RTOL
from mtcontrol.paper.plants import PLANT_NAMES, benchmark_controllers, benchmark_plants

CORPUS = json.loads((Path(__file__).parent / "data" / "h2_corpus.json").read_text())["cases"]


def _systems(case):
    return ([np.array(X) for X in case["first"]], [np.array(X) for X in case["second"]])


def _plain(first, second):
    """The error by unbalanced Schur solves and float64 traces (what the package did)."""
    (A1, B1, C1), (A2, B2, C2) = first, second
    P11 = scipy.linalg.solve_continuous_lyapunov(A1, -B1 @ B1.T)
    P12 = scipy.linalg.solve_sylvester(A1, A2.T, -B1 @ B2.T)
    P22 = scipy.linalg.solve_continuous_lyapunov(A2, -B2 @ B2.T)
    return (np.trace(C1 @ P11 @ C1.T) - 2 * np.trace(C1 @ P12 @ C2.T)
            + np.trace(C2 @ P22 @ C2.T))


def test_the_corpus_defeats_plain_solves():
    # Without balancing and refinement some cases lose every digit (so the corpus tests
    # something); the accurate path is then judged on exactly those.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # SciPy: nearly singular equations
        errors = [abs(_plain(*_systems(c)) / c["reference"] - 1) for c in CORPUS]
    assert max(errors) > 1.0 and sum(e > 1e-4 for e in errors) >= 5


@pytest.mark.parametrize("case", CORPUS, ids=[c["name"] for c in CORPUS])
def test_h2_error_matches_the_50_digit_reference(case):
    first, second = _systems(case)
    e = lti.h2_error(first, *second)
    error = abs(e.value - case["reference"])
    assert error <= 1e-10 * abs(case["reference"])
    assert error <= e.error          # the estimate is honest
    assert e.value >= 0


def test_stored_references_are_mpmath_values():
    # Recompute a few stored references independently (the smallest cases: fast).
    small = sorted(CORPUS, key=lambda c: len(c["first"][0]) + len(c["second"][0]))[:3]
    for case in small:
        first, second = _systems(case)
        assert mpmath_reference.h2_error(*first, *second, dps=40) == pytest.approx(
            case["reference"], rel=1e-14)


def test_h2_squared_matches_mpmath_on_a_badly_scaled_realization():
    rng = np.random.default_rng(3)
    A = -np.eye(4) + 0.4 * rng.standard_normal((4, 4))
    B, C = rng.standard_normal((4, 1)), rng.standard_normal((1, 4))
    s = 2.0 ** np.array([-20, -3, 7, 25])
    A, B, C = A * s[None] / s[:, None], B / s[:, None], C * s[None]
    ref = mpmath_reference.h2_squared(A, B, C)
    assert lti.h2_squared(A, B, C) == pytest.approx(ref, rel=1e-13)


# -- the gauge -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def fitted():
    targets = mtcontrol.random_targets(4, n=2, seed=3)
    return mtcontrol.fit(targets, 3, seed=0, restarts=4, maxiter=300)


GAUGES = [2.0 ** 20, [2.0 ** -10, 1.0, 2.0 ** 10], [2.0 ** -17, 2.0 ** 3, 2.0 ** 19],
          [1e-3, 1.0, 1e3]]


@pytest.mark.parametrize("S", GAUGES, ids=str)
def test_evaluate_cost_is_invariant_under_the_gauge(fitted, S, tmp_path):
    c = fitted.controller
    base = mtcontrol.evaluate_cost(c.W, c.B, c.C, fitted.D, fitted.targets)
    r = fitted.rescaled(S)
    ev = mtcontrol.evaluate_cost(r.controller.W, r.controller.B, r.controller.C, r.D,
                                 r.targets)
    np.testing.assert_allclose(ev.task_costs, base.task_costs, rtol=1e-10)
    s = np.full(3, S) if np.isscalar(S) else np.asarray(S)
    for name, g in ev.gradient.items():   # the gradient transforms contragrediently
        expected = {"W": base.gradient["W"] * s[:, None] / s[None],
                    "B": base.gradient["B"] * s[:, None], "C": base.gradient["C"] / s[None],
                    "D": base.gradient["D"]}[name]
        np.testing.assert_allclose(g, expected, rtol=1e-6,
                                   atol=1e-9 * np.abs(expected).max())
    path = r.save(tmp_path / "r.json")
    assert mtcontrol.FitResult.load(path).task_costs.tolist() == r.task_costs.tolist()


def test_power_of_2_gauges_change_no_digit(fitted):
    c = fitted.controller
    base = mtcontrol.evaluate_cost(c.W, c.B, c.C, fitted.D, fitted.targets).task_costs
    for S in ([2.0 ** -10, 1.0, 2.0 ** 10], 2.0 ** 20):
        r = fitted.rescaled(S)
        rc = r.controller
        assert mtcontrol.evaluate_cost(rc.W, rc.B, rc.C, r.D, r.targets).task_costs.tolist() \
            == base.tolist()


def test_fits_keep_the_network_balanced(fitted):
    c = fitted.controller
    assert np.all(lti.balancing_exponents(c.W, c.B, c.C) == 0)


@settings(max_examples=40)
@given(seed=st.integers(0, 2 ** 31), shift=st.lists(st.integers(-40, 40), min_size=4,
                                                     max_size=4))
def test_balancing_moves_with_any_power_of_2_gauge(seed, shift):
    rng = np.random.default_rng(seed)
    A, B, C = rng.standard_normal((4, 4)), rng.standard_normal((4, 2)), rng.standard_normal(
        (1, 4))
    e = lti.balancing_exponents(A, B, C)
    g = np.array(shift)
    A2, B2, C2 = lti.scale_realization(A, B, C, g)
    np.testing.assert_array_equal(lti.balancing_exponents(A2, B2, C2), e - g)
    # The balanced realization is the same from every gauge, and larger than none by
    # more than the rounding of its exponents allows (a factor 2^2 per entry).
    np.testing.assert_array_equal(lti.scale_realization(A2, B2, C2, e - g)[0],
                                  lti.scale_realization(A, B, C, e)[0])
    size = sum(np.sum(X * X) for X in lti.scale_realization(A, B, C, e))
    assert size <= 4 * sum(np.sum(X * X) for X in (A2, B2, C2))


def test_the_conditioning_term_holds_the_gauge():
    # Along the gauge orbit the term pulls a badly scaled network back toward the
    # balanced realization, so a fit that minimizes it cannot drift along the orbit.
    rng = np.random.default_rng(7)
    W, B, C = rng.standard_normal((3, 3)), rng.standard_normal((3, 1)), rng.standard_normal(
        (2, 3))
    W, B, C = lti.scale_realization(W, B, C, np.array([-12, 0, 15]))
    coords = NetworkCoordinates(3, 1, 2, 1)
    value, (dW, dB, dC) = coords.gain(W, B, C)
    balanced, _ = coords.gain(*lti.scale_realization(W, B, C, lti.balancing_exponents(W, B, C)))
    assert balanced < 1e-6 * value
    # d/dt_k of the term along S = diag(e^t): the pull on each neuron's scale.
    pull = [np.sum(dW[:, k] * W[:, k]) - np.sum(dW[k] * W[k]) - np.sum(dB[k] * B[k])
            + np.sum(dC[:, k] * C[:, k]) for k in range(3)]
    assert pull[0] < 0 < pull[2]   # the shrunk neuron grows, the inflated one shrinks


# -- double-double ---------------------------------------------------------------------
# Products neither overflow nor underflow there (the error of a subnormal product is not
# representable): the range of the Gramian computations.
magnitude = st.floats(1e-100, 1e100)
finite = st.one_of(st.just(0.0), magnitude, magnitude.map(lambda x: -x))


@given(a=finite, b=finite)
def test_two_sum_and_two_prod_are_exact(a, b):
    s, e = two_sum(np.float64(a), np.float64(b))
    assert Fraction(s) + Fraction(e) == Fraction(a) + Fraction(b)
    p, e = two_prod(np.float64(a), np.float64(b))
    assert Fraction(p) + Fraction(e) == Fraction(a) * Fraction(b)


def test_accumulated_products_are_as_accurate_as_twice_the_precision():
    # Ogita-Rump-Oishi's bound for Dot2: |result - exact| <= eps |exact| (the final
    # rounding; here kept as hi + lo, so eps^2) + (n eps)^2 sum |terms|.
    rng = np.random.default_rng(0)
    A, X = rng.standard_normal((3, 5)), rng.standard_normal((5, 2))
    eps = Fraction(2) ** -52
    for signs in ((1.0,), (1.0, -1.0)):
        acc = Accumulator((3, 2))
        for sign in signs:
            acc.add_matmul(A, X, sign)
        hi, lo = acc.value()
        for i, j in np.ndindex(3, 2):
            terms = [Fraction(sign) * Fraction(A[i, k]) * Fraction(X[k, j])
                     for sign in signs for k in range(5)]
            exact = sum(terms)
            bound = eps * eps * abs(exact) + (10 * eps) ** 2 * sum(abs(t) for t in terms)
            assert abs(Fraction(hi[i, j]) + Fraction(lo[i, j]) - exact) <= bound


# -- the fast paths --------------------------------------------------------------------
def test_the_fast_objective_is_accurate_or_falls_back(fitted):
    obj = MultiTaskObjective(fitted.targets, 3)
    for S in [1.0] + GAUGES:
        r = fitted.rescaled(S)
        c = r.controller
        theta = obj.pack(c.W, c.B, c.C, r.pre_activation)
        _, _, task = obj.evaluate_tasks(theta)
        np.testing.assert_allclose(task, fitted.task_costs, rtol=FAST_RTOL)
        assert np.all(task >= 0)


def test_the_closed_loop_objective_is_never_negative_on_rescaled_networks():
    plants = benchmark_plants()
    K = benchmark_controllers(plants)
    P, T = [plants[n] for n in PLANT_NAMES], [K[n] for n in PLANT_NAMES]
    result = mtcontrol.fit_closed_loop(T, P, 3, seed=0, restarts=2, open_loop_maxiter=100,
                                       maxiter=100)
    obj = ClosedLoopObjective(T, P, 3, weights="relative", z_max=result.z_max)
    reference = mtcontrol.loop_errors(result, P)["errors"]
    for S in [1.0, 2.0 ** 24, [2.0 ** -17, 2.0 ** 3, 2.0 ** 19]]:
        r = result.rescaled(S)
        c = r.controller
        theta = obj.pack(c.W, c.B, c.C, r.pre_activation)
        cost, _, errors = obj.evaluate_tasks(theta)
        np.testing.assert_allclose(errors, reference, rtol=FAST_RTOL)
        assert np.all(errors >= 0)
        np.testing.assert_allclose(mtcontrol.loop_errors(r, P)["errors"], reference,
                                   rtol=1e-10)


def test_files_that_mtcontrol_fit_writes_load_back(tmp_path):
    # The loader once rejected its own file: a task cost 1.7e8 times smaller than the
    # terms it is the difference of, checked at rtol 1e-6 against a recomputation less
    # accurate than the stored value.
    from mtcontrol.cli.app import main
    out = tmp_path / "r.json"
    assert main(["fit", "--random", "4", "--order", "3", "--out", str(out),
                 "--no-progress"]) == 0
    r = mtcontrol.FitResult.load(out)
    ev = mtcontrol.evaluate_cost(r.controller.W, r.controller.B, r.controller.C, r.D, r.targets)
    np.testing.assert_allclose(r.task_costs, np.maximum(ev.task_costs, 0), rtol=1e-12)
    for S in GAUGES:
        path = r.rescaled(S).save(tmp_path / "s.json")
        back = mtcontrol.FitResult.load(path)
        np.testing.assert_allclose(back.task_costs, r.task_costs, rtol=1e-10)
