"""The Fig. 2 plants and their LQG controllers."""

import control
import numpy as np
import pytest

from mtcontrol.model.lqg import lqg_controller
from mtcontrol.paper.plants import PARAMETERS, PLANT_NAMES, benchmark_controllers, benchmark_plants

# The LQG controller poles, as recorded in the documentation's notes on the paper.
RECORDED_POLES = {
    "aircraft": [-2.737, -526.31],
    "pendulum": [-13.18, -40.16],
    "pendulum_friction": [-12.58, -40.35],
    "bicycle": [-4.114, -11.25],
}


def test_plant_matrices_match_spec():
    g = 9.8
    J_t = 0.006 + 0.2 * 0.3 ** 2
    plants = benchmark_plants()
    assert list(plants) == list(PLANT_NAMES)
    expected = {
        "aircraft": ([[0, 1], [0, 0]], [[0], [25 / 0.0475]]),
        "pendulum": ([[0, 1], [0.2 * g * 0.3 / J_t, 0]], [[0], [1 / J_t]]),
        "pendulum_friction": ([[0, 1], [0.2 * g * 0.3 / J_t, -0.01 / J_t]], [[0], [1 / J_t]]),
        "bicycle": ([[0, 1], [8 * g / 8, 0]],
                    [[4.8 * 2.5 / (1.2 * 8)], [8 * 2.5 ** 2 / (1.2 * 8)]]),
    }
    for name, (A, B) in expected.items():
        P = plants[name]
        np.testing.assert_allclose(P.A, A, rtol=1e-12)
        np.testing.assert_allclose(P.B, B, rtol=1e-12)
        np.testing.assert_array_equal(P.C, [[1, 0]])
        np.testing.assert_array_equal(P.D, [[0]])


@pytest.mark.parametrize("name", PLANT_NAMES)
def test_lqg_poles_match_spec(name):
    K = benchmark_controllers()[name]
    poles = np.sort(np.linalg.eigvals(K.A).real)
    np.testing.assert_allclose(poles, np.sort(RECORDED_POLES[name]), rtol=1e-3)
    assert np.all(np.linalg.eigvals(K.A).real < 0)


@pytest.mark.parametrize("name", PLANT_NAMES)
def test_lqg_is_the_observer_based_controller(name):
    P = benchmark_plants()[name]
    K_ctrl = lqg_controller(P)
    K, _, _ = control.lqr(P.A, P.B, np.eye(2), 1)
    L, _, _ = control.lqe(P.A, np.eye(2), P.C, np.eye(2), 1)
    np.testing.assert_allclose(K_ctrl.A, P.A - P.B @ K - L @ P.C, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(K_ctrl.B, L, rtol=1e-8)
    np.testing.assert_allclose(K_ctrl.C, -K, rtol=1e-8)
    # The loop closes stably (separation principle: LQR poles and observer poles).
    loop = control.feedback(P, K_ctrl, sign=1)
    lam = np.sort_complex(np.linalg.eigvals(loop.A))
    expected = np.sort_complex(np.concatenate([np.linalg.eigvals(P.A - P.B @ K),
                                               np.linalg.eigvals(P.A - L @ P.C)]))
    np.testing.assert_allclose(lam, expected, rtol=1e-6)


def test_paper_misprint_aircraft_is_not_stabilizable():
    # The aircraft as printed in the paper: A = 0, C = [0, 1].
    printed = control.ss([[0, 0], [0, 0]], [[0], [25 / 0.0475]], [[0, 1]], 0,
                         name="aircraft_as_printed")
    with pytest.raises(ValueError, match="aircraft_as_printed.*not stabilizable"):
        lqg_controller(printed)


def test_not_detectable_names_the_plant():
    P = control.ss([[1, 0], [0, -1]], [[1], [1]], [[0, 1]], 0, name="blind")
    with pytest.raises(ValueError, match="'blind' is not detectable"):
        lqg_controller(P)


def test_bad_inputs():
    P = benchmark_plants()["pendulum"]
    with pytest.raises(ValueError, match="Q must have shape"):
        lqg_controller(P, Q=np.eye(3))
    with pytest.raises(ValueError, match="StateSpace"):
        lqg_controller(([[0]], [[1]], [[1]]))
    with pytest.raises(ValueError, match="discrete"):
        lqg_controller(control.ss(P.A, P.B, P.C, 0, dt=0.1))
    with pytest.raises(ValueError, match="unknown plant parameter"):
        benchmark_plants({"mass": 1.0})


def test_parameters_override():
    plants = benchmark_plants({"r": 2 * PARAMETERS["r"]})
    assert plants["aircraft"].B[1, 0] == pytest.approx(2 * 25 / 0.0475)
