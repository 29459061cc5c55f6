"""The loop's sign convention (issue 23, trap 1): ``sign=`` wherever loops are formed,
python-control's ``sign=-1`` by negating the controllers' output matrices at the entry,
and errors that say which convention is in force.  Each test fails on the code as the
issue found it."""

import warnings

import control
import numpy as np
import pytest

import mtcontrol
from mtcontrol import FitResult, InvalidInputError, NeuralController
from mtcontrol.model.feedback import (
    as_plants,
    check_desired_loops,
    feedback_loop,
    positive,
    result_sign,
)
from pc_plants import DOUBLE, MOTOR, python_control_lqg
from test_discrete import NAMES, PLANTS, exact

PC_PLANTS = [MOTOR, DOUBLE]
PC_LQG = [python_control_lqg(P) for P in PC_PLANTS]


def negated(K):
    return control.ss(K.A, K.B, -K.C, 0)


def small_fit(controllers, plants, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
        return mtcontrol.fit_closed_loop(controllers, plants, 2, restarts=2, maxiter=30,
                                         open_loop_maxiter=30, **options)


def test_a_python_control_lqg_fails_with_a_message_that_names_the_convention():
    # Before: "desired loop 0 ... is not stable enough: largest pole real part 0.6448".
    with pytest.raises(InvalidInputError) as exc:
        mtcontrol.fit_closed_loop(PC_LQG, PC_PLANTS, 2)
    text = str(exc.value)
    assert "sign=+1 (u = +K(s) y, mtcontrol's convention)" in text
    assert "python-control's feedback(P, K)" in text and "pass sign=-1" in text
    assert "0.6448" in text          # the motor loop's pole, as the issue measured


def test_a_controller_that_stabilizes_in_neither_convention_is_named_so():
    unstable = control.ss(-1, 1, 100, 0)      # a large positive gain either way round
    with pytest.raises(InvalidInputError, match="unstable too: controller 0 does not"):
        check_desired_loops(as_plants([DOUBLE]), [unstable], -1)


def test_loops_in_python_control_convention_are_control_feedback():
    for P, K in zip(PC_PLANTS, PC_LQG):
        mine = feedback_loop(P, K, sign=-1)
        theirs = control.feedback(P, K)            # python-control's default sign=-1
        np.testing.assert_allclose(np.sort_complex(control.poles(mine)),
                                   np.sort_complex(control.poles(theirs)), atol=1e-9)
        T = np.linspace(0, 10, 201)
        np.testing.assert_allclose(control.impulse_response(mine, T).outputs,
                                   control.impulse_response(theirs, T).outputs, atol=1e-10)


def test_a_sign_minus_one_fit_is_the_fit_of_the_negated_controllers():
    fitted = small_fit(PC_LQG, PC_PLANTS, sign=-1)
    plain = small_fit([negated(K) for K in PC_LQG], PC_PLANTS)
    assert fitted.info["sign"] == -1 and plain.info["sign"] == 1
    # The targets are kept as given; the network stands in for them in their convention.
    np.testing.assert_array_equal(fitted.targets[0].C, PC_LQG[0].C)
    np.testing.assert_array_equal(fitted.controller.C, -plain.controller.C)
    np.testing.assert_array_equal(fitted.controller.W, plain.controller.W)
    assert fitted.cost == pytest.approx(plain.cost, rel=1e-12)
    assert fitted.info["closed_loop_errors"] == pytest.approx(
        plain.info["closed_loop_errors"], rel=1e-9)
    # Loops of the result are closed with its recorded convention, here and after a save.
    assert mtcontrol.loop_errors(fitted, PC_PLANTS)["errors"] == pytest.approx(
        fitted.info["closed_loop_errors"], rel=1e-9)
    with pytest.raises(InvalidInputError, match="fitted for loops with sign=-1"):
        mtcontrol.loop_errors(fitted, PC_PLANTS, sign=1)
    lin = fitted.linearized()[0]
    neural = control.feedback(PC_PLANTS[0], lin)        # python-control's own loop
    assert max(control.poles(neural).real) < 0


def test_the_recorded_sign_survives_a_file_and_is_checked(tmp_path):
    r = exact()
    c = r.controller
    ev = mtcontrol.evaluate_cost(c.W, c.B, c.C, r.D, r.targets)
    r = FitResult(**{**r.__dict__, "cost": float(ev.cost), "task_costs": ev.task_costs,
                     "info": {"sign": -1}})
    back = FitResult.load(r.save(tmp_path / "r.json"))
    assert result_sign(back) == -1
    np.testing.assert_array_equal(positive(back).controller.C, -r.controller.C)
    text = (tmp_path / "r.json").read_text().replace('"sign": -1', '"sign": 2')
    (tmp_path / "bad.json").write_text(text)
    with pytest.raises(InvalidInputError, match=r"'info'\['sign'\].*must be 1 or -1"):
        FitResult.load(tmp_path / "bad.json")


def test_switching_and_ranges_take_the_convention():
    # The same network written for sign = -1 (C and the targets negated): every
    # simulated loop is the same.
    r = exact(D=(0.5, 0.499), scale=2.0 ** 10)
    flipped = positive(r, 1)
    c = r.controller
    minus = FitResult(**{**r.__dict__, "controller": NeuralController(c.W, c.B, -c.C),
                         "targets": [mtcontrol.Target(t.A, t.B, -t.C) for t in r.targets],
                         "info": {"sign": -1}})
    assert flipped is r
    plants = [PLANTS[n] for n in NAMES]
    options = dict(impulse=1e-4, points=50, mechanism="transfer")
    a = mtcontrol.simulate_switching(r, plants, [0, 1], [1.0], 2.0, **options,
                                     controllers=r.targets)
    b = mtcontrol.simulate_switching(minus, plants, [0, 1], [1.0], 2.0, **options,
                                     controllers=minus.targets)
    np.testing.assert_allclose(b.y, a.y, rtol=1e-9, atol=1e-15)
    np.testing.assert_allclose(b.u, a.u, rtol=1e-9, atol=1e-15)     # the plant input
    np.testing.assert_allclose(b.desired.y, a.desired.y, rtol=1e-12)
    with pytest.raises(InvalidInputError, match="unstable with sign=-1"):
        mtcontrol.simulate_switching(minus, plants, [0, 1], [1.0], 2.0, **options,
                                     controllers=r.targets)


