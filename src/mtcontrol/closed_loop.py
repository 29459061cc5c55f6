"""Deprecated: the contents of this module moved in mtcontrol 0.2.

Loops are in :mod:`mtcontrol.loops`, simulations in :mod:`mtcontrol.simulation`, the
closed-loop objective in :mod:`mtcontrol.closed_loop_objective` and the closed-loop fit
in :mod:`mtcontrol.closed_loop_fit`.  The old names still work for one release, with a
``DeprecationWarning``.
"""

from __future__ import annotations

from ._deprecation import forward

__all__: list = []

#: Former names of this module and their new homes.
MOVED = {
    "Plant": "targets.Plant", "as_plants": "loops.as_plants",
    "feedback_loop": "loops.feedback_loop", "neural_loop": "loops.neural_loop",
    "loops": "loops.loops", "loop_errors": "loops.loop_errors",
    "as_target_any": "loops.as_controller", "loop_poles": "lti.poles",
    "spectral_abscissa": "lti.spectral_abscissa", "impulse_response": "lti.impulse_response",
    "nonlinear_impulse_response": "simulation.nonlinear_impulse_response",
    "pre_activation_peak": "simulation.pre_activation_peak",
    "SwitchingRun": "simulation.SwitchingRun",
    "simulate_switching": "simulation.simulate_segments",
    "ClosedLoopObjective": "closed_loop_objective.ClosedLoopObjective",
    "fit_closed_loop": "closed_loop_fit.fit_closed_loop",
    "closed_loop_info": "closed_loop_fit.closed_loop_info",
}


def __getattr__(name):
    if name in MOVED:
        return forward(f"mtcontrol.closed_loop.{name}", MOVED[name])
    raise AttributeError(f"module 'mtcontrol.closed_loop' has no attribute {name!r}")
