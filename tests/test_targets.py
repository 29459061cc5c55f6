import control
import numpy as np
import pytest
import scipy.signal

from mtcontrol.model.targets import as_target, as_targets, h2_norm_squared, random_targets


def test_random_targets_are_stable_strictly_proper_and_seeded():
    a = random_targets(6, 2, seed=7)
    b = random_targets(6, 2, seed=7)
    c = random_targets(6, 2, seed=8)
    for s, t in zip(a, b):
        assert np.array_equal(s.A, t.A) and np.array_equal(s.B, t.B) and np.array_equal(s.C, t.C)
    assert not np.array_equal(a[0].A, c[0].A)
    for s in a:
        assert s.nstates == 2 and s.ninputs == 1 and s.noutputs == 1
        assert np.all(np.linalg.eigvals(s.A).real < 0)
        assert np.all(s.D == 0)


def test_random_targets_follow_rss_pole_distribution():
    # rss: real poles -exp(randn), complex pairs with imaginary parts 3 exp(randn).
    poles = np.concatenate([np.linalg.eigvals(s.A) for s in random_targets(400, 2, seed=0)])
    real_parts = -poles.real
    assert np.all(real_parts > 0)
    assert abs(np.median(np.log(real_parts))) < 0.15      # median of exp(randn) is 1
    frac_complex = np.mean(np.abs(poles.imag) > 0)
    # n = 2: complex pair unless the first draw is real (p = 0.6): 40 % complex.
    assert 0.33 < frac_complex < 0.47


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
def test_interop_forms_give_the_same_target():
    A = [[-1.0, 2.0], [0.0, -3.0]]
    B = [[0.0], [1.0]]
    C = [[1.0, 0.0]]
    forms = [(A, B, C), control.ss(A, B, C, 0), scipy.signal.StateSpace(A, B, C, [[0.0]]),
             {"A": A, "B": B, "C": C}, control.ss2tf(control.ss(A, B, C, 0))]
    ref = h2_norm_squared(as_target(forms[0]))
    for f in forms:
        t = as_target(f)
        assert t.A.dtype == np.float64
        assert h2_norm_squared(t) == pytest.approx(ref, rel=1e-10)
    assert ref == pytest.approx(control.system_norm(control.ss(A, B, C, 0), 2) ** 2, rel=1e-10)


@pytest.mark.parametrize("bad, pattern", [
    (([[0.5, 0], [0, -1]], [[1], [1]], [[1, 1]]), r"target 1 is not stable: eigenvalue 0\.5"),
    (control.ss([[-1.0]], [[1.0]], [[1.0]], [[2.0]]), "nonzero feedthrough"),
    (([[-1.0, 0], [0, -1]], [[1], [1]], [[1, np.nan]]), "NaN or inf"),
    (([[-1.0, 0], [0, -1]], [[1], [1], [1]], [[1, 1]]), "B has 3 rows"),
    (([[-1.0, 0], [0, -1]], [[1, 0], [1, 0]], [[1, 1]]), "target 1 has 2 inputs"),
    (control.ss([[0.5]], [[1.0]], [[1.0]], 0, 0.1), "discrete-time"),
    ("not a system", "expected a control.StateSpace"),
])
def test_bad_targets_are_named(bad, pattern):
    good = ([[-1.0]], [[1.0]], [[1.0]])
    with pytest.raises(ValueError, match=pattern):
        as_targets([good, bad])


def test_empty_target_list():
    with pytest.raises(ValueError, match="empty"):
        as_targets([])
