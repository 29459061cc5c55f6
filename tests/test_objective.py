import control
import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from conftest import stable_W
from mtcontrol.activation import sigmoid
from mtcontrol.exceptions import NotHurwitzError
from mtcontrol.model.targets import random_targets
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.objective.modal import eig_with_inverse
from mtcontrol.objective.reference import cost_and_gradient, evaluate_cost, task_costs


def mixed_mimo_targets(seed=3):
    """Two-input, two-output targets with state sizes 1, 2, 3 and 4."""
    return [random_targets(1, n, inputs=2, outputs=2, seed=seed + n)[0] for n in (1, 2, 3, 4)]


def controller_parameters(rng, N, m, p, M):
    return (stable_W(rng, N), rng.standard_normal((N, m)), rng.standard_normal((p, N)),
            rng.uniform(0.05, 0.95, (M, N)))


def central_difference(f, X, h):
    G = np.zeros_like(X)
    for idx in np.ndindex(X.shape):
        Xp, Xm = X.copy(), X.copy()
        Xp[idx] += h
        Xm[idx] -= h
        G[idx] = (f(Xp) - f(Xm)) / (2 * h)
    return G


def test_cost_equals_python_control_h2_norms(rng):
    targets = mixed_mimo_targets()
    W, B, C, D = controller_parameters(rng, 5, 2, 2, len(targets))
    ev = evaluate_cost(W, B, C, D, targets)
    J, per_task = ev.cost, ev.task_costs
    for i, t in enumerate(targets):
        lin = control.ss(-np.eye(5) + np.diag(D[i]) @ W, B, C, 0)
        assert per_task[i] == pytest.approx(control.system_norm(t - lin, 2) ** 2, rel=1e-9)
    assert J == pytest.approx(per_task.sum(), rel=1e-12)
    np.testing.assert_allclose(task_costs(W, B, C, D, targets), per_task)


@pytest.mark.parametrize("weights", [None, "relative", "array"])
def test_theorem2_gradient_matches_central_differences(rng, weights):
    targets = mixed_mimo_targets()
    M = len(targets)
    if weights == "array":
        weights = rng.uniform(0.5, 2.0, M)
    W, B, C, D = controller_parameters(rng, 4, 2, 2, M)
    params = {"W": W, "B": B, "C": C, "D": D}
    _, grads = cost_and_gradient(W, B, C, D, targets, weights=weights)
    for name, X in params.items():
        def f(Y, name=name):
            return cost_and_gradient(**{**params, name: Y}, targets=targets, weights=weights)[0]
        numeric = central_difference(f, X, 1e-6)
        err = np.linalg.norm(numeric - grads[name]) / np.linalg.norm(grads[name])
        assert err < 1e-6, (name, err)


def test_relative_weights_are_inverse_target_norms(rng):
    targets = random_targets(3, seed=4)
    W, B, C, D = controller_parameters(rng, 3, 1, 1, 3)
    ev = evaluate_cost(W, B, C, D, targets, weights="relative")
    J_rel, per_task = ev.cost, ev.task_costs
    norms = np.array([control.system_norm(t, 2) ** 2 for t in targets])
    assert J_rel == pytest.approx(np.sum(per_task / norms), rel=1e-9)


@pytest.mark.parametrize("z_max", [20.0, 3.0, np.inf])
def test_fitting_coordinates_gradient_matches_central_differences(rng, z_max):
    targets = mixed_mimo_targets()
    obj = MultiTaskObjective(targets, 4, weights="relative", z_max=z_max)
    W, B, C, D = controller_parameters(rng, 4, 2, 2, len(targets))
    theta = obj.pack(W, B, C, np.log(D / (1 - D)))
    _, g = obj.evaluate(theta)
    numeric = central_difference(lambda x: obj.evaluate(x)[0], theta, 1e-6)
    assert np.linalg.norm(numeric - g) / np.linalg.norm(g) < 1e-6


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), N=st.integers(1, 6), M=st.integers(1, 5))
@example(seed=939, N=3, M=2)  # the non-normal target of the comment: the assume drops it
def test_batched_objective_equals_reference(seed, N, M):
    rng = np.random.default_rng(seed)
    targets = random_targets(M, 2, seed=seed)
    # A strongly non-normal realization limits both methods: for seed 939 (eigenvector
    # condition 2e4) the reference's gradients on the given realization and on a
    # balanced one of the same target differ by 1.5e-9 relative, the batched one from
    # the former by 4e-9.  Compare where the realization allows 1e-10.
    assume(all(eig_with_inverse(np.asarray(t.A))[3] < 100 for t in targets))
    obj = MultiTaskObjective(targets, N, z_max=20.0)
    K = 4
    thetas = np.stack([obj.pack(*controller_parameters(rng, N, 1, 1, M)[:3],
                                rng.uniform(-4, 4, (M, N))) for _ in range(K)])
    costs, grads, per_task = obj.evaluate_tasks(thetas)
    for k in range(K):
        W, B, C, z = obj.unpack(thetas[k])
        D = sigmoid(z)
        ev = evaluate_cost(W, B, C, D, targets)
        J, gr, tc = ev.cost, ev.gradient, ev.task_costs
        assert costs[k] == pytest.approx(J, rel=1e-10)
        np.testing.assert_allclose(per_task[k], tc, rtol=1e-10, atol=1e-14 * J)
        gz = gr["D"] * D * (1 - D) * (1 - (z / 20.0) ** 2)
        ref = np.concatenate([gr["W"].ravel(), gr["B"].ravel(), gr["C"].ravel(), gz.ravel()])
        assert np.linalg.norm(grads[k] - ref) <= 1e-10 * np.linalg.norm(ref)


def test_pre_activations_stay_below_z_max():
    obj = MultiTaskObjective(random_targets(2, seed=1), 3, z_max=5.0)
    W, B, C, z = obj.unpack(np.full(obj.n_params, 1e6))
    assert np.all(np.abs(z) <= 5.0)
    theta = obj.pack(np.zeros((3, 3)), np.zeros((3, 1)), np.zeros((1, 3)), np.full((2, 3), 4.0))
    np.testing.assert_allclose(obj.unpack(theta)[3], 4.0)


def test_not_hurwitz_linearization_is_rejected(rng):
    targets = random_targets(2, seed=1)
    W = 3.0 * np.eye(2)                    # -1 + 0.5 * 3 = 0.5 > 0
    D = np.full((2, 2), 0.5)
    with pytest.raises(NotHurwitzError, match=r"linearization 0 .* not Hurwitz: eigenvalue 0\.5"):
        cost_and_gradient(W, np.ones((2, 1)), np.ones((1, 2)), D, targets)
    obj = MultiTaskObjective(targets, 2)
    theta = obj.pack(W, np.ones((2, 1)), np.ones((1, 2)), np.zeros((2, 2)))
    cost, grad = obj.evaluate(theta)
    assert cost == np.inf and np.all(np.isnan(grad))


@pytest.mark.parametrize("change, pattern", [
    ({"B": np.ones((3, 2))}, r"B must have shape \(3, 1\)"),
    ({"C": np.ones((2, 3))}, r"C must have shape \(1, 3\)"),
    ({"D": np.full((3, 3), 0.5)}, r"D must have shape \(2, 3\)"),
    ({"W": np.full((3, 3), np.nan)}, "W has NaN"),
    ({"weights": [1.0, -1.0]}, r"weights\[1\] = -1\.0"),
    ({"weights": "bogus"}, "weights must be"),
])
def test_bad_parameters_are_named(change, pattern):
    targets = random_targets(2, seed=1)
    args = {"W": 0.1 * np.eye(3), "B": np.ones((3, 1)), "C": np.ones((1, 3)),
            "D": np.full((2, 3), 0.5)}
    weights = change.pop("weights", None)
    args.update(change)
    with pytest.raises(ValueError, match=pattern):
        cost_and_gradient(**args, targets=targets, weights=weights)


def test_objective_rejects_bad_order():
    with pytest.raises(ValueError, match="positive integer"):
        MultiTaskObjective(random_targets(1), 0)
