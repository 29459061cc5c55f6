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
"""

from ._deprecation import forward, install_module_alias
from .activation import logit, sigmoid, softplus, softplus_inverse
from .adaptation import adapt
from .bounds import (
    impulse_lower_bound,
    impulse_peak_error,
    l1_error,
    scalar_l1_lower_bound,
    trivial_bound,
    upper_bound,
)
from .closed_loop_fit import fit_closed_loop
from .controller import EquilibriumInfo, NeuralController
from .demo import run_demo
from .exceptions import (
    ConvergenceWarning,
    EquilibriumError,
    InvalidInputError,
    MtcontrolError,
    NotHurwitzError,
    UnsafeSwitchWarning,
)
from .family import fit_family
from .family_report import family_report
from .family_result import FamilyMember, FamilyResult
from .family_simulation import FamilyRun, simulate_family
from .fitting import fit
from .io import load_targets, save_targets
from .loops import feedback_loop, loop_errors, loops, neural_loop
from .lti import spectral_abscissa
from .objective import CostEvaluation, cost_and_gradient, evaluate_cost, task_costs
from .plants import benchmark_controllers, benchmark_plants, lqg_controller
from .realization import LinearRange, linear_range, realize
from .results import AdaptResult, FitResult
from .simulation import nonlinear_impulse_response
from .switching import simulate_switching, tracking, transition_risks
from .targets import (
    Plant,
    Target,
    as_plant,
    as_target,
    as_targets,
    h2_norm_squared,
    random_targets,
    to_statespace,
)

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

# mtcontrol 0.1.0 had modules mtcontrol/fit.py and mtcontrol/adapt.py, hidden behind the
# functions of the same names; `from mtcontrol.fit import X` keeps working one release.
install_module_alias(f"{__name__}.fit", {
    "FitResult": "results.FitResult", "TaskViews": "results.TaskViews",
    "FORMAT_VERSION": "results.FORMAT_VERSION", "fit": "fitting.fit",
    "METHODS": "fitting.METHODS", "PaperCoordinates": "fitting.PaperCoordinates",
    "BatchResult": "optimize.BatchResult", "batch_bfgs": "optimize.batch_bfgs",
    "batch_trust_region": "optimize.batch_trust_region",
    "batch_gradient_descent": "optimize.batch_gradient_descent",
    "fd_hessian": "optimize.fd_hessian", "halving_schedule": "optimize.halving_schedule",
    "HALVING_CUTS": "optimize.HALVING_CUTS", "EARLY_HALVING_CUTS": "optimize.EARLY_HALVING_CUTS",
    "SinhCoordinates": "optimize.SinhCoordinates", "random_starts": "starts.random_starts",
    "structured_starts": "starts.structured_starts", "initial_point": "starts.initial_point",
    "default_budget": "starts.default_budget",
})
install_module_alias(f"{__name__}.adapt", {
    "adapt": "adaptation.adapt", "AdaptResult": "results.AdaptResult",
    "BiasObjective": "adaptation.BiasObjective",
})

_MOVED = {"MultiTaskObjective": "multitask_objective.MultiTaskObjective"}


def __getattr__(name):
    if name in _MOVED:
        return forward(f"mtcontrol.{name}", _MOVED[name])
    raise AttributeError(f"module 'mtcontrol' has no attribute {name!r}")
