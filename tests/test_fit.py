import json

import numpy as np
import pytest

import mtcontrol
from mtcontrol import fit
from mtcontrol.fitting.results import FitResult
from mtcontrol.model.targets import h2_norm_squared, random_targets


@pytest.fixture(scope="module")
def targets():
    return random_targets(4, 2, seed=11)


@pytest.fixture(scope="module")
def result(targets):
    return fit(targets, 3, seed=5, restarts=4, maxiter=300)


def spectral_abscissa(sys):
    return np.max(np.linalg.eigvals(sys.A).real)


def test_fit_beats_the_trivial_controller_and_stays_hurwitz(targets, result):
    trivial = sum(h2_norm_squared(t) for t in mtcontrol.as_targets(targets))
    assert result.cost < 0.05 * trivial
    lins = result.linearized()
    assert len(lins) == len(targets)
    assert all(spectral_abscissa(s) < 0 for s in lins)
    assert result.cost == pytest.approx(result.task_costs.sum(), rel=1e-12)
    assert np.all(np.abs(result.pre_activation) <= result.z_max)


def test_result_attributes_are_consistent(result):
    c = result.controller
    d, x_eq = c.bias_for(result.D)
    np.testing.assert_allclose(result.bias, d)
    np.testing.assert_allclose(result.x_eq, x_eq)
    for i in range(result.M):
        x = c.equilibrium(result.bias[i], x0=result.x_eq[i])
        np.testing.assert_allclose(x, result.x_eq[i], rtol=1e-9, atol=1e-9)
        lin = c.linearize(result.bias[i], x)
        np.testing.assert_allclose(lin.A, result.linearized()[i].A, atol=1e-8)
    J = mtcontrol.cost_and_gradient(c.W, c.B, c.C, result.D, result.targets)[0]
    assert J == pytest.approx(result.cost, rel=1e-9)
    assert result.history[-1] <= result.history[0]
    assert np.all(np.diff(result.history) <= 1e-12 * np.abs(result.history[:-1]))


def test_fit_is_deterministic_for_a_seed(targets, result):
    again = fit(targets, 3, seed=5, restarts=4, maxiter=300)
    assert again.cost == result.cost
    np.testing.assert_array_equal(again.controller.W, result.controller.W)
    other = fit(targets, 3, seed=6, restarts=4, maxiter=300)
    # The random starts follow the seed (the kept one may be the seed-free Theorem 3 start).
    assert other.info["restart_costs"] != result.info["restart_costs"]


def test_save_and_load_round_trip(tmp_path, result):
    path = result.save(tmp_path / "sub" / "result.json")
    data = json.loads(path.read_text())
    assert data["format"] == "mtcontrol.FitResult" and data["version"] == 1
    back = FitResult.load(path)
    assert back.cost == result.cost
    np.testing.assert_array_equal(back.controller.W, result.controller.W)
    np.testing.assert_array_equal(back.pre_activation, result.pre_activation)
    np.testing.assert_array_equal(back.bias, result.bias)
    assert back.method == result.method and back.seed == result.seed
    data["version"] = 99
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="version 99"):
        FitResult.load(path)
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        FitResult.load(tmp_path / "bad.json")


def test_paper_gradient_descent_lowers_the_cost_and_stays_hurwitz(targets):
    res = fit(targets, 2, seed=0, method="paper-gd", restarts=2, maxiter=400)
    start = res.history[0]
    assert res.cost < 0.7 * start
    assert all(spectral_abscissa(s) < 0 for s in res.linearized())
    assert np.all(np.diff(res.history) <= 0)
    assert np.all(np.abs(res.pre_activation) <= res.z_max)


def test_init_is_used_as_a_start(targets, result):
    res = fit(targets, 3, seed=1, restarts=1, maxiter=5, init=result)
    assert res.cost <= result.cost * (1 + 1e-12)


def test_z_max_bounds_every_result(targets):
    res = fit(targets, 3, seed=2, restarts=2, maxiter=200, z_max=2.0)
    assert np.all(np.abs(res.pre_activation) <= 2.0)
    assert res.z_max == 2.0


@pytest.mark.parametrize("kwargs, pattern", [
    ({"N": 0}, "N must be a positive integer"),
    ({"N": 2.5}, "N must be"),
    ({"restarts": 0}, "restarts"),
    ({"method": "newton"}, "method must be one of"),
    ({"maxiter": -1}, "maxiter"),
])
def test_bad_arguments_fail_before_any_work(targets, kwargs, pattern):
    args = {"N": 2, **kwargs}
    with pytest.raises(ValueError, match=pattern):
        fit(targets, **args)


def test_unstable_target_is_named_before_work():
    good = random_targets(2, seed=0)
    bad = ([[0.0, 1.0], [-1.0, 0.1]], [[0.0], [1.0]], [[1.0, 0.0]])
    with pytest.raises(ValueError, match=r"target 2 is not stable: eigenvalue 0\.05"):
        fit(good + [bad], 2)
