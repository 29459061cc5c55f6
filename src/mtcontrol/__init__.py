"""mtcontrol: controllable neural architectures for multi-task control.

One nonlinear softplus recurrent controller ``x' = -x + Phi(W x + d) + B u``,
``y = C x`` with a fixed connectivity ``W`` serves many linear control tasks; only its
bias ``d`` changes between them (Casti, Baggio, Zampieri, Pasqualetti, "Controllable
Neural Architectures for Multi-Task Control", arXiv 2501.19059).

The names below are the public interface.  Each lives in a module of a folder that is a
chapter of the user guide: :mod:`mtcontrol.model` (targets, the network, its loops),
:mod:`mtcontrol.objective`, :mod:`mtcontrol.optimize`, :mod:`mtcontrol.fitting`,
:mod:`mtcontrol.family`, :mod:`mtcontrol.bounds`, :mod:`mtcontrol.nonlinear`,
:mod:`mtcontrol.sweeps` and :mod:`mtcontrol.paper`, on the ground utilities at the top
(:mod:`mtcontrol.exceptions`, :mod:`mtcontrol.activation`, :mod:`mtcontrol.lti`,
:mod:`mtcontrol.h2`).

``import mtcontrol`` itself imports nothing heavy: the first use of a public name
imports them all (NumPy, SciPy, python-control with them), so that ``mtcontrol
--version`` and tools that only read ``mtcontrol.__version__`` start at once.
"""

import importlib

from ._version import __version__ as __version__

__all__ = [
    # the controller
    "NeuralController", "EquilibriumInfo",
    # targets, plants and their files
    "Target", "Plant", "as_target", "as_targets", "as_plant", "random_targets",
    "h2_norm_squared", "to_statespace", "load_targets", "save_targets",
    # the objective (paper eq. 5, Theorem 2)
    "cost_and_gradient", "evaluate_cost", "CostEvaluation", "task_costs",
    # fitting and its results
    "fit", "fit_closed_loop", "adapt", "FitResult", "AdaptResult",
    # one network for a plant family
    "fit_family", "FamilyResult", "FamilyMember", "family_report", "simulate_family",
    "FamilyRun",
    # bounds (Theorems 3-5)
    "upper_bound", "trivial_bound", "impulse_lower_bound", "impulse_peak_error",
    "scalar_l1_lower_bound", "l1_error",
    # plants, loops and simulation
    "benchmark_plants", "benchmark_controllers", "lqg_controller", "feedback_loop",
    "neural_loop", "loops", "loop_errors", "spectral_abscissa",
    "nonlinear_impulse_response", "simulate_switching", "run_demo",
    # the network as a nonlinear controller
    "linear_range", "LinearRange", "realize", "transition_risks", "tracking",
    # activation functions
    "softplus", "sigmoid", "logit", "softplus_inverse",
    # errors and warnings
    "MtcontrolError", "InvalidInputError", "NotHurwitzError", "EquilibriumError",
    "ConvergenceWarning", "UnsafeSwitchWarning",
]

#: The module that defines each public name (imported on first use).
_HOMES = {
    "activation": ("logit", "sigmoid", "softplus", "softplus_inverse"),
    "exceptions": (
        "ConvergenceWarning", "EquilibriumError", "InvalidInputError", "MtcontrolError",
        "NotHurwitzError", "UnsafeSwitchWarning",
    ),
    "lti": ("spectral_abscissa",),
    "model.controller": ("EquilibriumInfo", "NeuralController"),
    "model.feedback": ("feedback_loop", "loop_errors", "loops", "neural_loop"),
    "model.io": ("load_targets", "save_targets"),
    "model.lqg": ("lqg_controller",),
    "model.targets": (
        "Plant", "Target", "as_plant", "as_target", "as_targets", "h2_norm_squared",
        "random_targets", "to_statespace",
    ),
    "objective.reference": ("cost_and_gradient", "evaluate_cost", "task_costs"),
    "objective.terms": ("CostEvaluation",),
    "bounds.impulse": ("impulse_lower_bound", "impulse_peak_error"),
    "bounds.l1": ("l1_error", "scalar_l1_lower_bound"),
    "bounds.upper": ("trivial_bound", "upper_bound"),
    "fitting.adaptation": ("adapt",),
    "fitting.closed_loop": ("fit_closed_loop",),
    "fitting.dispatch": ("fit",),
    "fitting.results": ("AdaptResult", "FitResult"),
    "family.design": ("fit_family",),
    "family.report": ("family_report",),
    "family.result": ("FamilyMember", "FamilyResult"),
    "family.simulation": ("FamilyRun", "simulate_family"),
    "nonlinear.realization": ("LinearRange", "linear_range", "realize"),
    "nonlinear.simulation": ("nonlinear_impulse_response",),
    "nonlinear.switching": ("simulate_switching", "tracking", "transition_risks"),
    "paper.demo": ("run_demo",),
    "paper.plants": ("benchmark_controllers", "benchmark_plants"),
}


def _load() -> None:
    """Import the modules of the public interface and bind its names here."""
    for module, names in _HOMES.items():
        home = importlib.import_module(f"{__name__}.{module}")
        globals().update({name: getattr(home, name) for name in names})


def __getattr__(name):
    if name in __all__:
        _load()
        return globals()[name]
    raise AttributeError(f"module 'mtcontrol' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
