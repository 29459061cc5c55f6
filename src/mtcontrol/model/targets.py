"""Target systems: the desired linear controllers.

Target systems: the desired linear controllers ``Sigma_i^D = (A_i, B_i, C_i)``.

Targets may be given as :class:`control.StateSpace`, :class:`scipy.signal.StateSpace`,
:class:`control.TransferFunction` or ``(A, B, C)`` tuples.  :func:`as_targets` turns any
mix of these into validated float64 :class:`Target` triples and rejects, before any work
starts, what the multi-task H2 problem cannot take: an unstable target (its H2 norm is
infinite), a nonzero feedthrough ``D`` (likewise), a discrete-time system, NaN or inf
entries, and input/output sizes that differ between targets.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import NamedTuple

import control
import numpy as np
import scipy.signal

from .._defaults import HURWITZ_MARGIN
from .._validation import check_positive_int, check_seed
from ..exceptions import InvalidInputError
from ..h2 import h2_squared
from ..lti import hurwitz

__all__ = [
    "Target",
    "Plant",
    "as_system",
    "as_plant",
    "as_target",
    "as_targets",
    "random_targets",
    "h2_norm_squared",
    "to_statespace",
]


class Target(NamedTuple):
    """One desired system ``(A, B, C)``: ``x' = A x + B u``, ``y = C x``.

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    C : (p, n) ndarray
        Output matrix.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    @property
    def n(self) -> int:
        """State dimension ``n_i``."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]


#: Largest magnitude of an entry of a system matrix: the Gramians square the entries,
#: and squares above about 1e308 overflow float64.
ENTRY_LIMIT = 1e150


def _matrix(value, name: str, label: str) -> np.ndarray:
    try:
        arr = np.array(value)
        if arr.dtype.kind not in "iufc" and not (arr.dtype == object and all(
                isinstance(v, numbers.Number) and not isinstance(v, bool) for v in arr.flat)):
            # Strings ("-1"), booleans and None would be converted (or become NaN).
            raise InvalidInputError(f"{label}: {name} is not a numeric matrix (it holds "
                                    f"{_non_numeric(arr)})")
        if np.iscomplexobj(arr):
            if np.any(arr.imag != 0):
                raise InvalidInputError(f"{label}: {name} has complex entries")
            arr = arr.real
        arr = arr.astype(float)
    except OverflowError:
        raise InvalidInputError(f"{label}: {name} has an entry beyond the float range") from None
    except (TypeError, ValueError) as exc:
        if isinstance(exc, InvalidInputError):
            raise
        raise InvalidInputError(f"{label}: {name} is not a numeric matrix ({exc})") from None
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim == 1:
        # A bare vector: a row for C, a column for B, a 1x1 for a scalar A.
        arr = arr.reshape(1, -1) if name == "C" else arr.reshape(-1, 1)
    if arr.ndim != 2:
        raise InvalidInputError(f"{label}: {name} must be a 2-D matrix, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidInputError(f"{label}: {name} has NaN or inf entries")
    peak = np.max(np.abs(arr)) if arr.size else 0.0
    if peak > ENTRY_LIMIT:
        raise InvalidInputError(
            f"{label}: {name} has an entry of magnitude {peak:.3g}, beyond "
            f"{ENTRY_LIMIT:.0e}: products such as B B^T would overflow float64")
    return arr


def _non_numeric(arr) -> str:
    if arr.dtype.kind == "b":
        return "booleans"
    for v in arr.flat:
        v = v.item() if isinstance(v, np.generic) else v
        if v is None or isinstance(v, (str, bool)) or not isinstance(v, numbers.Number):
            return "None" if v is None else f"the {type(v).__name__} {v!r}"
    return "no numbers"  # pragma: no cover - only called for a non-numeric array


def as_system(system, label: str = "system", *, stable: bool = True) -> Target:
    """Validate one strictly proper system as a :class:`Target`.

    Validate one continuous-time, strictly proper system as a float64 :class:`Target`.

    The one validator of every system the package takes: targets (``stable=True``),
    plants and controllers of loops (``stable=False``).

    Parameters
    ----------
    system : control.StateSpace, scipy.signal.StateSpace, control.TransferFunction or tuple
        The desired system.  Tuples are ``(A, B, C)`` or ``(A, B, C, D)`` with ``D = 0``.
    label : str
        Name used in error messages (for example ``"target 3"``).
    stable : bool
        Require ``A`` to be Hurwitz.

    Raises
    ------
    InvalidInputError
        If the system is discrete time, has a nonzero feedthrough, complex, NaN or inf
        entries, entries beyond ``ENTRY_LIMIT`` in magnitude, inconsistent shapes, or
        (with ``stable``) has an eigenvalue with real part above ``-HURWITZ_MARGIN``
        (1e-9; the offending eigenvalue is named).
    """
    feedthrough = None
    if isinstance(system, control.TransferFunction):
        system = control.ss(system)
    if isinstance(system, control.StateSpace):
        if not system.isctime():
            raise InvalidInputError(
                f"{label}: discrete-time systems are not supported (dt={system.dt})")
        A, B, C, feedthrough = system.A, system.B, system.C, system.D
    elif isinstance(system, scipy.signal.StateSpace):
        if system.dt is not None:
            raise InvalidInputError(
                f"{label}: discrete-time systems are not supported (dt={system.dt})")
        A, B, C, feedthrough = system.A, system.B, system.C, system.D
    elif isinstance(system, dict):
        try:
            A, B, C = system["A"], system["B"], system["C"]
        except KeyError as exc:
            raise InvalidInputError(f"{label}: missing key {exc} (need A, B, C)") from None
        feedthrough = system.get("D")
    elif isinstance(system, (tuple, list)) and len(system) in (3, 4):
        A, B, C = system[:3]
        feedthrough = system[3] if len(system) == 4 else None
    else:
        raise InvalidInputError(
            f"{label}: expected a control.StateSpace, scipy.signal.StateSpace or an "
            f"(A, B, C) tuple, got {type(system).__name__}"
            )
    A = _matrix(A, "A", label)
    B = _matrix(B, "B", label)
    C = _matrix(C, "C", label)
    n = A.shape[0]
    if A.shape != (n, n) or n == 0:
        raise InvalidInputError(f"{label}: A must be square and nonempty, got shape {A.shape}")
    if B.shape[0] != n:
        raise InvalidInputError(f"{label}: B has {B.shape[0]} rows but A is {n}x{n}")
    if C.shape[1] != n:
        raise InvalidInputError(f"{label}: C has {C.shape[1]} columns but A is {n}x{n}")
    if feedthrough is not None:
        Dm = _matrix(feedthrough, "D", label)
        if Dm.size and np.any(Dm != 0):
            raise InvalidInputError(
                f"{label}: nonzero feedthrough D (max |D| = {np.max(np.abs(Dm)):.3g}); "
                "its H2 norm is infinite, so it cannot be approximated"
                )
    if not stable:
        return Target(A, B, C)
    eigs = np.linalg.eigvals(A)
    worst = eigs[np.argmax(eigs.real)]
    if not hurwitz(worst.real) and worst.real >= 0:
        raise InvalidInputError(
            f"{label} is not stable: eigenvalue {worst:.6g} has real part >= 0 "
            "(its H2 norm is infinite)"
            )
    if not hurwitz(worst.real):
        # The same margin as for the controller's linearizations: a pole this close to
        # the imaginary axis makes the H2 norm a matter of rounding.
        raise InvalidInputError(
            f"{label} is numerically marginal: eigenvalue {worst:.6g} has real part "
            f"within {HURWITZ_MARGIN:g} of 0 (its H2 norm is not reliable in float64)"
            )
    return Target(A, B, C)


def as_target(system, label: str = "target") -> Target:
    """Validate one target: stable and strictly proper.

    Validate one target (stable, strictly proper): :func:`as_system` with ``stable=True``.

    Parameters
    ----------
    system : control.StateSpace, scipy.signal.StateSpace, control.TransferFunction or (A, B, C)
        The system.
    label : str
        How error messages name it.

    Returns
    -------
    Target
    """
    return as_system(system, label, stable=True)


class Plant(Target):
    """A validated plant ``(A, B, C)``, stable or not.

    A validated plant ``(A, B, C)`` (strictly proper, continuous time, any stability).

    Parameters
    ----------
    A : (n, n) ndarray
        State matrix.
    B : (n, m) ndarray
        Input matrix.
    C : (p, n) ndarray
        Output matrix.
    """


def as_plant(system, label: str = "plant") -> Plant:
    """Validate a plant: a target that may be unstable.

    Validate a plant: like a target, but it may be unstable (that is why it is controlled).

    Parameters
    ----------
    system : control.StateSpace, scipy.signal.StateSpace, control.TransferFunction or (A, B, C)
        The plant.
    label : str
        How error messages name it.

    Returns
    -------
    Plant
    """
    return Plant(*as_system(system, label, stable=False))


def as_targets(targets: Sequence) -> list[Target]:
    """Validate a set of targets with common sizes.

    Validate a set of targets (see :func:`as_target`) with common input/output sizes.

    Parameters
    ----------
    targets : sequence
        Systems as :func:`as_target` accepts them (a single system is a set of one).

    Returns
    -------
    list of Target
        Float64 copies, in the given order.  Error messages name targets by their
        zero-based index (``"target 0"`` is the first).
    """
    if isinstance(targets, (control.StateSpace, scipy.signal.StateSpace, Target,
                            control.TransferFunction)) or _is_matrix_triple(targets):
        targets = [targets]
    try:
        items = list(targets)
    except TypeError:
        raise InvalidInputError(
            f"targets must be a sequence of systems, got {type(targets).__name__}") from None
    if not items:
        raise InvalidInputError("targets is empty: at least one target system is needed")
    out = [as_target(t, f"target {i}") for i, t in enumerate(items)]
    m, p = out[0].m, out[0].p
    for i, t in enumerate(out):
        if (t.m, t.p) != (m, p):
            raise InvalidInputError(
                f"target {i} has {t.m} inputs and {t.p} outputs, but target 0 has "
                f"{m} inputs and {p} outputs: all targets must share them"
                )
    return out


def _is_matrix_triple(value) -> bool:
    """Whether ``value`` is one ``(A, B, C)`` (or ``(A, B, C, D)``) of matrices rather
    than a sequence of systems: its first item is a 2-D matrix, which no system is."""
    if not isinstance(value, (tuple, list)) or len(value) not in (3, 4):
        return False
    try:
        first = np.asarray(value[0])
    except (TypeError, ValueError):  # a ragged sequence: systems
        return False
    return first.ndim == 2


def to_statespace(target: Target, name: str | None = None) -> control.StateSpace:
    """A :class:`Target` as a python-control ``StateSpace`` with zero feedthrough.

    Parameters
    ----------
    target : Target
        The system.
    name : str, optional
        Name of the returned system.

    Returns
    -------
    control.StateSpace
    """
    return control.ss(target.A, target.B, target.C, np.zeros((target.p, target.m)), name=name)


def h2_norm_squared(target: Target) -> float:
    """``||Sigma||_H2^2 = tr(C P C^T)`` with the controllability Gramian ``P``.

    This is also the cost of approximating ``target`` by a controller whose output
    matrix is zero, the trivial value the multi-task cost must beat.

    Parameters
    ----------
    target : Target
        A stable system.

    Returns
    -------
    float
    """
    return h2_squared(*as_target(target))


def _rss_poles(n: int, rng: np.random.Generator) -> np.ndarray:
    # python-control's rss (and MATLAB's): real poles -exp(randn), complex pairs
    # -exp(randn) +/- 3j exp(randn), occasionally repeated.
    p_repeat, p_real = 0.05, 0.6
    poles = np.zeros(n, dtype=complex)
    i = 0
    while i < n:
        if rng.random() < p_repeat and i != 0 and i != n - 1:
            if poles[i - 1].imag == 0:
                poles[i] = poles[i - 1]
                i += 1
            else:
                poles[i:i + 2] = poles[i - 2:i]
                i += 2
        elif rng.random() < p_real or i == n - 1:
            poles[i] = -np.exp(rng.standard_normal())
            i += 1
        else:
            poles[i] = complex(-np.exp(rng.standard_normal()), 3.0 * np.exp(rng.standard_normal()))
            poles[i + 1] = poles[i].conjugate()
            i += 2
    return poles


def _random_target(n: int, m: int, p: int, rng: np.random.Generator) -> Target:
    poles = _rss_poles(n, rng)
    A = np.zeros((n, n))
    i = 0
    while i < n:
        if poles[i].imag == 0:
            A[i, i] = poles[i].real
            i += 1
        else:
            A[i, i] = A[i + 1, i + 1] = poles[i].real
            A[i, i + 1] = poles[i].imag
            A[i + 1, i] = -poles[i].imag
            i += 2
    while True:
        T = rng.standard_normal((n, n))
        if np.linalg.cond(T) < 1e12:
            break
    A = np.linalg.solve(T, A) @ T
    B = rng.standard_normal((n, m))
    C = rng.standard_normal((p, n))
    p_mask = 0.8
    while True:
        b_mask = rng.random((n, m)) < p_mask
        if b_mask.any():
            break
    while True:
        c_mask = rng.random((p, n)) < p_mask
        if c_mask.any():
            break
    return Target(A, B * b_mask, C * c_mask)


def random_targets(
    M: int, n: int = 2, *, inputs: int = 1, outputs: int = 1, seed=0
) -> list[control.StateSpace]:
    """Draw ``M`` random stable, strictly proper systems.

    Draw ``M`` random stable, strictly proper systems as python-control's ``rss`` does.

    The distribution is that of :func:`control.rss` (and MATLAB's ``rss``) with
    ``strictly_proper=True``: poles ``-exp(randn)`` (60 %) or complex pairs
    ``-exp(randn) +/- 3j exp(randn)``, occasionally repeated, a random similarity
    transform, and ``B``, ``C`` with Gaussian entries of which each is kept with
    probability 0.8.  Unlike ``control.rss`` it draws from an explicit
    :class:`numpy.random.Generator`, so every set is reproducible from its seed.

    Parameters
    ----------
    M : int
        Number of systems.
    n : int
        State dimension of each system (the paper uses ``n = 2``).
    inputs, outputs : int
        Input and output sizes (the paper uses SISO systems).
    seed : int or numpy.random.Generator
        Seed of the draw.

    Returns
    -------
    list of control.StateSpace
    """
    for name, value in (("M", M), ("n", n), ("inputs", inputs), ("outputs", outputs)):
        check_positive_int(name, value)
    if not isinstance(seed, (np.random.Generator, np.random.SeedSequence)):
        seed = check_seed("seed", seed)
    rng = np.random.default_rng(seed)
    return [
        to_statespace(_random_target(int(n), int(inputs), int(outputs), rng))
        for _ in range(int(M))
    ]
