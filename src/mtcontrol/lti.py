"""General numerics of linear time-invariant systems.

General numerics of linear time-invariant systems ``(A, B, C)`` with zero feedthrough.

Nothing here is specific to the paper: Gramians by Lyapunov equations, balanced
minimal realizations (square-root method), the H-infinity norm, the peak of the impulse
response ``sup_t ||C e^{At} B||_2``, impulse responses by exact matrix-exponential
stepping, poles and spectral abscissae, and the package's one Hurwitz test
(:func:`hurwitz`).  Squared H2 norms and H2 errors, which must hold
on every realization, are :mod:`mtcontrol.h2`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg
from scipy.optimize import minimize_scalar

from ._defaults import HURWITZ_MARGIN
from .exceptions import InvalidInputError, MissingDependencyError

try:  # SLICOT, the optional extra mtcontrol[slycot]
    import slycot
except ImportError:  # pragma: no cover - depends on the installation
    slycot = None

__all__ = ["gramians", "HSV_RTOL", "BalancedRealization", "balanced_realization", "hinf_norm",
           "HINF_METHODS", "peak_norm", "time_grid", "impulse_response", "poles",
           "spectral_abscissa", "hurwitz", "is_hurwitz"]

#: The methods of :func:`hinf_norm`.
HINF_METHODS = ("auto", "slycot", "scipy")

_EPS = np.finfo(float).eps


def gramians(A, B, C):
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    Q = scipy.linalg.solve_continuous_lyapunov(A.T, -C.T @ C)
    return (P + P.T) / 2, (Q + Q.T) / 2


def _psd_factor(P):
    """``L`` with ``P = L L^T`` for a symmetric positive semidefinite Gramian.

    Eigenvalues at or below ``n eps lambda_max`` are rounding noise of the Lyapunov solve
    (a Cholesky factor would turn them into entries of order ``sqrt(eps)``, which would
    make an exactly uncontrollable direction look like a Hankel singular value of
    relative size ``1e-8``), so they are set to zero.
    """
    w, V = np.linalg.eigh(P)
    top = max(float(w[-1]), 0.0) if w.size else 0.0
    w = np.where(w > P.shape[0] * _EPS * top, w, 0.0)
    return V * np.sqrt(w)


#: Hankel singular values at or below ``HSV_RTOL * sigma_1`` count as zero: they decide the
#: order ``R`` of the minimal realization.  With the Gramian factors of
#: :func:`_psd_factor`, the singular values of an exactly non-minimal part come out near
#: ``1e-17 sigma_1`` while genuine ones of random targets stay above ``1e-11 sigma_1``.
HSV_RTOL = 1e-10


def _square_root_step(A, B, C, R=None, rtol=HSV_RTOL):
    """One pass of the square-root method; ``R`` given: keep that many states."""
    P, Q = gramians(A, B, C)
    Lc, Lo = _psd_factor(P), _psd_factor(Q)
    U, s, Vt = np.linalg.svd(Lo.T @ Lc)
    if R is None:
        R = int(np.sum(s > rtol * s[0])) if s.size and s[0] > 0 else 0
    U, sig, V = U[:, :R], s[:R], Vt[:R].T
    T = (Lc @ V) / np.sqrt(sig)
    Tinv = (U / np.sqrt(sig)).T @ Lo.T
    return Tinv @ A @ T, Tinv @ B, C @ T, sig, s[R:]


@dataclass(frozen=True)
class BalancedRealization:
    """A balanced minimal realization ``(A, B, C)`` of order ``R``.

    Attributes
    ----------
    A : (R, R) ndarray
    B : (R, m) ndarray
    C : (p, R) ndarray
    hankel_singular_values : (R,) ndarray
        Decreasing; both Gramians of ``(A, B, C)`` equal their diagonal matrix.
    discarded : ndarray
        The Hankel singular values of the given realization that were treated as zero
        (at or below ``rtol * sigma_1``).
    rtol : float
        The relative tolerance that decided ``R``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    hankel_singular_values: np.ndarray
    discarded: np.ndarray
    rtol: float

    @property
    def R(self) -> int:
        """Order of the minimal realization."""
        return self.A.shape[0]


def balanced_realization(A, B, C, *, rtol=HSV_RTOL) -> BalancedRealization:
    """Balanced minimal realization by the square-root method.

    Balanced minimal realization by the square-root method (Tombs and Postlethwaite).

    With Gramian factors ``P = Lc Lc^T`` and ``Q = Lo Lo^T`` (:func:`_psd_factor`) and
    the SVD ``Lo^T Lc = U S V^T``, the Hankel singular values are ``diag(S)``; those at
    or below ``rtol * sigma_1`` count as zero and their directions (uncontrollable or
    unobservable ones) are dropped, leaving order ``R``, and
    ``T = Lc V S^{-1/2}``, ``T^+ = S^{-1/2} U^T Lo^T`` give ``(T^+ A T, T^+ B, C T)``.
    A second square-root pass on that realization (no further truncation) removes the
    rounding the first transformation left: its Gramians then equal ``diag(S)`` to about
    ``1e-13 sigma_1`` (one pass leaves up to about ``1e-8 sigma_1`` on random targets).

    Exactly non-minimal directions (a target repeated, a masked input or output) are
    found reliably.  A direction whose Gramian eigenvalue is at rounding level is
    dropped too: its Hankel singular value, at most ``sqrt(n eps ||P|| ||Q||)`` (about
    ``4e-8`` times the scale), cannot be resolved from Gramians, so the realization
    matches the transfer function to twice that per dropped state (a Cholesky-factor
    Lyapunov solver, e.g. Slycot's, would resolve it).

    Parameters
    ----------
    A : (n, n) array_like
        Hurwitz.
    B : (n, m) array_like
    C : (p, n) array_like
    rtol : float
        Relative tolerance on the Hankel singular values that decides the order ``R``
        (default :data:`HSV_RTOL`).

    Returns
    -------
    BalancedRealization
    """
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    if not (rtol >= 0):
        raise ValueError(f"rtol must be >= 0, got {rtol!r}")
    if not is_hurwitz(A):
        raise ValueError("balanced_realization needs a Hurwitz A (the Gramians are infinite)")
    Ab, Bb, Cb, sig, discarded = _square_root_step(A, B, C, rtol=rtol)
    R = sig.size
    if R:
        # The second pass keeps R states; when rounding leaves one of its singular values
        # at zero the pass is rejected below, so its divisions by zero are expected.
        with np.errstate(divide="ignore", invalid="ignore"):
            A2, B2, C2, sig2, _ = _square_root_step(Ab, Bb, Cb, R=R)
        if np.all(np.isfinite(A2)) and sig2[-1] > rtol * sig2[0]:
            Ab, Bb, Cb, sig = A2, B2, C2, sig2
    return BalancedRealization(Ab, Bb, Cb, sig, discarded, float(rtol))


def _sigma_max(A, B, C, w):
    """``||G(j w)||_2`` for an array of frequencies."""
    w = np.atleast_1d(np.asarray(w, dtype=float))
    n = A.shape[0]
    G = C @ np.linalg.solve(1j * w[:, None, None] * np.eye(n) - A,
                            np.broadcast_to(B.astype(complex), (w.size,) + B.shape))
    return np.linalg.norm(G, 2, axis=(1, 2))


def _distinct(x, rtol=1e-9):
    """Sorted values of ``x`` with near-duplicates removed, so that the grid neighbours
    of a local maximum bracket the true maximum (a complex pair gives the same
    frequency twice up to rounding)."""
    x = np.sort(np.asarray(x, dtype=float))
    keep = np.concatenate([[True], np.diff(x) > rtol * np.abs(x[1:])])
    return x[keep]


def _frequency_peak(A, B, C, lam):
    """An attained ``max_w ||G(jw)||_2``: log grid plus the modes' frequencies, refined."""
    mags = np.abs(lam)
    lo, hi = max(float(mags.min()), 1e-12) * 1e-4, max(float(mags.max()), 1e-12) * 1e4
    w = _distinct(np.concatenate([[0.0], np.geomspace(lo, hi, 801), np.abs(lam.imag), mags]))
    g = _sigma_max(A, B, C, w)
    left = np.concatenate([[-np.inf], g[:-1]])
    right = np.concatenate([g[1:], [-np.inf]])
    peaks = np.flatnonzero((g >= left) & (g >= right))
    best = float(g.max())
    for k in peaks[np.argsort(g[peaks])[::-1][:6]]:
        a, b = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
        if b > a:
            res = minimize_scalar(lambda x: -_sigma_max(A, B, C, x)[0], bounds=(a, b),
                                  method="bounded", options={"xatol": 1e-12 * b})
            best = max(best, float(-res.fun))
    return best


def hinf_norm(A, B, C, *, tol=1e-10, method="auto") -> float:
    """H-infinity norm of ``(A, B, C)`` (zero feedthrough, ``A`` Hurwitz).

    ``method="slycot"`` (the default ``"auto"`` where Slycot is installed, the extra
    ``mtcontrol[slycot]``): SLICOT's ``ab13dd`` (the Bruinsma-Steinbuch iteration on
    the equilibrated system), and the frequency response at the peak frequency it
    reports; the larger is returned.

    ``method="scipy"`` (``"auto"`` without Slycot): python-control's
    :func:`control.system_norm` (``p="inf"``, its SciPy Hamiltonian bisection)
    checked against an attained frequency-response peak ``max_w ||G(jw)||_2`` (log
    grid, the modes' frequencies, refined by Brent's method); the larger of the two
    is returned.

    Three limits of that routine (python-control 0.10.2) are worked around: its
    bisection starts from [0, 1] and never ends for a zero system, so the gain is scaled
    by the frequency peak first and a zero system (its response vanishes at all the
    sampled frequencies, which a nonzero rational function cannot do) returns 0; it
    fails unless ``p = m``, so a non-square system is padded with zero inputs or outputs
    (norm unchanged); and it decides "eigenvalue on the imaginary axis" with an absolute
    tolerance of 1e-8, which for badly scaled realizations ends the bisection early and
    underestimates the norm (by up to about 1e-5 relative on random targets; it was
    never found to overestimate by more than 1e-9 relative), which the attained peak
    corrects.
    """
    if method not in HINF_METHODS:
        raise InvalidInputError(f"method must be one of {HINF_METHODS}, got {method!r}")
    if method == "slycot" and slycot is None:
        raise MissingDependencyError("method='slycot' needs Slycot: pip install "
                                     "'mtcontrol[slycot]'")
    A, B, C = (np.asarray(M, dtype=float) for M in (A, B, C))
    n = A.shape[0]
    if n == 0 or not np.any(B) or not np.any(C):
        return 0.0
    if method == "slycot" or (method == "auto" and slycot is not None):
        return _hinf_slycot(A, B, C, tol)
    lam = np.linalg.eigvals(A)
    peak = _frequency_peak(A, B, C, lam)
    if peak <= 1e-300:
        return 0.0
    p, m = C.shape[0], B.shape[1]
    B = np.hstack([B, np.zeros((n, max(p - m, 0)))])
    C = np.vstack([C, np.zeros((max(m - p, 0), n))])
    sys = control.ss(A, B / peak, C, np.zeros((C.shape[0], B.shape[1])))
    value = control.system_norm(sys, p="inf", tol=tol, method="scipy", print_warning=False)
    return max(float(value) * peak, peak)


def _hinf_slycot(A, B, C, tol):
    """:func:`hinf_norm` by SLICOT's ``ab13dd``."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    gpeak, fpeak = slycot.ab13dd("C", "I", "S", "Z", n, m, p, A, np.eye(n), B, C,
                                 np.zeros((p, m)), tol)
    at_peak = float(_sigma_max(A, B, C, float(fpeak))[0]) if np.isfinite(fpeak) else 0.0
    return max(float(gpeak), at_peak)


def _peak_grid_values(A, B, C, h, K):
    """``||C e^{A k h} B||_2`` for ``k = 0..K-1`` by exact stepping with ``e^{A h}``.

    Powers ``Phi^j`` for ``j < s`` (``s ~ sqrt(K)``) are formed once; block ``a`` of the
    grid is then one batched product ``(C Phi^j) (Phi^{s a} B)``, so the work in Python is
    ``O(sqrt(K))`` steps.
    """
    n = A.shape[0]
    Phi = scipy.linalg.expm(A * h)
    s = max(1, int(math.ceil(math.sqrt(K))))
    powers = np.empty((s, n, n))
    powers[0] = np.eye(n)
    for j in range(1, s):
        powers[j] = powers[j - 1] @ Phi
    CP = C @ powers                                    # (s, p, n)
    Phi_s = powers[-1] @ Phi
    out = np.empty(s * int(math.ceil(K / s)))
    Y = B.copy()
    for a in range(int(math.ceil(K / s))):
        G = CP @ Y                                     # (s, p, m)
        out[a * s:(a + 1) * s] = _spectral_norms(G)
        Y = Phi_s @ Y
    return out[:K]


def _spectral_norms(G):
    if G.shape[-1] == 1 or G.shape[-2] == 1:
        return np.sqrt(np.sum(G * G, axis=(-2, -1)))
    return np.linalg.norm(G, 2, axis=(-2, -1))


def peak_norm(A, B, C, *, points_per_radian=8.0, decay=36.0, max_points=400_000, refine=8):
    """``(sup_t ||C e^{At} B||_2, argmax t)`` for Hurwitz ``A``.

    The grid is the union, over the eigenvalues ``lambda`` of ``A``, of a uniform grid
    with step ``1 / (points_per_radian |lambda|)`` on ``[0, decay / |Re lambda|]`` (where
    that mode has decayed by ``e^-36``): wherever a mode is alive its own resolution is
    present.  A grid longer than ``max_points`` is coarsened to that many points.  The
    ``refine`` largest local maxima of the merged grid are then polished with bounded
    Brent searches on the exact ``||C expm(A t) B||_2`` between their grid neighbours.
    """
    lam = np.linalg.eigvals(A)
    keys = {}
    for mu in lam:
        keys[(round(abs(mu), 10), round(abs(mu.real), 10))] = (abs(mu), abs(mu.real))
    times, values = [np.zeros(1)], [_spectral_norms((C @ B)[None])]
    for mag, re in keys.values():
        T = decay / re
        h = 1.0 / (points_per_radian * mag)
        K = int(min(math.ceil(T / h), max_points)) + 1
        h = T / (K - 1)
        times.append(h * np.arange(K))
        values.append(_peak_grid_values(A, B, C, h, K))
    t = np.concatenate(times)
    f = np.concatenate(values)
    order = np.argsort(t, kind="stable")
    t, f = t[order], f[order]
    keep = np.concatenate([[True], np.diff(t) > 1e-9 * t[1:]])
    t, f = t[keep], f[keep]
    left = np.concatenate([[-np.inf], f[:-1]])
    right = np.concatenate([f[1:], [-np.inf]])
    peaks = np.flatnonzero((f >= left) & (f >= right))
    peaks = peaks[np.argsort(f[peaks])[::-1][:refine]]

    def norm_at(tau):
        return float(_spectral_norms((C @ scipy.linalg.expm(A * tau) @ B)[None])[0])

    best_t, best_f = float(t[peaks[0]]), float(f[peaks[0]])
    for k in peaks:
        lo, hi = t[max(k - 1, 0)], t[min(k + 1, t.size - 1)]
        if hi > lo:
            res = minimize_scalar(lambda tau: -norm_at(tau), bounds=(lo, hi), method="bounded",
                                  options={"xatol": 1e-12 * max(1.0, hi)})
            if -res.fun > best_f:
                best_t, best_f = float(res.x), float(-res.fun)
        if f[k] > best_f:
            best_t, best_f = float(t[k]), float(f[k])
    return best_f, best_t


def time_grid(T):
    T = np.asarray(T, dtype=float)
    if T.ndim != 1 or T.size < 2 or np.any(np.diff(T) <= 0) or T[0] < 0:
        raise ValueError("T must be an increasing 1-D array of times >= 0 with at least 2 points")
    return T


def impulse_response(loop, T, *, input=0) -> np.ndarray:
    """Exact impulse response ``y(t) = C e^{A t} B e_input`` on the grid ``T``.

    On a uniform grid the state is propagated by the one-step matrix exponential (exact
    up to rounding); otherwise ``e^{A t}`` is evaluated at each time.

    Returns
    -------
    (len(T), p) ndarray
    """
    T = time_grid(T)
    A, B, C = (np.asarray(M, dtype=float) for M in (loop.A, loop.B, loop.C))
    x = scipy.linalg.expm(A * T[0]) @ B[:, input]
    dt = np.diff(T)
    out = np.empty((T.size, C.shape[0]))
    out[0] = C @ x
    if np.allclose(dt, dt[0], rtol=1e-9, atol=0):
        E = scipy.linalg.expm(A * dt[0])
        for k in range(1, T.size):
            x = E @ x
            out[k] = C @ x
    else:
        for k in range(1, T.size):
            out[k] = C @ scipy.linalg.expm(A * T[k]) @ B[:, input]
    return out


def poles(loop) -> np.ndarray:
    """Poles of a loop (eigenvalues of its ``A``), sorted by decreasing real part."""
    A = loop.A if isinstance(loop, control.StateSpace) else np.asarray(loop, dtype=float)
    lam = np.linalg.eigvals(A)
    return lam[np.argsort(-lam.real)]


def spectral_abscissa(loop) -> float:
    """The largest real part of the loop's poles (stable: :func:`hurwitz` of it).

    Parameters
    ----------
    loop : control.StateSpace or (A, B, C)
        A system (only its state matrix is used).

    Returns
    -------
    float
    """
    return float(poles(loop)[0].real)


def hurwitz(abscissa, shift=0.0):
    """Whether spectral abscissae are Hurwitz: the one test.

    Whether spectral abscissae are those of Hurwitz matrices: the package's one test.

    A matrix counts as Hurwitz when its eigenvalues lie left of ``shift -
    HURWITZ_MARGIN`` (``HURWITZ_MARGIN`` of ``mtcontrol._defaults``, 1e-9): a pole
    closer to the line than that makes an H2 norm a matter of rounding.

    Parameters
    ----------
    abscissa : float or array_like
        Largest real part(s) of the eigenvalues.
    shift : float
        The line the poles must lie left of (0: the imaginary axis).

    Returns
    -------
    bool or ndarray of bool
    """
    out = np.asarray(abscissa) < shift - HURWITZ_MARGIN
    return bool(out) if out.ndim == 0 else out


def is_hurwitz(A) -> bool:
    """Whether a square matrix (or a loop's ``A``) is Hurwitz, by :func:`hurwitz`.

    Parameters
    ----------
    A : (n, n) array_like or control.StateSpace

    Returns
    -------
    bool
    """
    return hurwitz(float(poles(A)[0].real))
