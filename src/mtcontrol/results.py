"""Result objects of the fits and their persistence as JSON.

:class:`FitResult` (from :func:`mtcontrol.fit` and :func:`mtcontrol.fit_closed_loop`)
and :class:`AdaptResult` (from :func:`mtcontrol.adapt`) share one shape: ``success``,
``status`` and ``message`` mean what they mean in :class:`scipy.optimize.OptimizeResult`
(whether the optimizer met its convergence test, a code, and a sentence), and
``to_dict``/``from_dict``/``save``/``load`` write and read strict JSON
(non-finite numbers as the strings ``"inf"``, ``"-inf"``, ``"nan"``).  Files are
written atomically.

Theorem 1 of the paper turns the stored pre-activations ``z_i = W x_eq,i + d_i`` into
everything else: ``D_i = sigmoid(z_i)``, ``x_eq,i = softplus(z_i)`` and
``d_i = z_i - W x_eq,i`` (:class:`TaskViews`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ._result_checks import (
    STATUS_MESSAGES,
    adapt_fields,
    check_adapt_result,
    check_fit_result,
    fit_fields,
)
from ._serialize import atomic_write_text, dumps, jsonable, read_json
from ._validation import check_index
from .activation import sigmoid, softplus
from .controller import NeuralController
from .discrete import DiscreteController
from .exceptions import ConvergenceWarning, InvalidInputError
from .iosys import NeuralIOSystem
from .loops import result_sign
from .objective import evaluate_cost
from .optimize import STOP_REASONS
from .targets import Target, to_statespace

__all__ = ["TaskViews", "FitResult", "AdaptResult", "FORMAT_VERSION", "STATUS_MESSAGES",
           "stop_status", "warn_unconverged"]

#: Version of the JSON formats written by :meth:`FitResult.save` and
#: :meth:`AdaptResult.save`.
FORMAT_VERSION = 1

#: The status of a run that did not converge, by why it stopped
#: (:data:`mtcontrol.optimize.STOP_REASONS`).
_NOT_CONVERGED = {"maxiter": 1, "stalled": 5, "pruned": 6}


def stop_status(converged, reason=None, nit=0, maxiter=None) -> tuple[int, str]:
    """``(status, message)`` of a result from the optimizer's verdict on its kept run.

    Parameters
    ----------
    converged : bool
        Whether the run met a convergence test.
    reason : str, optional
        Why it stopped (:attr:`mtcontrol.optimize.BatchResult.reason`); without it a
        run that did not converge counts as having reached ``maxiter``.
    nit : int
        Its accepted iterations.
    maxiter : int, optional
        The iteration budget (named in the message).

    Returns
    -------
    (int, str)
        A code of :data:`STATUS_MESSAGES` and a sentence that names the cause.
    """
    reason = str(reason) if reason is not None else None
    if converged:
        why = STOP_REASONS.get(reason, STATUS_MESSAGES[0].split(": ", 1)[1])
        return 0, f"converged after {nit} iterations: {why}"
    status = _NOT_CONVERGED.get(reason, 1)
    if status == 1:
        budget = f"maxiter = {maxiter}" if maxiter is not None else "maxiter"
        return 1, (f"not converged: {budget} reached ({nit} steps accepted) before the "
                   "convergence test was met; the result is the best point found, and a "
                   "larger maxiter may lower its cost")
    return status, f"{STATUS_MESSAGES[status]} (after {nit} iterations)"


def warn_unconverged(result, stacklevel: int = 3) -> None:
    """Issue a :class:`~mtcontrol.exceptions.ConvergenceWarning` with the result's
    message unless its ``status`` is 0 (the fits call it last, so that the warning
    points at their caller).

    Parameters
    ----------
    result : FitResult or AdaptResult
        A fit.
    stacklevel : int
        As for :func:`warnings.warn`, counted from the caller of this function.
    """
    if result.status != 0:
        warnings.warn(f"{type(result).__name__} status {result.status}: {result.message}",
                      ConvergenceWarning, stacklevel=stacklevel)

class TaskViews:
    """Gains, equilibria and biases derived from ``pre_activation`` by Theorem 1.

    For a class with attributes ``controller`` and ``pre_activation`` (``z``):
    ``D = sigmoid(z)``, ``x_eq = softplus(z)``, ``bias = z - W x_eq``.
    """

    @property
    def D(self) -> np.ndarray:
        """The gains ``D = sigmoid(z)``."""
        return sigmoid(self.pre_activation)

    @property
    def x_eq(self) -> np.ndarray:
        """The equilibria ``x_eq = softplus(z)``."""
        return softplus(self.pre_activation)

    @property
    def bias(self) -> np.ndarray:
        """The biases ``d = z - W x_eq``."""
        return self.controller.bias_for_pre_activation(self.pre_activation)[0]

    @property
    def N(self) -> int:
        """The controller order."""
        return self.controller.N


class _Persistent:
    """``save``/``load`` over ``to_dict``/``from_dict`` and a format name."""

    FORMAT = ""

    def to_dict(self) -> dict:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def save(self, path) -> Path:
        """Write :meth:`to_dict` as strict JSON, atomically (parents created).

        Parameters
        ----------
        path : str or os.PathLike
            The file.

        Returns
        -------
        pathlib.Path
            The file written.
        """
        return atomic_write_text(path, dumps(self.to_dict()))

    @classmethod
    def _check_header(cls, data) -> None:
        if not isinstance(data, dict) or data.get("format") != cls.FORMAT:
            if isinstance(data, dict):
                raise InvalidInputError(f"not an {cls.FORMAT} (format is "
                                        f"{data.get('format')!r})")
            hint = " (a targets file?)" if isinstance(data, list) else ""
            raise InvalidInputError(f"not an {cls.FORMAT} but a JSON "
                                    f"{type(data).__name__}{hint}")
        version = data.get("version")
        if type(version) is not int or version != FORMAT_VERSION:  # true == 1 in Python
            raise InvalidInputError(f"unsupported {cls.FORMAT} version {data.get('version')!r} "
                                    f"(this mtcontrol reads version {FORMAT_VERSION})")

    @classmethod
    def load(cls, path):
        """Read a result written by :meth:`save`; errors name the file and the field
        (see :meth:`from_dict` for what is checked).

        Parameters
        ----------
        path : str or os.PathLike
            The file.
        """
        data = read_json(path, cls.FORMAT.split(".")[-1])
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise InvalidInputError(f"{path}: {exc}") from None


@dataclass
class FitResult(TaskViews, _Persistent):
    """The outcome of :func:`mtcontrol.fit` (and of :func:`mtcontrol.fit_closed_loop`).

    Attributes
    ----------
    cost : float
        Weighted multi-task cost ``sum_i w_i ||Sigma_i^D - Sigma_i^L||^2``.
    task_costs : (M,) ndarray
        Unweighted per-task H2 errors (rounding below zero is clipped at 0).
    controller : NeuralController
        The fitted ``W``, ``B``, ``C``.
    pre_activation : (M, N) ndarray
        ``z_i = W x_eq,i + d_i``; ``D = sigmoid(z)``.
    targets : list of Target
    weights : (M,) ndarray
    z_max : float
        The bound on ``|z|`` the fit used (``inf`` for none).
    method : str
    seed : int or None
    success : bool
        Whether the optimizer met its convergence test (``status == 0``).  It says
        nothing of the fit's quality: the costs (and, for a closed-loop fit, the loop
        errors in ``info``) do.
    status : int
        0 converged, 1 ``maxiter`` reached, 2 no stabilizing start (closed-loop fit), 4
        no improvement over the trivial controller ``C = 0``, 5 the search stalled (no
        step decreased the cost), 6 stopped by successive halving; see
        :data:`STATUS_MESSAGES`.  A fit that ends with a status other than 0 issues a
        :class:`~mtcontrol.exceptions.ConvergenceWarning`.
    message : str
    nit : int
        Iterations of the kept run.
    seconds : float
        Wall time of the fit.
    history : list of float
        Best cost after each iteration.
    info : dict
        Method-specific diagnostics (budget, costs of every start, closed-loop figures).
    """

    FORMAT = "mtcontrol.FitResult"

    cost: float
    task_costs: np.ndarray
    controller: NeuralController
    pre_activation: np.ndarray
    targets: list
    weights: np.ndarray
    z_max: float
    method: str
    seed: int | None
    success: bool
    message: str
    nit: int
    seconds: float
    history: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    status: int = 0

    @property
    def M(self) -> int:
        """The number of tasks."""
        return len(self.targets)

    def linearized(self) -> list:
        """The linearizations ``(-I + D_i W, B, C)`` as ``control.StateSpace``."""
        c = self.controller
        return [to_statespace(Target(c.linearized_matrix(Di), c.B, c.C), f"linearized[{i}]")
                for i, Di in enumerate(self.D)]

    def rescaled(self, S) -> FitResult:
        """The equivalent controller in the coordinates scaled by a positive diagonal ``S``.

        ``(W, B, C) -> (S^-1 W S, S^-1 B, C S)``; the pre-activations ``z_i``, and with
        them ``D_i`` and ``x_eq,i``, are kept, and the biases follow from Theorem 1
        (``d_i = z_i - S^-1 W S x_eq,i``).  Since ``-I + D_i S^-1 W S =
        S^-1 (-I + D_i W) S``, every linearization, hence every cost and closed loop,
        is unchanged; the nonlinear network is not: an input moves the
        pre-activations ``S^-1`` times as far, so a scalar ``S = s`` multiplies every
        loop's linear range (:func:`mtcontrol.linear_range`) by exactly ``s``, and the
        readout ``C S`` by ``s`` too.

        Parameters
        ----------
        S : float or (N,) array_like
            Positive scale, one for all neurons or one per neuron.

        Returns
        -------
        FitResult
            A copy with the new controller; ``info["realization_scale"]`` holds the
            per-neuron scale accumulated over successive rescalings.

        Examples
        --------
        >>> import numpy as np
        >>> from mtcontrol import fit, random_targets
        >>> r = fit(random_targets(2, 2, seed=0), 2, seed=0, restarts=2, maxiter=50)
        >>> r10 = r.rescaled(10.0)
        >>> bool(np.allclose(r10.controller.C, 10 * r.controller.C))
        True
        """
        s = np.asarray(S, dtype=float)
        if s.ndim == 0:
            s = np.full(self.N, float(s))
        if s.shape != (self.N,) or not np.all(np.isfinite(s)) or np.any(s <= 0):
            raise InvalidInputError(f"S must be a positive finite scalar or {self.N} of them, "
                                    f"got {np.asarray(S).tolist()!r}")
        c = self.controller
        controller = NeuralController(c.W * s[None, :] / s[:, None], c.B / s[:, None],
                                      c.C * s[None, :])
        info = dict(self.info)
        info["realization_scale"] = (np.asarray(info.get("realization_scale", 1.0)) * s).tolist()
        return replace(self, controller=controller, pre_activation=self.pre_activation.copy(),
                       history=list(self.history), info=info)

    def to_nlsys(self, task=0, *, inputs=None, outputs=None, states=None, name=None,
                 sign=None) -> NeuralIOSystem:
        """The fitted network as a ``control.NonlinearIOSystem`` whose task is a parameter.

        The state is the network's absolute state (start at ``x_eq[task]``), the input
        the plant output ``y`` and the output the command ``u = sign (C x - C x_eq,j)``
        of the active task ``j``: ``x' = -x + Phi(W x + d_j) + B y``.  The parameter
        ``task`` selects ``j``, bias and command offset together, wherever
        python-control passes parameters (``input_output_response``, ``linearize``, an
        interconnection that contains the system); a change of ``task`` with the state
        kept is the paper's bias-only switch (mechanism ``"bias"`` of
        :func:`mtcontrol.simulate_switching`).  The exact Jacobian and linearization
        are :class:`~mtcontrol.iosys.NeuralIOSystem`'s.

        Parameters
        ----------
        task : int
            The default task (``params={"task": task}``).
        inputs, outputs, states : list of str, optional
            Signal names (default ``y[i]``, ``u[i]``, ``x[i]``, so that a plant made by
            ``control.ss`` -- inputs ``u[i]``, outputs ``y[i]`` -- connects by name).
        name : str, optional
            The system's name (default ``"neural"``).
        sign : {1, -1}, optional
            The loop convention (default: the one the fit recorded,
            :func:`mtcontrol.loops.result_sign`); the output is the plant input in
            either, so the loop is ``control.feedback(plant, nl, sign=+1)``.

        Returns
        -------
        NeuralIOSystem

        Examples
        --------
        A network for two plants, in closed loop with python-control; after 5 s the
        plant and the task change (``params``), with the network's deviation from
        its equilibrium carried over (mechanism ``"transfer"``):

        >>> import control
        >>> import numpy as np
        >>> import mtcontrol
        >>> plants = mtcontrol.benchmark_plants()
        >>> K = mtcontrol.benchmark_controllers(plants)
        >>> names = ["pendulum", "pendulum_friction"]
        >>> r = mtcontrol.fit_closed_loop([K[n] for n in names],
        ...                               [plants[n] for n in names], 2,
        ...                               restarts=2, maxiter=40,
        ...                               open_loop_maxiter=40)
        >>> nl = r.to_nlsys()             # input y[0], output u[0], states x[i]
        >>> loops = [control.interconnect([control.ss(plants[n], name="plant"), nl],
        ...                               inplist=[], outlist=["y[0]"])
        ...          for n in names]      # connected by signal name
        >>> kick = 1e-3 * np.ravel(plants["pendulum"].B)
        >>> x0 = np.concatenate([kick, r.x_eq[0]])
        >>> T = np.linspace(0, 5, 501)
        >>> first = control.input_output_response(
        ...     loops[0], T, 0, x0, params={"task": 0}, solve_ivp_method="Radau")
        >>> x1 = first.states[:, -1] + np.concatenate([kick, r.x_eq[1] - r.x_eq[0]])
        >>> second = control.input_output_response(
        ...     loops[1], T + 5, 0, x1, params={"task": 1}, solve_ivp_method="Radau")
        >>> bool(np.max(np.abs(second.outputs)) < 2 * np.max(np.abs(first.outputs)))
        True
        """

        task = check_index("task", task, self.M, "tasks")
        return NeuralIOSystem(self.controller, self.bias, self.x_eq, params={"task": task},
                              name=name, inputs=inputs, outputs=outputs, states=states,
                              sign=result_sign(self, sign))

    def discretize(self, dt, *, dtype=np.float32):
        """The network as a sampled controller that holds its absolute state in ``dtype``
        (:class:`~mtcontrol.discrete.DiscreteController`: RK4 steps with the input held,
        the command offset calibrated on the equilibrium the discrete network holds).

        Parameters
        ----------
        dt : float
            Sample time.
        dtype : {numpy.float32, numpy.float64, numpy.float16}
            State and arithmetic.

        Returns
        -------
        DiscreteController

        Examples
        --------
        >>> import numpy as np
        >>> from mtcontrol import fit, random_targets
        >>> r = fit(random_targets(2, 2, seed=0), 2, seed=0, restarts=2, maxiter=50)
        >>> net = r.discretize(1e-3, dtype=np.float32)
        >>> x = net.step(net.x_eq[0], [0.0], task=0)
        >>> x.dtype == np.float32 and bool(np.all(net.command(x, 0) == 0))
        True
        """
        c = self.controller
        return DiscreteController(c.W, c.B, c.C, self.bias, self.x_eq, dt, dtype)

    @classmethod
    def from_objective(cls, objective, theta, *, method, seed, converged, nit, history,
                       start_time, info=None, reason=None) -> FitResult:
        """The result at the parameter vector ``theta`` of a
        :class:`~mtcontrol.multitask_objective.MultiTaskObjective`.

        Parameters
        ----------
        objective : MultiTaskObjective
            The objective that was minimized.
        theta : (P,) ndarray
            The parameter vector kept.
        method : str
            Name of the fit method.
        seed : int or None
            Seed of the fit.
        converged : bool
            Whether the optimizer met its convergence test.
        nit : int
            Iterations of the kept run.
        history : sequence of float
            Best cost after each iteration.
        start_time : float
            ``time.perf_counter()`` when the fit started.
        info : dict, optional
            Method-specific diagnostics (its ``maxiter`` is named in the message).
        reason : str, optional
            Why the kept run stopped (:attr:`mtcontrol.optimize.BatchResult.reason`).

        Returns
        -------
        FitResult
        """
        W, B, C, z = objective.unpack(theta)
        # Reported costs come from the accurate path (mtcontrol.h2.h2_error), never from
        # the optimizer's fast one; there an error is negative only within its error
        # estimate of zero (a target the controller matches exactly), and is 0.
        ev = evaluate_cost(W, B, C, sigmoid(z), objective.targets, weights=objective.weights)
        task = np.maximum(ev.task_costs, 0.0)
        cost = float(objective.weights @ task)
        status, message = stop_status(converged, reason, nit, (info or {}).get("maxiter"))
        trivial = float(objective.weights @ [t.h2_squared for t in objective.targets])
        if method != "closed-loop" and not cost < trivial * (1 - 1e-9):
            # C = 0 is a stationary point, so a run can pass the convergence test there
            # (a target with a pole at -1e-12 did, after one iteration): say what it is.
            status, converged = 4, False
            message = f"{STATUS_MESSAGES[4]} (cost {trivial:.6g})"
        return cls(
            cost=float(cost), task_costs=np.asarray(task), controller=NeuralController(W, B, C),
            pre_activation=np.asarray(z),
            targets=[Target(t.A, t.B, t.C) for t in objective.targets],
            weights=objective.weights, z_max=objective.z_max, method=method, seed=seed,
            success=bool(converged), status=status, message=message, nit=int(nit),
            seconds=time.perf_counter() - start_time, history=list(history), info=info or {})

    def __repr__(self) -> str:
        return (f"FitResult(cost={self.cost:.6g}, M={self.M}, N={self.N}, method={self.method!r}, "
                f"success={self.success}, nit={self.nit}, seconds={self.seconds:.2f})")

    def to_dict(self) -> dict:
        """The JSON-ready form written by :meth:`save`.

        Keys: ``format`` (``"mtcontrol.FitResult"``), ``version``, ``cost``,
        ``task_costs``, ``W``, ``B``, ``C``, the pre-activations ``pre_activation``
        (``M`` x ``N``), the derived ``bias`` and ``x_eq``, ``targets`` as ``{A, B, C}``
        objects, ``weights``, ``z_max``, ``method``, ``seed``, ``success``, ``status``,
        ``message``, ``nit``, ``seconds``, ``history`` and ``info``.
        """
        c = self.controller
        return jsonable({
            "format": self.FORMAT, "version": FORMAT_VERSION,
            "cost": float(self.cost), "task_costs": np.asarray(self.task_costs, dtype=float),
            "W": c.W, "B": c.B, "C": c.C,
            "pre_activation": self.pre_activation, "bias": self.bias, "x_eq": self.x_eq,
            "targets": [{"A": t.A, "B": t.B, "C": t.C} for t in self.targets],
            "weights": np.asarray(self.weights, dtype=float), "z_max": float(self.z_max),
            "method": self.method, "seed": self.seed, "success": bool(self.success),
            "status": int(self.status), "message": self.message, "nit": int(self.nit),
            "seconds": float(self.seconds), "history": [float(h) for h in self.history],
            "info": self.info,
        })

    @classmethod
    def from_dict(cls, data: dict) -> FitResult:
        """The inverse of :meth:`to_dict`, trusting nothing.

        Every field is checked for presence, type and shape, then for consistency: every
        linearization must be Hurwitz and ``cost`` and ``task_costs`` must be what the
        stored controller gives (recomputed); errors name the field.

        Parameters
        ----------
        data : dict
            As :meth:`to_dict` writes it.

        Returns
        -------
        FitResult
        """
        cls._check_header(data)
        fields = fit_fields(data)
        result = cls(controller=NeuralController(fields.pop("W"), fields.pop("B"),
                                                 fields.pop("C")), **fields)
        check_fit_result(result)
        return result


@dataclass
class AdaptResult(TaskViews, _Persistent):
    """The outcome of :func:`mtcontrol.adapt`.

    Attributes
    ----------
    controller : NeuralController
        The controller that was adapted -- the very object of the input result: ``W``,
        ``B`` and ``C`` are not touched.
    target : Target
        The new task.
    pre_activation : (N,) ndarray
        The fitted ``z``; ``D = sigmoid(z)``, ``x_eq = softplus(z)``, ``bias = z - W x_eq``.
    h2_error : float
        ``||Sigma^D - Sigma^L||_H2^2`` at the fitted bias (rounding below zero is
        clipped at 0).
    trivial : float
        ``||Sigma^D||_H2^2``, the error of a zero controller.  The fixed ``C`` does not
        allow a zero output, so beating it is not automatic.
    z_max : float
    success : bool
        Whether the kept run met its convergence test.
    status : int
        0 converged, 1 ``maxiter`` reached, 3 no feasible start, 5 the search stalled, 6
        stopped by successive halving (:data:`STATUS_MESSAGES`).
    message : str
    nit : int
    seconds : float
    info : dict
    """

    FORMAT = "mtcontrol.AdaptResult"

    controller: NeuralController
    target: Target
    pre_activation: np.ndarray
    h2_error: float
    trivial: float
    z_max: float
    success: bool
    message: str
    nit: int
    seconds: float
    info: dict = field(default_factory=dict)
    status: int = 0

    @property
    def beats_trivial(self) -> bool:
        """Whether the error is below that of a zero controller (``trivial``)."""
        return bool(self.h2_error < self.trivial)

    @property
    def relative_error(self) -> float:
        """``h2_error / trivial``."""
        return self.h2_error / self.trivial if self.trivial > 0 else math.inf

    def __repr__(self) -> str:
        return (f"AdaptResult(h2_error={self.h2_error:.6g}, trivial={self.trivial:.6g}, "
                f"N={self.N}, success={self.success})")

    def to_dict(self) -> dict:
        """JSON-ready form (format ``mtcontrol.AdaptResult``): the fitted ``pre_activation``
        with ``D``, ``bias`` and ``x_eq``, the errors, the ``target`` and the fixed
        ``W``, ``B``, ``C``, and the optimizer's ``success``, ``status``, ``message``."""
        t = self.target
        return jsonable({
            "format": self.FORMAT, "version": FORMAT_VERSION,
            "h2_error": float(self.h2_error), "trivial": float(self.trivial),
            "pre_activation": self.pre_activation, "D": self.D, "bias": self.bias,
            "x_eq": self.x_eq, "target": {"A": t.A, "B": t.B, "C": t.C},
            "W": self.controller.W, "B": self.controller.B, "C": self.controller.C,
            "z_max": float(self.z_max), "success": bool(self.success),
            "status": int(self.status), "message": self.message, "nit": int(self.nit),
            "seconds": float(self.seconds), "info": self.info,
        })

    @classmethod
    def from_dict(cls, data: dict) -> AdaptResult:
        """The inverse of :meth:`to_dict`, trusting nothing: fields are checked as in
        :meth:`FitResult.from_dict` and ``h2_error`` and ``trivial`` are recomputed.

        Parameters
        ----------
        data : dict
            As :meth:`to_dict` writes it.

        Returns
        -------
        AdaptResult
        """
        cls._check_header(data)
        fields = adapt_fields(data)
        result = cls(controller=NeuralController(fields.pop("W"), fields.pop("B"),
                                                 fields.pop("C")), **fields)
        check_adapt_result(result)
        return result

