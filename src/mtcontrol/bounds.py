"""Bounds on the multi-task problem: Theorems 3, 4 and 5 of the paper (Section 4).

Upper bound (Theorem 3), :func:`upper_bound`
    Balanced truncation of the parallel system ``Sigma_ext`` (all targets side by side,
    shared input, ``p M`` outputs) to the controller order ``N``.  The bound is
    constructive: ``-I + D W = A11^B``, ``B = B1^B`` and ``C`` the average output block
    of ``C1^B`` is a controller whose cost the bound claims to exceed, so the result
    carries that controller (:class:`Construction`) and its actual cost.

Lower bound on ``J_2`` (Theorem 4), :func:`impulse_lower_bound`
    ``J_2 = sum_i sup_t ||g_i^D(t) - g_i^L(t)||_2`` (peak impulse-response error,
    induced 2-norm), evaluated for a controller by :func:`impulse_peak_error`.

Lower bound on ``J_1`` (Theorem 5), :func:`scalar_l1_lower_bound`
    First-order SISO targets ``(a_i, b_i, c_i)`` with ``a_i < 0``, ``r_i = b_i c_i > 0``
    and a first-order controller (``N = 1``); ``J_1`` is the sum of the L1 norms of
    the impulse-response errors, evaluated in closed form by :func:`l1_error`.

What was found checking the printed statements numerically (see the docstrings of
:func:`upper_bound` and :class:`ScalarL1Bound`): ``(J^B)^2`` is not always an upper
bound on the balanced-truncation error, and Theorem 3's bound fails for some MIMO
targets; Theorem 5's ``A(j, l)`` is not the optimum once ``r_l / r_j`` exceeds
``-2 W_{-1}(-1/2e)`` (about 5.357), where the printed bound stays valid but is not tight.
Both printed values are returned as printed, beside exact quantities that show it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.special import lambertw

from ._validation import check_positive_int
from .activation import logit, softplus
from .controller import NeuralController
from .exceptions import InvalidInputError
from .lti import (
    HSV_RTOL,
    BalancedRealization,
    balanced_realization,
    h2_squared,
    hinf_norm,
    peak_norm,
)
from .objective import NotHurwitzError, evaluate_cost
from .targets import Target, as_targets, h2_norm_squared

__all__ = [
    "LAMBERT_W",
    "RHO_STAR",
    "parallel_system",
    "Construction",
    "UpperBound",
    "upper_bound",
    "trivial_bound",
    "impulse_lower_bound",
    "impulse_peak_error",
    "ScalarL1Bound",
    "scalar_l1_lower_bound",
    "l1_error",
]


#: ``W_{-1}(-1/(2e))``, the Lambert W function on its lower branch (about -2.6783).
LAMBERT_W = float(lambertw(-1.0 / (2.0 * math.e), k=-1).real)

#: ``-2 W_{-1}(-1/(2e)) = e^{-(1 + W_{-1}(-1/(2e)))}`` (about 5.3566): the ratio
#: ``r_l / r_j`` beyond which the paper's scenario b) holds for every ``r`` in
#: ``[r_j, r_l]``, and beyond which ``A(j, l)`` is not attained (see :class:`ScalarL1Bound`).
RHO_STAR = -2.0 * LAMBERT_W


# ---------------------------------------------------------------------------------------
# Parallel system, balanced minimal realization, H-infinity norm
# ---------------------------------------------------------------------------------------

def parallel_system(targets) -> Target:
    """The parallel system ``Sigma_ext`` of the paper (eq. 12).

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
        Its multi-task H2 cost (:func:`mtcontrol.objective.cost_and_gradient`); ``inf``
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
        The bound as printed: ``(J^B + sqrt(sigma_1) ||Delta C||_F)^2`` if ``R > N``,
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
        ``sqrt(tr(B2^T S2 B2) + 2 N ||Sigma_aux||_inf)``; 0 if ``R <= N``.
    hinf_aux : float
        ``||Sigma_aux||_inf``; 0 if ``R <= N``.
    delta_C_norm : float
        ``||Delta C||_F``.
    truncation_error : float
        The exact ``||Sigma_ext - Sigma_ext,1||_H2`` that ``J^B`` stands for (0 if
        ``R <= N``); ``truncation_error > J_B`` happens (see :func:`upper_bound`).
    construction : Construction
        The proof's controller and its actual cost.
    balanced : BalancedRealization
        The balanced minimal realization of the parallel system.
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

    def summary(self) -> dict:
        """The scalar fields, JSON-ready."""
        return {
            "value": self.value, "trivial": self.trivial, "N": self.N, "M": self.M,
            "R": self.R, "case": self.case, "sigma_1": self.sigma_1, "J_B": self.J_B,
            "hinf_aux": self.hinf_aux, "delta_C_norm": self.delta_C_norm,
            "truncation_error": self.truncation_error,
            "construction_cost": self.construction.cost,
            "hankel_singular_values": self.hankel_singular_values.tolist(),
        }


def trivial_bound(targets) -> float:
    """``sum_i ||Sigma_i^D||_H2^2``: the cost of the controller with ``C = 0``."""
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
        ev = evaluate_cost(W, B_c, C_c, D, targets)
        cost, task = ev.cost, ev.task_costs
    except NotHurwitzError:
        cost, task = math.inf, np.full(M, math.inf)
    return Construction(W, B_c, C_c, D, z, bias, x_eq, float(cost), np.asarray(task))


def upper_bound(targets, N, *, gain=0.5, rtol=HSV_RTOL) -> UpperBound:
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

    Returns
    -------
    UpperBound

    Notes
    -----
    Implemented as printed.  Checked numerically, two parts of the argument do not hold
    in general:

    * ``(J^B)^2`` is not an upper bound on ``||Sigma_ext - Sigma_ext,1||_H2^2`` (the
      balanced-truncation error): on random sets it is exceeded by up to a few per cent,
      for SISO targets too (the parallel system has ``p M`` outputs).
      :attr:`UpperBound.truncation_error` gives the exact value.
    * The bound itself can then fail: for ``M = 1`` (``Delta C = 0``) with MIMO targets,
      e.g. ``random_targets(1, 4, inputs=3, outputs=2, seed=906)`` with ``N = 1``, the
      construction costs about 0.7439 against a bound of about 0.7311.  No failure was
      found on SISO target sets.

    ``construction.cost`` is a rigorous upper bound on ``min J`` in every case, and so is
    :attr:`UpperBound.trivial`.
    """
    targets = as_targets(targets)
    N = check_positive_int("N (the controller order)", N)
    if not (0.0 < gain < 1.0):
        raise InvalidInputError(f"gain must lie strictly inside (0, 1), got {gain!r}")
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
        hinf_aux = hinf_norm(bal.A, B_aux, C_aux)
        J_B = math.sqrt(max(float(np.trace(B2.T @ S2 @ B2)) + 2 * N * hinf_aux, 0.0))
        C_avg, delta_C = _block_average(C1, M, p)
        dC = float(np.linalg.norm(delta_C))
        value = (J_B + math.sqrt(sigma_1) * dC) ** 2
        truncation = _truncation_error(bal, N)
        A_c, B_c, C_c = A11, B1, C_avg
        case = "R>N"
    else:
        C_avg, delta_C = _block_average(bal.C, M, p)
        dC = float(np.linalg.norm(delta_C))
        value = sigma_1 * dC ** 2
        J_B = hinf_aux = truncation = 0.0
        A_c = scipy.linalg.block_diag(bal.A, -np.eye(N - R))
        B_c = np.vstack([bal.B, np.zeros((N - R, m))])
        C_c = np.hstack([C_avg, np.zeros((p, N - R))])
        case = "R<=N"
    construction = _construction(A_c, B_c, C_c, M, gain, targets)
    return UpperBound(float(value), trivial_bound(targets), N, M, R, case, sig.copy(),
                      sigma_1, float(J_B), float(hinf_aux), dC, float(truncation),
                      construction, bal)


def _truncation_error(bal: BalancedRealization, N: int) -> float:
    """``||Sigma^B - (A11, B1, C1)||_H2`` (inf if ``A11`` is not Hurwitz)."""
    A11 = bal.A[:N, :N]
    if np.max(np.linalg.eigvals(A11).real) >= 0:
        return math.inf
    A = scipy.linalg.block_diag(bal.A, A11)
    B = np.vstack([bal.B, bal.B[:N]])
    C = np.hstack([bal.C, -bal.C[:, :N]])
    return math.sqrt(max(h2_squared(A, B, C), 0.0))


# ---------------------------------------------------------------------------------------
# Theorem 4 and the peak impulse-response error J_2
# ---------------------------------------------------------------------------------------

def impulse_lower_bound(targets) -> float:
    """Theorem 4: ``min J_2 >= sqrt(sum_i ||C_i B_i - mean_j C_j B_j||_F^2 / min(p, m))``.

    ``J_2 = sum_i sup_t ||g_i^D(t) - g_i^L(t)||_2``; the bound compares the impulse
    responses at ``t = 0`` only, where every linearization gives the same ``C B``.
    """
    targets = as_targets(targets)
    G0 = np.array([t.C @ t.B for t in targets])
    spread = float(np.sum((G0 - G0.mean(axis=0)) ** 2))
    return math.sqrt(spread / min(targets[0].p, targets[0].m))


def _controller_and_gains(result_or_W, B, C, D, targets):
    """``(W, B, C, D, targets)`` from a FitResult-like object or explicit arrays."""
    if hasattr(result_or_W, "controller") and hasattr(result_or_W, "targets"):
        if any(v is not None for v in (B, C, D, targets)):
            raise InvalidInputError(
                "give either a FitResult or explicit W, B, C, D, targets, not both")
        c = result_or_W.controller
        D = np.asarray(result_or_W.D, dtype=float)
        return c.W, c.B, c.C, D, as_targets(result_or_W.targets)
    if any(v is None for v in (B, C, D, targets)):
        raise InvalidInputError("without a FitResult, W, B, C, D and targets are all needed")
    targets = as_targets(targets)
    ctrl = NeuralController(result_or_W, B, C)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if D.shape != (len(targets), ctrl.N):
        raise InvalidInputError(
            f"D must have shape ({len(targets)}, {ctrl.N}) (one row per target), "
            f"got {D.shape}")
    if (ctrl.m, ctrl.p) != (targets[0].m, targets[0].p):
        raise InvalidInputError(f"the controller has {ctrl.m} inputs and {ctrl.p} outputs, the "
                         f"targets {targets[0].m} and {targets[0].p}")
    return ctrl.W, ctrl.B, ctrl.C, D, targets


def impulse_peak_error(result_or_W, B=None, C=None, D=None, targets=None, *,
                       return_details=False):
    """``J_2 = sum_i sup_{t >= 0} ||g_i^D(t) - g_i^L(t)||_2`` of a controller.

    ``g_i^D(t) = C_i e^{A_i t} B_i`` and ``g_i^L(t) = C e^{(-I + D_i W) t} B`` are the
    impulse responses of target ``i`` and of the controller's linearization ``i``;
    ``||.||_2`` is the induced 2-norm (largest singular value).  Each supremum is taken
    on an exact-exponential grid adapted to the modes of the error system, then
    refined around the largest local maxima (:func:`_peak_norm`).

    Parameters
    ----------
    result_or_W : FitResult or (N, N) array_like
        A :class:`mtcontrol.FitResult` (its controller, gains and targets are used), or
        the connectivity ``W`` with ``B``, ``C``, ``D`` and ``targets`` given.
    B, C : array_like, optional
    D : (M, N) array_like, optional
        Row ``i`` is the diagonal of ``D_i``.
    targets : sequence, optional
    return_details : bool
        Also return the per-task suprema and the times where they occur.

    Returns
    -------
    J2 : float
        ``inf`` if some ``-I + D_i W`` is not Hurwitz.
    sups, times : (M,) ndarray, only with ``return_details``
    """
    W, B, C, D, targets = _controller_and_gains(result_or_W, B, C, D, targets)
    N = W.shape[0]
    sups, times = np.empty(len(targets)), np.empty(len(targets))
    for i, t in enumerate(targets):
        A_L = -np.eye(N) + D[i][:, None] * W
        if np.max(np.linalg.eigvals(A_L).real) >= 0:
            sups[i], times[i] = math.inf, math.nan
            continue
        A_err = scipy.linalg.block_diag(t.A, A_L)
        B_err = np.vstack([t.B, B])
        C_err = np.hstack([t.C, -C])
        sups[i], times[i] = peak_norm(A_err, B_err, C_err)
    J2 = float(np.sum(sups))
    if return_details:
        return J2, sups, times
    return J2


# ---------------------------------------------------------------------------------------
# Theorem 5 and the L1 error J_1 of a first-order controller
# ---------------------------------------------------------------------------------------

def _scalar_targets(targets):
    """``(a, r)`` arrays of first-order SISO targets with ``r = b c > 0``, validated."""
    targets = as_targets(targets)
    a, r = np.empty(len(targets)), np.empty(len(targets))
    for i, t in enumerate(targets):
        if (t.n, t.m, t.p) != (1, 1, 1):
            raise InvalidInputError(
                f"target {i}: Theorem 5 needs first-order SISO targets (n = m = p = 1); this "
                f"one has n={t.n}, m={t.m}, p={t.p}")
        a[i], r[i] = t.A[0, 0], t.B[0, 0] * t.C[0, 0]
        if not r[i] > 0:
            raise InvalidInputError(
                f"target {i}: r = b c = {r[i]:.6g} is not positive; Theorem 5 needs "
                "r_i = b_i c_i > 0 for every target")
    return a, r


def _A(j, l, a, r):
    """The paper's ``A(j, l) = r_j/a_j - (r_l/a_j) (ln(r_l/r_j) / W_{-1}(-1/2e) + 1)``."""
    return r[j] / a[j] - (r[l] / a[j]) * (math.log(r[l] / r[j]) / LAMBERT_W + 1.0)


@dataclass(frozen=True)
class ScalarL1Bound:
    """Theorem 5 evaluated on first-order SISO targets (see :func:`scalar_l1_lower_bound`).

    Attributes
    ----------
    value : float
        The bound as printed, maximized over pairs:
        ``max_{j<l} min{A(j,l), -A(l,j), -r_j/a_j}`` with the targets sorted by ``r``.
    pair : (int, int) or None
        Indices ``(j, l)`` (into the given targets, ``r_j <= r_l``) that attain it;
        ``None`` when ``M = 1`` (an exact fit exists, the bound is 0).
    terms : (float, float, float)
        ``A(j,l)``, ``-A(l,j)``, ``-r_j/a_j`` at that pair.
    sharp_value : float
        The same with ``A(j,l)`` replaced by ``-r_j/a_j`` whenever
        ``r_l >= RHO_STAR r_j``, maximized over pairs.  It is ``>= value``, is the exact
        two-target optimum of the relaxed problem, and is a valid lower bound too.
    sharp_pair : (int, int) or None

    Notes
    -----
    ``A(j,l)`` is the value at ``r = r_l`` of the optimum over ``x_j``, which the proof's
    stationary point gives only while it lies in the domain, i.e. for
    ``r_l < RHO_STAR r_j`` (``RHO_STAR = -2 W_{-1}(-1/2e)``, about 5.357).  Beyond it the
    optimum is the limit ``x_j -> -inf``, ``-r_j/a_j``, while ``A(j,l)`` keeps
    decreasing (it reaches 0 at ``r_l/r_j = e^{-W}`` and is negative after): the printed
    minimum remains a lower bound but is not attained, so the paper's equality for
    ``M = 2`` holds only for ``r_2/r_1 < RHO_STAR`` (``sharp_value`` attains it always).
    """

    value: float
    pair: tuple | None
    terms: tuple
    sharp_value: float
    sharp_pair: tuple | None

    def __float__(self) -> float:
        return self.value


def scalar_l1_lower_bound(targets) -> ScalarL1Bound:
    """Theorem 5: a lower bound on ``inf J_1`` for a first-order controller (``N = 1``).

    ``J_1 = sum_i ||Sigma_i^D - Sigma_i^L||_1`` (L1 norms of the impulse-response
    errors).  For targets ``(a_i, b_i, c_i)`` with ``a_i < 0`` and ``r_i = b_i c_i > 0``,
    sorted so that ``r_j <= r_l`` for ``j < l``, every pair gives
    ``inf J_1 >= min{A(j,l), -A(l,j), -r_j/a_j}`` (:func:`_A`, with
    ``W_{-1}(-1/(2e))`` = :data:`LAMBERT_W`); the bound returned is the largest over
    pairs, as the paper suggests.

    Parameters
    ----------
    targets : sequence
        First-order SISO targets with ``b_i c_i > 0``.

    Returns
    -------
    ScalarL1Bound
        ``.value`` is the printed bound; ``.sharp_value`` its correction (see there).

    Raises
    ------
    ValueError
        If a target is not first-order SISO or has ``b c <= 0`` (it is named).
    """
    a, r = _scalar_targets(targets)
    order = np.argsort(r, kind="stable")
    best = (0.0, None, (0.0, 0.0, 0.0))
    sharp = (0.0, None)
    for jj in range(len(order)):
        for ll in range(jj + 1, len(order)):
            j, l = int(order[jj]), int(order[ll])
            terms = (_A(j, l, a, r), -_A(l, j, a, r), -r[j] / a[j])
            value = min(terms)
            if best[1] is None or value > best[0]:
                best = (value, (j, l), terms)
            first = terms[0] if r[l] < RHO_STAR * r[j] else terms[2]
            sharp_value = min(first, terms[1], terms[2])
            if sharp[1] is None or sharp_value > sharp[0]:
                sharp = (sharp_value, (j, l))
    return ScalarL1Bound(float(best[0]), best[1], tuple(float(v) for v in best[2]),
                         float(sharp[0]), sharp[1])


def _l1_terms(r_i, a_i, r, x):
    """``int_0^inf |r_i e^{a_i t} - r e^{x t}| dt`` in closed form, broadcasting.

    The difference of two exponentials changes sign at most once, at
    ``t* = ln(r / r_i) / (a_i - x)``; with ``F(t)`` its integral from 0, the L1 norm is
    ``|F(t*)| + |F(inf) - F(t*)|`` when ``0 < t* < inf`` and ``|F(inf)|`` otherwise.
    ``x >= 0`` (with ``r != 0``) gives ``inf``.
    """
    r_i, a_i, r, x = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (r_i, a_i, r, x)))
    out = np.full(r_i.shape, np.inf)
    stable = x < 0
    zero_r = (r == 0)
    out[zero_r] = r_i[zero_r] / -a_i[zero_r]
    ok = stable & ~zero_r
    ri, ai, rr, xx = r_i[ok], a_i[ok], r[ok], x[ok]
    F_inf = ri / -ai - rr / -xx
    with np.errstate(divide="ignore", invalid="ignore"):
        t_star = np.log(rr / ri) / (ai - xx)
    cross = (rr > 0) & (ai != xx) & np.isfinite(t_star) & (t_star > 0)
    ts = np.where(cross, t_star, 0.0)
    F_star = (ri / -ai) * -np.expm1(ai * ts) - (rr / -xx) * -np.expm1(xx * ts)
    out[ok] = np.where(cross, np.abs(F_star) + np.abs(F_inf - F_star), np.abs(F_inf))
    return out


def l1_error(targets, r=None, x=None, *, per_task=False):
    """``J_1 = sum_i int_0^inf |r_i e^{a_i t} - r e^{x_i t}| dt`` of a first-order controller.

    Parameters
    ----------
    targets : sequence or FitResult
        First-order SISO targets (``r_i = b_i c_i > 0``, :func:`scalar_l1_lower_bound`'s
        class); or a :class:`mtcontrol.FitResult` with ``N = 1`` fitted to such targets,
        whose ``r = B C`` and poles ``x_i = -1 + D_i W`` are used.
    r : float, optional
        ``B C`` of the controller.
    x : (M,) array_like, optional
        Its pole for each task, ``x_i = -1 + D_i W`` (any negative values: the relaxed
        problem of Theorem 5).
    per_task : bool
        Return the ``M`` terms instead of their sum.

    Returns
    -------
    float or (M,) ndarray
        ``inf`` where ``x_i >= 0`` and ``r != 0``.
    """
    if hasattr(targets, "controller") and hasattr(targets, "targets"):
        if r is not None or x is not None:
            raise InvalidInputError("give either a FitResult or targets with r and x, not both")
        result = targets
        c = result.controller
        if c.N != 1:
            raise InvalidInputError(
                f"l1_error needs a first-order controller (N = 1), got N = {c.N}")
        targets = result.targets
        r = float(c.B[0, 0] * c.C[0, 0])
        x = -1.0 + np.asarray(result.D, dtype=float)[:, 0] * c.W[0, 0]
    a, r_i = _scalar_targets(targets)
    if r is None or x is None:
        raise InvalidInputError("l1_error needs the controller's r = B C and its poles x")
    r = float(r)
    x = np.atleast_1d(np.asarray(x, dtype=float))
    if x.shape != a.shape:
        raise InvalidInputError(f"x must have one pole per target, shape {a.shape}, got {x.shape}")
    if not (math.isfinite(r) and np.all(np.isfinite(x))):
        raise InvalidInputError("r and x must be finite")
    terms = _l1_terms(r_i, a, r, x)
    return terms if per_task else float(np.sum(terms))
