"""The names of mtcontrol 0.1.0 keep working for one release, with a DeprecationWarning
that points at the caller, and give the same objects and values as the new names."""

import importlib

import numpy as np
import pytest

import mtcontrol
from conftest import stable_W
from mtcontrol import adaptation, closed_loop_fit, fitting, multitask_objective, results
from mtcontrol.controller import NeuralController
from mtcontrol.objective import cost_and_gradient, evaluate_cost
from mtcontrol.targets import random_targets


def assert_warns_here(record):
    """One DeprecationWarning, attributed to this file (stacklevel points at the caller)."""
    deprecations = [w for w in record if issubclass(w.category, DeprecationWarning)]
    assert len(deprecations) == 1
    assert deprecations[0].filename == __file__


def test_from_fit_import_gives_the_moved_objects():
    with pytest.warns(DeprecationWarning, match="mtcontrol.fit.FitResult") as record:
        from mtcontrol.fit import FitResult
    assert FitResult is results.FitResult
    assert_warns_here(record)
    with pytest.warns(DeprecationWarning, match="mtcontrol.fit.batch_bfgs"):
        from mtcontrol.fit import batch_bfgs
    assert batch_bfgs is importlib.import_module("mtcontrol.optimize").batch_bfgs


def test_from_adapt_import_gives_the_moved_objects():
    with pytest.warns(DeprecationWarning, match="mtcontrol.adapt.AdaptResult") as record:
        from mtcontrol.adapt import AdaptResult
    assert AdaptResult is results.AdaptResult
    assert_warns_here(record)
    with pytest.warns(DeprecationWarning):
        from mtcontrol.adapt import BiasObjective
    assert BiasObjective is adaptation.BiasObjective


def test_importing_the_old_modules_does_not_hide_the_functions():
    # mtcontrol.fit and mtcontrol.adapt are functions; the old module names live only in
    # sys.modules, so `import mtcontrol.fit` must not rebind the package attribute.
    import mtcontrol.adapt  # noqa: F401
    import mtcontrol.fit  # noqa: F401
    assert callable(mtcontrol.fit) and mtcontrol.fit is fitting.fit
    assert callable(mtcontrol.adapt) and mtcontrol.adapt is adaptation.adapt


def test_old_closed_loop_names_forward():
    import mtcontrol.closed_loop as old
    with pytest.warns(DeprecationWarning, match="closed_loop.fit_closed_loop") as record:
        f = old.fit_closed_loop
    assert f is closed_loop_fit.fit_closed_loop
    assert_warns_here(record)
    with pytest.raises(AttributeError):
        old.no_such_name  # noqa: B018


def test_package_level_multitask_objective_forwards():
    with pytest.warns(DeprecationWarning, match="mtcontrol.MultiTaskObjective") as record:
        cls = mtcontrol.MultiTaskObjective
    assert cls is multitask_objective.MultiTaskObjective
    assert_warns_here(record)


def test_objective_coordinate_aliases_equal_the_new_methods():
    # z = z_max tanh(zeta / z_max) and its inverse, under their old names.
    obj = multitask_objective.MultiTaskObjective(random_targets(2, seed=0), 2, z_max=5.0)
    zeta = np.array([[-7.0, 0.3], [2.0, 11.0]])
    with pytest.warns(DeprecationWarning, match="pre_activation is deprecated") as record:
        z = obj.pre_activation(zeta)
    np.testing.assert_array_equal(z, obj.z_from_zeta(zeta))
    assert_warns_here(record)
    with pytest.warns(DeprecationWarning, match="zeta_for is deprecated"):
        back = obj.zeta_for(z)
    np.testing.assert_array_equal(back, obj.zeta_from_z(z))
    np.testing.assert_allclose(back, zeta, rtol=1e-9)   # the round trip is the identity


def test_evaluate_return_task_costs_equals_evaluate_tasks():
    obj = multitask_objective.MultiTaskObjective(random_targets(2, seed=0), 2)
    theta = obj.pack(-np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.zeros((2, 2)))
    with pytest.warns(DeprecationWarning) as record:
        old = obj.evaluate(theta, return_task_costs=True)
    assert_warns_here(record)
    for a, b in zip(old, obj.evaluate_tasks(theta)):
        np.testing.assert_array_equal(a, b)


def test_cost_and_gradient_return_task_costs_equals_evaluate_cost():
    targets = random_targets(3, seed=1)
    args = (-np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.full((3, 2), 0.5), targets)
    with pytest.warns(DeprecationWarning, match="return_task_costs") as record:
        J, grads, tasks = cost_and_gradient(*args, return_task_costs=True)
    assert_warns_here(record)
    ev = evaluate_cost(*args)
    assert J == ev.cost and J == pytest.approx(tasks.sum(), rel=1e-12)
    np.testing.assert_array_equal(tasks, ev.task_costs)
    for k in ev.gradient:
        np.testing.assert_array_equal(grads[k], ev.gradient[k])


def test_equilibrium_full_output_equals_equilibrium_info(rng):
    ctrl = NeuralController(stable_W(rng, 3), np.ones((3, 1)), np.ones((1, 3)))
    d, x_eq = ctrl.bias_for(np.array([0.2, 0.5, 0.8]))
    with pytest.warns(DeprecationWarning, match="full_output") as record:
        x, info = ctrl.equilibrium(d, full_output=True)
    assert_warns_here(record)
    new = ctrl.equilibrium_info(d)
    np.testing.assert_array_equal(x, new.x)
    assert (info.method, info.converged, info.iterations) == (new.method, new.converged,
                                                               new.iterations)
    np.testing.assert_allclose(x, x_eq, atol=1e-10)     # Theorem 1's equilibrium
