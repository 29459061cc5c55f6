"""The result of a family fit: one network and a bias schedule, and its JSON.

:class:`FamilyResult` (from :func:`mtcontrol.fit_family`) holds the shared ``W``,
``B``, ``C``, the schedule's coefficients (:mod:`mtcontrol.family.objective`) and the
training members it was fitted to; :meth:`FamilyResult.at` gives the controller of any
member, a :class:`FamilyMember`: the pre-activation ``z(theta)`` and, by Theorem 1, the
gains, the equilibrium, the bias and the command offset.  ``save``/``load`` write and
read strict JSON like :class:`~mtcontrol.fitting.results.FitResult`'s, checked on load against
the mathematics (the training loops' errors recomputed, the collocation loops stable).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import control
import numpy as np

from .._serialize import jsonable
from ..exceptions import InvalidInputError
from ..fitting.results import (
    FORMAT_VERSION,
    FitResult,
    PersistentResult,
    TaskViews,
    costs_close,
    family_fields,
)
from ..lti import hurwitz
from ..model.controller import NeuralController
from ..model.targets import Target, to_statespace
from ..objective.batched import MultiTaskObjective
from ..objective.closed_loop import ClosedLoopObjective
from ..objective.coordinates import NetworkCoordinates
from .objective import CollocationLoops, Schedule

__all__ = ["FamilyResult", "FamilyMember"]


@dataclass(frozen=True)
class FamilyMember(TaskViews):
    """The controller of one family member.

    The shared network at the scheduled
    pre-activation.

    With ``z = z(theta)``: the gains ``D = sigmoid(z)``, the equilibrium
    ``x_eq = softplus(z)`` and the bias ``d = z - W x_eq`` (Theorem 1, :class:`TaskViews`);
    the network runs with bias ``d`` and command ``u = C x - offset``, ``offset = C x_eq``.

    Attributes
    ----------
    theta : float
        The family parameter.
    controller : NeuralController
        The shared ``W``, ``B``, ``C``.
    pre_activation : (N,) ndarray
        ``z(theta)``.
    """

    theta: float
    controller: NeuralController
    pre_activation: np.ndarray

    @property
    def offset(self) -> np.ndarray:
        """The command offset ``C x_eq``: the network's output at rest."""
        return self.controller.C @ self.x_eq

    def linearized(self, name=None) -> control.StateSpace:
        """The linearization ``(-I + D W, B, C)`` as a ``control.StateSpace``.

        Parameters
        ----------
        name : str, optional
            Name of the returned system.
        """
        c = self.controller
        return to_statespace(Target(c.linearized_matrix(self.D), c.B, c.C),
                             name or "linearized")

    def to_nlsys(self, name=None) -> control.NonlinearIOSystem:
        """The network with this member's bias as a NonlinearIOSystem.

        The network with this member's bias as a ``control.NonlinearIOSystem``
        (output ``C x - C x_eq``; :meth:`mtcontrol.NeuralController.to_nlsys`).

        Parameters
        ----------
        name : str, optional
            Name of the returned system.
        """
        return self.controller.to_nlsys(self.bias, self.x_eq, name=name)


@dataclass
class FamilyResult(PersistentResult):
    """The outcome of :func:`fit_family`.

    Attributes
    ----------
    controller : NeuralController
        The shared ``W``, ``B``, ``C`` (in the balanced gauge).
    schedule : Schedule
        The schedule's kind and range.
    coefficients : (size, N) ndarray
        The schedule's coefficients of ``zeta`` (:mod:`mtcontrol.family.objective`).
    z_max : float
        The bound on the pre-activations.
    thetas : (M,) ndarray
        The training members' parameters.
    targets : list of Target
        Their designs.
    plants : list of Plant
        Their plants.
    weights : (M,) ndarray
        The weights of the training loops.
    loop_errors : (M,) ndarray
        The training loops' squared H2 errors (accurate path; ``inf`` where unstable).
    collocation : (J,) ndarray
        The collocation parameters.
    collocation_plants : list of Plant
        The plants there.
    seed : int or None
        Seed of the fit.
    success : bool
        Whether the kept run met its convergence test.
    message : str
        What happened.
    nit : int
        Iterations of the kept run.
    seconds : float
        Wall time of the fit.
    history : list of float
        Best cost after each iteration of the last stage.
    info : dict
        Diagnostics (budget, starts, verified costs, the check grid's pole real parts).
    status : int
        0 converged, 1 not converged, 2 no stabilizing start (:data:`STATUS_MESSAGES`).
    """

    FORMAT = "mtcontrol.FamilyResult"

    controller: NeuralController
    schedule: Schedule
    coefficients: np.ndarray
    z_max: float
    thetas: np.ndarray
    targets: list
    plants: list
    weights: np.ndarray
    loop_errors: np.ndarray
    collocation: np.ndarray
    collocation_plants: list
    seed: int | None
    success: bool
    message: str
    nit: int
    seconds: float
    history: list = field(default_factory=list)
    info: dict = field(default_factory=dict)
    status: int = 0

    @property
    def N(self) -> int:
        """The controller order."""
        return self.controller.N

    @property
    def M(self) -> int:
        """The number of training members."""
        return len(self.thetas)

    def __repr__(self) -> str:
        return (f"FamilyResult(schedule={self.schedule.kind!r}, M={self.M}, N={self.N}, "
                f"closed_loop_cost={float(self.weights @ self.loop_errors):.6g}, "
                f"success={self.success}, seconds={self.seconds:.2f})")

    def _objective(self) -> ClosedLoopObjective:
        return ClosedLoopObjective(self.targets, self.plants, self.N, weights=self.weights,
                                   z_max=self.z_max)

    def pre_activations(self, thetas) -> np.ndarray:
        """The scheduled pre-activations ``z(theta)`` at ``thetas``: (K, N).

        Parameters
        ----------
        thetas : float or (K,) array_like
            Family parameters (outside the fitted range the schedule extrapolates).

        Returns
        -------
        (K, N) ndarray
        """
        t = np.atleast_1d(np.asarray(thetas, dtype=float))
        if t.ndim != 1 or not np.all(np.isfinite(t)):
            raise InvalidInputError("thetas must be finite numbers")
        zeta = self.schedule.basis(t) @ self.coefficients
        c = self.controller
        return NetworkCoordinates(self.N, c.m, c.p, 1, z_max=self.z_max).z_from_zeta(zeta)

    def at(self, theta) -> FamilyMember:
        """The controller of the member ``theta``.

        Parameters
        ----------
        theta : float
            The family parameter.

        Returns
        -------
        FamilyMember
        """
        theta = float(theta)
        return FamilyMember(theta, self.controller, self.pre_activations(theta)[0])

    def recomputed_loop_errors(self):
        """The training loops' errors on the accurate path.

        The training loops' squared errors on the accurate path and their error
        estimates, (M,) arrays (``inf`` where a loop is unstable).
        """
        objective = self._objective()
        c = self.controller
        theta = objective.pack(c.W, c.B, c.C, self.pre_activations(self.thetas))
        return objective.accurate_errors(theta)

    @property
    def relative_loop_errors(self) -> np.ndarray:
        """``loop_errors`` over the desired loops' squared norms."""
        return np.asarray(self.loop_errors) / self._objective().desired_h2_squared

    def collocation_abscissae(self) -> np.ndarray:
        """The largest pole real part of every collocation loop, (J,)."""
        if not len(self.collocation):
            return np.zeros(0)
        c = self.controller
        loops = CollocationLoops(self.collocation_plants, self.schedule.basis(self.collocation),
                                 self.N, c.m, c.p)
        z = self.pre_activations(self.collocation)
        return loops.abscissae(c.W[None], c.B[None], c.C[None], z[None])[0]

    def as_fit_result(self) -> FitResult:
        """The training members as a FitResult.

        The training members as a :class:`~mtcontrol.fitting.results.FitResult` (``method``
        ``"closed-loop"``, the schedule in ``info["family"]``), for the tools that take
        one (:func:`mtcontrol.loop_errors`, :func:`mtcontrol.linear_range`,
        :func:`mtcontrol.simulate_switching`).
        """
        record = MultiTaskObjective(self.targets, self.N, weights="relative", z_max=self.z_max)
        c = self.controller
        theta = record.pack(c.W, c.B, c.C, self.pre_activations(self.thetas))
        return FitResult.from_objective(
            record, theta, method="closed-loop", seed=self.seed, converged=self.success,
            nit=self.nit, history=self.history, start_time=time.perf_counter(),
            info={"family": {"schedule": self.schedule.kind, "thetas": self.thetas.tolist()}})

    # -- persistence ---------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The JSON-ready form written by :meth:`save`.

        The JSON-ready form written by :meth:`save` (format ``"mtcontrol.FamilyResult"``):
        ``W``, ``B``, ``C``, ``schedule`` (``kind``, ``lo``, ``hi``), ``coefficients``,
        ``z_max``, the training ``thetas`` with their ``targets``, ``plants``, ``weights``
        and ``loop_errors``, the ``collocation`` parameters and ``collocation_plants``,
        the pre-activations at the training members (``pre_activation``, derived), and
        ``seed``, ``success``, ``status``, ``message``, ``nit``, ``seconds``,
        ``history``, ``info``.
        """
        c = self.controller
        systems = lambda items: [{"A": t.A, "B": t.B, "C": t.C} for t in items]  # noqa: E731
        return jsonable({
            "format": self.FORMAT, "version": FORMAT_VERSION,
            "W": c.W, "B": c.B, "C": c.C,
            "schedule": {"kind": self.schedule.kind, "lo": self.schedule.lo,
                         "hi": self.schedule.hi},
            "coefficients": self.coefficients, "z_max": float(self.z_max),
            "thetas": self.thetas, "targets": systems(self.targets),
            "plants": systems(self.plants), "weights": self.weights,
            "loop_errors": np.asarray(self.loop_errors, dtype=float),
            "pre_activation": self.pre_activations(self.thetas),
            "collocation": np.asarray(self.collocation, dtype=float),
            "collocation_plants": systems(self.collocation_plants),
            "seed": self.seed, "success": bool(self.success), "status": int(self.status),
            "message": self.message, "nit": int(self.nit), "seconds": float(self.seconds),
            "history": [float(h) for h in self.history], "info": self.info,
        })

    @classmethod
    def from_dict(cls, data) -> FamilyResult:
        """The inverse of :meth:`to_dict`, trusting nothing.

        Every field is checked for
        presence, type and shape, then the training loops' errors are recomputed from the
        stored network and schedule and must match ``loop_errors``, and (unless
        ``status`` is 2) every collocation loop must be stable; errors name the field.

        Parameters
        ----------
        data : dict
            As :meth:`to_dict` writes it.

        Returns
        -------
        FamilyResult
        """
        cls._check_header(data)
        fields = family_fields(data)
        spec = fields.pop("schedule")
        try:
            sched = Schedule(spec["kind"], spec["lo"], spec["hi"])
        except InvalidInputError as exc:
            raise InvalidInputError(f"field 'schedule': {exc}") from None
        N = fields["W"].shape[0]
        if fields["coefficients"].shape != (sched.size, N):
            raise InvalidInputError(f"field 'coefficients' has shape "
                                    f"{fields['coefficients'].shape}, expected "
                                    f"{(sched.size, N)} for the {sched.kind} schedule")
        result = cls._from_fields(fields, schedule=sched)
        _check_consistent(result)
        return result


def _check_consistent(result: FamilyResult) -> None:
    """The checks of :meth:`FamilyResult.from_dict` against the mathematics."""
    errors, accuracy = result.recomputed_loop_errors()
    for i, (stored, computed, acc) in enumerate(zip(result.loop_errors, errors, accuracy)):
        if np.isinf(stored) or np.isinf(computed):
            ok = np.isinf(stored) and np.isinf(computed)
        else:
            ok = costs_close(stored, computed, acc)
        if not ok:
            raise InvalidInputError(
                f"field 'loop_errors'[{i}] = {float(stored):.10g} does not match the loop "
                f"error of the stored network and schedule ({float(computed):.10g})")
    if result.status == 2:
        return
    alpha = result.collocation_abscissae()
    bad = np.flatnonzero(~hurwitz(alpha))
    if bad.size:
        j = int(bad[0])
        raise InvalidInputError(
            f"field 'collocation'[{j}]: the loop at theta = {result.collocation[j]:g} is "
            f"unstable (largest pole real part {alpha[j]:.6g}) but status is "
            f"{result.status}")
