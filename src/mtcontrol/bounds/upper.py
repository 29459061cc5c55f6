"""Theorem 3: an upper bound on the multi-task cost.

:func:`upper_bound` balances and truncates the parallel system ``Sigma_ext`` (all
targets side by side, shared input, ``p M`` outputs) to the controller order ``N``.  The
bound is constructive: ``-I + D W = A11^B``, ``B = B1^B`` and ``C`` the average output
block of ``C1^B`` is a controller whose cost the bound claims to exceed, so the result
carries that controller (:class:`Construction`) and its actual cost.
:func:`trivial_bound` is the cost of the zero controller.  Theorem 4 is
:mod:`mtcontrol.bounds.impulse`, Theorem 5 :mod:`mtcontrol.bounds.l1`.

What numerical checks of the printed statement found (the documentation's "Notes on
the paper" gives the evidence): Theorem 3 as printed is not a bound for every target
set: with several inputs or several outputs per target, already at ``M = 1``,
``N = 1``, the optimum itself can lie above it.  Its ``J^B`` takes the H-infinity norm
of ``Sigma_aux`` built on ``A^B``; the balanced-truncation error is governed by the
same system built on ``(A^B)^T``, and :func:`upper_bound` offers that reading
(``reading="transposed"``, this project's result) and a fully proven one
(``reading="rigorous"``).  On the paper's random sets the printed bound usually lies
above the trivial bound (:attr:`UpperBound.vacuous`); :attr:`UpperBound.useful` is the
smaller of the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from .._validation import check_positive_int
from ..activation import logit, softplus
from ..exceptions import InvalidInputError, NotHurwitzError
from ..h2 import h2_squared
from ..lti import HSV_RTOL, BalancedRealization, balanced_realization, hinf_norm, is_hurwitz
from ..model.controller import NeuralController
from ..model.targets import Target, as_targets, h2_norm_squared
from ..objective.terms import prepare_targets, reference_cost

__all__ = ["READINGS", "parallel_system", "Construction", "UpperBound", "upper_bound",
           "trivial_bound"]

#: Readings of Theorem 3's ``J^B`` that :func:`upper_bound` offers: the paper's as printed
#: (the default), and this project's two corrections (see :func:`upper_bound`).
READINGS = ("printed", "transposed", "rigorous")


# ---------------------------------------------------------------------------------------
# Parallel system, balanced minimal realization, H-infinity norm
# ---------------------------------------------------------------------------------------

def parallel_system(targets) -> Target:
    """The parallel system ``Sigma_ext`` of the paper (equation 12).

    ``A_ext = blkdiag(A_i)``, ``B_ext = [B_1; ...; B_M]`` (the input is shared) and
    ``C_ext = blkdiag(C_i)``: ``p M`` outputs, output block ``i`` is target ``i``'s.
    """
    targets = as_targets(targets)
    return Target(scipy.linalg.block_diag(*[t.A for t in targets]),
                  np.vstack([t.B for t in targets]),
                  scipy.linalg.block_diag(*[t.C for t in targets]))


# ---------------------------------------------------------------------------------------
# Theorem 3
# ---------------------------------------------------------------------------------------

@dataclass
class Construction:
    """The controller that Theorem 3's proof builds, with all ``D_i`` equal.

    Attributes
    ----------
    W : (N, N) ndarray
        ``W = D^{-1} (A_c + I)`` with ``A_c = A11^B`` (``R > N``) or
        ``blkdiag(A^B, -I)`` (``R <= N``), so that ``-I + D W = A_c``.
    B : (N, m) ndarray
    C : (p, N) ndarray
    D : (M, N) ndarray
        Gains, the same row for every task.
    pre_activation, bias, x_eq : (M, N) ndarray
        Theorem 1: ``z = logit(D)``, ``x_eq = softplus(z)``, ``d = z - W x_eq``.
    cost : float
        Its multi-task H2 cost (:func:`mtcontrol.objective.reference.cost_and_gradient`); ``inf``
        if ``A_c`` is not Hurwitz (possible only when ``sigma_N = sigma_{N+1}``).
    task_costs : (M,) ndarray
    """

    W: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    pre_activation: np.ndarray
    bias: np.ndarray
    x_eq: np.ndarray
    cost: float
    task_costs: np.ndarray

    @property
    def controller(self) -> NeuralController:
        return NeuralController(self.W, self.B, self.C)

    def as_init(self) -> dict:
        """The start that :func:`mtcontrol.fit` accepts as ``init``."""
        return {"W": self.W, "B": self.B, "C": self.C, "D": self.D}


@dataclass
class UpperBound:
    """Theorem 3 evaluated on a target set (see :func:`upper_bound`).

    Attributes
    ----------
    value : float
        The bound in the chosen :attr:`reading`; with the default ``"printed"`` it is
        the paper's ``(J^B + sqrt(sigma_1) ||Delta C||_F)^2`` if ``R > N``,
        ``sigma_1 ||Delta C||_F^2`` if ``R <= N``.
    trivial : float
        ``sum_i ||Sigma_i^D||_H2^2``, the cost of any controller with ``C = 0``.
    N, M, R : int
        Controller order, number of targets, order of the minimal parallel system.
    case : {"R>N", "R<=N"}
    hankel_singular_values : (R,) ndarray
    sigma_1 : float
        Largest Hankel singular value (0 if every target is zero).
    J_B : float
        ``sqrt(tr(B2^T S2 B2) + 2 N ||Sigma_aux||_inf)`` as printed; 0 if ``R <= N``.
    hinf_aux : float
        ``||Sigma_aux||_inf`` as printed, ``Sigma_aux = (A^B, B_aux, C_aux)``; 0 if
        ``R <= N``.
    delta_C_norm : float
        ``||Delta C||_F``.
    truncation_error : float
        The exact ``||Sigma_ext - Sigma_ext,1||_H2`` that ``J^B`` stands for (0 if
        ``R <= N``); ``truncation_error > J_B`` happens (see :func:`upper_bound`).
    construction : Construction
        The proof's controller and its actual cost.
    balanced : BalancedRealization
        The balanced minimal realization of the parallel system.
    reading : {"printed", "transposed", "rigorous"}
        Which bound :attr:`value` holds.
    printed : float
        The paper's bound as printed, whatever the reading.
    transposed : float
        This project's reading: ``J^B`` with ``||(A^B^T, B_aux, C_aux)||_inf``.
    rigorous : float
        As ``transposed`` with the factor ``N`` replaced by :attr:`kappa`; proven.
    hinf_aux_transposed : float
        ``||((A^B)^T, B_aux, C_aux)||_inf``; 0 if ``R <= N``.
    kappa : float
        ``sum_k ||w_k|| ||v_k||`` over the eigenvalues of ``A11^B`` (right eigenvectors
        ``v_k``, left ``w_k`` with ``w_k^T v_k = 1``): ``>= N``, equal to ``N`` when
        ``A11^B`` is normal, ``inf`` when it is defective; ``N`` if ``R <= N``.
    useful : float
        ``min(value, trivial)``: the bound worth quoting (both are upper bounds on
        ``min J`` wherever :attr:`value` is one).
    vacuous : bool
        ``value >= trivial``: the theorem says no more than the zero controller does.
    """

    value: float
    trivial: float
    N: int
    M: int
    R: int
    case: str
    hankel_singular_values: np.ndarray
    sigma_1: float
    J_B: float
    hinf_aux: float
    delta_C_norm: float
    truncation_error: float
    construction: Construction
    balanced: BalancedRealization = field(repr=False)
    reading: str = "printed"
    printed: float = math.nan
    transposed: float = math.nan
    rigorous: float = math.nan
    hinf_aux_transposed: float = math.nan
    kappa: float = math.nan

    @property
    def useful(self) -> float:
        return min(self.value, self.trivial)

    @property
    def vacuous(self) -> bool:
        return bool(self.value >= self.trivial)

    def summary(self) -> dict:
        """The scalar fields, JSON-ready."""
        return {
            "value": self.value, "trivial": self.trivial, "N": self.N, "M": self.M,
            "R": self.R, "case": self.case, "sigma_1": self.sigma_1, "J_B": self.J_B,
            "hinf_aux": self.hinf_aux, "delta_C_norm": self.delta_C_norm,
            "truncation_error": self.truncation_error,
            "construction_cost": self.construction.cost,
            "hankel_singular_values": self.hankel_singular_values.tolist(),
            "reading": self.reading, "printed": self.printed, "transposed": self.transposed,
            "rigorous": self.rigorous, "hinf_aux_transposed": self.hinf_aux_transposed,
            "kappa": self.kappa, "useful": self.useful, "vacuous": self.vacuous,
        }


def trivial_bound(targets) -> float:
    """``sum_i ||Sigma_i^D||_H2^2``: the cost of the controller with ``C = 0``.

    Parameters
    ----------
    targets : sequence
        Stable, strictly proper targets.

    Returns
    -------
    float
    """
    return float(sum(h2_norm_squared(t) for t in as_targets(targets)))


def _block_average(C_rows, M, p):
    """``(1/M) [I ... I] C_rows`` and ``Delta C = C_rows - [C; ...; C]``."""
    C_avg = C_rows.reshape(M, p, -1).mean(axis=0)
    return C_avg, C_rows - np.tile(C_avg, (M, 1))


def _construction(A_c, B_c, C_c, M, gain, targets) -> Construction:
    N = A_c.shape[0]
    W = (A_c + np.eye(N)) / gain
    D = np.full((M, N), gain)
    z = logit(D)
    x_eq = softplus(z)
    bias = z - x_eq @ W.T
    try:
        ev = reference_cost(W, B_c, C_c, D, prepare_targets(targets), np.ones(M))
        cost, task = ev.cost, ev.task_costs
    except NotHurwitzError:
        cost, task = math.inf, np.full(M, math.inf)
    return Construction(W, B_c, C_c, D, z, bias, x_eq, float(cost), np.asarray(task))


def upper_bound(targets, N, *, gain=0.5, rtol=HSV_RTOL, reading="printed") -> UpperBound:
    """Theorem 3: an upper bound on ``min J`` and the controller that realizes it.

    The parallel system ``Sigma_ext`` (:func:`parallel_system`) is brought to balanced
    minimal form (:func:`balanced_realization`, order ``R``, Hankel singular values
    ``sigma_1 >= ... >= sigma_R``), partitioned after ``N`` states, and

    * ``R > N``: ``J^B = sqrt(tr(B2^T S2 B2) + 2 N ||Sigma_aux||_inf)`` with
      ``Sigma_aux = (A^B, [0; S2 A21], [0, A12 S2])`` and
      ``Delta C = C1^B - [C; ...; C]``, ``C = (1/M) [I ... I] C1^B``;
      bound ``(J^B + sqrt(sigma_1) ||Delta C||_F)^2``;
    * ``R <= N``: ``Delta C`` from the whole ``C^B``; bound ``sigma_1 ||Delta C||_F^2``.

    The proof's controller (all ``D_i`` equal) is built and its cost evaluated:
    ``-I + D W = A11^B`` (``R > N``) or ``blkdiag(A^B, -I_{N-R})`` (``R <= N``, ``B``
    and ``C`` padded with zeros), ``B = B1^B``, ``C`` the average output block.

    Parameters
    ----------
    targets : sequence
        Stable, strictly proper targets with common input/output sizes.
    N : int
        Controller order.
    gain : float
        The common diagonal of ``D`` (in (0, 1)); any value gives the same linearization
        and cost.  The default 1/2 puts the pre-activations at ``z = 0``, far inside
        ``|z| < z_max``, so the construction is a valid start for :func:`mtcontrol.fit`.
    rtol : float
        Tolerance on the Hankel singular values that decides ``R``.
    reading : {"printed", "transposed", "rigorous"}
        Which form of ``J^B`` gives :attr:`UpperBound.value` (all three are computed):
        the paper's as printed (default), or one of this project's corrections, with
        ``Sigma_aux`` built on ``(A^B)^T`` and the factor ``N`` (``"transposed"``) or
        ``kappa`` (``"rigorous"``).  They differ only when ``R > N``.

    Returns
    -------
    UpperBound

    Raises
    ------
    ValueError
        If ``N`` is not a positive integer, ``gain`` is outside (0, 1) or ``reading``
        is unknown; or if a target is invalid (it is named).

    Notes
    -----
    The printed bound is not always a bound.  Its ``J^B`` stands for the
    balanced-truncation error ``||Sigma_ext - Sigma_ext,1||_H2``, which
    :attr:`UpperBound.truncation_error` gives exactly, but ``(J^B)^2`` falls below it on
    some sets (SISO ones too, where ``Delta C`` usually absorbs the deficit), and for
    targets with several inputs or outputs the bound itself then fails: for
    ``random_targets(1, 4, inputs=3, outputs=2, seed=906)`` and ``N = 1`` (``M = 1``,
    ``Delta C = 0``) the optimum over every first-order controller is 0.733932, above
    the printed bound 0.731061 (the construction costs 0.743905).

    The error satisfies ``||Sigma_ext - Sigma_ext,1||_H2^2 = tr(B2^T S2 B2) +
    2 tr(C_aux E)`` with ``(A^B)^T E + E A11 = B_aux``, and
    ``|tr(C_aux E)| <= kappa ||((A^B)^T, B_aux, C_aux)||_inf``: the H-infinity norm
    that bounds it is that of the auxiliary system built on ``(A^B)^T``, with ``kappa``
    the summed eigenvalue condition numbers of ``A11`` (``N`` when ``A11`` is normal
    or ``N = 1``).  ``reading="rigorous"`` is that proven bound; ``"transposed"``
    keeps the paper's factor ``N`` (never violated on thousands of random MIMO sets).

    ``construction.cost`` and :attr:`UpperBound.trivial` are rigorous upper bounds on
    ``min J`` in every case; :attr:`UpperBound.useful` is ``min(value, trivial)`` and
    :attr:`UpperBound.vacuous` flags a bound no smaller than the trivial one.

    Examples
    --------
    >>> import mtcontrol
    >>> ub = mtcontrol.upper_bound(mtcontrol.random_targets(5, 2, seed=0), N=2)
    >>> ub.construction.cost <= ub.useful <= ub.trivial
    True
    """
    targets = as_targets(targets)
    N = check_positive_int("N (the controller order)", N)
    if not (0.0 < gain < 1.0):
        raise InvalidInputError(f"gain must lie strictly inside (0, 1), got {gain!r}")
    if reading not in READINGS:
        raise InvalidInputError(f"reading must be one of {READINGS}, got {reading!r}")
    M, m, p = len(targets), targets[0].m, targets[0].p
    ext = parallel_system(targets)
    bal = balanced_realization(*ext, rtol=rtol)
    R, sig = bal.R, bal.hankel_singular_values
    sigma_1 = float(sig[0]) if R else 0.0
    if R > N:
        A11, A12, A21 = bal.A[:N, :N], bal.A[:N, N:], bal.A[N:, :N]
        B1, B2, C1 = bal.B[:N], bal.B[N:], bal.C[:, :N]
        S2 = np.diag(sig[N:])
        B_aux = np.vstack([np.zeros((N, N)), S2 @ A21])
        C_aux = np.hstack([np.zeros((N, N)), A12 @ S2])
        first = float(np.trace(B2.T @ S2 @ B2))
        hinf_aux = hinf_norm(bal.A, B_aux, C_aux)
        hinf_t = hinf_norm(bal.A.T, B_aux, C_aux)
        kappa = _eigen_condition_sum(A11)
        C_avg, delta_C = _block_average(C1, M, p)
        dC = float(np.linalg.norm(delta_C))

        def bound(factor, hinf):
            J = math.sqrt(max(first + 2 * factor * hinf, 0.0))
            return J, (J + math.sqrt(sigma_1) * dC) ** 2

        J_B, printed = bound(N, hinf_aux)
        transposed, rigorous = bound(N, hinf_t)[1], bound(kappa, hinf_t)[1]
        truncation = _truncation_error(bal, N)
        A_c, B_c, C_c = A11, B1, C_avg
        case = "R>N"
    else:
        C_avg, delta_C = _block_average(bal.C, M, p)
        dC = float(np.linalg.norm(delta_C))
        printed = transposed = rigorous = sigma_1 * dC ** 2
        J_B = hinf_aux = hinf_t = truncation = 0.0
        kappa = float(N)
        A_c = scipy.linalg.block_diag(bal.A, -np.eye(N - R))
        B_c = np.vstack([bal.B, np.zeros((N - R, m))])
        C_c = np.hstack([C_avg, np.zeros((p, N - R))])
        case = "R<=N"
    construction = _construction(A_c, B_c, C_c, M, gain, targets)
    values = {"printed": printed, "transposed": transposed, "rigorous": rigorous}
    return UpperBound(float(values[reading]), trivial_bound(targets), N, M, R, case,
                      sig.copy(), sigma_1, float(J_B), float(hinf_aux), dC, float(truncation),
                      construction, bal, reading, float(printed), float(transposed),
                      float(rigorous), float(hinf_t), float(kappa))


def _eigen_condition_sum(A) -> float:
    """``sum_k ||w_k|| ||v_k||`` with ``w_k^T v_k = 1`` (inf if ``A`` is defective)."""
    lam, V = np.linalg.eig(A)
    try:
        W = np.linalg.inv(V)
    except np.linalg.LinAlgError:
        return math.inf
    kappa = float(np.sum(np.linalg.norm(V, axis=0) * np.linalg.norm(W, axis=1)))
    return kappa if math.isfinite(kappa) and kappa < 1e12 else math.inf


def _truncation_error(bal: BalancedRealization, N: int) -> float:
    """``||Sigma^B - (A11, B1, C1)||_H2`` (inf if ``A11`` is not Hurwitz)."""
    A11 = bal.A[:N, :N]
    if not is_hurwitz(A11):
        return math.inf
    A = scipy.linalg.block_diag(bal.A, A11)
    B = np.vstack([bal.B, bal.B[:N]])
    C = np.hstack([bal.C, -bal.C[:, :N]])
    return math.sqrt(max(h2_squared(A, B, C), 0.0))


# ---------------------------------------------------------------------------------------
# Theorem 4 and the peak impulse-response error J_2
# ---------------------------------------------------------------------------------------


