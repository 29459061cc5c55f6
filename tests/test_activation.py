import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from mtcontrol.activation import logit, sigmoid, softplus, softplus_inverse

finite = st.floats(-30, 30, allow_nan=False)


@given(finite)
def test_sigmoid_is_the_derivative_of_softplus(s):
    h = 1e-5
    numeric = (softplus(s + h) - softplus(s - h)) / (2 * h)
    assert abs(numeric - sigmoid(s)) < 1e-8


@given(st.floats(-15, 15, allow_nan=False))
def test_logit_inverts_sigmoid(s):
    # sigmoid loses relative precision in 1 - D as s grows: error ~ eps * e^|s|.
    assert abs(logit(sigmoid(s)) - s) < 1e-15 * np.exp(abs(s)) + 1e-12


@given(finite)
def test_softplus_inverse(s):
    y = softplus(s)
    if y > 1e-12:
        assert abs(softplus(softplus_inverse(y)) - y) <= 1e-9 * max(y, 1)


def test_no_overflow_for_large_arguments():
    s = np.array([-1000.0, 0.0, 1000.0])
    assert np.all(np.isfinite(softplus(s)))
    assert softplus(1000.0) == 1000.0
    assert sigmoid(-1000.0) == 0.0 and sigmoid(1000.0) == 1.0
    assert softplus(0.0) == np.log(2.0)
