import numpy as np
import pytest


def stable_W(rng, N, radius=0.9):
    """A connectivity with spectral norm ``radius < 1``: every -I + D W is then Hurwitz."""
    W = rng.standard_normal((N, N))
    return W * (radius / np.linalg.norm(W, 2))


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
