"""mtcontrol: controllable neural architectures for multi-task control.

One nonlinear softplus recurrent controller ``x' = -x + Phi(W x + d) + B u``,
``y = C x`` with a fixed connectivity ``W`` serves many linear control tasks; only its
bias ``d`` changes between them (Casti, Baggio, Zampieri, Pasqualetti, "Controllable
Neural Architectures for Multi-Task Control", arXiv 2501.19059).

The names below are the public interface; each lives in a module of one idea
(:mod:`mtcontrol.controller`, :mod:`mtcontrol.targets`, :mod:`mtcontrol.objective`,
:mod:`mtcontrol.fitting`, :mod:`mtcontrol.closed_loop_fit`, :mod:`mtcontrol.family`,
:mod:`mtcontrol.adaptation`,
:mod:`mtcontrol.results`, :mod:`mtcontrol.bounds`, :mod:`mtcontrol.plants`,
:mod:`mtcontrol.loops`, :mod:`mtcontrol.simulation`, :mod:`mtcontrol.demo`, ...).

``import mtcontrol`` itself imports nothing heavy: the first use of a public name
imports them all (NumPy, SciPy, python-control with them), so that ``mtcontrol
--version`` and tools that only read ``mtcontrol.__version__`` start at once.
"""

import importlib
import sys
import types

__version__ = "0.2.0"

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
    "adaptation": ("adapt",),
    "bounds": (
        "impulse_lower_bound", "impulse_peak_error", "l1_error", "scalar_l1_lower_bound",
        "trivial_bound", "upper_bound",
    ),
    "closed_loop_fit": ("fit_closed_loop",),
    "controller": ("EquilibriumInfo", "NeuralController"),
    "demo": ("run_demo",),
    "exceptions": (
        "ConvergenceWarning", "EquilibriumError", "InvalidInputError", "MtcontrolError",
        "NotHurwitzError", "UnsafeSwitchWarning",
    ),
    "family": ("fit_family",),
    "family_report": ("family_report",),
    "family_result": ("FamilyMember", "FamilyResult"),
    "family_simulation": ("FamilyRun", "simulate_family"),
    "fitting": ("fit",),
    "io": ("load_targets", "save_targets"),
    "loops": ("feedback_loop", "loop_errors", "loops", "neural_loop"),
    "lti": ("spectral_abscissa",),
    "objective": ("CostEvaluation", "cost_and_gradient", "evaluate_cost", "task_costs"),
    "plants": ("benchmark_controllers", "benchmark_plants", "lqg_controller"),
    "realization": ("LinearRange", "linear_range", "realize"),
    "results": ("AdaptResult", "FitResult"),
    "simulation": ("nonlinear_impulse_response",),
    "switching": ("simulate_switching", "tracking", "transition_risks"),
    "targets": (
        "Plant", "Target", "as_plant", "as_target", "as_targets", "h2_norm_squared",
        "random_targets", "to_statespace",
    ),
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


class _Package(types.ModuleType):
    """The package module.  Importing the submodule :mod:`mtcontrol.loops` would bind
    it here under the name of the function :func:`mtcontrol.loops`; that binding is
    dropped, so that the name keeps meaning the function (as when everything was
    imported with the package)."""

    def __setattr__(self, name, value):
        if (name in __all__ and isinstance(value, types.ModuleType)
                and value.__name__ == f"{__name__}.{name}"):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
