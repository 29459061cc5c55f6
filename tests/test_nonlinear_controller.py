"""The fitted network as a nonlinear controller: rescaled realizations, linear range,
the default realization and switching mechanisms."""

import warnings

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from mtcontrol import (
    UnsafeSwitchWarning,
    linear_range,
    realize,
    simulate_switching,
    tracking,
    transition_risks,
)
from mtcontrol.activation import logit
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.fitting.closed_loop import fit_closed_loop
from mtcontrol.fitting.results import FitResult
from mtcontrol.h2 import h2_squared
from mtcontrol.lti import impulse_response
from mtcontrol.model.controller import NeuralController
from mtcontrol.model.feedback import dynamic_range_estimate, loops
from mtcontrol.model.targets import as_target
from mtcontrol.nonlinear.simulation import nonlinear_impulse_response
from mtcontrol.nonlinear.switching import matched_state_maps
from mtcontrol.paper.plants import benchmark_controllers, benchmark_plants

PLANTS = benchmark_plants()
CONTROLLERS = benchmark_controllers(PLANTS)
NAMES = ["pendulum", "pendulum_friction"]
T = np.linspace(0.0, 10.0, 1001)


def small_result(D=(0.5, 0.45)):
    """A FitResult (N = 2, two tasks) whose first linearization is the pendulum's LQG
    controller exactly (-I + 0.5 W = A_K); the second task has gains ``D[1]``."""
    K = CONTROLLERS["pendulum"]
    W = (np.asarray(K.A) + np.eye(2)) / D[0]
    neural = NeuralController(W, K.B, K.C)
    z = logit(np.array([[D[0]] * 2, [D[1]] * 2]))
    targets = [as_target(CONTROLLERS[n]) for n in NAMES]
    return FitResult(cost=0.0, task_costs=np.zeros(2), controller=neural, pre_activation=z,
                     targets=targets, weights=np.ones(2), z_max=np.inf, method="test",
                     seed=0, success=True, message="", nit=0, seconds=0.0)


def plants():
    return [PLANTS[n] for n in NAMES]


def h2_distance(a, b):
    """Relative squared H2 distance of two StateSpace systems."""
    A = scipy.linalg.block_diag(np.asarray(a.A), np.asarray(b.A))
    B = np.vstack([np.asarray(a.B), np.asarray(b.B)])
    C = np.hstack([np.asarray(a.C), -np.asarray(b.C)])
    return h2_squared(A, B, C) / h2_squared(np.asarray(a.A), np.asarray(a.B), np.asarray(a.C))


# -- FitResult.rescaled ---------------------------------------------------------------

@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-6.0, 6.0), min_size=1, max_size=2))
def test_rescaled_leaves_every_linearization_unchanged(log_s):
    r = small_result()
    S = 10.0 ** np.array(log_s) if len(log_s) == 2 else 10.0 ** log_s[0]
    new = r.rescaled(S)
    s = np.broadcast_to(S, (2,))
    np.testing.assert_allclose(new.controller.W, np.diag(1 / s) @ r.controller.W @ np.diag(s),
                               rtol=1e-12)
    np.testing.assert_array_equal(new.pre_activation, r.pre_activation)
    np.testing.assert_array_equal(new.x_eq, r.x_eq)
    for old, lin in zip(r.linearized(), new.linearized()):
        assert h2_distance(old, lin) < 1e-9
    # Theorem 1 in the new coordinates: x_eq is the equilibrium of the new bias.
    for d, x in zip(new.bias, new.x_eq):
        residual = x - np.logaddexp(0.0, new.controller.W @ x + d)
        assert np.max(np.abs(residual)) < 1e-9 * max(1.0, np.max(np.abs(new.controller.W)))


def test_rescaled_rejects_bad_scales():
    r = small_result()
    for bad in (0.0, -1.0, np.inf, [1.0, 2.0, 3.0], [1.0, -2.0]):
        with pytest.raises(InvalidInputError, match="S must be"):
            r.rescaled(bad)


# -- linear range -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def ranges():
    return linear_range(small_result(), plants(), T=T)


def deviation(result, i, size):
    y_l = impulse_response(loops(result, plants())[i].neural, T)[:, 0]
    y_n = nonlinear_impulse_response(plants()[i], result.controller, result.bias[i], T,
                                     size=size, x_eq=result.x_eq[i]).y[0]
    return np.max(np.abs(y_n - y_l)) / np.max(np.abs(y_l))


def test_linear_range_is_the_largest_linear_impulse(ranges):
    r = small_result()
    for i in range(2):
        a = ranges.impulse[i]
        assert a > 0
        assert deviation(r, i, a) <= 0.01
        assert deviation(r, i, 1.25 * a) > 0.01        # the bracket is 1.1 wide
    assert np.all(ranges.dynamic_range == ranges.output_peak / ranges.state_output)


@pytest.mark.parametrize("s", [8.0, 0.25])
def test_linear_range_scales_as_predicted(ranges, s):
    # A scalar S = s is an exact change of units: the loop with impulse s a has s times
    # the plant output of the loop with impulse a, so the range scales by s and the
    # dynamic range does not change.
    scaled = linear_range(small_result().rescaled(s), plants(), T=T)
    np.testing.assert_allclose(scaled.impulse, s * ranges.impulse, rtol=1e-6)
    np.testing.assert_allclose(scaled.output_peak, s * ranges.output_peak, rtol=1e-6)
    np.testing.assert_allclose(scaled.dynamic_range, ranges.dynamic_range, rtol=1e-6)
    predicted = ranges.rescaled(s)
    for key in ("impulse", "output_peak", "dynamic_range", "state_output"):
        np.testing.assert_allclose(getattr(scaled, key), getattr(predicted, key), rtol=1e-6)


def test_realize_reaches_the_requested_output(ranges):
    r = small_result()
    new = realize(r, plants(), [CONTROLLERS[n] for n in NAMES], output=0.05, T=T,
                  ranges=ranges)
    info = new.info["realization"]
    s = info["scale"]
    assert np.log2(s) == np.round(np.log2(s))                 # exact in float64
    np.testing.assert_array_equal(new.controller.C, s * r.controller.C)
    # Every range covers margin x the requirement; the limiting task by less than 2x
    # that (the smallest power of 2 that does).
    ratio = s * ranges.impulse / (info["margin"] * np.array(info["impulse_required"]))
    assert np.all(ratio >= 1) and np.min(ratio) < 2


# -- switching ----------------------------------------------------------------------------

def test_transfer_keeps_the_command_continuous_and_tracks():
    r = realize(small_result(), plants(), [CONTROLLERS[n] for n in NAMES], output=0.05, T=T)
    lr = linear_range(r, plants(), T=T)
    impulse = 0.5 * float(np.min(lr.impulse))
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnsafeSwitchWarning)
        # Compared with the network's own linearizations, switched with their state
        # (the network's deviation) carried over: bumpless transfer is that switched
        # linear system, up to the nonlinearity.
        run = simulate_switching(r, plants(), [0, 1, 0], [3.0, 6.0], 9.0, impulse=impulse,
                                 controllers=r.linearized(), points=200, ranges=lr,
                                 mechanism="transfer")
    with pytest.warns(UnsafeSwitchWarning, match="exceeds task 0's linear range"):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0, impulse=3 * impulse, points=20,
                           ranges=lr)
    assert run.diverged_at is None and run.mechanism == "transfer"
    for k in (1, 2):
        end = np.flatnonzero(run.segment == k - 1)[-1]
        start = np.flatnonzero(run.segment == k)[0]
        np.testing.assert_allclose(run.u[:, start], run.u[:, end], rtol=1e-12, atol=0)
        x = run.network_states
        np.testing.assert_allclose(x[:, start] - x[:, end],
                                   r.x_eq[run.tasks[k]] - r.x_eq[run.tasks[k - 1]], rtol=1e-9)
    fig = tracking(run)
    assert abs(fig["peak_ratio"] - 1) < 0.01 and max(fig["error"]) < 0.01


def test_matched_maps_are_the_state_correspondence_of_exact_realizations():
    # Task i's linearization realizes the pendulum's LQG controller through T_i: the
    # matched map between two such tasks is T_j^-1 T_i, and the neural switched loop is
    # then the desired switched loop itself.
    K = CONTROLLERS["pendulum"]
    A, B, C = (np.asarray(M, dtype=float) for M in (K.A, K.B, K.C))
    W = (A + np.eye(2)) / 0.5
    neural = NeuralController(W, B, C)
    z = logit(np.full((2, 2), 0.5))
    same = [as_target(K), as_target(K)]
    r = FitResult(cost=0.0, task_costs=np.zeros(2), controller=neural, pre_activation=z,
                  targets=same, weights=np.ones(2), z_max=np.inf, method="test", seed=0,
                  success=True, message="", nit=0, seconds=0.0)
    P = [PLANTS["pendulum"], PLANTS["pendulum"]]
    M = matched_state_maps(r, P, [(0, 1)])[(0, 1)]
    np.testing.assert_allclose(M, np.eye(2), atol=1e-9)
    # A network that realizes the controller in other coordinates: T = diag(2, 0.5).
    T = np.diag([2.0, 0.5])
    other = [as_target((np.linalg.solve(T, A @ T), np.linalg.solve(T, B), C @ T))] * 2
    r2 = FitResult(**{**r.__dict__, "targets": other})
    np.testing.assert_allclose(matched_state_maps(r2, P, [(0, 1)])[(0, 1)], np.eye(2),
                               atol=1e-9)


def test_bias_switch_is_flagged_before_the_run():
    r = small_result(D=(0.5, 0.4))
    risks = transition_risks(r, plants(), [0, 1], impulse=1e-9)
    assert risks[1]["kick_excursion"] > 0.1
    assert risks[1]["unsafe"]["bias"] and not risks[1]["unsafe"]["transfer"]
    with pytest.warns(UnsafeSwitchWarning, match="switch 0 -> 1 is unsafe with mechanism 'bias'"):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0, impulse=1e-9, mechanism="bias",
                           points=50)


def test_switching_bad_input():
    r = small_result()
    with pytest.raises(InvalidInputError, match="mechanism"):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0, impulse=0.0, mechanism="magic")
    with pytest.raises(InvalidInputError, match="out of range"):
        simulate_switching(r, plants(), [0, 2], [1.0], 2.0, impulse=0.0)
    with pytest.raises(InvalidInputError, match="needs impulse"):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0)
    with pytest.raises(TypeError):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0, 3.0, impulse=0.0)


def test_the_form_of_0_2_is_refused_with_a_pointer():
    r = small_result()
    with pytest.raises(InvalidInputError, match="simulate_segments"):
        simulate_switching(r.controller, plants(), [0, 1], [1.0], 2.0, impulse=1e-9)
    with pytest.raises(InvalidInputError, match="impulse"):
        simulate_switching(r, plants(), [0, 1], [1.0], 2.0, impulse=-1.0)


# -- the dynamic-range option of the closed-loop fit ---------------------------------------

def test_dynamic_range_estimate_is_invariant_under_scalar_rescaling():
    r = small_result()
    for i, P in enumerate(plants()):
        e = dynamic_range_estimate(P, r.controller, r.D[i], T)
        assert e > 0
        assert dynamic_range_estimate(P, r.rescaled(2.0 ** 20).controller, r.D[i], T) == \
            pytest.approx(e, rel=1e-6)


def test_dynamic_range_slack_keeps_the_best_estimate_within_the_slack():
    targets = [CONTROLLERS[n] for n in NAMES]
    r = fit_closed_loop(targets, plants(), 2, seed=1, restarts=3, maxiter=40,
                        open_loop_maxiter=40, weights="relative", dynamic_range_slack=1e6)
    sel = r.info["selection"]
    best = max(sel["candidates"], key=lambda c: c["dynamic_range_estimate"])
    assert sel["chosen_cost"] == best["cost"] <= (1 + 1e6) * sel["best_cost"]
    assert r.info["closed_loop_cost"] == pytest.approx(sel["chosen_cost"], rel=1e-9)
    with pytest.raises(InvalidInputError, match="dynamic_range_slack"):
        fit_closed_loop(targets, plants(), 2, restarts=1, maxiter=5, open_loop_maxiter=5,
                        dynamic_range_slack=-1.0)
