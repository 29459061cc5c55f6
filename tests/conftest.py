import os

# The problem's matrices are tiny: multithreaded BLAS only adds contention on a shared
# machine (measured: one fit 5 s with one thread, 60-100 s with default threading).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import numpy as np
import pytest


def stable_W(rng, N, radius=0.9):
    """A connectivity with spectral norm ``radius < 1``: every -I + D W is then Hurwitz."""
    W = rng.standard_normal((N, N))
    return W * (radius / np.linalg.norm(W, 2))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
