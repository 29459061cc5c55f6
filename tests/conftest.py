import os

# The problem's matrices are tiny: multithreaded BLAS only adds contention on a shared
# machine (measured: one fit 5 s with one thread, 60-100 s with default threading).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np
import pytest
from hypothesis import settings

# Hypothesis profiles.  "ci" (loaded when the environment variable CI is set, as CI
# services do) is derandomized: every run draws the same examples, so a red build is
# reproducible and is never a new random draw; no example database, no deadline (a
# shared runner's timing says nothing about correctness) and the reproduction blob of
# any failure printed.  "dev" (the default) draws new examples each run and keeps the
# local example database, so a failure found once is replayed first next time.
# Known bad examples are pinned in the tests with @example, so both profiles run them.
settings.register_profile("ci", derandomize=True, deadline=None, print_blob=True,
                          database=None)
settings.register_profile("dev", deadline=None, print_blob=True)
_ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if _ci else "dev"))


def stable_W(rng, N, radius=0.9):
    """A connectivity with spectral norm ``radius < 1``: every -I + D W is then Hurwitz."""
    W = rng.standard_normal((N, N))
    return W * (radius / np.linalg.norm(W, 2))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
