"""The optional Slycot paths (``pip install ".[slycot]"``): the H-infinity norm by
SLICOT's ``ab13dd``, the first solves of the H2 Gramians by SLICOT's Lyapunov and
Sylvester solvers.  The SciPy paths are tested everywhere; the Slycot ones where it
is installed, against the SciPy ones and the 50-digit references."""

import json
from pathlib import Path

import control
import numpy as np
import pytest

from mtcontrol import h2, lti
from mtcontrol.exceptions import MissingDependencyError

HAVE_SLYCOT = lti.slycot is not None
needs_slycot = pytest.mark.skipif(not HAVE_SLYCOT, reason="slycot is not installed")

CORPUS = json.loads((Path(__file__).parent / "data" / "h2_corpus.json").read_text())["cases"]


def systems(count, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        n, m, p = (int(v) for v in rng.integers(1, 5, 3))
        s = control.rss(n + 1, p, m, strictly_proper=True)
        out.append(tuple(np.asarray(X, dtype=float) for X in (s.A, s.B, s.C)))
    return out


def test_auto_takes_slycot_where_installed_and_scipy_otherwise(monkeypatch):
    A, B, C = systems(1)[0]
    expected = lti.hinf_norm(A, B, C, method="slycot" if HAVE_SLYCOT else "scipy")
    assert lti.hinf_norm(A, B, C) == expected
    monkeypatch.setattr(lti, "slycot", None)
    assert lti.hinf_norm(A, B, C) == lti.hinf_norm(A, B, C, method="scipy")
    with pytest.raises(MissingDependencyError, match=r"pip install 'mtcontrol\[slycot\]'"):
        lti.hinf_norm(A, B, C, method="slycot")
    monkeypatch.setattr(h2, "slycot", None)
    with pytest.raises(MissingDependencyError, match="solver='slycot' needs Slycot"):
        h2.gramian(A, B, C, solver="slycot")
    with pytest.raises(ValueError, match="method must be one of"):
        lti.hinf_norm(A, B, C, method="fast")


@needs_slycot
def test_slycot_hinf_norm_agrees_with_the_scipy_path():
    for A, B, C in systems(12, seed=1):
        scipy_value = lti.hinf_norm(A, B, C, method="scipy")
        assert lti.hinf_norm(A, B, C, method="slycot") == pytest.approx(scipy_value,
                                                                         rel=1e-8)
    # Zero systems stay 0 on both paths.
    assert lti.hinf_norm(-np.eye(2), np.zeros((2, 1)), np.ones((1, 2)), method="slycot") == 0


@needs_slycot
@pytest.mark.parametrize("case", CORPUS[::3], ids=[c["name"] for c in CORPUS[::3]])
def test_slycot_first_solves_keep_the_h2_error_accurate(case):
    # The refinement is the same, so the accuracy is: the corpus's 50-digit references.
    first = [np.array(X) for X in case["first"]]
    second = [np.array(X) for X in case["second"]]
    e = h2.h2_error(first, *second, solver="slycot")
    assert abs(e.value - case["reference"]) <= 1e-10 * abs(case["reference"])
    assert h2.gramian(*first, solver="slycot").h2 == pytest.approx(
        h2.gramian(*first).h2, rel=1e-14)
