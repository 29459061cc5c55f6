"""One network and a bias schedule for a plant family: the scheduled objective, the fit,
its result file, the sweep report, closed-loop adaptation and the time-varying run."""

import json

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import mtcontrol
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.family.design import interpolated_design
from mtcontrol.family.objective import CollocationLoops, Schedule, ScheduledObjective
from mtcontrol.fitting.adaptation import ClosedLoopBiasObjective
from mtcontrol.fitting.closed_loop import stabilize
from mtcontrol.h2 import gramian, h2_error
from mtcontrol.model.feedback import loop_matrices
from mtcontrol.nonlinear.simulation import nonlinear_impulse_response
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.objective.closed_loop import ClosedLoopObjective

THETAS = np.array([0.2, 0.4, 0.6])


def pendulum(length):
    return mtcontrol.benchmark_plants({"l": length})["pendulum"]


@pytest.fixture(scope="module")
def family():
    """A small family fit: the pendulum at three lengths, N = 2, a small budget."""
    return mtcontrol.fit_family(pendulum, THETAS, 2, restarts=4, open_loop_maxiter=60,
                                maxiter=60, collocation=2)


def fd_error(objective, x, h=1e-6):
    """Relative error of the gradient against central differences."""
    cost, grad = objective.evaluate(x)
    assert np.isfinite(cost)
    fd = np.empty_like(x)
    for j in range(x.size):
        step = h * max(1.0, abs(x[j]))
        e = np.zeros_like(x)
        e[j] = step
        fd[j] = (objective.evaluate(x + e)[0] - objective.evaluate(x - e)[0]) / (2 * step)
    return np.linalg.norm(fd - grad) / np.linalg.norm(grad)


def scheduled(family, shift=0.0, barrier=0.0, base=None):
    sched = family.schedule
    designs = family.targets
    base = base or ClosedLoopObjective(designs, family.plants, family.N, weights="relative",
                                       gain_penalty=1e-3)
    col = np.array([0.3, 0.5])
    loops = CollocationLoops([pendulum(t) for t in col], sched.basis(col), family.N, 1, 1)
    obj = ScheduledObjective(base, sched.basis(family.thetas), loops)
    c = family.controller
    x = obj.join(obj.coordinates.pack(c.W, c.B, c.C, np.zeros((base.M, family.N)))[
        :obj.shared], family.coefficients)
    return (obj.with_shift(shift, barrier) if shift or barrier else obj), x


# -- the scheduled objective -----------------------------------------------------------

def test_the_scheduled_gradient_matches_finite_differences(family):
    rng = np.random.default_rng(0)
    obj, x = scheduled(family)
    x = x + 1e-3 * rng.standard_normal(x.size)
    assert fd_error(obj, x) < 1e-5
    # The continuation's objective: shifted training and collocation loops, both barriers.
    alpha = obj.abscissae(x).max()
    shifted = obj.with_shift(alpha + 0.5, 0.1)
    assert fd_error(shifted, x) < 1e-5
    # The open-loop objective composed with the schedule (the starts).
    warm = ScheduledObjective(MultiTaskObjective(family.targets, family.N, weights="relative"),
                              family.schedule.basis(family.thetas))
    assert fd_error(warm, x) < 1e-5


def test_the_schedule_is_a_linear_map_to_the_task_coordinates(family):
    obj, x = scheduled(family)
    base = obj.to_base(x)
    np.testing.assert_allclose(obj.from_base(base), x, rtol=1e-12, atol=1e-12)
    cost, grad = obj.with_collocation_barrier(0.0).evaluate(x)
    base_cost, base_grad = obj.base.evaluate(base)
    assert cost == base_cost
    # The pulled-back gradient: d/dc = Phi^T d/dzeta.
    g_zeta = base_grad[obj.shared:].reshape(obj.M, obj.N)
    np.testing.assert_allclose(grad[obj.shared:].reshape(obj.size, obj.N),
                               obj.basis.T @ g_zeta, rtol=1e-12)


def test_an_unstable_collocation_loop_makes_the_cost_infinite(family):
    obj, x = scheduled(family)
    W, B, C, z, _ = obj.network(x, obj.collocation.basis)
    alpha = obj.collocation.abscissae(W, B, C, z).max()
    assert alpha < 0 and np.isfinite(obj.evaluate(x)[0])
    # A shift left of the collocation loops' poles (the training loops keep theirs).
    tight = obj.with_shift(0.0)
    tight.shift = alpha - 1e-3
    assert np.isinf(tight.evaluate(x)[0])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from(["affine", "quadratic"]))
def test_a_schedule_recovers_its_coefficients_and_differentiates(seed, kind):
    rng = np.random.default_rng(seed)
    sched = Schedule(kind, 1.0, 4.0)
    c = rng.standard_normal((sched.size, 3))
    t = np.sort(rng.uniform(1.0, 4.0, 6))
    np.testing.assert_allclose(sched.fit(t, sched.basis(t) @ c), c, atol=1e-9)
    h = 1e-6
    fd = (sched.basis(t + h) - sched.basis(t - h)) / (2 * h)
    np.testing.assert_allclose(sched.basis_derivative(t), fd, atol=1e-6)


# -- the fit and its members -----------------------------------------------------------

def independent_loop_error(plant, design, member):
    """The relative loop error of a member's network, built here from its gains."""
    d = gramian(*loop_matrices(mtcontrol.as_plant(plant), *(np.asarray(M) for M in (
        design.A, design.B, design.C))))
    A_L = -np.eye(member.N) + member.D[:, None] * member.controller.W
    A, B, C = loop_matrices(mtcontrol.as_plant(plant), A_L, member.controller.B,
                            member.controller.C)
    assert np.linalg.eigvals(A).real.max() < 0
    return h2_error(d, A, B, C).value


def test_at_a_training_member_reproduces_the_closed_loop_objective(family):
    assert family.status in (0, 1) and family.info["check_stable"]
    c = family.controller
    objective = ClosedLoopObjective(family.targets, family.plants, family.N,
                                    weights=family.weights)
    theta = objective.pack(c.W, c.B, c.C, family.pre_activations(family.thetas))
    _, _, per_task = objective.evaluate_tasks(theta)
    for i, t in enumerate(family.thetas):
        member = family.at(t)
        np.testing.assert_allclose(member.pre_activation, family.pre_activations(t)[0])
        error = independent_loop_error(pendulum(t), family.targets[i], member)
        np.testing.assert_allclose(per_task[i], error, rtol=1e-6)
        np.testing.assert_allclose(family.loop_errors[i], error, rtol=1e-6)
    # Theorem 1 along the schedule: the bias realizes x_eq, and the offset is C x_eq.
    member = family.at(0.33)
    x = member.controller.equilibrium(member.bias, x0=member.x_eq)
    np.testing.assert_allclose(x, member.x_eq, rtol=1e-9)
    np.testing.assert_allclose(member.offset, c.C @ member.x_eq)
    np.testing.assert_allclose(np.asarray(member.linearized().A),
                               c.linearized_matrix(member.D))


def test_every_accepted_point_keeps_the_collocation_loops_stable(family):
    assert np.all(family.collocation_abscissae() < 0)
    assert len(family.collocation) == 4          # two per interval
    assert np.all(np.array(family.info["check_abscissa"]) < 0)


def test_finishing_the_chosen_candidate_lowers_its_verified_cost(family):
    finish = family.info["finish"]
    chosen = family.info["verified_costs"][family.info["chosen"]]
    assert finish["iterations"] > 0
    assert finish["kept"] == (finish["verified_cost"] <= chosen)
    if finish["kept"]:
        assert family.info["closed_loop_cost"] == pytest.approx(finish["verified_cost"],
                                                                 rel=1e-9)
    unfinished = mtcontrol.fit_family(pendulum, THETAS, 2, restarts=4, open_loop_maxiter=60,
                                      maxiter=60, collocation=2, finish_iter=0)
    assert "finish" not in unfinished.info
    assert unfinished.info["closed_loop_cost"] == pytest.approx(chosen, rel=1e-9)
    assert family.info["closed_loop_cost"] <= unfinished.info["closed_loop_cost"]
    assert unfinished.info["check_stable"] and family.info["check_stable"]


def test_bad_family_arguments_are_rejected_first():
    with pytest.raises(InvalidInputError, match="thetas"):
        mtcontrol.fit_family(pendulum, [0.4, 0.2], 2)
    with pytest.raises(InvalidInputError, match="schedule"):
        mtcontrol.fit_family(pendulum, THETAS, 2, schedule="cubic")
    with pytest.raises(InvalidInputError, match="plant_of"):
        mtcontrol.fit_family("pendulum", THETAS, 2)
    with pytest.raises(InvalidInputError, match="finish_iter"):
        mtcontrol.fit_family(pendulum, THETAS, 2, finish_iter=-1)
    with pytest.raises(InvalidInputError, match="at least 3"):
        mtcontrol.fit_family(pendulum, [0.2, 0.6], 2, schedule="quadratic")


# -- the result file -------------------------------------------------------------------

def test_a_family_result_survives_a_round_trip(family, tmp_path):
    path = family.save(tmp_path / "family.json")
    again = mtcontrol.FamilyResult.load(path)
    np.testing.assert_array_equal(again.controller.W, family.controller.W)
    np.testing.assert_array_equal(again.coefficients, family.coefficients)
    np.testing.assert_array_equal(again.loop_errors, family.loop_errors)
    np.testing.assert_array_equal(again.pre_activations([0.25, 0.55]),
                                  family.pre_activations([0.25, 0.55]))
    assert again.schedule.kind == family.schedule.kind and again.status == family.status


@pytest.mark.parametrize("field, change, message", [
    ("loop_errors", lambda d: d["loop_errors"].__setitem__(1, d["loop_errors"][1] * 1.5),
     "'loop_errors'\\[1\\]"),
    ("coefficients", lambda d: d["coefficients"][0].__setitem__(0, 3.0), "'loop_errors'"),
    ("schedule", lambda d: d["schedule"].__setitem__("kind", "cubic"), "'schedule'"),
    ("thetas", lambda d: d.__setitem__("thetas", d["thetas"][::-1]), "'thetas'"),
    ("plants", lambda d: d["plants"].pop(), "'plants'"),
    ("W", lambda d: d.pop("W"), "'W' is missing"),
])
def test_a_tampered_family_file_is_refused_naming_the_field(family, tmp_path, field, change,
                                                             message):
    data = json.loads(json.dumps(family.to_dict()))
    change(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError, match=message):
        mtcontrol.FamilyResult.load(path)


# -- the sweep report ------------------------------------------------------------------

def test_the_interpolation_baseline_is_the_members_design_at_the_members(family):
    report = mtcontrol.family_report(family, pendulum, family.thetas)
    assert report["interpolated"]["relative_error"] == [0.0, 0.0, 0.0]
    assert report["nearest"]["relative_error"] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(report["network"]["relative_error"],
                               family.relative_loop_errors, rtol=1e-9)
    mid = interpolated_design(family.thetas, family.targets, 0.3)
    for X, a, b in zip(mid, family.targets[0], family.targets[1]):
        np.testing.assert_allclose(X, 0.5 * (a + b), rtol=1e-12)
    summary = report["summary"]["interpolated"]
    assert summary == {"points": 3, "stable": 3, "median": 0.0, "worst": 0.0}


def mass_spring_damper(k):
    return control.ss([[0.0, 1.0], [-k, -0.4]], [[0.0], [1.0]], [[1.0, 0.0]], 0.0)


@pytest.mark.parametrize("seed", [3, 7])     # above interpolation before the finishing stage
def test_the_network_beats_gain_scheduling_where_the_designs_barely_move(seed):
    # the family of benchmarks/family.py with the thinnest margin: LQG interpolation
    # from the five members is within 6.2e-7 of every design in median
    members = np.linspace(1.0, 4.0, 9)[::2]
    result = mtcontrol.fit_family(mass_spring_damper, members, 3, seed=seed)
    summary = mtcontrol.family_report(result, mass_spring_damper,
                                      np.linspace(1.0, 4.0, 81))["summary"]
    network, interpolated = summary["network"], summary["interpolated"]
    assert network["stable"] == interpolated["stable"] == 81
    assert network["median"] < interpolated["median"]
    assert network["worst"] <= 2 * interpolated["worst"]


def test_the_report_scores_against_each_members_own_design(family):
    theta = 0.27                         # nearest member: 0.2
    report = mtcontrol.family_report(family, pendulum, [theta])
    P = pendulum(theta)
    own = mtcontrol.lqg_controller(P)
    desired = control.feedback(P, own, sign=1)
    for name, controller in (("network", family.at(theta).linearized()),
                             ("nearest", mtcontrol.to_statespace(family.targets[0]))):
        loop = control.feedback(P, controller, sign=1)
        stable = np.linalg.eigvals(np.asarray(loop.A)).real.max() < 0
        assert report[name]["stable"][0] == stable
        if stable:
            d = gramian(*(np.asarray(M) for M in (desired.A, desired.B, desired.C)))
            e = h2_error(d, *(np.asarray(M) for M in (loop.A, loop.B, loop.C))).value / d.h2
            np.testing.assert_allclose(report[name]["relative_error"][0], e, rtol=1e-8)


# -- closed-loop adaptation ------------------------------------------------------------

def test_closed_loop_adaptation_keeps_the_held_out_loop_stable(family, tmp_path):
    theta = 0.5
    P, K = pendulum(theta), mtcontrol.lqg_controller(pendulum(theta))
    adapted = mtcontrol.adapt(family, K, plants=P, restarts=2, maxiter=100)
    assert adapted.status in (0, 1) and adapted.info["closed_loop_stable"]
    loop = control.feedback(P, adapted.controller.linearize(adapted.bias, adapted.x_eq),
                            sign=1)
    assert np.linalg.eigvals(np.asarray(loop.A)).real.max() < 0
    assert adapted.controller is family.controller
    again = mtcontrol.AdaptResult.load(adapted.save(tmp_path / "adapted.json"))
    np.testing.assert_array_equal(again.pre_activation, adapted.pre_activation)


def test_closed_loop_adaptation_stabilizes_from_an_unstable_start(family):
    P, K = pendulum(0.5), mtcontrol.lqg_controller(pendulum(0.5))
    problem = ClosedLoopBiasObjective(family.controller, K, P, z_max=family.z_max)
    good = problem.objective.zeta_from_z(family.pre_activations(0.5)[0])
    assert problem.abscissae(good)[0, 0] < 0
    # Along the way to every gain nearly off (the network barely acts, the pendulum
    # falls): the first point whose loop is unstable.
    off = problem.objective.zeta_from_z(np.full(family.N, -15.0))
    path = [good + t * (off - good) for t in np.linspace(0.0, 1.0, 201)]
    start = next(x for x in path if problem.abscissae(x)[0, 0] > 0)
    assert np.isinf(problem.evaluate(start)[0])
    x, _ = stabilize(problem, start, stage_iter=30, max_stages=12, callback=None)
    assert x is not None and problem.abscissae(x)[0, 0] < 0
    assert np.isfinite(problem.evaluate(x)[0])


# -- a time-varying parameter ----------------------------------------------------------

def test_a_constant_parameter_gives_the_fixed_task_simulation(family):
    theta, T = 0.45, np.linspace(0.0, 5.0, 101)
    member = family.at(theta)
    reference = nonlinear_impulse_response(pendulum(theta), family.controller, member.bias,
                                           T, size=1e-7, x_eq=member.x_eq)
    for path in (theta, lambda t: theta, (np.array([0.0, 5.0]), np.array([theta, theta]))):
        run = mtcontrol.simulate_family(family, pendulum, path, 5.0, impulse=1e-7, points=101)
        assert isinstance(run, control.TimeResponseData) and run.y.shape == (1, 101)
        np.testing.assert_allclose(run.y / 1e-7, reference.y,
                                   atol=1e-6 * np.abs(reference.y).max())
        np.testing.assert_allclose(run.x_ref, np.broadcast_to(member.x_eq[:, None],
                                                              run.x_ref.shape))
        assert run.x.shape == (2 + family.N, 101) and run.nplant == 2


def test_the_bias_and_the_command_offset_move_with_the_parameter(family):
    path = (np.array([0.0, 1.0, 3.0]), np.array([0.25, 0.25, 0.55]))
    run = mtcontrol.simulate_family(family, pendulum, path, 3.0, impulse=0.0, points=61)
    # The bias follows the schedule by Theorem 1 along the path.
    d, _ = family.controller.bias_for_pre_activation(family.pre_activations(run.theta))
    np.testing.assert_allclose(run.bias, d.T)
    # Without input the network follows its own reference and commands nothing.
    assert np.all(run.u == 0) and np.all(run.y == 0)
    # Subtracting the moving equilibrium instead leaves the state's lag in the command.
    lagged = mtcontrol.simulate_family(family, pendulum, path, 3.0, impulse=0.0, points=61,
                                       offset="equilibrium")
    assert np.abs(lagged.u).max() > 0
