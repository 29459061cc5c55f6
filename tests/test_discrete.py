"""The network as an implementation runs it: absolute state, fixed steps, a number format;
and switching by the bias alone."""

import shutil
import subprocess
import warnings

import numpy as np
import pytest

from mtcontrol import NeuralController
from mtcontrol.activation import logit
from mtcontrol.exceptions import InvalidInputError, UnsafeSwitchWarning
from mtcontrol.fitting.results import FitResult
from mtcontrol.lti import impulse_response
from mtcontrol.model.feedback import feedback_loop, neural_loop
from mtcontrol.model.targets import as_target
from mtcontrol.nonlinear.sampled import loop_deviation, simulate_discrete, state_digits
from mtcontrol.nonlinear.switching import BIAS_ONLY, MECHANISMS, simulate_switching, slow_ramp_time
from mtcontrol.paper.plants import benchmark_controllers, benchmark_plants

PLANTS = benchmark_plants()
CONTROLLERS = benchmark_controllers(PLANTS)
NAMES = ["pendulum", "pendulum_friction"]


def exact(D=(0.5, 0.45), scale=1.0):
    """N = 2, two tasks: task 0's linearization is the pendulum's LQG controller exactly;
    the network rescaled by ``scale`` (B / s, C s)."""
    K = CONTROLLERS["pendulum"]
    W = (np.asarray(K.A) + np.eye(2)) / D[0]
    neural = NeuralController(W, np.asarray(K.B) / scale, np.asarray(K.C) * scale)
    z = logit(np.array([[D[0]] * 2, [D[1]] * 2]))
    return FitResult(cost=0.0, task_costs=np.zeros(2), controller=neural, pre_activation=z,
                     targets=[as_target(CONTROLLERS[n]) for n in NAMES], weights=np.ones(2),
                     z_max=np.inf, method="test", seed=0, success=True, message="", nit=0,
                     seconds=0.0)


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_the_discrete_network_rests_at_its_own_equilibrium(dtype):
    net = exact().discretize(1e-3, dtype=dtype)
    for task in range(2):
        x = net.x_eq[task]
        assert x.dtype == dtype
        np.testing.assert_array_equal(net.step(x, [0.0], task), x)
        np.testing.assert_array_equal(net.command(x, task), 0.0)
        np.testing.assert_allclose(x, exact().x_eq[task], rtol=1e-5)


def test_float64_absolute_state_follows_the_linearized_loop():
    # At an impulse within the linear range (the network rescaled by 2^10 so that the
    # pre-activations move little), the sampled loop with the absolute state stays
    # within 1% of the continuous linearized loop.
    r = exact(scale=2.0 ** 10)
    net = r.discretize(1e-3, dtype=np.float64)
    P = PLANTS["pendulum"]
    T = np.linspace(0, 10, 1001)
    size = 0.01 / np.max(np.abs(impulse_response(feedback_loop(P, CONTROLLERS["pendulum"]), T)))
    assert loop_deviation(r, P, 0, net, size, 5.0) < 0.01
    t, y = simulate_discrete(net, P, 0, size, 5.0)
    lin = size * impulse_response(neural_loop(P, r.controller, D=r.D[0]), t)
    assert np.max(np.abs(y - lin)) < 0.01 * np.max(np.abs(lin))


def test_fewer_digits_never_help_and_state_digits_is_the_threshold():
    r = exact(scale=2.0 ** 10)
    P = [PLANTS[n] for n in NAMES]
    digits = state_digits(r, P, output=0.01, t_end=5.0)
    assert np.all((3 <= digits) & (digits <= 16))
    net = r.discretize(1e-3, dtype=np.float64)
    T = np.linspace(0, 5, 501)
    size = 0.01 / np.max(np.abs(impulse_response(feedback_loop(P[0], CONTROLLERS[NAMES[0]]),
                                                 T)))
    dev = loop_deviation(r, P[0], 0, net, size, 5.0, digits=np.arange(3, 17))
    k = int(digits[0]) - 3
    assert np.all(dev[k:] <= 0.01) and (k == 0 or dev[k - 1] > 0.01)


def test_discrete_controller_rejects_bad_input():
    with pytest.raises(InvalidInputError, match="dtype"):
        exact().discretize(1e-3, dtype=np.int32)
    with pytest.raises(InvalidInputError, match="dt"):
        exact().discretize(-1.0)


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_the_c_source_computes_what_the_python_step_does(tmp_path):
    net = exact(scale=4.0).discretize(1e-3, dtype=np.float32)
    main = """
#include <stdio.h>
int main(void) {
    float x[MTCONTROL_N], u[1] = {0.25f}, y[1];
    for (int i = 0; i < MTCONTROL_N; ++i) x[i] = mtcontrol_x_eq[MTCONTROL_N + i];
    for (int k = 0; k < 50; ++k) mtcontrol_step(x, u, 1);
    mtcontrol_command(x, 1, y);
    printf("%.9g %.9g %.9g\\n", x[0], x[1], y[0]);
    return 0;
}
"""
    (tmp_path / "net.c").write_text(net.c_source() + main)
    subprocess.run(["gcc", "-O0", "-o", str(tmp_path / "net"), str(tmp_path / "net.c"), "-lm"],
                   check=True)
    out = subprocess.run([str(tmp_path / "net")], capture_output=True, text=True, check=True)
    c_values = np.array(out.stdout.split(), dtype=float)
    x = net.x_eq[1].copy()
    for _ in range(50):
        x = net.step(x, [0.25], 1)
    np.testing.assert_allclose(c_values[:2], x, rtol=1e-5)
    np.testing.assert_allclose(c_values[2], net.command(x, 1)[0], rtol=1e-3, atol=1e-5)


# -- switching by the bias alone -----------------------------------------------------

def test_every_run_records_its_bias_and_resets():
    r = exact(scale=2.0 ** 8)
    P = [PLANTS[n] for n in NAMES]
    assert set(BIAS_ONLY) <= set(MECHANISMS) and "ramp" in BIAS_ONLY
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnsafeSwitchWarning)
        for mechanism in MECHANISMS:
            run = simulate_switching(r, P, [0, 1], [2.0], 4.0, impulse=1e-6,
                                     mechanism=mechanism, points=50, ramp=0.5)
            assert run.bias.shape == (2, run.t.size)
            first = run.segment == 0
            np.testing.assert_allclose(run.bias[:, first].T,
                                       np.broadcast_to(r.bias[0], (first.sum(), 2)))
            if mechanism in BIAS_ONLY:
                assert run.resets == []
            else:
                assert [(e["from_task"], e["to_task"]) for e in run.resets] == [(0, 1)]
    # The ramp moves the bias continuously from task 0's to task 1's.
    run = simulate_switching(r, P, [0, 1], [2.0], 4.0, impulse=1e-6, mechanism="ramp",
                             points=200, ramp=1.0, warn=False)
    after = run.segment == 1
    np.testing.assert_allclose(run.bias[:, after][:, 0], r.bias[0], atol=1e-6)
    np.testing.assert_allclose(run.bias[:, after][:, -1], r.bias[1], atol=1e-12)
    assert np.max(np.abs(np.diff(run.bias[:, after].T, axis=0))) < 0.05 * np.max(
        np.abs(r.bias[1] - r.bias[0]))


def test_a_slow_ramp_between_tasks_that_stabilize_each_other_tracks():
    # The pendulum's controller stabilizes the pendulum with friction and vice versa: every
    # frozen loop on the path is stable, the slow-variation time is finite, and a ramp
    # that long keeps the bias-only loop bounded and near the linearized switched loop.
    r = exact(D=(0.5, 0.4), scale=2.0 ** 8)
    P = [PLANTS[n] for n in NAMES]
    T = slow_ramp_time(r, P[1], 0, 1)
    assert np.isfinite(T) and T > 0
    run = simulate_switching(r, P, [0, 1], [3.0], 8.0, impulse=1e-4, mechanism="ramp",
                             controllers=r.linearized(), points=300)
    assert run.diverged_at is None and run.resets == []
    assert np.max(np.abs(run.y)) < 10 * np.max(np.abs(run.desired.y))


def test_an_unstable_path_has_no_safe_ramp_time():
    # The pendulum's controller destabilizes the bicycle: the path's first frozen loop
    # (the bicycle with task 0's gains) is unstable, so no ramp time is safe.
    r = exact(D=(0.5, 0.45))
    bicycle = PLANTS["bicycle"]
    assert np.linalg.eigvals(neural_loop(bicycle, r.controller, D=r.D[0]).A).real.max() > 1
    assert slow_ramp_time(r, bicycle, 0, 1) == np.inf
