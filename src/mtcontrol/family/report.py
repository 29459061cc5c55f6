"""A dense-sweep check of a family fit against the gain-scheduling baselines.

:func:`family_report` judges, at every parameter of a sweep, the loop of the member
``plant_of(theta)`` with three controllers against the loop with that member's own
design ``controller_of(theta)`` (default: its LQG design):

``network``
    the fitted network at the scheduled pre-activation ``z(theta)``
    (:meth:`mtcontrol.FamilyResult.at`);
``nearest``
    the design of the nearest training member, used as is;
``interpolated``
    the gain-scheduling baseline: the state-space matrices of the designs of the two
    training members that bracket ``theta`` interpolated linearly, entry by entry
    (:func:`mtcontrol.family.design.interpolated_design`; only where the two designs
    have the same order --
    the LQG designs of a family are in its plants' coordinates, so their entries
    interpolate meaningfully).

Each gets its stability (the loop's largest pole real part) and its squared relative
loop error ``||T_own - T||_H2^2 / ||T_own||_H2^2`` on the accurate path
(:func:`mtcontrol.h2.h2_error`; ``inf`` for an unstable loop).
"""

from __future__ import annotations

import numpy as np

from ..activation import sigmoid
from ..exceptions import InvalidInputError
from ..h2 import gramian
from ..lti import hurwitz
from ..model.feedback import as_controller, loop_matrices
from .design import family_members, interpolated_design, loop_comparison
from .result import FamilyResult

__all__ = ["METHODS", "family_report"]

#: The controllers :func:`family_report` judges, in its order.
METHODS = ("network", "nearest", "interpolated")


def _summary(rows):
    errors = np.array([r["relative_error"] for r in rows], dtype=float)
    known = errors[~np.isnan(errors)]
    return {"points": len(rows), "stable": int(sum(bool(r["stable"]) for r in rows)),
            "median": float(np.median(known)) if known.size else np.nan,
            "worst": float(np.max(known)) if known.size else np.nan}


def family_report(result: FamilyResult, plant_of, thetas, *, controller_of=None) -> dict:
    """Judge a family fit on a dense sweep against gain scheduling.

    Stability and loop error of the scheduled network and of the gain-scheduling
    baselines at every parameter of a sweep (module docstring).

    Parameters
    ----------
    result : FamilyResult
        A family fit.
    plant_of : callable
        ``plant_of(theta)``: the family member (as for :func:`mtcontrol.fit_family`).
    thetas : sequence of float
        The parameters of the sweep.
    controller_of : callable, optional
        ``controller_of(theta)``: the member's own design, the reference of every error
        (default its LQG design, :func:`mtcontrol.lqg_controller`).  The baselines use
        the designs the fit stored for its training members.

    Returns
    -------
    dict
        ``theta`` (the sweep), and for each of :data:`METHODS` a dict of lists
        ``stable``, ``relative_error`` and ``abscissa`` (``interpolated``: ``nan`` where
        the bracketing designs' orders differ), and ``summary``: per method the number
        of ``points``, the ``stable`` count and the ``median`` and ``worst`` relative
        error (over the points where it is defined).  ``desired_abscissa`` is the own
        design's loop's (an own loop that is not stable makes every error ``nan``).
    """
    if not isinstance(result, FamilyResult):
        raise InvalidInputError(f"result must be a FamilyResult, got "
                                f"{type(result).__name__}")
    try:
        sweep = np.asarray(thetas, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError("thetas must be a sequence of numbers") from None
    if not sweep.size or not np.all(np.isfinite(sweep)):
        raise InvalidInputError("thetas must be a nonempty sequence of finite numbers")
    plants, designs = family_members(plant_of, sweep, controller_of)
    c = result.controller
    rows = {name: [] for name in METHODS}
    desired_alpha = []
    z = result.pre_activations(sweep)
    for theta, P, K, z_t in zip(sweep, plants, designs, z):
        own = as_controller(K)
        A_d, B_d, C_d = loop_matrices(P, *own)
        alpha_d = float(np.linalg.eigvals(A_d).real.max())
        desired_alpha.append(alpha_d)
        desired = gramian(A_d, B_d, C_d) if hurwitz(alpha_d) else None
        nearest = int(np.argmin(np.abs(result.thetas - theta)))
        network = (c.linearized_matrix(sigmoid(z_t)), c.B, c.C)
        candidates = {"network": network, "nearest": as_controller(result.targets[nearest]),
                      "interpolated": interpolated_design(result.thetas, result.targets,
                                                          theta)}
        for name, controller in candidates.items():
            if controller is None:
                rows[name].append({"stable": False, "relative_error": np.nan,
                                   "abscissa": np.nan})
                continue
            if desired is None:
                A = loop_matrices(P, *controller)[0]
                error, alpha = np.nan, float(np.linalg.eigvals(A).real.max())
            else:
                error, alpha = loop_comparison(P, desired, controller)
            rows[name].append({"stable": bool(hurwitz(alpha)), "relative_error": float(error),
                               "abscissa": alpha})
    report = {"theta": sweep.tolist(), "desired_abscissa": desired_alpha}
    for name, items in rows.items():
        report[name] = {key: [r[key] for r in items]
                        for key in ("stable", "relative_error", "abscissa")}
    report["summary"] = {name: _summary(items) for name, items in rows.items()}
    return report
