"""The neural controller of the paper and Theorem 1.

The neural controller of the paper, its equilibria, linearization and Theorem 1.

The controller (paper eq. 1) is the softplus recurrent network::

    x' = -x + Phi(W x + d) + B u,        y = C x,

with connectivity ``W`` (N x N), input matrix ``B`` (N x m), output matrix ``C``
(p x N) and bias ``d`` (N).  For ``u = 0`` its equilibria solve (eq. 2)
``x_eq = Phi(W x_eq + d)``; about one of them it behaves like (eq. 3)
``(-I + D W, B, C)`` with ``D = diag(phi_d(W x_eq + d))``.  Theorem 1 inverts this:
any ``D`` in (0, 1)^N is realized by ``x_eq = Phi(z)``, ``d = z - W Phi(z)`` with
``z = logit(D)`` the pre-activation at equilibrium.
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from ..activation import logit, sigmoid, softplus
from ..exceptions import EquilibriumError, InvalidInputError
from .iosys import NeuralIOSystem

__all__ = ["NeuralController", "EquilibriumInfo"]


#: States beyond this magnitude count as divergence of the equilibrium iterations.
_DIVERGED = 1e12


@dataclass(frozen=True)
class EquilibriumInfo:
    """How an equilibrium was found (:meth:`NeuralController.equilibrium_info`).

    Parameters
    ----------
    x : (N,) ndarray
        The equilibrium.
    method : {"newton", "damped-iteration"}
        ``"damped-iteration"`` is the fallback, finished by Newton.
    converged : bool
        Whether plain Newton from the initial guess converged.
    iterations : int
        The total count of iterations.
    residual : float
        The final ``max |x - Phi(W x + d)|``.
    """

    x: np.ndarray
    method: str
    converged: bool
    iterations: int
    residual: float


def _as_matrix(value, name, shape=None):
    arr = np.array(value, dtype=float)
    if arr.ndim != 2:
        raise InvalidInputError(f"{name} must be a 2-D matrix, got shape {arr.shape}")
    if shape is not None and arr.shape != shape:
        raise InvalidInputError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{name} has NaN or inf entries")
    return arr


class NeuralController:
    """The softplus recurrent controller of the paper.

    The softplus recurrent controller ``x' = -x + Phi(W x + d) + B u``, ``y = C x``.

    Parameters
    ----------
    W : (N, N) array_like
        Connectivity, fixed across tasks.
    B : (N, m) array_like
        Input matrix.
    C : (p, N) array_like
        Output matrix.

    Attributes
    ----------
    W, B, C : ndarray
        Float64 copies of the matrices.
    N, m, p : int
        State, input and output sizes.
    """

    def __init__(self, W, B, C):
        W = _as_matrix(W, "W")
        N = W.shape[0]
        if W.shape != (N, N) or N < 1:
            raise InvalidInputError(f"W must be square and nonempty, got shape {W.shape}")
        B = np.array(B, dtype=float)
        if B.ndim == 1:
            B = B.reshape(N, -1)
        B = _as_matrix(B, "B")
        if B.shape[0] != N:
            raise InvalidInputError(f"B has {B.shape[0]} rows but W is {N}x{N}")
        C = np.array(C, dtype=float)
        if C.ndim == 1:
            C = C.reshape(-1, N)
        C = _as_matrix(C, "C")
        if C.shape[1] != N:
            raise InvalidInputError(f"C has {C.shape[1]} columns but W is {N}x{N}")
        self.W, self.B, self.C = W, B, C

    @property
    def N(self) -> int:
        return self.W.shape[0]

    @property
    def m(self) -> int:
        return self.B.shape[1]

    @property
    def p(self) -> int:
        return self.C.shape[0]

    def __repr__(self) -> str:
        return f"NeuralController(N={self.N}, m={self.m}, p={self.p})"

    # -- the model -------------------------------------------------------------------
    def _bias(self, d) -> np.ndarray:
        d = np.asarray(d, dtype=float)
        if d.shape != (self.N,):
            raise InvalidInputError(f"bias d must have shape ({self.N},), got {d.shape}")
        if not np.all(np.isfinite(d)):
            raise InvalidInputError("bias d has NaN or inf entries")
        return d

    def pre_activation(self, x, d) -> np.ndarray:
        """The pre-activation ``W x + d``.

        Parameters
        ----------
        x : (N,) array_like
            State.
        d : (N,) ndarray
            Bias.

        Returns
        -------
        (N,) ndarray
        """
        return self.W @ np.asarray(x, dtype=float) + d

    def dynamics(self, x, u, d) -> np.ndarray:
        """Right-hand side ``-x + Phi(W x + d) + B u`` (paper, equation 1).

        Parameters
        ----------
        x : (N,) array_like
            State.
        u : float or (m,) array_like
            Input.
        d : (N,) ndarray
            Bias.

        Returns
        -------
        (N,) ndarray
        """
        x = np.asarray(x, dtype=float)
        return -x + softplus(self.pre_activation(x, d)) + self.B @ np.atleast_1d(u)

    def output(self, x) -> np.ndarray:
        """The output ``y = C x``.

        Parameters
        ----------
        x : (N,) array_like
            State.

        Returns
        -------
        (p,) ndarray
        """
        return self.C @ np.asarray(x, dtype=float)

    # -- equilibria ------------------------------------------------------------------
    def _newton(self, x, d, tol, maxiter):
        eye = np.eye(self.N)
        for it in range(1, maxiter + 1):
            if not np.all(np.abs(x) < _DIVERGED):
                return x, False, it
            s = self.pre_activation(x, d)
            F = x - softplus(s)
            if np.max(np.abs(F)) <= tol:
                return x, True, it - 1
            J = eye - sigmoid(s)[:, None] * self.W
            try:
                step = np.linalg.solve(J, F)
            except np.linalg.LinAlgError:
                return x, False, it
            # Backtrack on |F| so that a far-away start cannot throw Newton off.
            norm0, t = np.linalg.norm(F), 1.0
            while t > 1e-8:
                x_new = x - t * step
                residual = np.linalg.norm(x_new - softplus(self.pre_activation(x_new, d)))
                if residual < (1 - 1e-4 * t) * norm0:
                    break
                t *= 0.5
            else:
                return x, False, it
            x = x_new
        s = self.pre_activation(x, d)
        ok = np.all(np.abs(x) < _DIVERGED) and np.max(np.abs(x - softplus(s))) <= tol
        return x, bool(ok), maxiter

    def _tolerance(self, tol, x, d):
        """``tol (1 + max|x|)`` plus the rounding floor of evaluating ``W x + d``."""
        xm = np.max(np.abs(x))
        floor = 16 * np.finfo(float).eps * (np.max(np.abs(d))
                                            + np.max(np.abs(self.W).sum(axis=1)) * xm)
        return tol * (1 + xm) + floor

    def equilibrium(self, d, x0=None, *, tol=1e-12, maxiter=100):
        """Solve ``x_eq = Phi(W x_eq + d)`` (paper, equation 2) for a fixed bias ``d``.

        The equilibrium of :meth:`equilibrium_info`, which says how it was found.

        Parameters
        ----------
        d : (N,) array_like
            Bias.
        x0 : (N,) array_like, optional
            Initial guess.
        tol : float
            Tolerance (see :meth:`equilibrium_info`).
        maxiter : int
            Newton iterations per attempt.

        Returns
        -------
        (N,) ndarray

        Raises
        ------
        EquilibriumError
            If no equilibrium is found.
        """
        return self.equilibrium_info(d, x0, tol=tol, maxiter=maxiter).x

    def equilibrium_info(self, d, x0=None, *, tol=1e-12, maxiter=100) -> EquilibriumInfo:
        """Solve ``x_eq = Phi(W x_eq + d)`` (paper, equation 2) and say how.

        Newton's method on ``F(x) = x - Phi(W x + d)`` with backtracking, from ``x0``
        (default ``Phi(d)``).  If it fails, a damped fixed-point iteration
        ``x <- (1 - a) x + a Phi(W x + d)`` is run and finished by Newton.  The
        equilibrium need not be unique; the one found is the one reached from ``x0``.

        Parameters
        ----------
        d : (N,) array_like
            Bias.
        x0 : (N,) array_like, optional
            Initial guess.
        tol : float
            Tolerance on ``max |x - Phi(W x + d)|`` (scaled by ``1 + max |x|``, plus the
            rounding floor ``16 eps (max |d| + ||W||_inf max |x|)`` of ``W x + d``).
        maxiter : int
            Newton iterations per attempt.

        Returns
        -------
        EquilibriumInfo

        Raises
        ------
        EquilibriumError
            If neither method converges.
        """
        d = self._bias(d)
        x = softplus(d) if x0 is None else np.array(x0, dtype=float)
        x_newton, ok, its = self._newton(x, d, self._tolerance(tol, x, d), maxiter)
        method = "newton"
        if not ok:
            method = "damped-iteration"
            x = softplus(d) if x0 is None else np.array(x0, dtype=float)
            for alpha in (0.5, 0.1, 0.02):
                xk = x.copy()
                settled = False
                for k in range(20000):  # noqa: B007 - k counts the iterations
                    x_next = (1 - alpha) * xk + alpha * softplus(self.pre_activation(xk, d))
                    if not np.all(np.abs(x_next) < _DIVERGED):
                        break
                    settled = np.max(np.abs(x_next - xk)) < 1e-6 * (1 + np.max(np.abs(xk)))
                    xk = x_next
                    if settled:
                        break
                its += k + 1
                if not settled:
                    continue
                x_try, ok2, its2 = self._newton(xk, d, self._tolerance(tol, xk, d), maxiter)
                its += its2
                if ok2:
                    x_newton = x_try
                    break
            else:
                residual = np.max(np.abs(x_newton - softplus(self.pre_activation(x_newton, d))))
                raise EquilibriumError(
                    f"no equilibrium x = Phi(W x + d) found for this bias: Newton and "
                    f"damped iteration failed (last residual {residual:.3g})"
                )
        residual = float(np.max(np.abs(x_newton - softplus(self.pre_activation(x_newton, d)))))
        return EquilibriumInfo(x_newton, method, ok, its, residual)

    # -- linearization and Theorem 1 ---------------------------------------------------
    def gains(self, d, x_eq=None) -> np.ndarray:
        """The gains ``D`` at the equilibrium for ``d``.

        The diagonal of ``D = diag(phi_d(W x_eq + d))`` at the equilibrium for ``d``.

        Parameters
        ----------
        d : (N,) array_like
            Bias.
        x_eq : (N,) array_like, optional
            The equilibrium, if known; otherwise it is solved for (:meth:`equilibrium`).

        Returns
        -------
        (N,) ndarray
            Gains in (0, 1).
        """
        d = self._bias(d)
        if x_eq is None:
            x_eq = self.equilibrium(d)
        return sigmoid(self.pre_activation(x_eq, d))

    def linearized_matrix(self, D) -> np.ndarray:
        """``A_L = -I + diag(D) W`` for a gain vector ``D``.

        Parameters
        ----------
        D : (N,) array_like
            The diagonal of ``D``.

        Returns
        -------
        (N, N) ndarray
        """
        return -np.eye(self.N) + np.asarray(D, dtype=float)[:, None] * self.W

    def linearize(self, d, x_eq=None, name=None) -> control.StateSpace:
        """The linearization about the equilibrium for ``d``.

        The linearization ``(-I + D W, B, C)`` about the equilibrium for ``d`` (equation 3).

        It lives in deviation coordinates ``dx = x - x_eq``, ``dy = y - C x_eq``.

        Parameters
        ----------
        d : (N,) array_like
            Bias.
        x_eq : (N,) array_like, optional
            The equilibrium, if known; otherwise it is solved for (:meth:`equilibrium`).
        name : str, optional
            Name of the returned system.

        Returns
        -------
        control.StateSpace
        """
        D = self.gains(d, x_eq)
        return control.ss(self.linearized_matrix(D), self.B, self.C,
                          np.zeros((self.p, self.m)), name=name)

    def bias_for(self, D):
        """Theorem 1: the bias ``d`` and equilibrium ``x_eq`` that realize gains ``D``.

        With ``z = logit(D)``, ``x_eq = Phi(z)`` and ``d = z - W Phi(z)``; then
        ``x_eq = Phi(W x_eq + d)`` and ``phi_d(W x_eq + d) = D``.

        Parameters
        ----------
        D : (N,) or (M, N) array_like
            Gains, each strictly inside (0, 1); a 2-D array is a batch of tasks.

        Returns
        -------
        d, x_eq : ndarray
            Same shape as ``D``.
        """
        D = np.asarray(D, dtype=float)
        if D.shape[-1:] != (self.N,) or D.ndim not in (1, 2):
            raise InvalidInputError(
                f"D must have shape ({self.N},) or (M, {self.N}), got {D.shape}")
        bad = ~((D > 0) & (D < 1))
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise InvalidInputError(
                f"D must lie strictly inside (0, 1); D{list(idx)} = {float(D[idx])!r}")
        return self.bias_for_pre_activation(logit(D))

    def bias_for_pre_activation(self, z):
        """Theorem 1 in the pre-activation coordinate.

        Theorem 1 in the pre-activation coordinate: ``x_eq = Phi(z)``, ``d = z - W x_eq``.

        Parameters
        ----------
        z : (N,) or (M, N) array_like
            Pre-activations at equilibrium, ``z = W x_eq + d = logit(D)``.

        Returns
        -------
        d, x_eq : ndarray
            Same shape as ``z``.
        """
        z = np.asarray(z, dtype=float)
        x_eq = softplus(z)
        return z - x_eq @ self.W.T, x_eq

    # -- python-control interop -------------------------------------------------------
    def to_nlsys(self, d, x_eq=None, name=None, *, inputs=None, outputs=None, states=None,
                 sign=1) -> NeuralIOSystem:
        """The nonlinear controller for bias ``d`` as a ``control.NonlinearIOSystem``.

        Its input is the plant output ``y`` (m), its state the network's absolute state
        ``x`` (N) and its output the command ``u = sign (C x - C x_eq)`` (p), which is
        zero at rest: the desired controllers it stands in for have zero output at their
        equilibrium.  Start simulations at ``x_eq``.  The bias and the equilibrium are
        the system's parameters ``d`` and ``x_eq``; parameters passed to
        python-control's functions (``params={"d": ..., "x_eq": ...}``) take effect
        (:class:`NeuralIOSystem`).  :meth:`mtcontrol.FitResult.to_nlsys` selects one of
        a fit's tasks instead.

        Parameters
        ----------
        d : (N,) array_like
            Bias.
        x_eq : (N,) array_like, optional
            The equilibrium, if known; otherwise it is solved for (:meth:`equilibrium`).
        name : str, optional
            Name of the returned system (default ``"neural"``).
        inputs, outputs, states : list of str, optional
            Signal names (default :func:`default_labels`).
        sign : {1, -1}
            The loop convention (:mod:`mtcontrol.model.feedback`): the output is the plant input.

        Returns
        -------
        NeuralIOSystem
        """
        d = self._bias(d)
        x_eq = self.equilibrium(d) if x_eq is None else np.array(x_eq, dtype=float)
        if x_eq.shape != (self.N,) or not np.all(np.isfinite(x_eq)):
            raise InvalidInputError(f"x_eq must be {self.N} finite numbers, got shape "
                                    f"{x_eq.shape}")
        return NeuralIOSystem(self, d[None], x_eq[None], params={"d": d, "x_eq": x_eq},
                              name=name, inputs=inputs, outputs=outputs, states=states,
                              sign=sign)
