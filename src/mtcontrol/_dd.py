"""Double-double arithmetic on small float64 arrays: error-free sums and products.

A double-double value is a pair ``(hi, lo)`` of float64 arrays whose sum carries about
32 significant digits.  :func:`two_sum` and :func:`two_prod` are the error-free
transformations of Knuth and Dekker (``a + b = s + e`` and ``a b = p + e`` exactly);
:class:`Accumulator` sums products with them, as Ogita, Rump and Oishi's ``Dot2``
("Accurate sum and dot product", SIAM J. Sci. Comput. 26, 2005): the result is as
accurate as if it had been computed in twice the working precision.  The H2 errors of
:mod:`mtcontrol.lti` use them for the residuals of iterative refinement and for the
traces whose difference is the error, where float64 would cancel away the digits.
"""

from __future__ import annotations

import numpy as np

__all__ = ["two_sum", "two_prod", "Accumulator"]

#: Veltkamp's splitting constant ``2^27 + 1``: ``a = hi + lo`` with 26-bit halves.
_SPLIT = 134217729.0


def two_sum(a, b):
    """``(s, e)`` with ``s = fl(a + b)`` and ``a + b = s + e`` exactly (Knuth)."""
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _split(a):
    c = _SPLIT * a
    hi = c - (c - a)
    return hi, a - hi


def two_prod(a, b):
    """``(p, e)`` with ``p = fl(a b)`` and ``a b = p + e`` exactly (Dekker), for
    factors whose product neither overflows nor underflows (below about 1e300 and
    above about 1e-290 in magnitude, or zero)."""
    p = a * b
    ah, al = _split(a)
    bh, bl = _split(b)
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


class Accumulator:
    """A sum of matrix products and arrays kept in double-double.

    Products of float64 factors are added exactly (their rounding errors are kept);
    :meth:`add_small` adds a term that is known to be small against the sum (a
    correction), whose own rounding does not matter.

    Parameters
    ----------
    shape : tuple
        Shape of the sum.
    """

    def __init__(self, shape):
        self.hi = np.zeros(shape)
        self.lo = np.zeros(shape)

    def add(self, x, sign=1.0):
        """Add the float64 array ``sign * x`` exactly."""
        self.hi, e = two_sum(self.hi, sign * x)
        self.lo += e

    def add_matmul(self, A, X, sign=1.0):
        """Add ``sign * A @ X`` (float64 factors) with every product and sum kept."""
        p, pe = two_prod(sign * A[..., :, :, None], X[..., None, :, :])   # (..., n, k, m)
        for k in range(p.shape[-2]):
            self.hi, e = two_sum(self.hi, p[..., k, :])
            self.lo += e
        self.lo += pe.sum(axis=-2)

    def add_small(self, x, sign=1.0):
        """Add a float64 correction ``sign * x`` (no error-free transformation)."""
        self.lo += sign * x

    def value(self):
        """``(hi, lo)``, normalized so that ``hi = fl(hi + lo)``."""
        return two_sum(self.hi, self.lo)
