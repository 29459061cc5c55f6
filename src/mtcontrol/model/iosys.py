"""The network as a python-control input/output system.

:class:`NeuralIOSystem` (from :meth:`mtcontrol.NeuralController.to_nlsys` and
:meth:`mtcontrol.FitResult.to_nlsys`) is a ``control.NonlinearIOSystem`` with the
network's absolute state, named signals, parameters that select the operating point
and take effect in its update and output functions, and the exact Jacobian.
"""

from __future__ import annotations

import control
import numpy as np

from ..activation import sigmoid
from ..exceptions import InvalidInputError

__all__ = ["NeuralIOSystem", "default_labels", "signal_labels"]


def signal_labels(prefix: str, n: int) -> list[str]:
    """python-control's signal names ``prefix[0]``, ..., ``prefix[n-1]``.

    Parameters
    ----------
    prefix : str
        The signal's name.
    n : int
        How many.

    Returns
    -------
    list of str
    """
    return [f"{prefix}[{i}]" for i in range(n)]


def default_labels(m: int, p: int, N: int) -> dict:
    """The signal names of :class:`NeuralIOSystem`.

    Inputs ``y[i]`` (the plant outputs
    it reads), outputs ``u[i]`` (the plant inputs it commands), states ``x[i]``; a plant
    made by ``control.ss`` has the same names the other way round, so that
    ``control.interconnect`` connects the two by name.

    Parameters
    ----------
    m, p, N : int
        Input, output and state sizes of the network.

    Returns
    -------
    dict
        ``inputs``, ``outputs``, ``states`` (lists of str).
    """
    return {"inputs": signal_labels("y", m), "outputs": signal_labels("u", p),
            "states": signal_labels("x", N)}


def _labels(given, default, what):
    if given is None:
        return default
    labels = [given] if isinstance(given, str) else list(given)
    if len(labels) != len(default) or not all(isinstance(v, str) for v in labels):
        raise InvalidInputError(f"{what} must be {len(default)} names (strings), got {given!r}")
    return labels


class NeuralIOSystem(control.NonlinearIOSystem):
    """The network as a ``control.NonlinearIOSystem``.

    The network ``x' = -x + Phi(W x + d) + B y``, ``u = sign (C x - C x_eq)`` as a
    ``control.NonlinearIOSystem``, its operating point chosen by its parameters.

    Made by :meth:`mtcontrol.FitResult.to_nlsys` (parameter ``task``: the task whose
    bias ``d`` and command offset ``C x_eq`` apply) and
    :meth:`NeuralController.to_nlsys` (parameters ``d`` and ``x_eq``, which, when
    given, override ``task``).  python-control passes the parameters of a call
    (``input_output_response(..., params={"task": 1})``, of an interconnection that
    contains the system, or of :meth:`dynamics`) to the update and output functions,
    so they take effect there.  The state is the network's *absolute* state: a
    change of task between two runs from the same state is the paper's bias-only
    switch.

    The right-hand side has the exact Jacobian ``-I + diag(sigmoid(W x + d)) W``
    (:meth:`jacobian`), and :meth:`linearize` uses it (python-control's default takes
    finite differences, whose step ``1e-6`` is no match for a network whose state
    entries span many orders of magnitude).  The network is stiff once realized
    (poles near ``-1e5``): simulate it with ``solve_ivp_method="Radau"``; alone, with
    ``solve_ivp_kwargs={"jac": nl.jacobian_function(params)}``.

    Parameters
    ----------
    controller : NeuralController
        The network.
    biases : (M, N) array_like
        The tasks' biases.
    x_eq : (M, N) array_like
        Their equilibria.
    params : dict
        The default parameters (``{"task": j}`` or ``{"d": ..., "x_eq": ...}``).
    name : str, optional
        The system's name (default ``"neural"``).
    inputs, outputs, states : list of str, optional
        Signal names (default :func:`default_labels`).
    sign : {1, -1}
        The loop convention: the output is ``sign (C x - C x_eq)``, the plant input.
    """

    def __init__(self, controller, biases, x_eq, *, params, name=None, inputs=None,
                 outputs=None, states=None, sign=1):
        if sign not in (1, -1) or isinstance(sign, bool):
            raise InvalidInputError(f"sign must be +1 or -1, got {sign!r}")
        self.controller = controller
        self.sign = int(sign)
        self.biases = np.array(biases, dtype=float).reshape(-1, controller.N)
        self.x_eq = np.array(x_eq, dtype=float).reshape(-1, controller.N)
        self._offsets = self.x_eq @ controller.C.T
        labels = default_labels(controller.m, controller.p, controller.N)
        super().__init__(self._update, self._output, params=params,
                         name="neural" if name is None else name,
                         inputs=_labels(inputs, labels["inputs"], "inputs"),
                         outputs=_labels(outputs, labels["outputs"], "outputs"),
                         states=_labels(states, labels["states"], "states"))

    def operating_point(self, params=None):
        """The bias ``d`` and the command offset ``C x_eq`` that ``params`` select.

        Parameters
        ----------
        params : dict, optional
            ``{"task": j}``, or ``{"d": ..., "x_eq": ...}`` (default: the system's own).

        Returns
        -------
        d : (N,) ndarray
        offset : (p,) ndarray
        """
        params = self.params if params is None else {**self.params, **params}
        c = self.controller
        if "d" in params:
            d = np.asarray(params["d"], dtype=float)
            x_eq = np.asarray(params.get("x_eq", np.zeros(c.N)), dtype=float)
            if d.shape != (c.N,) or x_eq.shape != (c.N,):
                raise InvalidInputError(f"params 'd' and 'x_eq' must each be {c.N} numbers")
            return d, c.C @ x_eq
        task = params.get("task", 0)
        if isinstance(task, bool) or not isinstance(task, (int, np.integer)) or not (
                0 <= task < len(self.biases)):
            raise InvalidInputError(f"params 'task' must be a task index 0..."
                                    f"{len(self.biases) - 1}, got {task!r}")
        return self.biases[task], self._offsets[task]

    def _update(self, t, x, u, params):
        d, _ = self.operating_point(params)
        return self.controller.dynamics(x, u, d)

    def _output(self, t, x, u, params):
        _, offset = self.operating_point(params)
        return self.sign * (self.controller.C @ np.asarray(x, dtype=float) - offset)

    def jacobian(self, t, x, u=None, params=None) -> np.ndarray:
        """The exact Jacobian ``d(x')/dx``.

        The exact ``d(x')/dx = -I + diag(sigmoid(W x + d)) W`` (it does not depend on
        the input).

        Parameters
        ----------
        t : float
            Time (unused: the system is time invariant).
        x : (N,) array_like
            State.
        u : array_like, optional
            Input (unused).
        params : dict, optional
            Parameters (default: the system's own).

        Returns
        -------
        (N, N) ndarray
        """
        d, _ = self.operating_point(params)
        c = self.controller
        return c.linearized_matrix(sigmoid(c.pre_activation(x, d)))

    def jacobian_function(self, params=None):
        """``jac(t, x)`` for python-control's ``solve_ivp_kwargs``.

        ``jac(t, x)`` for ``solve_ivp_kwargs={"jac": ...}`` of
        ``control.input_output_response`` (this system alone, parameters fixed).

        Parameters
        ----------
        params : dict, optional
            Parameters (default: the system's own).

        Returns
        -------
        callable
        """
        fixed = dict(params or {})
        return lambda t, x: self.jacobian(t, x, params=fixed)

    def linearize(self, x0, u0=None, t=0, params=None, eps=1e-6, copy_names=False,
                  **kwargs) -> control.StateSpace:
        """The exact linearization at ``x0``.

        The exact linearization ``(jacobian, B, sign C, 0)`` at ``x0`` (at the
        equilibrium of a task, that task's ``(-I + D W, B, sign C)``), in the form of
        ``control.NonlinearIOSystem.linearize``.

        Parameters
        ----------
        x0 : (N,) array_like or control.OperatingPoint
            The state.
        u0 : array_like, optional
            The input (the linearization does not depend on it).
        t : float
            Time (unused).
        params : dict, optional
            Parameters (default: the system's own).
        eps : float
            Unused (no finite differences are taken); kept for python-control's
            signature.
        copy_names : bool
            Give the result this system's signal names (python-control's behaviour).
        **kwargs
            Passed to ``control.StateSpace`` (``name``, ``inputs``, ...).

        Returns
        -------
        control.StateSpace
        """
        if isinstance(x0, control.OperatingPoint):
            x0 = x0.states
        x0 = np.asarray(x0, dtype=float).reshape(-1)
        if x0.shape != (self.nstates,):
            raise InvalidInputError(f"x0 must be {self.nstates} numbers, got shape {x0.shape}")
        c = self.controller
        linsys = control.StateSpace(self.jacobian(t, x0, params=params), c.B, self.sign * c.C,
                                    np.zeros((c.p, c.m)), remove_useless_states=False)
        if copy_names:
            linsys._copy_names(self, prefix_suffix_name="linearized")
        return control.StateSpace(linsys, **kwargs)
