"""Fitting the neural controller to a set of targets: optimizers, starts and results.

:func:`fit` minimizes the multi-task H2 cost (paper eq. 5) over ``W``, ``B``, ``C`` and
the per-task pre-activations ``z_i`` (``D_i = sigmoid(z_i)``, Theorem 1's coordinate),
and returns a :class:`FitResult`.  Three methods:

``"multistart"`` (default)
    Starts (the Theorem 3 construction and random ones with self-inhibited neurons,
    :func:`random_starts`; how many and how long: :func:`default_budget`) run as one
    batch by a trust-region SR1 method (:func:`batch_trust_region`) with periodic
    finite-difference Hessians, in the coordinates ``arcsinh(theta)``
    (:class:`SinhCoordinates`), pruned by successive halving (:func:`halving_schedule`)
    to the 2 best, which run on to ``maxiter``.  The problem is strongly non-convex and
    its good minima lie far out (fast neurons, saturated gains), along valleys in which
    parameters grow by orders of magnitude; on random target sets this finds lower
    costs than 20 BFGS runs of 3000 iterations in a small fraction of their time
    (``benchmarks/fit_quality.py``, ``benchmarks/RESULTS.md``).
``"bfgs"``
    Quasi-Newton from several random starts run as one batch (:func:`batch_bfgs`), the
    best one kept.
``"paper-gd"``
    The paper's procedure: plain gradient descent on ``(W, B, C, D_i)`` with the
    Theorem 2 gradient, ``D_i`` kept inside ``[sigmoid(-z_max), sigmoid(z_max)]``.

All of them reject (or shorten) any step that leaves the set where every
``-I + D_i W`` is Hurwitz (the objective is ``inf`` outside it), so every accepted
iterate, and the result, has finite cost.
"""

from __future__ import annotations

import json
import math
from contextlib import contextmanager
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.linalg.lapack import dpotrf as potrf, dpotrs as potrs, dtrtrs as trtrs

from .activation import logit, sigmoid, softplus
from .controller import NeuralController
from .objective import MultiTaskObjective
from .targets import Target, as_targets, to_statespace

__all__ = ["fit", "FitResult", "batch_bfgs", "batch_trust_region", "batch_gradient_descent",
           "SinhCoordinates",
           "fd_hessian", "random_starts", "structured_starts", "initial_point",
           "default_budget", "halving_schedule", "METHODS", "FORMAT_VERSION"]

METHODS = ("multistart", "bfgs", "paper-gd")

#: Version of the JSON format written by :meth:`FitResult.save`.
FORMAT_VERSION = 1


class TaskViews:
    """Gains, equilibria and biases derived from ``pre_activation`` by Theorem 1.

    For a class with attributes ``controller`` and ``pre_activation`` (``z``):
    ``D = sigmoid(z)``, ``x_eq = softplus(z)``, ``bias = z - W x_eq``.
    """

    @property
    def D(self) -> np.ndarray:
        return sigmoid(self.pre_activation)

    @property
    def x_eq(self) -> np.ndarray:
        return softplus(self.pre_activation)

    @property
    def bias(self) -> np.ndarray:
        return self.controller.bias_for_pre_activation(self.pre_activation)[0]

    @property
    def N(self) -> int:
        return self.controller.N


@dataclass
class FitResult(TaskViews):
    """The outcome of :func:`fit`.

    Attributes
    ----------
    cost : float
        Weighted multi-task cost ``sum_i w_i ||Sigma_i^D - Sigma_i^L||^2``.
    task_costs : (M,) ndarray
        Unweighted per-task H2 errors.
    controller : NeuralController
        The fitted ``W``, ``B``, ``C``.
    pre_activation : (M, N) ndarray
        ``z_i = W x_eq,i + d_i``; ``D = sigmoid(z)``.
    D, bias, x_eq : (M, N) ndarray
        Gains, biases ``d_i`` and equilibria (Theorem 1).
    history : list of float
        Best cost after each iteration.
    success : bool
        Whether the optimizer met its convergence test (rather than ``maxiter``).
    message : str
    nit : int
        Iterations of the kept run.
    seconds : float
        Wall time of the fit.
    """

    cost: float
    task_costs: np.ndarray
    controller: NeuralController
    pre_activation: np.ndarray
    targets: list
    weights: np.ndarray
    z_max: float
    method: str
    seed: int | None
    success: bool
    message: str
    nit: int
    seconds: float
    history: list = field(default_factory=list)
    info: dict = field(default_factory=dict)

    @property
    def M(self) -> int:
        return len(self.targets)

    def linearized(self) -> list:
        """The linearizations ``(-I + D_i W, B, C)`` as ``control.StateSpace``."""
        c = self.controller
        return [to_statespace(Target(c.linearized_matrix(Di), c.B, c.C), f"linearized[{i}]")
                for i, Di in enumerate(self.D)]

    def __repr__(self) -> str:
        return (f"FitResult(cost={self.cost:.6g}, M={self.M}, N={self.N}, method={self.method!r}, "
                f"success={self.success}, nit={self.nit}, seconds={self.seconds:.2f})")

    # -- persistence -----------------------------------------------------------------
    def to_dict(self) -> dict:
        """The JSON-ready form written by :meth:`save` (see :meth:`load` for the schema)."""
        c = self.controller
        return {
            "format": "mtcontrol.FitResult",
            "version": FORMAT_VERSION,
            "cost": float(self.cost),
            "task_costs": np.asarray(self.task_costs, dtype=float).tolist(),
            "W": c.W.tolist(), "B": c.B.tolist(), "C": c.C.tolist(),
            "pre_activation": self.pre_activation.tolist(),
            "bias": self.bias.tolist(),
            "x_eq": self.x_eq.tolist(),
            "targets": [{"A": t.A.tolist(), "B": t.B.tolist(), "C": t.C.tolist()}
                        for t in self.targets],
            "weights": np.asarray(self.weights, dtype=float).tolist(),
            "z_max": None if np.isinf(self.z_max) else float(self.z_max),
            "method": self.method, "seed": self.seed, "success": bool(self.success),
            "message": self.message, "nit": int(self.nit), "seconds": float(self.seconds),
            "history": [float(h) for h in self.history],
            "info": _jsonable(self.info),
        }

    def save(self, path) -> Path:
        """Write the result as JSON (format ``mtcontrol.FitResult``, version 1).

        The file holds ``W``, ``B``, ``C``, the pre-activations ``z`` (``M`` x ``N``), the
        derived ``bias`` and ``x_eq``, the targets as ``{A, B, C}`` lists, weights,
        ``z_max`` (``null`` for none), the costs and optimizer diagnostics.  Parents are
        created; the file is written to a temporary name and renamed, so a crash never
        leaves half a file.
        """
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1))
        tmp.replace(path)
        return path

    @classmethod
    def from_dict(cls, data: dict) -> "FitResult":
        if data.get("format") != "mtcontrol.FitResult":
            raise ValueError("not an mtcontrol FitResult (missing format 'mtcontrol.FitResult')")
        if data.get("version") != FORMAT_VERSION:
            raise ValueError(f"unsupported FitResult version {data.get('version')!r} "
                             f"(this mtcontrol reads version {FORMAT_VERSION})")
        z_max = data.get("z_max")
        return cls(
            cost=float(data["cost"]), task_costs=np.array(data["task_costs"], dtype=float),
            controller=NeuralController(data["W"], data["B"], data["C"]),
            pre_activation=np.array(data["pre_activation"], dtype=float),
            targets=as_targets([(t["A"], t["B"], t["C"]) for t in data["targets"]]),
            weights=np.array(data["weights"], dtype=float),
            z_max=np.inf if z_max is None else float(z_max),
            method=data["method"], seed=data.get("seed"), success=bool(data["success"]),
            message=data["message"], nit=int(data["nit"]), seconds=float(data["seconds"]),
            history=list(data.get("history", [])), info=dict(data.get("info", {})),
        )

    @classmethod
    def load(cls, path) -> "FitResult":
        """Read a result written by :meth:`save`."""
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ValueError(f"cannot read FitResult from {path}: {exc}") from None
        return cls.from_dict(data)


def _jsonable(obj):
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        return obj.item()
    return obj


# ---------------------------------------------------------------------------------------
# Starts
# ---------------------------------------------------------------------------------------

def random_starts(objective: MultiTaskObjective, count: int, rng: np.random.Generator,
                  *, radius: float = 0.9, self_inhibition=None, z_scale: float = 1.0):
    """Random feasible starting vectors, shape (count, P).

    ``W = R - diag(a)`` with ``R`` Gaussian scaled to spectral norm ``radius < 1`` and
    ``a = 0`` (default) or, with ``self_inhibition = (lo, hi)``, ``a`` log-uniform in
    ``[lo, hi]``.  Every ``-I + D_i W = -(I + D_i diag(a)) + D_i R`` is then Hurwitz
    whatever the ``z_i``: its symmetric part is below ``-(1 - radius) I`` because every
    gain lies in (0, 1).  ``B`` and ``C`` have entries ``N(0, 1/N)``; ``z`` entries
    ``N(0, z_scale^2)``, clipped to ``0.9 z_max``.
    """
    if not 0 < radius < 1:
        raise ValueError(f"radius must lie in (0, 1), got {radius!r}")
    N, m, p, M = objective.N, objective.m, objective.p, objective.M
    W = rng.standard_normal((count, N, N))
    W *= radius / np.linalg.norm(W, 2, axis=(1, 2))[:, None, None]
    if self_inhibition is not None:
        lo, hi = self_inhibition
        a = np.exp(rng.uniform(np.log(lo), np.log(hi), (count, N)))
        W -= a[:, :, None] * np.eye(N)
    B = rng.standard_normal((count, N, m)) / np.sqrt(N)
    C = rng.standard_normal((count, p, N)) / np.sqrt(N)
    z = np.clip(z_scale * rng.standard_normal((count, M, N)),
                -0.9 * objective.z_max, 0.9 * objective.z_max)
    return objective.pack(W, B, C, z)


def structured_starts(objective: MultiTaskObjective) -> np.ndarray:
    """Starts built from the targets, shape (k, P), k in {0, 1}.

    The controller of the proof of Theorem 3 (:func:`mtcontrol.bounds.upper_bound`): the
    balanced truncation of the parallel system of all targets, realized with every
    ``D_i = 1/2`` -- one linearization for all tasks, whose cost is the bound's
    construction cost.  Empty if :mod:`mtcontrol.bounds` is not available or the
    construction is infeasible.
    """
    try:
        from .bounds import upper_bound
    except ImportError:  # pragma: no cover - the bounds module is optional here
        return np.zeros((0, objective.n_params))
    targets = [Target(t.A, t.B, t.C) for t in objective.targets]
    try:
        c = upper_bound(targets, objective.N).construction
    except (ValueError, np.linalg.LinAlgError, ArithmeticError):
        return np.zeros((0, objective.n_params))
    x = objective.pack(c.W, c.B, c.C, np.clip(c.pre_activation, -0.9 * objective.z_max,
                                               0.9 * objective.z_max))[None]
    return x[np.isfinite(objective.evaluate(x)[0])]


# ---------------------------------------------------------------------------------------
# Optimizers
# ---------------------------------------------------------------------------------------

@dataclass
class BatchResult:
    """Final state of :func:`batch_bfgs` or :func:`batch_gradient_descent` per run."""

    x: np.ndarray
    cost: np.ndarray
    nit: np.ndarray
    converged: np.ndarray
    history: list


def _backtrack(evaluate, x, f, g, p, t0, active, c1=1e-4, shrink=0.5, max_halvings=40):
    """Armijo backtracking for every active run at once; infeasible trials count as failures.

    Returns the step taken (0 where none was accepted) and the new points, costs, grads.
    """
    K = x.shape[0]
    t = t0.copy()
    slope = np.einsum("kp,kp->k", g, p)
    pending = active.copy()
    x_new, f_new, g_new = x.copy(), f.copy(), g.copy()
    step = np.zeros(K)
    for _ in range(max_halvings):
        idx = np.flatnonzero(pending)
        if idx.size == 0:
            break
        trial = x[idx] + t[idx, None] * p[idx]
        ft, gt = evaluate(trial)
        ok = np.isfinite(ft) & (ft <= f[idx] + c1 * t[idx] * slope[idx])
        acc = idx[ok]
        x_new[acc], f_new[acc], g_new[acc], step[acc] = trial[ok], ft[ok], gt[ok], t[acc]
        pending[acc] = False
        t[idx[~ok]] *= shrink
    return step, x_new, f_new, g_new


def _stop_stalled(window, f, active, converged, ftol, patience):
    """Record ``f`` in ``window``; stop (in place) the active runs whose cost fell by less
    than a relative ``ftol`` per iteration over the last ``patience`` iterations."""
    window.append(f.copy())
    if len(window) > patience:
        old = window.pop(0)
        slow = active & ((old - f) <= ftol * patience * np.abs(f))
        converged |= slow
        active &= ~slow


def _evaluate_starts(objective, x):
    """Cost and gradient at the starts, which must all be feasible."""
    f, g = objective.evaluate(x)
    if not np.all(np.isfinite(f)):
        bad = int(np.flatnonzero(~np.isfinite(f))[0])
        raise ValueError(f"start {bad} is infeasible (some -I + D_i W is not Hurwitz)")
    return f, g


def batch_bfgs(objective, x0, *, maxiter=1000, gtol=1e-10, ftol=1e-13, patience=30,
               callback=None):
    """BFGS with Armijo backtracking, run for a batch of starts in lock step.

    Each run keeps its own dense inverse-Hessian estimate; all trial points of an
    iteration are evaluated in one call of ``objective.evaluate``.  A run stops when its
    gradient norm falls below ``gtol * (1 + |f|)`` or its cost has decreased by less
    than a relative ``ftol`` per iteration over ``patience`` iterations.

    Parameters
    ----------
    objective : object with ``evaluate(X) -> (costs, grads)``
    x0 : (K, P) ndarray
        Feasible starts (finite cost).
    callback : callable, optional
        Called as ``callback(iteration, costs)`` after each iteration.
    """
    x = np.array(x0, dtype=float)
    K, P = x.shape
    f, g = _evaluate_starts(objective, x)
    H = np.broadcast_to(np.eye(P), (K, P, P)).copy()
    scaled = np.zeros(K, dtype=bool)
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    nit = np.zeros(K, dtype=int)
    best_window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        gnorm = np.linalg.norm(g, axis=1)
        done = active & (gnorm <= gtol * (1 + np.abs(f)))
        converged |= done
        active &= ~done
        if not active.any():
            break
        p = -np.einsum("kpq,kq->kp", H, g)
        uphill = np.einsum("kp,kp->k", p, g) >= 0
        H[uphill] = np.eye(P)
        p[uphill] = -g[uphill]
        # First step of a run: unit length in parameter space, as BFGS has no scale yet.
        t0 = np.where(scaled, 1.0, 1.0 / np.maximum(np.linalg.norm(p, axis=1), 1e-300))
        t0 = np.minimum(t0, 1.0)
        step, x_new, f_new, g_new = _backtrack(objective.evaluate, x, f, g, p, t0, active)
        moved = active & (step > 0)
        failed = active & ~moved
        # A failed line search with a curvature estimate: retry from steepest descent next time.
        retry = failed & scaled
        H[retry] = np.eye(P)
        scaled[retry] = False
        stalled = failed & ~retry
        converged |= stalled & (gnorm <= 1e-6 * (1 + np.abs(f)))
        active &= ~stalled
        s = x_new - x
        y = g_new - g
        sy = np.einsum("kp,kp->k", s, y)
        upd = moved & (sy > 1e-12 * np.linalg.norm(s, axis=1) * np.linalg.norm(y, axis=1))
        first = upd & ~scaled
        if first.any():  # Nocedal & Wright (6.20): scale H0 before the first update.
            yy = np.einsum("kp,kp->k", y[first], y[first])
            H[first] = (sy[first] / yy)[:, None, None] * np.eye(P)
            scaled[first] = True
        if upd.any():  # the BFGS inverse update, all runs at once
            Hk, sk, yk = H[upd], s[upd], y[upd]
            rho = 1.0 / sy[upd]
            Hy = np.einsum("kpq,kq->kp", Hk, yk)
            yHy = np.einsum("kp,kp->k", yk, Hy)
            H[upd] = (Hk + ((rho * rho * yHy + rho)[:, None, None] * sk[:, :, None] * sk[:, None, :])
                      - rho[:, None, None] * (Hy[:, :, None] * sk[:, None, :]
                                              + sk[:, :, None] * Hy[:, None, :]))
        x, f, g = x_new, f_new, g_new
        nit[moved] += 1
        _stop_stalled(best_window, f, active, converged, ftol, patience)
        history.append(float(np.min(f)))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history)


def fd_hessian(objective, x, g, *, rel=1e-6):
    """Hessians at the points ``x`` (R, P) by forward differences of analytic gradients.

    All ``R * P`` perturbed points go to ``objective.evaluate`` in one batch.  The step
    in coordinate ``j`` is ``rel * (1 + |x_j|)``; a coordinate whose forward point is
    infeasible (the point sits at the edge of the Hurwitz set) is differenced backwards.
    The result is symmetrized.

    Returns
    -------
    H : (R, P, P) ndarray
    ok : (R,) bool ndarray
        False where some column could be differenced neither way (its ``H`` is not valid).
    """
    x = np.asarray(x, dtype=float)
    R, P = x.shape
    h = rel * (1.0 + np.abs(x))
    eye = np.eye(P)
    cols = np.empty((R, P, P))
    bad = np.ones((R, P), dtype=bool)
    for sign in (1.0, -1.0):
        r, j = np.nonzero(bad)
        if r.size == 0:
            break
        hj = sign * h[r, j]
        f_t, g_t = objective.evaluate(x[r] + hj[:, None] * eye[j])
        fine = np.isfinite(f_t)
        cols[r[fine], j[fine]] = (g_t[fine] - g[r[fine]]) / hj[fine, None]
        bad[r[fine], j[fine]] = False
    ok = ~bad.any(axis=1)
    H = 0.5 * (cols + np.swapaxes(cols, 1, 2))
    return H, ok


def _trust_region_steps(ev, Q, gt, delta):
    """Solve ``min g.p + p.H p / 2`` subject to ``|p| <= delta``, for each run.

    Takes the eigendecomposition ``H = Q diag(ev) Q^T`` (``np.linalg.eigh``) and
    ``gt = Q^T g``, so that several radii can be tried on one decomposition.  Exact
    solution: the Newton
    step if ``H`` is positive definite and the step fits, else ``p(s) = -(H + s I)^-1 g``
    on the boundary, with ``s > max(0, -ev_min)`` found by the safeguarded Newton
    iteration of More and Sorensen on ``1/delta - 1/|p(s)|``; in the "hard case" (``g``
    nearly orthogonal to the lowest eigenvector) the lowest eigenvector is added to
    reach the boundary.

    Returns
    -------
    p : (R, P) ndarray
    predicted : (R,) ndarray
        The model decrease ``-(g.p + p.H p / 2) >= 0``.
    """
    scale = np.abs(ev).max(axis=1) + 1e-300
    lo = np.maximum(0.0, -ev[:, 0]) + 1e-12 * scale
    gq2 = gt * gt
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        newton = ev[:, 0] > 1e-12 * scale
        newton &= np.sqrt(np.sum(gq2 / np.where(newton[:, None], ev, 1.0) ** 2, axis=1)) <= delta
        sig = np.where(newton, 0.0, lo)
        a, b = lo.copy(), np.sqrt(np.sum(gq2, axis=1)) / delta + scale
        for _ in range(30):
            inv = 1.0 / (ev + sig[:, None])
            t = gq2 * inv * inv
            norm2 = np.sum(t, axis=1)
            norm = np.sqrt(norm2)
            done = newton | (np.abs(norm - delta) <= 1e-3 * delta)
            if done.all():
                break
            big = norm > delta
            a = np.where(big, sig, a)
            b = np.where(big, b, sig)
            trial = sig + (norm - delta) * norm2 / (delta * np.sum(t * inv, axis=1))
            trial = np.where(np.isfinite(trial) & (trial > a) & (trial < b), trial, 0.5 * (a + b))
            sig = np.where(done, sig, trial)
        pt = -gt / (ev + sig[:, None])
    pt = np.where(np.isfinite(pt), pt, 0.0)
    # Hard case: even at the smallest admissible shift the step is inside the region.
    short = (~newton) & (ev[:, 0] < 0)
    norm = np.linalg.norm(pt, axis=1)
    hard = short & (norm < 0.999 * delta)
    if hard.any():
        pt[hard, 0] += np.sqrt(np.maximum(delta[hard] ** 2 - norm[hard] ** 2, 0.0))
    p = np.einsum("rpq,rq->rp", Q, pt)
    predicted = -(np.einsum("rq,rq->r", gt, pt) + 0.5 * np.einsum("rq,rq,rq->r", ev, pt, pt))
    return p, predicted


#: From this many parameters on, :func:`batch_trust_region` solves its subproblems by
#: Cholesky factorizations, one run at a time; below, by one batched eigendecomposition
#: (cheaper for small matrices, where the per-call overhead dominates).
CHOLESKY_MIN_PARAMS = 30


def _trust_region_step_cholesky(H, g, delta, sigma0=0.0, rtol=1e-2, maxit=12):
    """One run's trust-region step by Cholesky factorizations (More and Sorensen, 1983).

    Solves ``min g.p + p.H p / 2`` subject to ``|p| <= delta`` like
    :func:`_trust_region_steps`, but with a few factorizations of ``H + sigma I``
    instead of an eigendecomposition (several times cheaper for the 30-100 parameters
    of a fit): the Newton step where ``H`` is positive definite and the step fits, else
    a ``sigma`` with ``| |p(sigma)| - delta | <= rtol delta`` by safeguarded Newton
    iterations on ``1/delta - 1/|p(sigma)|``, bracketed by the bounds of More and
    Sorensen and started from ``sigma0`` (the previous iteration's shift).

    Returns ``(p, predicted, sigma)``, or ``None`` where the iteration does not settle
    (the hard case, where ``g`` is nearly orthogonal to the lowest eigenvector), for
    which the caller falls back to the eigendecomposition.
    """
    gnorm = math.sqrt(g @ g)
    hnorm = np.abs(H).sum(axis=0).max()
    base = H.diagonal().copy()
    lo = max(0.0, -base.min(), gnorm / delta - hnorm)
    hi = gnorm / delta + hnorm
    sigma = min(max(sigma0, lo), hi)
    Hs = H.copy()
    diag = np.einsum("ii->i", Hs)  # a writable view of the diagonal

    def bisect(lo, hi):  # More and Sorensen's safeguard when Newton leaves the bracket
        return max(math.sqrt(lo * hi), lo + 0.01 * (hi - lo))

    for _ in range(maxit):
        diag[:] = base + sigma
        L, info = potrf(Hs, lower=1, clean=1)
        if info != 0:  # not positive definite: the shift is below -lambda_min
            lo = sigma
            sigma = bisect(lo, hi)
            continue
        p = potrs(L, -g, lower=1)[0]
        pnorm = math.sqrt(p @ p)
        if (sigma == 0.0 and pnorm <= delta) or abs(pnorm - delta) <= rtol * delta:
            return p, -(g @ p + 0.5 * p @ (H @ p)), sigma
        if pnorm < delta:
            hi = sigma
        else:
            lo = sigma
        q = trtrs(L, p, lower=1)[0]
        trial = sigma + (pnorm * pnorm / (q @ q)) * (pnorm - delta) / delta
        if not lo < trial < hi:
            trial = bisect(lo, hi)
        if hi - lo <= 1e-14 * max(hi, 1.0):
            break
        sigma = trial
    return None


def _subproblem_steps(Hs, gs, delta, shift, idx):
    """Trust-region steps for the rows of ``Hs``, ``gs`` (runs ``idx``), radii ``delta``.

    By :func:`_trust_region_step_cholesky` from ``CHOLESKY_MIN_PARAMS`` parameters on
    (warm-started from, and updating, the shifts ``shift[idx]``); by one batched
    eigendecomposition (:func:`_trust_region_steps`) below that and for the runs where
    the Cholesky iteration does not settle.
    """
    R, P = gs.shape
    pt, predicted = np.empty((R, P)), np.empty(R)
    hard = []
    for r in range(R):
        out = (_trust_region_step_cholesky(Hs[r], gs[r], delta[r], shift[idx[r]])
               if P >= CHOLESKY_MIN_PARAMS else None)
        if out is None:
            hard.append(r)
        else:
            pt[r], predicted[r], shift[idx[r]] = out
    if hard:
        ev, Q = np.linalg.eigh(Hs[hard])
        gq = np.einsum("rpq,rp->rq", Q, gs[hard])
        pt[hard], predicted[hard] = _trust_region_steps(ev, Q, gq, delta[hard])
    return pt, predicted


def batch_trust_region(objective, x0, *, maxiter=1000, hessian_every=50, delta0=0.5,
                       gtol=1e-10, ftol=1e-12, patience=100, prune=(), scaled=True,
                       callback=None):
    """Trust-region quasi-Newton (SR1) method for a batch of starts in lock step.

    The model Hessian of each run starts as a finite-difference Hessian
    (:func:`fd_hessian`), is refreshed that way every ``hessian_every`` iterations (0:
    never) and is updated by the symmetric rank-one formula in between, from every trial
    point whose gradient is finite, accepted or not -- SR1 can represent the negative
    curvature that this problem has almost everywhere, which BFGS cannot.  (Measured:
    updating from accepted trials only, or reusing a decomposition for a second
    iteration, costs an order of magnitude in final cost at equal iterations.)  Each
    iteration solves the trust-region subproblem to within 1 % of the radius
    (:func:`_subproblem_steps`: Cholesky-based More-Sorensen iterations, or an
    eigendecomposition for small problems and the hard case).  With ``scaled`` the
    region is measured in the relative variable ``p / (1 + |x|)``, which lets a run
    travel far out in geometrically growing strides; :func:`fit` instead runs it on
    :class:`SinhCoordinates` with ``scaled=False``, which does the same and also makes
    the quadratic model follow costs that vary with log-parameters.  A trial point
    where some ``-I + D_i W`` is not Hurwitz has ``inf`` cost and is rejected, so every
    accepted iterate stays feasible.

    A run stops when its gradient norm falls below ``gtol * (1 + |f|)``, when its trust
    region has shrunk below ``1e-12`` (scaled), or when its cost has decreased by less
    than a relative ``ftol`` per iteration over ``patience`` iterations.

    Parameters
    ----------
    objective : object with ``evaluate(X) -> (costs, grads)``
    x0 : (K, P) ndarray
        Feasible starts.
    maxiter : int
    hessian_every : int
        Iterations between finite-difference Hessians (each costs ``P`` gradients per run,
        evaluated as one batch).
    delta0 : float
        Initial trust radius (scaled).
    prune : sequence of (int, int)
        Successive halving: ``(i, k)`` stops, after iteration ``i``, every run but the
        ``k`` lowest-cost ones still running (pruned runs are not ``converged``).
    scaled : bool
        Measure the region in ``p / (1 + |x|)`` (default) or in plain ``p``.
    callback : callable, optional
        ``callback(iteration, costs)`` after each iteration.

    Returns
    -------
    BatchResult
    """
    x = np.array(x0, dtype=float)
    K, P = x.shape
    prune = dict(prune)
    f, g = _evaluate_starts(objective, x)
    H, ok = fd_hessian(objective, x, g)
    H[~ok] = np.eye(P)
    delta = np.full(K, float(delta0))
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    nit = np.zeros(K, dtype=int)
    since_hessian = np.zeros(K, dtype=int)
    shift = np.zeros(K)
    window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        xa, ga, Ha = x[idx], g[idx], H[idx]
        sc = 1.0 + np.abs(xa) if scaled else np.ones_like(xa)
        Hs, gs = Ha * sc[:, :, None] * sc[:, None, :], ga * sc
        pt, predicted = _subproblem_steps(Hs, gs, delta[idx], shift, idx)
        step = pt * sc
        ft, gt = objective.evaluate(xa + step)
        finite = np.isfinite(ft)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho = np.where(finite & (predicted > 0), (f[idx] - ft) / predicted, -1.0)
        norm = np.linalg.norm(pt, axis=1)
        delta[idx] = np.where(rho < 0.25, 0.25 * norm,
                              np.where((rho > 0.75) & (norm > 0.8 * delta[idx]),
                                       2.0 * delta[idx], delta[idx]))
        # SR1: H += r r^T / (r.s), r = y - H s, skipped where |r.s| is tiny.
        y = np.where(finite[:, None], gt, ga) - ga
        r = y - np.einsum("kpq,kq->kp", Ha, step)
        den = np.einsum("kp,kp->k", r, step)
        upd = finite & (np.abs(den) > 1e-8 * np.linalg.norm(r, axis=1)
                        * np.linalg.norm(step, axis=1))
        Ha[upd] += r[upd, :, None] * r[upd, None, :] / den[upd, None, None]
        H[idx] = Ha
        accept = rho > 1e-4
        acc = idx[accept]
        x[acc] = xa[accept] + step[accept]
        f[acc] = ft[accept]
        g[acc] = gt[accept]
        nit[acc] += 1
        since_hessian[idx] += 1
        if hessian_every:
            due = idx[since_hessian[idx] >= hessian_every]
            if due.size:
                Hd, ok = fd_hessian(objective, x[due], g[due])
                H[due[ok]] = Hd[ok]
                since_hessian[due] = 0
        gnorm = np.linalg.norm(g, axis=1)
        done = active & ((gnorm <= gtol * (1 + np.abs(f))) | (delta < 1e-12))
        converged |= done
        active &= ~done
        _stop_stalled(window, f, active, converged, ftol, patience)
        if it in prune:
            running = np.flatnonzero(active)
            keep = running[np.argsort(f[running], kind="stable")[:prune[it]]]
            active[:] = False
            active[keep] = True
        history.append(float(np.min(f)))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history)

def batch_gradient_descent(objective, x0, *, maxiter=5000, step0=1e-2, ftol=1e-13,
                           patience=50, callback=None):
    """The paper's procedure: gradient descent with backtracking, for a batch of starts.

    ``objective`` is a :class:`PaperCoordinates` view, in which the gains ``D_i`` are
    optimized directly.  The step grows by 1.2 after each accepted step and halves on
    rejection (a step that leaves the Hurwitz set or fails Armijo's test is rejected).
    """
    x = np.array(x0, dtype=float)
    K = x.shape[0]
    f, g = objective.evaluate(x)
    t = np.full(K, step0)
    active = np.ones(K, dtype=bool)
    converged = np.zeros(K, dtype=bool)
    nit = np.zeros(K, dtype=int)
    window = [f.copy()]
    history = [float(np.min(f))]
    for it in range(1, maxiter + 1):
        if not active.any():
            break
        step, x_new, f_new, g_new = _backtrack(objective.evaluate, x, f, g, -g, t, active)
        moved = active & (step > 0)
        active &= moved
        t = np.where(moved, 1.2 * np.maximum(step, 1e-300), t)
        x, f, g = x_new, f_new, g_new
        nit[moved] += 1
        _stop_stalled(window, f, active, converged, ftol, patience)
        history.append(float(np.min(f)))
        if callback is not None:
            callback(it, f)
    return BatchResult(x, f, nit, converged, history)


class PaperCoordinates:
    """The objective in the paper's coordinates ``(W, B, C, D_1..D_M)``.

    ``D`` is projected onto ``[sigmoid(-z_max), sigmoid(z_max)]``, so ``|z| <= z_max``
    holds for every iterate, as in the other method.
    """

    def __init__(self, objective: MultiTaskObjective):
        self.objective = objective
        self.n_params = objective.n_params
        zm = min(objective.z_max, 35.0)
        self.lo, self.hi = sigmoid(-zm), sigmoid(zm)
        self._d = slice(objective.n_params - objective.M * objective.N, None)

    def to_paper(self, theta):
        x = np.array(theta, dtype=float)
        x[..., self._d] = sigmoid(self.objective.pre_activation(theta[..., self._d]))
        return x

    def from_paper(self, x):
        theta = np.array(x, dtype=float)
        D = np.clip(x[..., self._d], self.lo, self.hi)
        theta[..., self._d] = self.objective.zeta_for(logit(D))
        return theta

    def evaluate(self, x):
        x = np.array(x, dtype=float)
        outside = np.any((x[:, self._d] < self.lo) | (x[:, self._d] > self.hi), axis=1)
        costs, grads = self.objective.evaluate(self.from_paper(x))
        # Chain back from zeta to D: dJ/dD = dJ/dzeta / (dzeta/dD).
        D = x[:, self._d]
        z = logit(np.clip(D, self.lo, self.hi))
        dzeta_dD = 1.0 / (D * (1 - D))
        if not np.isinf(self.objective.z_max):
            dzeta_dD = dzeta_dD / np.maximum(1 - (z / self.objective.z_max) ** 2, 1e-300)
        grads[:, self._d] = grads[:, self._d] / dzeta_dD
        costs = np.where(outside, np.inf, costs)
        return costs, grads


class SinhCoordinates:
    """The objective in the coordinates ``u = arcsinh(theta)``, entry by entry.

    Near 0 the map is the identity; far out ``u ~ sign(theta) log(2 |theta|)``, so a
    quadratic model in ``u`` follows costs that change with the logarithm of a
    parameter.  That is the shape of this problem's deep valleys: along them a neuron's
    self-inhibition and its input weight grow by orders of magnitude while the cost
    keeps falling (a fast neuron approaching a static map), and a trust-region method
    in ``u`` travels them in far fewer iterations than one in ``theta``, even with
    relative steps (measured in ``benchmarks/RESULTS.md``).  The gradient is
    ``dJ/du = dJ/dtheta * cosh(u)``.
    """

    def __init__(self, objective: MultiTaskObjective):
        self.objective = objective
        self.n_params = objective.n_params

    @staticmethod
    def to_theta(u):
        with np.errstate(over="ignore"):  # beyond |u| ~ 710 theta is inf: infeasible
            return np.sinh(u)

    @staticmethod
    def from_theta(theta):
        return np.arcsinh(theta)

    def evaluate(self, u):
        u = np.asarray(u, dtype=float)
        costs, grads = self.objective.evaluate(self.to_theta(u))
        with np.errstate(over="ignore", invalid="ignore"):
            return costs, grads * np.cosh(u)


# ---------------------------------------------------------------------------------------
# fit
# ---------------------------------------------------------------------------------------

def _check_positive_int(name, value, minimum=1):
    if isinstance(value, bool) or int(value) != value or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def initial_point(objective: MultiTaskObjective, init) -> np.ndarray:
    """A user-supplied start as a parameter vector.

    ``init`` is a :class:`FitResult` or a mapping with ``W``, ``B``, ``C`` and either the
    gains ``D`` ((M, N), in (0, 1)) or the pre-activations ``pre_activation`` ((M, N));
    pre-activations beyond ``z_max`` are clipped to it.
    """
    if isinstance(init, FitResult):
        W, B, C, z = init.controller.W, init.controller.B, init.controller.C, init.pre_activation
    else:
        try:
            W, B, C = (np.asarray(init[k], dtype=float) for k in ("W", "B", "C"))
        except (KeyError, TypeError):
            raise ValueError("init must be a FitResult or a mapping with W, B, C and D "
                             "(or pre_activation)") from None
        if "pre_activation" in init:
            z = np.asarray(init["pre_activation"], dtype=float)
        elif "D" in init:
            D = np.asarray(init["D"], dtype=float)
            if not np.all((D > 0) & (D < 1)):
                raise ValueError("init: D must lie strictly inside (0, 1)")
            z = logit(D)
        else:
            raise ValueError("init needs D or pre_activation")
    N, m, p, M = objective.N, objective.m, objective.p, objective.M
    for name, arr, shape in (("W", W, (N, N)), ("B", B, (N, m)), ("C", C, (p, N)),
                             ("D/pre_activation", z, (M, N))):
        if np.shape(arr) != shape:
            raise ValueError(f"init: {name} must have shape {shape}, got {np.shape(arr)}")
    lim = objective.z_max * (1 - 1e-9)
    return objective.pack(W, B, C, np.clip(z, -lim, lim))


def default_budget(M: int, N: int) -> tuple[int, int]:
    """Default ``(restarts, maxiter)`` of the ``"multistart"`` method.

    =========  ==========================================  ======================
    ``N``      ``restarts``                                ``maxiter``
    =========  ==========================================  ======================
    1, 2       32                                          600
    3, 4       8 (M <= 6), 20 (M <= 8), 16                 600, 800, 700
    5, 6       6                                           500
    >= 7       4                                           400
    =========  ==========================================  ======================

    Small controllers have genuine local minima and cheap iterations, so many starts
    pay; larger ones need long runs into far-out valleys (the final cost falls much
    faster than linearly with the iterations of the surviving runs) while an iteration
    costs ``O(P^3)`` per run (``P`` parameters), so few starts and long runs pay.  The
    budgets for (M, N) = (5, 2), (5, 4), (5, 6) and (8, 4) were set on seeded target
    sets so that a fit takes at most about 1/20 of the naive multistart's time
    (``benchmarks/fit_quality.py``, ``benchmarks/RESULTS.md``); the others follow them.
    With more than 16 starts and ``N > 2`` :func:`fit` makes the first halving cut after
    10 % of the iterations instead of 20 %: for (8, 4), 20 starts cut early cost about
    what 12 to 16 cost with the later cuts, and remove most of the sets where 12 starts
    all missed the naive multistart's basin (32 benchmark sets: 90th percentile of q
    2.05 -> 0.92, worst 4.2 -> 1.3).  For ``N <= 2`` early cuts made the median q worse.
    """
    if N <= 2:
        return 32, 600
    if N <= 4:
        if M <= 6:
            return 8, 600
        return (20, 800) if M <= 8 else (16, 700)
    return (6, 500) if N <= 6 else (4, 400)


#: Fractions of ``maxiter`` after which :func:`halving_schedule` cuts, by default and, in
#: :func:`fit`, with more than 16 starts and ``N > 2``.
HALVING_CUTS = (0.2, 0.35, 0.5, 0.7)
EARLY_HALVING_CUTS = (0.1, 0.25, 0.4, 0.6)


def halving_schedule(restarts: int, maxiter: int, cuts=HALVING_CUTS) -> list[tuple[int, int]]:
    """Successive halving: after each fraction ``cuts`` of ``maxiter`` (20, 35, 50 and
    70 % by default) the running starts are cut to the best half, never below 2
    (``(iteration, keep)`` pairs for :func:`batch_trust_region`)."""
    schedule, keep = [], restarts
    for frac in cuts:
        if keep <= 2:
            break
        keep = max(2, keep // 2)
        schedule.append((max(1, int(frac * maxiter)), keep))
    return schedule


def fit(targets, N, *, seed=0, method="multistart", maxiter=None, restarts=None,
        weights=None, z_max=20.0, init=None, plants=None, progress=False) -> FitResult:
    """Fit a neural controller of order ``N`` whose linearizations match ``targets``.

    Parameters
    ----------
    targets : sequence
        ``M`` stable, strictly proper targets with common input/output sizes
        (control.StateSpace, scipy.signal.StateSpace or ``(A, B, C)`` tuples).
    N : int
        Controller order (number of neurons).
    seed : int
        Seed of the random starts; the result is deterministic for a given seed.
    method : {"multistart", "bfgs", "paper-gd"}
        See the module docstring.
    maxiter : int, optional
        Iterations of the longest-running start (default: :func:`default_budget` for
        ``"multistart"``, 2000 for BFGS, 20000 for gradient descent).
    restarts : int, optional
        Number of starts, run as one batch (default: :func:`default_budget` for
        ``"multistart"``, 8 otherwise); the best result is kept.
    weights : None, "relative" or (M,) array_like
        Task weights (:func:`mtcontrol.objective.resolve_weights`); ``None`` is the paper's.
    z_max : float
        Bound on the pre-activations ``|z_i|`` (``inf`` for none).  Large ``z`` saturates
        ``D`` into 0/1 masks and makes ``x_eq = softplus(z)`` and the offset ``C x_eq``
        huge, which is bad for the nonlinear controller; 20 keeps ``D`` within 2e-9 of
        the open interval's ends.
    init : FitResult, mapping or list of them, optional
        Extra starting points (see :func:`initial_point`), run beside the random ones
        (and never pruned before the random ones that do worse).
    plants : sequence of control.StateSpace, optional
        One plant per target: fit the closed loops instead of the controllers
        (:func:`mtcontrol.closed_loop.fit_closed_loop`).
    progress : bool
        Show a tqdm progress bar over iterations.

    Returns
    -------
    FitResult
    """
    start_time = time.perf_counter()
    N = _check_positive_int("N", N)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if restarts is not None:
        restarts = _check_positive_int("restarts", restarts)
    if maxiter is not None:
        maxiter = _check_positive_int("maxiter", maxiter)
    if plants is not None:
        from .closed_loop import fit_closed_loop
        return fit_closed_loop(targets, plants, N, seed=seed, maxiter=maxiter or 2000,
                               restarts=restarts or 8, weights=weights, z_max=z_max,
                               init=init, progress=progress)
    objective = MultiTaskObjective(targets, N, weights=weights, z_max=z_max)
    if method == "multistart":
        budget = default_budget(objective.M, N)
        restarts = restarts or budget[0]
        maxiter = maxiter or budget[1]
    else:
        restarts = restarts or 8
        maxiter = maxiter or (2000 if method == "bfgs" else 20000)
    rng = np.random.default_rng(seed)
    if method == "multistart":
        # Starts with self-inhibition (fast neurons) and spread gains reach the deep
        # minima far more often than small random ones (benchmarks/RESULTS.md).
        x0 = np.vstack([structured_starts(objective),
                        random_starts(objective, restarts, rng, self_inhibition=(0.5, 50.0),
                                      z_scale=3.0)])[:restarts]
    else:
        x0 = random_starts(objective, restarts, rng)
    if init is not None:
        inits = init if isinstance(init, (list, tuple)) else [init]
        extra = np.vstack([initial_point(objective, i)[None] for i in inits])
        bad = np.flatnonzero(~np.isfinite(objective.evaluate(extra)[0]))
        if bad.size:
            raise ValueError(f"init {int(bad[0])}: some -I + D_i W is not Hurwitz, so its "
                             "cost is infinite and it cannot start a fit")
        x0 = np.vstack([x0, extra])

    info = {"restarts": restarts, "maxiter": maxiter}
    with progress_callback(progress, f"fit N={N} M={objective.M}", maxiter) as callback:
        if method == "multistart":
            # Many starts are cheap to screen early; a few need the time to separate, and
            # so do the genuinely different local minima of N <= 2 (benchmarks/RESULTS.md,
            # issue-4 section 4).
            cuts = EARLY_HALVING_CUTS if len(x0) > 16 and N > 2 else HALVING_CUTS
            schedule = halving_schedule(len(x0), maxiter, cuts)
            view = SinhCoordinates(objective)
            run = batch_trust_region(view, view.from_theta(x0), maxiter=maxiter,
                                     prune=schedule, scaled=False, callback=callback)
            info["schedule"] = schedule
            x_best_all = view.to_theta(run.x)
        elif method == "bfgs":
            run = batch_bfgs(objective, x0, maxiter=maxiter, callback=callback)
            x_best_all = run.x
        else:
            view = PaperCoordinates(objective)
            run = batch_gradient_descent(view, view.to_paper(x0), maxiter=maxiter,
                                         callback=callback)
            x_best_all = view.from_paper(run.x)
    best = int(np.argmin(run.cost))
    info["restart_costs"] = run.cost.tolist()
    return _result(objective, x_best_all[best], method, seed, bool(run.converged[best]),
                   int(run.nit[best]), run.history, start_time, info=info)


@contextmanager
def progress_callback(enabled: bool, desc: str, total=None):
    """A tqdm bar over optimizer iterations, as an optimizer ``callback(it, costs)``.

    Yields ``None`` (no callback) when ``enabled`` is false; the bar shows the best cost.
    """
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm
    with tqdm(total=total, desc=desc, unit="it", leave=False) as bar:
        def callback(it, costs):
            bar.update(1)
            bar.set_postfix(cost=f"{np.min(costs):.4g}")
        yield callback


def _result(objective, theta, method, seed, converged, nit, history, start_time, info=None):
    cost, _, task = objective.evaluate(theta, return_task_costs=True)
    W, B, C, z = objective.unpack(theta)
    if converged:
        message = "converged: gradient or relative cost decrease below tolerance"
    else:
        message = (f"not converged after {nit} iterations: maxiter reached or the line "
                   "search could not decrease the cost further")
    return FitResult(
        cost=float(cost), task_costs=np.asarray(task), controller=NeuralController(W, B, C),
        pre_activation=np.asarray(z), targets=[Target(t.A, t.B, t.C) for t in objective.targets],
        weights=objective.weights, z_max=objective.z_max, method=method, seed=seed,
        success=converged, message=message, nit=nit, seconds=time.perf_counter() - start_time,
        history=list(history), info=info or {},
    )
