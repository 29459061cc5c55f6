"""Simulation results as ``control.TimeResponseData`` (issue 23, trap 3): named signals,
``.plot()`` and python-control's habits."""

import control
import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")

import mtcontrol  # noqa: E402
from mtcontrol.nonlinear.simulation import ImpulseResponse  # noqa: E402
from mtcontrol.nonlinear.switching import SwitchingRun
from test_discrete import NAMES, PLANTS, exact  # noqa: E402


def test_nonlinear_impulse_response_is_a_named_time_response():
    r = exact(scale=2.0 ** 10)
    T = np.linspace(0, 5, 101)
    resp = mtcontrol.nonlinear_impulse_response(PLANTS["pendulum"], r.controller, r.bias[0],
                                                T, size=1e-6, x_eq=r.x_eq[0])
    assert isinstance(resp, control.TimeResponseData) and isinstance(resp, ImpulseResponse)
    assert resp.output_labels == ["y[0]"] and resp.state_labels[-1] == "neural_dx[1]"
    t, y = resp                                        # python-control's legacy tuple
    assert t is resp.time and y.shape == (101,)
    lin = mtcontrol.loops(r, [PLANTS["pendulum"], PLANTS["pendulum"]])[0].neural
    np.testing.assert_allclose(resp.outputs, control.impulse_response(lin, T).outputs,
                               rtol=1e-3, atol=1e-6)
    assert resp.plot().axes.shape == (1, 1)
    # The array access of mtcontrol 0.2 is gone: python-control's indexing only.
    with pytest.raises((TypeError, IndexError, KeyError)):
        resp[:, 0]  # noqa: B018


def test_switching_runs_are_named_time_responses():
    r = exact(D=(0.5, 0.499), scale=2.0 ** 10)
    plants = [PLANTS[n] for n in NAMES]
    run = mtcontrol.simulate_switching(r, plants, [0, 1], [1.0], 2.0, impulse=1e-4, points=50,
                                       mechanism="transfer", controllers=r.targets)
    assert isinstance(run, control.TimeResponseData) and isinstance(run, SwitchingRun)
    assert (run.output_labels, run.input_labels) == (["y[0]"], ["u[0]"])
    assert run.state_labels == ["plant_x[0]", "plant_x[1]", "neural_x[0]", "neural_x[1]"]
    assert run.y.shape == (1, 100) and run.outputs.shape == (100,)
    np.testing.assert_array_equal(run.network_states, run.x[2:])
    assert isinstance(run.desired, control.TimeResponseData)
    assert run.desired.output_labels == ["y[0]"]
    assert run.plot().axes.shape == (2, 1)                 # output and command
    frame = run.to_pandas() if _has_pandas() else None
    assert frame is None or list(frame.columns)[:3] == ["time", "u[0]", "y[0]"]
    assert not hasattr(run, "y_desired") and not hasattr(run, "t_desired")


def _has_pandas():
    try:
        import pandas  # noqa: F401
    except ImportError:
        return False
    return True
