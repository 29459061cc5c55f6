"""Closed loops with linear and neural controllers, switching, and the closed-loop fit."""

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from mtcontrol import fit
from mtcontrol.activation import logit
from mtcontrol.fitting.closed_loop import fit_closed_loop, stabilize
from mtcontrol.fitting.results import STATUS_MESSAGES, FitResult
from mtcontrol.fitting.starts import random_starts
from mtcontrol.lti import impulse_response, spectral_abscissa
from mtcontrol.model.controller import NeuralController
from mtcontrol.model.feedback import feedback_loop, loop_errors, loops, neural_loop
from mtcontrol.model.targets import random_targets
from mtcontrol.nonlinear.simulation import nonlinear_impulse_response
from mtcontrol.nonlinear.switching import simulate_segments
from mtcontrol.objective.closed_loop import ClosedLoopObjective
from mtcontrol.paper.plants import benchmark_controllers, benchmark_plants

PLANTS = benchmark_plants()
CONTROLLERS = benchmark_controllers(PLANTS)
NAMES = list(PLANTS)


def realization(name="pendulum", D=0.5):
    """A neural controller (N = 2) whose linearization at gains D is the LQG controller
    of ``name`` exactly: -I + D W = A_K, B = B_K, C = C_K."""
    K = CONTROLLERS[name]
    W = (np.asarray(K.A) + np.eye(2)) / D
    return NeuralController(W, K.B, K.C)


def fd_check(objective, x, h=1e-4):
    """Relative error of the gradient against a fourth-order central difference."""
    cost, grad = objective.evaluate(x)
    assert np.isfinite(cost)
    fd = np.empty_like(x)
    for j in range(x.size):
        step = h * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = step
        f = [objective.evaluate(x + k * e)[0] for k in (2, 1, -1, -2)]
        fd[j] = (-f[0] + 8 * f[1] - 8 * f[2] + f[3]) / (12 * step)
    return np.linalg.norm(fd - grad) / np.linalg.norm(grad)


# -- interconnections ----------------------------------------------------------------

@settings(max_examples=15, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(NAMES))
def test_feedback_loop_is_positive_feedback(seed, name):
    K = random_targets(1, n=3, seed=seed)[0]
    ours = feedback_loop(PLANTS[name], K)
    ref = control.feedback(PLANTS[name], K, sign=1)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(ours.A)),
                               np.sort_complex(np.linalg.eigvals(ref.A)), rtol=1e-9, atol=1e-9)
    T = np.linspace(0, 2, 201)
    _, y_ref = control.impulse_response(ref, T)
    np.testing.assert_allclose(impulse_response(ours, T)[:, 0], np.ravel(y_ref),
                               rtol=1e-7, atol=1e-9 * np.max(np.abs(y_ref)))


@pytest.mark.parametrize("name", NAMES)
def test_desired_loops_are_stable(name):
    loop = feedback_loop(PLANTS[name], CONTROLLERS[name])
    assert spectral_abscissa(loop) < 0


def test_linearized_neural_loop_matches_python_control():
    neural = realization("pendulum")
    d, _ = neural.bias_for(np.full(2, 0.5))
    for name in ("pendulum", "pendulum_friction"):
        ours = neural_loop(PLANTS[name], neural, d)
        ref = control.feedback(PLANTS[name], neural.linearize(d), sign=1)
        T = np.linspace(0, 6, 601)
        _, y_ref = control.impulse_response(ref, T)
        y = impulse_response(ours, T)[:, 0]
        np.testing.assert_allclose(y, np.ravel(y_ref), rtol=1e-6,
                                   atol=1e-8 * np.max(np.abs(y_ref)))
    # ... and the exact realization reproduces the desired loop.
    desired = feedback_loop(PLANTS["pendulum"], CONTROLLERS["pendulum"])
    np.testing.assert_allclose(impulse_response(neural_loop(PLANTS["pendulum"], neural, d), T),
                               impulse_response(desired, T), rtol=1e-8, atol=1e-10)


def test_impulse_response_nonuniform_grid():
    loop = feedback_loop(PLANTS["bicycle"], CONTROLLERS["bicycle"])
    T = np.array([0.0, 0.1, 0.35, 1.0, 2.5])
    y = impulse_response(loop, T)
    for t, v in zip(T, y[:, 0]):
        A, B, C = loop.A, loop.B, loop.C
        assert v == pytest.approx((C @ scipy.linalg.expm(A * t) @ B).item(), rel=1e-10)


def test_nonlinear_loop_converges_to_linearized_linearly_in_size():
    neural = realization("pendulum")
    d, x_eq = neural.bias_for(np.full(2, 0.5))
    T = np.linspace(0, 6, 301)
    plant = PLANTS["pendulum"]
    y_lin = impulse_response(neural_loop(plant, neural, d), T)[:, 0]
    diffs = []
    for size in (1e-6, 1e-7, 1e-8):
        y = nonlinear_impulse_response(plant, neural, d, T, size=size, x_eq=x_eq).y[0]
        diffs.append(np.max(np.abs(y - y_lin)) / np.max(np.abs(y_lin)))
    assert diffs[-1] < 1e-4
    for big, small in zip(diffs, diffs[1:]):
        assert 5 < big / small < 20        # first order in the impulse size


def test_nonlinear_divergence_is_reported_as_nan():
    # The pendulum's controller on the bicycle: the linearized loop is unstable.
    neural = realization("pendulum")
    d, x_eq = neural.bias_for(np.full(2, 0.5))
    assert spectral_abscissa(neural_loop(PLANTS["bicycle"], neural, d)) > 0
    y = nonlinear_impulse_response(PLANTS["bicycle"], neural, d, np.linspace(0, 20, 201),
                                   size=1e-3, x_eq=x_eq, blowup=1e3)
    assert np.isnan(y.y[0, -1]) and np.isfinite(y.y[0, 0]) and y.diverged_at > 0


# -- switching ---------------------------------------------------------------------

def test_switching_state_is_continuous_and_only_the_bias_changes():
    neural = realization("pendulum")
    # Gains that differ little: this realization's nonlinear loop is linear only for
    # tiny excursions, and a switch kicks it by C (x_eq,0 - x_eq,1).
    biases = np.stack([neural.bias_for(np.full(2, D))[0] for D in (0.5, 0.49999)])
    plants = [PLANTS["pendulum"], PLANTS["pendulum_friction"]]
    tasks = [0, 1, 0]
    run = simulate_segments(neural, biases, plants, tasks, [2.0, 4.0], 6.0, impulse=1e-7,
                             controllers=[CONTROLLERS["pendulum"],
                                          CONTROLLERS["pendulum_friction"]], points=200)
    assert run.diverged_at is None
    for k in (1, 2):
        end = np.flatnonzero(run.segment == k - 1)[-1]
        start = np.flatnonzero(run.segment == k)[0]
        assert run.t[end] == run.t[start]
        np.testing.assert_array_equal(run.network_states[:, end], run.network_states[:, start])
        # The command switches its offset with the bias: C x - C x_eq,i.
        x_eq = [neural.equilibrium(b) for b in biases]
        np.testing.assert_allclose(run.u[:, start],
                                   neural.C @ (run.network_states[:, start] - x_eq[tasks[k]]),
                                   atol=1e-12)
    assert run.desired.y.shape == (1, 600)
    # Before the first switch the desired run is the desired loop's impulse response.
    desired = feedback_loop(PLANTS["pendulum"], CONTROLLERS["pendulum"])
    np.testing.assert_allclose(run.desired.y[0, :200] / 1e-7,
                               impulse_response(desired, run.desired.t[:200])[:, 0],
                               rtol=1e-7, atol=1e-9)


def test_switching_between_identical_tasks_has_no_transient():
    neural = realization("pendulum")
    d = neural.bias_for(np.full(2, 0.5))[0]
    run = simulate_segments(neural, np.stack([d, d]), [PLANTS["pendulum"]] * 2, [0, 1, 0],
                             [1.0, 2.0], 3.0, impulse=0.0, points=50)
    assert np.max(np.abs(run.y)) < 1e-12
    x = run.network_states
    np.testing.assert_allclose(x, np.broadcast_to(neural.equilibrium(d)[:, None], x.shape),
                               atol=1e-10)


def test_switching_reports_divergence():
    neural = realization("pendulum")
    d = neural.bias_for(np.full(2, 0.5))[0]
    run = simulate_segments(neural, np.stack([d, d]),
                             [PLANTS["pendulum"], PLANTS["bicycle"]], [0, 1], [1.0], 30.0,
                             impulse=1e-3, blowup=1.0)
    assert run.diverged_at is not None and run.diverged_at > 1.0
    assert run.t[-1] == run.diverged_at                      # the run ends at the event
    assert np.max(np.abs(run.y[:, -1])) <= 1.0 + 1e-9


def test_switching_bad_input():
    neural = realization("pendulum")
    d = neural.bias_for(np.full(2, 0.5))[0]
    plants = [PLANTS["pendulum"], PLANTS["bicycle"]]
    with pytest.raises(ValueError, match="tasks"):
        simulate_segments(neural, np.stack([d, d]), plants, [0, 1], [1.0, 2.0], 3.0)
    with pytest.raises(ValueError, match="increasing"):
        simulate_segments(neural, np.stack([d, d]), plants, [0, 1], [4.0], 3.0)
    with pytest.raises(ValueError, match="out of range"):
        simulate_segments(neural, np.stack([d, d]), plants, [0, 2], [1.0], 3.0)
    with pytest.raises(ValueError, match="one plant per target"):
        simulate_segments(neural, np.stack([d, d]), plants[:1], [0, 1], [1.0], 3.0)


# -- the closed-loop objective -------------------------------------------------------

def pendulum_pair(weights="relative", **kw):
    targets = [CONTROLLERS["pendulum"], CONTROLLERS["pendulum_friction"]]
    plants = [PLANTS["pendulum"], PLANTS["pendulum_friction"]]
    return ClosedLoopObjective(targets, plants, 2, weights=weights, **kw)


def stabilizing_theta(objective, D=0.5):
    neural = realization("pendulum", D)
    z = np.full((objective.M, 2), logit(D))
    return objective.pack(neural.W, neural.B, neural.C, z)


@pytest.mark.parametrize("weights", [None, "relative", [2.0, 0.5]])
def test_closed_loop_gradient_matches_finite_differences(weights):
    obj = pendulum_pair(weights)
    x = stabilizing_theta(obj) + 1e-2 * np.random.default_rng(0).standard_normal(obj.n_params)
    assert fd_check(obj, x) < 1e-6


@pytest.mark.parametrize("shift,barrier", [(10.0, 0.0), (10.0, 0.3), (0.0, 1e-3)])
def test_shifted_and_barrier_gradients(shift, barrier):
    obj = ClosedLoopObjective([CONTROLLERS[n] for n in NAMES], [PLANTS[n] for n in NAMES], 3,
                              weights="relative", shift=shift, barrier=barrier, z_max=5.0)
    if shift:
        x = random_starts(obj, 1, np.random.default_rng(3))[0]
    else:
        obj = pendulum_pair(barrier=barrier)
        x = stabilizing_theta(obj) + 1e-2 * np.random.default_rng(1).standard_normal(obj.n_params)
    assert fd_check(obj, x) < 1e-6


def test_closed_loop_cost_is_the_loops_h2_error():
    obj = pendulum_pair(None)
    x = stabilizing_theta(obj, D=0.5)
    x[-2:] = obj.zeta_from_z(logit(np.array([0.55, 0.45])))    # perturb task 1's gains
    costs, _, task = obj.evaluate_tasks(x[None])
    W, B, C, z = obj.unpack(x)
    result = FitResult(0.0, np.zeros(2), NeuralController(W, B, C), z, obj.targets,
                       np.ones(2), obj.z_max, "test", 0, True, "", 0, 0.0)
    ref = loop_errors(result, obj.plants)
    np.testing.assert_allclose(task[0], ref["errors"], rtol=1e-7, atol=1e-12)
    assert task[0, 0] == pytest.approx(0.0, abs=1e-9)        # exact realization
    assert costs[0] == pytest.approx(sum(ref["errors"]))


def test_infeasible_points_have_infinite_cost():
    obj = pendulum_pair()
    x = stabilizing_theta(obj)
    W, B, C, z = obj.unpack(x)
    bad = obj.pack(W, -B, C, z)                             # sign flip: the loops go unstable
    assert np.max(obj.abscissae(bad)) > 0
    costs, grads = obj.evaluate(np.stack([x, bad, np.full_like(x, np.nan)]))
    assert np.isfinite(costs[0]) and np.isinf(costs[1]) and np.isinf(costs[2])
    assert np.all(np.isnan(grads[1:]))


def test_objective_bad_input():
    targets = [CONTROLLERS["pendulum"], CONTROLLERS["bicycle"]]
    with pytest.raises(ValueError, match="one plant per target"):
        ClosedLoopObjective(targets, [PLANTS["pendulum"]], 2)
    with pytest.raises(ValueError, match="not stable enough"):
        # The pendulum's controller does not stabilize the bicycle.
        ClosedLoopObjective([CONTROLLERS["pendulum"]], [PLANTS["bicycle"]], 2)
    with pytest.raises(ValueError, match="weights"):
        ClosedLoopObjective(targets, [PLANTS["pendulum"], PLANTS["bicycle"]], 2, weights="x")


# -- the closed-loop fit ---------------------------------------------------------------

def assert_status_contract(result):
    """The scipy-like contract of a result: status 0 iff success, and the message names
    the cause (the iteration count when converged, the budget when maxiter was reached,
    the status's sentence otherwise)."""
    assert result.success == (result.status == 0)
    if result.status == 0:
        assert result.message.startswith(f"converged after {result.nit} iterations: ")
    elif result.status == 1:
        assert result.message.startswith(f"not converged: maxiter = {result.info['maxiter']} "
                                         f"reached ({result.nit} steps accepted)")
    else:
        assert result.status in (2, 5, 6)
        assert result.message.startswith(STATUS_MESSAGES[result.status])


def assert_closed_loop_info_is_the_loops(result, plants):
    """Recompute the closed-loop figures of ``result.info`` with python-control alone:
    the loops as ``control.feedback(plant, controller, +1)``, their poles by eigvals and
    the squared H2 distance by ``control.system_norm``; the cost is the weighted sum."""
    info = result.info
    alphas, errors = [], []
    for P, t, lin in zip(plants, result.targets, result.linearized()):
        desired = control.feedback(P, control.ss(t.A, t.B, t.C, 0), sign=1)
        neural = control.feedback(P, lin, sign=1)
        alphas.append(np.linalg.eigvals(neural.A).real.max())
        errors.append(control.system_norm(desired - neural, 2) ** 2 if alphas[-1] < 0
                      else np.inf)
    np.testing.assert_allclose(info["closed_loop_abscissa"], alphas, rtol=1e-8, atol=1e-10)
    assert info["closed_loop_stable"] == (max(alphas) < 0)
    if info["closed_loop_stable"]:
        np.testing.assert_allclose(info["closed_loop_errors"], errors, rtol=1e-6,
                                   atol=1e-12 * max(errors))
        assert info["closed_loop_cost"] == pytest.approx(
            float(np.dot(info["closed_loop_weights"], errors)), rel=1e-6)


def test_fit_from_a_stabilizing_start_keeps_every_loop_stable():
    targets = [CONTROLLERS["pendulum"], CONTROLLERS["pendulum_friction"]]
    plants = [PLANTS["pendulum"], PLANTS["pendulum_friction"]]
    obj = pendulum_pair()
    W, B, C, z = obj.unpack(stabilizing_theta(obj))
    init = {"W": W, "B": B, "C": C, "pre_activation": z}
    start = obj.evaluate(stabilizing_theta(obj))[0]
    z_max = 3.0
    result = fit(targets, 2, plants=plants, init=init, maxiter=150, z_max=z_max,
                 weights="relative")
    assert result.method == "closed-loop"
    info = result.info
    assert info["objective"] == "closed-loop" and info["closed_loop_stable"]
    assert max(info["closed_loop_abscissa"]) < 0
    assert all(spectral_abscissa(lin) < 0 for _, lin in loops(result, plants))
    assert np.max(np.abs(result.pre_activation)) < z_max
    # BFGS only accepts steps that lower the closed-loop cost: never above the start's.
    assert info["closed_loop_cost"] <= start + 1e-12
    assert_status_contract(result)
    assert_closed_loop_info_is_the_loops(result, plants)


def test_fit_closed_loop_bounds_pre_activations_and_is_deterministic():
    targets = [CONTROLLERS[n] for n in NAMES]
    plants = [PLANTS[n] for n in NAMES]
    runs = [fit_closed_loop(targets, plants, 3, seed=4, maxiter=40, restarts=2, z_max=2.0,
                            weights="relative", open_loop_maxiter=60, max_stages=3)
            for _ in range(2)]
    for r in runs:
        assert np.max(np.abs(r.pre_activation)) < 2.0
        assert_status_contract(r)
        assert_closed_loop_info_is_the_loops(r, plants)
        if r.info["closed_loop_stable"]:
            # The kept run is the best of the verified candidates, on the accurate path.
            assert r.status in (0, 1) and r.info["stabilized_starts"] >= 1
            assert r.info["closed_loop_cost"] == pytest.approx(min(r.info["verified_costs"]),
                                                               rel=1e-9)
        else:
            assert r.status == 2 and "NOT all" in r.message
    np.testing.assert_array_equal(runs[0].controller.W, runs[1].controller.W)


def test_fit_closed_loop_bad_input():
    with pytest.raises(ValueError, match="one plant per target"):
        fit([CONTROLLERS["pendulum"], CONTROLLERS["bicycle"]], 2, plants=[PLANTS["pendulum"]])


def test_continuation_brings_an_unstable_start_into_the_stable_set():
    # The pendulum's exact realization, used for the bicycle too: that loop is unstable.
    targets = [CONTROLLERS["pendulum"], CONTROLLERS["bicycle"]]
    plants = [PLANTS["pendulum"], PLANTS["bicycle"]]
    obj = ClosedLoopObjective(targets, plants, 2, weights="relative")
    x = stabilizing_theta(obj)
    assert obj.abscissae(x)[0, 1] > 1.0
    theta, used = stabilize(obj, x, stage_iter=30, max_stages=12, callback=None)
    assert theta is not None and used > 0 and obj.abscissae(theta).max() < 0
    # The start is kept beside the open-loop stage's (one of them here).
    W, B, C, z = obj.unpack(x)
    result = fit_closed_loop(targets, plants, 2, restarts=1, maxiter=50,
                             open_loop_maxiter=50,
                             init={"W": W, "B": B, "C": C, "pre_activation": z})
    assert result.info["starts"] == 2
    assert result.info["closed_loop_stable"] and result.info["stabilized_starts"] >= 1
    assert max(loop_errors(result, plants)["abscissa"]) < 0
    assert_status_contract(result)
    assert_closed_loop_info_is_the_loops(result, plants)
