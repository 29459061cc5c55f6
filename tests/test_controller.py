import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from conftest import stable_W
from mtcontrol.activation import sigmoid, softplus
from mtcontrol.exceptions import EquilibriumError
from mtcontrol.model.controller import NeuralController


@settings(max_examples=60, deadline=None)
@given(N=st.integers(1, 8), seed=st.integers(0, 10_000), scale=st.floats(0.1, 5.0))
def test_theorem1_bias_realizes_any_gains(N, seed, scale):
    """Theorem 1: for any W and D in (0,1)^N, x_eq = Phi(z), d = z - W Phi(z), z = logit(D)."""
    rng = np.random.default_rng(seed)
    W = scale * rng.standard_normal((N, N))          # any W, not only contractive ones
    D = rng.uniform(0.01, 0.99, N)
    ctrl = NeuralController(W, np.ones((N, 1)), np.ones((1, N)))
    d, x_eq = ctrl.bias_for(D)
    s = W @ x_eq + d
    assert np.max(np.abs(x_eq - softplus(s))) < 1e-10 * (1 + np.max(np.abs(x_eq)))
    assert np.allclose(sigmoid(s), D, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ctrl.gains(d, x_eq), D, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(N=st.integers(1, 6), seed=st.integers(0, 10_000))
def test_equilibrium_newton_finds_the_theorem1_point(N, seed):
    # With ||W|| < 1 the map x -> Phi(W x + d) is a contraction: the equilibrium is unique.
    rng = np.random.default_rng(seed)
    W = stable_W(rng, N)
    ctrl = NeuralController(W, np.ones((N, 1)), np.ones((1, N)))
    d, x_eq = ctrl.bias_for(rng.uniform(0.05, 0.95, N))
    info = ctrl.equilibrium_info(d)
    x = info.x
    assert info.residual < 1e-10
    np.testing.assert_allclose(x, x_eq, atol=1e-9)


def test_equilibrium_fallback_and_failure():
    # A strongly self-exciting neuron: x = softplus(2x + d) has no solution for d = 0.
    ctrl = NeuralController([[2.0]], [[1.0]], [[1.0]])
    with pytest.raises(EquilibriumError, match="no equilibrium"):
        ctrl.equilibrium(np.array([0.0]))
    # With d very negative two equilibria exist; from the default guess Phi(d) plain
    # Newton finds the lower one.
    info = ctrl.equilibrium_info(np.array([-5.0]))
    x = info.x
    assert abs(x[0] - softplus(2 * x[0] - 5.0)) < 1e-10
    assert info.method == "newton" and info.converged


def test_equilibrium_falls_back_to_damped_iteration_at_a_singular_jacobian():
    # x = softplus(2x - 5): at x0 = 2.5 the pre-activation is 0, phi_d = 1/2, so the
    # Newton Jacobian 1 - 2 sigmoid(0) is exactly 0 and plain Newton cannot take a step.
    # The damped iteration x <- (x + Phi(2x - 5)) / 2 contracts onto the lower fixed
    # point (slope 2 sigmoid(2x - 5) << 1 there), which Newton then polishes.
    ctrl = NeuralController([[2.0]], [[1.0]], [[1.0]])
    info = ctrl.equilibrium_info(np.array([-5.0]), x0=np.array([2.5]))
    assert info.method == "damped-iteration" and not info.converged
    x = info.x[0]
    assert abs(x - softplus(2 * x - 5.0)) < 1e-12
    lower = brentq(lambda v: v - softplus(2 * v - 5.0), 0.0, 2.5, xtol=1e-15)
    assert x == pytest.approx(lower, rel=1e-10)
    assert info.residual == pytest.approx(abs(x - softplus(2 * x - 5.0)), abs=1e-15)


def test_equilibrium_falls_back_to_damped_iteration_when_backtracking_stalls():
    # Found by a random search: from this far-away x0, Newton's backtracking on |F| ends
    # at (-1.68, 1.99), a point where no step along the Newton direction lowers |F|
    # (a local minimum of |F| that is not a root).  The fallback must still return a
    # fixed point x = Phi(W x + d) -- here the one plain Newton finds from Phi(d).
    W = np.array([[-1.104, -2.537], [-3.067, -1.361]])
    d = np.array([3.159, -0.415])
    ctrl = NeuralController(W, np.ones((2, 1)), np.ones((1, 2)))
    info = ctrl.equilibrium_info(d, x0=np.array([-10.379, -6.095]))
    assert info.method == "damped-iteration" and not info.converged
    assert np.max(np.abs(info.x - softplus(W @ info.x + d))) < 1e-12 * (1 + np.max(info.x))
    from_default = ctrl.equilibrium_info(d)
    assert from_default.method == "newton" and from_default.converged
    np.testing.assert_allclose(info.x, from_default.x, rtol=1e-10, atol=1e-13)


def test_linearize_matches_python_control_numerical_linearization(rng):
    N, m, p = 4, 2, 3
    W = 1.5 * rng.standard_normal((N, N))
    B = rng.standard_normal((N, m))
    C = rng.standard_normal((p, N))
    ctrl = NeuralController(W, B, C)
    d, x_eq = ctrl.bias_for(rng.uniform(0.1, 0.9, N))
    lin = ctrl.linearize(d, x_eq)
    sys = ctrl.to_nlsys(d, x_eq)
    num = control.linearize(sys, x_eq, np.zeros(m), eps=1e-6)
    # control.linearize differences forward: error ~ eps * |second derivative|.
    np.testing.assert_allclose(lin.A, num.A, atol=1e-5)
    np.testing.assert_allclose(lin.B, num.B, atol=1e-9)
    np.testing.assert_allclose(lin.C, num.C, atol=1e-9)
    np.testing.assert_allclose(num.D, 0, atol=1e-12)
    # The command is zero at rest and the state is at rest at x_eq.
    assert np.allclose(sys._rhs(0, x_eq, np.zeros(m)), 0, atol=1e-12)
    assert np.allclose(sys._out(0, x_eq, np.zeros(m)), 0, atol=1e-12)
    np.testing.assert_allclose(lin.A, -np.eye(N) + np.diag(sigmoid(W @ x_eq + d)) @ W)


def test_nonlinear_system_simulates_in_python_control(rng):
    N = 3
    ctrl = NeuralController(stable_W(rng, N), rng.standard_normal((N, 1)),
                            rng.standard_normal((1, N)))
    d, x_eq = ctrl.bias_for(np.full(N, 0.5))
    sys = ctrl.to_nlsys(d, x_eq)
    t = np.linspace(0, 5, 201)
    resp = control.input_output_response(sys, t, 1e-4 * np.sin(t), X0=x_eq,
                                         solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-13})
    lin = control.forced_response(ctrl.linearize(d, x_eq), t, 1e-4 * np.sin(t))
    np.testing.assert_allclose(resp.outputs, lin.outputs, atol=1e-8)


@pytest.mark.parametrize("D, pattern", [
    (np.array([0.5, 1.0]), r"strictly inside \(0, 1\); D\[1\] = 1\.0"),
    (np.array([0.0, 0.5]), r"D\[0\] = 0\.0"),
    (np.array([0.5, 0.5, 0.5]), "shape"),
])
def test_bias_for_rejects_gains_outside_the_interval(D, pattern):
    ctrl = NeuralController(np.eye(2), np.ones((2, 1)), np.ones((1, 2)))
    with pytest.raises(ValueError, match=pattern):
        ctrl.bias_for(D)


@pytest.mark.parametrize("W, B, C, pattern", [
    (np.ones((2, 3)), np.ones((2, 1)), np.ones((1, 2)), "square"),
    (np.eye(2), np.ones((3, 1)), np.ones((1, 2)), "B has 3 rows"),
    (np.eye(2), np.ones((2, 1)), np.ones((1, 3)), "C has 3 columns"),
    (np.array([[np.nan, 0], [0, 1]]), np.ones((2, 1)), np.ones((1, 2)), "NaN"),
])
def test_controller_rejects_bad_matrices(W, B, C, pattern):
    with pytest.raises(ValueError, match=pattern):
        NeuralController(W, B, C)
