"""mtcontrol: controllable neural architectures for multi-task control.

One nonlinear softplus recurrent controller ``x' = -x + Phi(W x + d) + B u``,
``y = C x`` with a fixed connectivity ``W`` serves many linear control tasks; only its
bias ``d`` changes between them.  See ``README.md`` and the paper "Controllable Neural
Architectures for Multi-Task Control" (Casti, Baggio, Zampieri, Pasqualetti).
"""

from .activation import logit, sigmoid, softplus, softplus_inverse
from .adapt import AdaptResult, adapt
from .controller import EquilibriumError, NeuralController
from .fit import FitResult, fit
from .objective import MultiTaskObjective, NotHurwitzError, cost_and_gradient, task_costs
from .targets import as_targets, h2_norm_squared, random_targets

__version__ = "0.1.0"

__all__ = [
    "NeuralController", "EquilibriumError", "cost_and_gradient", "task_costs",
    "MultiTaskObjective", "NotHurwitzError", "fit", "FitResult", "as_targets",
    "random_targets", "h2_norm_squared", "softplus", "sigmoid", "logit", "softplus_inverse",
    "adapt", "AdaptResult",
]
