"""The optimizer's coordinates of the network and its diagonal gauge.

A parameter vector ``theta`` stacks ``W`` (N*N, row major), ``B`` (N*m), ``C`` (p*N) and
an (M, N) block ``zeta``.  The pre-activations are ``z = z_max * tanh(zeta / z_max)``, so
``|z| < z_max`` always, and the gains are ``D = sigmoid(z)`` -- Theorem 1's coordinate,
in which every ``D`` in (0, 1)^N is reachable and ``x_eq = softplus(z)``,
``d = z - W x_eq`` follow in closed form.  Bounding ``z`` keeps ``x_eq`` and the command
offset ``C x_eq`` moderate; the paper leaves ``D`` free, which corresponds to
``z_max = inf``.  ``zeta`` is clipped to ``|zeta| <= z_max artanh(1 - 1e-12)`` (where
the gradient in ``zeta`` is already about 1e-12), so that ``tanh`` never rounds to 1
and ``|z| < z_max`` holds strictly.

The gauge: ``(W, B, C) -> (S^-1 W S, S^-1 B, C S)`` for a positive diagonal ``S``
changes no linearization (``-I + D_i S^-1 W S = S^-1 (-I + D_i W) S``), so every
objective is flat along it.  :meth:`NetworkCoordinates.balanced` moves a parameter
vector to the balanced member of its orbit (:func:`mtcontrol.h2.balancing_exponents`,
powers of 2: exact), which the fits do to hold the gauge, and
:meth:`NetworkCoordinates.gain` is the conditioning term of the objectives
(``gain_penalty``), smallest over the orbit at the balanced member.
"""

from __future__ import annotations

import numpy as np

from .._defaults import Z_MAX
from .._validation import check_positive_float, check_positive_int
from ..h2 import balancing_exponents, scale_realization

__all__ = ["NetworkCoordinates", "CoordinateViews"]


class NetworkCoordinates:
    """The parameter vectors of a network of order ``N`` for ``M`` tasks.

    Parameters
    ----------
    N, m, p, M : int
        Controller order, inputs, outputs and tasks.
    z_max : float
        Bound on the pre-activations (``inf`` for none).

    Attributes
    ----------
    n_params : int
        Length of a parameter vector.
    arrow : (int, int)
        The Hessian's structure, ``(shared, block)``: ``W``, ``B``, ``C`` enter every
        task, each task's ``zeta_i`` only its own term, so the Hessian of a sum over tasks
        is an arrow (:class:`mtcontrol.optimize.models.Arrow`).
    """

    def __init__(self, N, m, p, M, *, z_max=Z_MAX):
        self.N = check_positive_int("N (the controller order)", N)
        self.m, self.p, self.M = int(m), int(p), int(M)
        self.z_max = check_positive_float("z_max", z_max, allow_inf=True)
        self._zeta_lim = self.z_max * np.arctanh(1 - 1e-12)
        N, m, p, M = self.N, self.m, self.p, self.M
        self.sizes = (N * N, N * m, p * N, M * N)
        self.n_params = sum(self.sizes)
        self._split = np.cumsum(self.sizes)[:-1]
        self.arrow = (self.n_params - M * N, N)

    def unpack(self, theta):
        """``theta`` (..., P) -> ``W`` (..., N, N), ``B``, ``C``, ``z`` (..., M, N)."""
        theta = np.asarray(theta, dtype=float)
        lead = theta.shape[:-1]
        w, b, c, zeta = np.split(theta, self._split, axis=-1)
        N, m, p, M = self.N, self.m, self.p, self.M
        return (w.reshape(lead + (N, N)), b.reshape(lead + (N, m)),
                c.reshape(lead + (p, N)), self.z_from_zeta(zeta.reshape(lead + (M, N))))

    def pack(self, W, B, C, z):
        """Inverse of :meth:`unpack` (``z`` are pre-activations, ``|z| < z_max``)."""
        W, B, C, z = (np.asarray(a, dtype=float) for a in (W, B, C, z))
        lead = W.shape[:-2]
        parts = [W, B, C, self.zeta_from_z(z)]
        return np.concatenate([a.reshape(lead + (-1,)) for a in parts], axis=-1)

    def z_from_zeta(self, zeta):
        """``z = z_max tanh(zeta / z_max)`` (``zeta`` clipped so that ``|z| < z_max``)."""
        if np.isinf(self.z_max):
            return np.array(zeta, dtype=float)
        zeta = np.clip(np.asarray(zeta, dtype=float), -self._zeta_lim, self._zeta_lim)
        return self.z_max * np.tanh(zeta / self.z_max)

    def zeta_from_z(self, z):
        """The inverse of :meth:`z_from_zeta`.

        Inverse of :meth:`z_from_zeta`; ``z`` is clipped just inside ``(-z_max, z_max)``.
        """
        z = np.asarray(z, dtype=float)
        if np.isinf(self.z_max):
            return z.copy()
        lim = self.z_max * (1 - 1e-12)
        return self.z_max * np.arctanh(np.clip(z, -lim, lim) / self.z_max)

    def gradient(self, gW, gB, gC, gD, D, z):
        """The gradient in ``theta`` from those in the network's matrices.

        The gradient in ``theta`` from those in ``W``, ``B``, ``C`` and the gains ``D``
        (batched, (K, ...)): the chain through ``D = sigmoid(z)`` and
        ``z = z_max tanh(zeta / z_max)``.
        """
        gz = gD * D * (1.0 - D)
        if not np.isinf(self.z_max):
            gz = gz * (1.0 - (z / self.z_max) ** 2)
        K = gW.shape[0]
        return np.concatenate([g.reshape(K, -1) for g in (gW, gB, gC, gz)], axis=1)

    def gauge(self, W, B, C):
        """The exponents of the balancing gauge and the network in it (exact)."""
        e = balancing_exponents(W, B, C)
        return e, scale_realization(W, B, C, e)

    def balanced(self, theta):
        """``theta`` moved to the balanced member of its gauge orbit.

        ``theta`` (..., P) moved to the balanced member of its gauge orbit: the same
        linearizations, hence the same costs, bit for bit up to the solves' rounding.
        """
        W, B, C, z = self.unpack(theta)
        _, (W, B, C) = self.gauge(W, B, C)
        return self.pack(W, B, C, z)

    @staticmethod
    def gain(W, B, C):
        """The conditioning term of the objectives and its gradient.

        The conditioning term of the objectives, ``||W||_F^2 + ||B||_F^2 + ||C||_F^2``
        (batched), and its gradient ``(2 W, 2 B, 2 C)``.

        Over the gauge orbit it is smallest at the balanced realization
        (:func:`mtcontrol.h2.balancing_exponents`, which minimizes it with the diagonal
        of ``W`` left out), where it is the network's size that no diagonal rescaling can
        shrink: so the term bounds the network and holds the gauge at once, since the
        rest of every objective is flat along the orbit.
        """
        value = (np.sum(W * W, axis=(-2, -1)) + np.sum(B * B, axis=(-2, -1))
                 + np.sum(C * C, axis=(-2, -1)))
        return value, (2.0 * W, 2.0 * B, 2.0 * C)


class CoordinateViews:
    """The attributes of an objective that owns coordinates.

    Attributes of an objective that owns a :class:`NetworkCoordinates` as
    ``coordinates`` (composition: the objectives share the coordinates, not a base).
    """

    coordinates: NetworkCoordinates

    @property
    def N(self) -> int:
        """The controller order."""
        return self.coordinates.N

    @property
    def m(self) -> int:
        """The controller's inputs."""
        return self.coordinates.m

    @property
    def p(self) -> int:
        """The controller's outputs."""
        return self.coordinates.p

    @property
    def M(self) -> int:
        """The number of tasks."""
        return self.coordinates.M

    @property
    def z_max(self) -> float:
        """The bound on the pre-activations."""
        return self.coordinates.z_max

    @property
    def n_params(self) -> int:
        """The length of a parameter vector."""
        return self.coordinates.n_params

    @property
    def arrow(self):
        """The Hessian's arrow structure ``(shared, block)``."""
        return self.coordinates.arrow

    def unpack(self, theta):
        """:meth:`NetworkCoordinates.unpack`."""
        return self.coordinates.unpack(theta)

    def pack(self, W, B, C, z):
        """:meth:`NetworkCoordinates.pack`."""
        return self.coordinates.pack(W, B, C, z)

    def z_from_zeta(self, zeta):
        """:meth:`NetworkCoordinates.z_from_zeta`."""
        return self.coordinates.z_from_zeta(zeta)

    def zeta_from_z(self, z):
        """:meth:`NetworkCoordinates.zeta_from_z`."""
        return self.coordinates.zeta_from_z(z)

    def normalize(self, theta):
        """The balanced gauge: the points of equal cost.

        The points of equal cost the optimizers may move to: the balanced gauge
        (:meth:`NetworkCoordinates.balanced`).
        """
        return self.coordinates.balanced(theta)
