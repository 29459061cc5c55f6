"""The fitted network as a python-control system (issue 23, trap 2):
``FitResult.to_nlsys`` with named signals, the task a parameter that takes effect where
python-control passes parameters, the exact Jacobian and linearization, and a run
switched through ``params`` that agrees with ``mtcontrol.simulate_switching``."""

import doctest
import warnings

import control
import numpy as np
import pytest

import mtcontrol
from mtcontrol import FitResult, InvalidInputError
from mtcontrol.exceptions import UnsafeSwitchWarning
from test_discrete import NAMES, PLANTS, exact


def test_to_nlsys_params_select_the_task_where_python_control_passes_them():
    # Before: nl.dynamics(0, x, [0], params=...) returned the same as without params.
    r = exact()
    nl = r.to_nlsys()
    x = r.x_eq[0]
    np.testing.assert_allclose(nl.dynamics(0, x, [0.0]), 0, atol=1e-12)
    moved = nl.dynamics(0, x, [0.0], params={"task": 1})
    np.testing.assert_allclose(moved, r.controller.dynamics(x, [0.0], r.bias[1]), rtol=1e-14)
    assert np.max(np.abs(moved)) > 1e-3
    # ... and the command offset with it: zero at each task's own equilibrium.
    assert nl.output(0, r.x_eq[1], [0.0], params={"task": 1}) == pytest.approx(0, abs=1e-12)
    assert abs(nl.output(0, r.x_eq[1], [0.0])[0]) > 1e-3
    with pytest.raises(InvalidInputError, match="task index 0...1"):
        nl.dynamics(0, x, [0.0], params={"task": 2})
    # The network's own form takes its bias and equilibrium as parameters too.
    single = r.controller.to_nlsys(r.bias[0], r.x_eq[0])
    np.testing.assert_allclose(single.dynamics(0, x, [0.0], params={"d": r.bias[1],
                                                                     "x_eq": r.x_eq[1]}),
                               moved, rtol=1e-14)


def test_to_nlsys_signals_are_named():
    r = exact()
    nl = r.to_nlsys()
    assert (nl.name, nl.input_labels, nl.output_labels, nl.state_labels) == (
        "neural", ["y[0]"], ["u[0]"], ["x[0]", "x[1]"])
    named = r.to_nlsys(1, inputs=["theta"], outputs="torque", states=["a", "b"], name="ctl")
    assert (named.name, named.input_labels, named.output_labels, named.params) == (
        "ctl", ["theta"], ["torque"], {"task": 1})
    with pytest.raises(InvalidInputError, match="states must be 2 names"):
        r.to_nlsys(states=["a"])
    # control.ss names a plant the other way round: they connect by name.
    loop = control.interconnect([control.ss(PLANTS["pendulum"], name="plant"), nl],
                                inplist=[], outlist=["y[0]"])
    assert loop.nstates == 4


def test_to_nlsys_linearization_is_exact():
    r = exact(scale=2.0 ** 20)               # entries of B and C 1e6 apart
    nl = r.to_nlsys()
    for j, lin in enumerate(r.linearized()):
        exact_lin = control.linearize(nl, r.x_eq[j], 0, params={"task": j})
        for M in "ABC":
            np.testing.assert_allclose(getattr(exact_lin, M), getattr(lin, M), rtol=1e-13,
                                       atol=1e-13 * np.max(np.abs(getattr(lin, M))))
    x = r.x_eq[0] + 0.1
    J = nl.jacobian(0, x)
    h = 1e-6
    fd = np.column_stack([(nl.dynamics(0, x + h * e, [0.0]) - nl.dynamics(0, x - h * e, [0.0]))
                          / (2 * h) for e in np.eye(2)])
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-8)


def test_input_output_response_switching_tasks_agrees_with_simulate_switching():
    # Two tasks whose bias-only switch is safe (gains 0.5 and 0.499, the network
    # rescaled into its linear range): python-control's run, its task switched
    # through params with the state kept, against mtcontrol's mechanism "bias".
    r = exact(D=(0.5, 0.499), scale=2.0 ** 10)
    plants = [PLANTS[n] for n in NAMES]
    impulse = 1e-3
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnsafeSwitchWarning)
        run = mtcontrol.simulate_switching(r, plants, [0, 1], [5.0], 10.0, impulse=impulse,
                                           mechanism="bias", points=101)
    nl = r.to_nlsys()
    loops = [control.interconnect([control.ss(P, name="plant"), nl], inplist=[],
                                  outlist=["y[0]"]) for P in plants]
    state = np.concatenate([np.zeros(2), r.x_eq[0]])
    outputs = []
    for task, T in ((0, np.linspace(0, 5, 101)), (1, np.linspace(5, 10, 101))):
        state = state + np.concatenate([impulse * np.ravel(plants[task].B), np.zeros(2)])
        resp = control.input_output_response(loops[task], T, 0, state, params={"task": task},
                                             solve_ivp_method="Radau",
                                             solve_ivp_kwargs={"rtol": 1e-7, "atol": 1e-10})
        outputs.append(resp.y[0])
        state = resp.states[:, -1]
    y = np.concatenate(outputs)
    assert run.diverged_at is None
    assert np.max(np.abs(y - run.y[0])) <= 0.01 * np.max(np.abs(run.y[0]))


def test_the_to_nlsys_example_runs():
    # The docstring's example: a closed-loop fit, then switching through params.
    examples = doctest.DocTestFinder().find(FitResult.to_nlsys, "to_nlsys",
                                            globs={})
    runner = doctest.DocTestRunner(optionflags=doctest.ELLIPSIS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
        for example in examples:
            runner.run(example)
    assert runner.failures == 0 and runner.tries >= 10


