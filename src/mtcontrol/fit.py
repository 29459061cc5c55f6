"""Fitting the neural controller to a set of targets: optimizers, starts and results.

:func:`fit` minimizes the multi-task H2 cost (paper eq. 5) over ``W``, ``B``, ``C`` and
the per-task pre-activations ``z_i`` (``D_i = sigmoid(z_i)``, Theorem 1's coordinate),
and returns a :class:`FitResult`.  Two methods:

``"bfgs"`` (default)
    Quasi-Newton from several random starts run as one batch (:func:`batch_bfgs`), the
    best one kept.
``"paper-gd"``
    The paper's procedure: plain gradient descent on ``(W, B, C, D_i)`` with the
    Theorem 2 gradient, ``D_i`` kept inside ``[sigmoid(-z_max), sigmoid(z_max)]``.

Both backtrack so that every accepted iterate keeps every ``-I + D_i W`` Hurwitz (the
objective is ``inf`` outside that set and a step that leaves it is shortened).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .activation import logit, sigmoid, softplus
from .controller import NeuralController
from .objective import MultiTaskObjective
from .targets import Target, as_targets, to_statespace

__all__ = ["fit", "FitResult", "batch_bfgs", "batch_gradient_descent", "random_starts",
           "initial_point", "METHODS", "FORMAT_VERSION"]

METHODS = ("bfgs", "paper-gd")

#: Version of the JSON format written by :meth:`FitResult.save`.
FORMAT_VERSION = 1


@dataclass
class FitResult:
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
    def N(self) -> int:
        return self.controller.N

    @property
    def M(self) -> int:
        return len(self.targets)

    @property
    def D(self) -> np.ndarray:
        return sigmoid(self.pre_activation)

    @property
    def x_eq(self) -> np.ndarray:
        return softplus(self.pre_activation)

    @property
    def bias(self) -> np.ndarray:
        return self.controller.bias_for_pre_activation(self.pre_activation)[0]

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
                  *, radius: float = 0.9):
    """Random feasible starting vectors, shape (count, P).

    ``W`` is Gaussian scaled to spectral norm ``radius < 1``: since every gain lies in
    (0, 1), ``||D_i W|| < 1`` and every ``-I + D_i W`` is Hurwitz whatever the ``z_i``.
    ``B`` and ``C`` have entries ``N(0, 1/N)``; ``z`` entries ``N(0, 1)``.
    """
    N, m, p, M = objective.N, objective.m, objective.p, objective.M
    W = rng.standard_normal((count, N, N))
    W *= radius / np.linalg.norm(W, 2, axis=(1, 2))[:, None, None]
    B = rng.standard_normal((count, N, m)) / np.sqrt(N)
    C = rng.standard_normal((count, p, N)) / np.sqrt(N)
    z = np.clip(rng.standard_normal((count, M, N)), -0.9 * objective.z_max, 0.9 * objective.z_max)
    return objective.pack(W, B, C, z)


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
    f, g = objective.evaluate(x)
    if not np.all(np.isfinite(f)):
        bad = int(np.flatnonzero(~np.isfinite(f))[0])
        raise ValueError(f"start {bad} is infeasible (some -I + D_i W is not Hurwitz)")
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
        for k in np.flatnonzero(upd):
            rho = 1.0 / sy[k]
            Hy = H[k] @ y[k]
            H[k] += (rho * rho * (y[k] @ Hy) + rho) * np.outer(s[k], s[k]) \
                - rho * (np.outer(Hy, s[k]) + np.outer(s[k], Hy))
        x, f, g = x_new, f_new, g_new
        nit[moved] += 1
        best_window.append(f.copy())
        if len(best_window) > patience:
            old = best_window.pop(0)
            slow = active & ((old - f) <= ftol * patience * np.abs(f))
            converged |= slow
            active &= ~slow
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
        window.append(f.copy())
        if len(window) > patience:
            old = window.pop(0)
            slow = active & ((old - f) <= ftol * patience * np.abs(f))
            converged |= slow
            active &= ~slow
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


def fit(targets, N, *, seed=0, method="bfgs", maxiter=None, restarts=8, weights=None,
        z_max=20.0, init=None, plants=None, progress=False) -> FitResult:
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
    method : {"bfgs", "paper-gd"}
        See the module docstring.
    maxiter : int, optional
        Iterations per start (default 2000 for BFGS, 20000 for gradient descent).
    restarts : int
        Number of random starts (run as one batch); the best is kept.
    weights : None, "relative" or (M,) array_like
        Task weights (:func:`mtcontrol.objective.resolve_weights`); ``None`` is the paper's.
    z_max : float
        Bound on the pre-activations ``|z_i|`` (``inf`` for none).  Large ``z`` saturates
        ``D`` into 0/1 masks and makes ``x_eq = softplus(z)`` and the offset ``C x_eq``
        huge, which is bad for the nonlinear controller; 20 keeps ``D`` within 2e-9 of
        the open interval's ends.
    init : FitResult, mapping or list of them, optional
        Extra starting points (see :func:`initial_point`), run beside the random ones.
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
    restarts = _check_positive_int("restarts", restarts)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if maxiter is None:
        maxiter = 2000 if method == "bfgs" else 20000
    maxiter = _check_positive_int("maxiter", maxiter)
    if plants is not None:
        from .closed_loop import fit_closed_loop
        return fit_closed_loop(targets, plants, N, seed=seed, maxiter=maxiter,
                               restarts=restarts, weights=weights, z_max=z_max, init=init,
                               progress=progress)
    objective = MultiTaskObjective(targets, N, weights=weights, z_max=z_max)
    rng = np.random.default_rng(seed)
    x0 = random_starts(objective, restarts, rng)
    if init is not None:
        inits = init if isinstance(init, (list, tuple)) else [init]
        x0 = np.vstack([x0] + [initial_point(objective, i)[None] for i in inits])

    bar = None
    callback = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=maxiter, desc=f"fit N={N} M={objective.M}", unit="it", leave=False)

        def callback(it, costs):
            bar.update(1)
            bar.set_postfix(cost=f"{np.min(costs):.4g}")

    try:
        if method == "bfgs":
            run = batch_bfgs(objective, x0, maxiter=maxiter, callback=callback)
            x_best_all = run.x
        else:
            view = PaperCoordinates(objective)
            run = batch_gradient_descent(view, view.to_paper(x0), maxiter=maxiter,
                                         callback=callback)
            x_best_all = view.from_paper(run.x)
    finally:
        if bar is not None:
            bar.close()
    best = int(np.argmin(run.cost))
    return _result(objective, x_best_all[best], method, seed, bool(run.converged[best]),
                   int(run.nit[best]), run.history, start_time,
                   info={"restart_costs": run.cost.tolist(), "restarts": restarts,
                         "maxiter": maxiter})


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
