"""Bias-only adaptation of a fitted controller to a new task."""

import json

import numpy as np
import pytest

from mtcontrol import adapt, fit
from mtcontrol.cli.app import main
from mtcontrol.fitting.adaptation import BiasObjective
from mtcontrol.fitting.results import AdaptResult
from mtcontrol.model.io import save_targets
from mtcontrol.model.targets import h2_norm_squared, random_targets
from mtcontrol.objective.reference import cost_and_gradient
from mtcontrol.optimize.drivers import batch_trust_region


@pytest.fixture(scope="module")
def trained():
    """Controllers fitted on 5 targets, for N = 1, 2, 3, and 4 held-out targets."""
    targets = random_targets(9, seed=404)
    fits = {N: fit(targets[:5], N, seed=N) for N in (1, 2, 3)}
    return targets[:5], targets[5:], fits


def dense_best(result, target, n_axis):
    """Best error over a dense grid of z (a wider box than adapt's pool), each of the
    40 lowest grid points polished by the trust-region method."""
    problem = BiasObjective(result.controller, target, z_max=result.z_max)
    axis = np.linspace(-0.97 * result.z_max, 0.97 * result.z_max, n_axis)
    Z = np.stack(np.meshgrid(*([axis] * result.N), indexing="ij"), -1).reshape(-1, result.N)
    X = problem.objective.zeta_from_z(Z)
    costs, _ = problem.evaluate(X)
    ok = np.flatnonzero(np.isfinite(costs))
    top = ok[np.argsort(costs[ok])[:40]]
    return float(batch_trust_region(problem, X[top], maxiter=600, scaled=False).cost.min())


def test_adapt_never_changes_the_controller(trained):
    _, held_out, fits = trained
    res = fits[3]
    W, B, C = (res.controller.W.copy(), res.controller.B.copy(), res.controller.C.copy())
    a = adapt(res, held_out[0])
    assert a.controller is res.controller
    for before, after in ((W, res.controller.W), (B, res.controller.B), (C, res.controller.C)):
        np.testing.assert_array_equal(before, after)
    np.testing.assert_array_equal(a.to_dict()["W"], W)


def test_adapted_bias_realizes_the_reported_error(trained):
    _, held_out, fits = trained
    res = fits[3]
    a = adapt(res, held_out[1])
    c = res.controller
    # Theorem 1: x_eq is an equilibrium for the bias, with gains D.
    x = c.equilibrium(a.bias, x0=a.x_eq)
    np.testing.assert_allclose(x, a.x_eq, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(c.gains(a.bias, x), a.D, rtol=1e-9, atol=1e-12)
    J = cost_and_gradient(c.W, c.B, c.C, a.D[None], [held_out[1]])[0]
    assert J == pytest.approx(a.h2_error, rel=1e-9)
    assert np.all(np.abs(a.pre_activation) < res.z_max)
    assert a.trivial == pytest.approx(h2_norm_squared(held_out[1]))


@pytest.mark.parametrize("N", [2, 3])
def test_held_out_targets_beat_the_trivial_value(trained, N):
    _, held_out, fits = trained
    for t in held_out:
        a = adapt(fits[N], t)
        assert a.success and a.h2_error < a.trivial


@pytest.mark.parametrize("N, n_axis", [(1, 801), pytest.param(2, 121, marks=pytest.mark.slow),
                                       pytest.param(3, 41, marks=pytest.mark.slow)])
def test_adapt_is_within_one_percent_of_a_dense_multistart(trained, N, n_axis):
    _, held_out, fits = trained
    for t in held_out:
        a = adapt(fits[N], t)
        assert a.h2_error <= 1.01 * dense_best(fits[N], t, n_axis)


def test_adapt_is_deterministic_and_accepts_a_bare_controller(trained):
    _, held_out, fits = trained
    a1 = adapt(fits[2], held_out[2], seed=3)
    a2 = adapt(fits[2], held_out[2], seed=3)
    np.testing.assert_array_equal(a1.pre_activation, a2.pre_activation)
    bare = adapt(fits[2].controller, held_out[2])
    assert isinstance(bare, AdaptResult) and np.isfinite(bare.h2_error)


def test_bad_inputs_fail_clearly(trained):
    _, held_out, fits = trained
    mimo = random_targets(1, 2, inputs=2, seed=1)[0]
    with pytest.raises(ValueError, match="2 inputs and 1 outputs"):
        adapt(fits[2], mimo)
    with pytest.raises(ValueError, match="not stable"):
        adapt(fits[2], (np.array([[1.0]]), np.array([[1.0]]), np.array([[1.0]])))
    with pytest.raises(ValueError, match="FitResult or a NeuralController"):
        adapt("result.json", held_out[0])
    with pytest.raises(ValueError, match="restarts"):
        adapt(fits[2], held_out[0], restarts=0)


def test_cli_prints_adapted_trivial_and_joint_errors(tmp_path, capsys, trained):
    train, held_out, fits = trained
    result_path = fits[2].save(tmp_path / "result.json")
    target_path = tmp_path / "target.json"
    target_path.write_text(json.dumps({"A": held_out[0].A.tolist(),
                                       "B": held_out[0].B.tolist(),
                                       "C": held_out[0].C.tolist()}))
    out = tmp_path / "adapt.json"
    assert main(["adapt", str(result_path), str(target_path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    a = adapt(fits[2], held_out[0])
    assert "adapted bias" in text and "trivial" in text and "trained jointly" in text
    assert f"{a.h2_error:.4g}" in text and f"{a.trivial:.4g}" in text
    saved = json.loads(out.read_text())
    assert saved["format"] == "mtcontrol.AdaptResult"
    assert saved["h2_error"] == pytest.approx(a.h2_error)
    np.testing.assert_allclose(saved["bias"], a.bias)


def test_cli_rejects_a_file_with_several_targets(tmp_path, capsys, trained):
    train, held_out, fits = trained
    result_path = fits[2].save(tmp_path / "result.json")
    many = save_targets(tmp_path / "many.json", held_out[:2])
    assert main(["adapt", str(result_path), str(many), "--no-joint"]) == 2
    assert "one {A, B, C} object" in capsys.readouterr().err
    one = save_targets(tmp_path / "one.json", held_out[:1])
    assert main(["adapt", str(result_path), str(one), "--no-joint"]) == 0
    assert "trained jointly" not in capsys.readouterr().out
