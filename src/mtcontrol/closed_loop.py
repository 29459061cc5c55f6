"""Closed loops of plants with linear and neural controllers, and fitting the closed loops.

Conventions (SPEC section 4, the paper's Fig. 2): a plant ``(A_p, B_p, C_p)`` and a
controller ``(A_K, B_K, C_K)`` are interconnected as::

    x_p' = A_p x_p + B_p u,   y = C_p x_p,   u = C_K x_K + w,   x_K' = A_K x_K + B_K y,

so the loop is ``A_cl = [[A_p, B_p C_K], [B_K C_p, A_K]]``, ``B_cl = [B_p; 0]``,
``C_cl = [C_p, 0]``: an impulse enters the plant input through ``w`` and the plant
output ``y`` is observed.  Used as a controller, the neural controller's command is its
output relative to its equilibrium output, ``u = C x - C x_eq + w``; its linearization
``(-I + D_i W, B, C)`` gives the *linearized neural loop* and the network itself the
*nonlinear neural loop*.

The module offers

* the interconnections (:func:`feedback_loop`, :func:`neural_loop`, :func:`loops`),
  their poles (:func:`loop_poles`, :func:`spectral_abscissa`), per-loop H2 errors
  (:func:`loop_errors`) and impulse responses (:func:`impulse_response`,
  :func:`nonlinear_impulse_response`, :func:`pre_activation_peak`);
* task switching (:func:`simulate_switching`): one run in which the plant changes at
  given instants and the neural controller changes only its bias, its state carried over;
* a closed-loop objective (:class:`ClosedLoopObjective`) and the closed-loop-aware fit
  (:func:`fit_closed_loop`, reached through ``mtcontrol.fit(..., plants=...)``).

The paper fits the controllers alone and gives no closed-loop stability guarantee: a
small H2 error of the controller does not keep the loop stable (for the Fig. 2 plants at
``N = 3`` the best open-loop fits leave the aircraft loop unstable).  The closed-loop
fit minimizes the H2 distance between the desired and the neural *closed loops*, which
is finite only while every neural loop is stable, so every accepted iterate keeps every
loop stable.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import control
import numpy as np
import scipy.integrate
import scipy.linalg

from .activation import sigmoid, softplus
from .controller import NeuralController
from .objective import HURWITZ_MARGIN, MultiTaskObjective
from .targets import Target, h2_squared

__all__ = [
    "Plant", "as_plants", "feedback_loop", "neural_loop", "loops", "loop_poles",
    "spectral_abscissa", "impulse_response", "nonlinear_impulse_response",
    "pre_activation_peak", "SwitchingRun", "simulate_switching", "ClosedLoopObjective",
    "fit_closed_loop", "closed_loop_info", "loop_errors",
]


# ---------------------------------------------------------------------------------------
# Plants and interconnections
# ---------------------------------------------------------------------------------------

class Plant(Target):
    """A validated plant ``(A, B, C)`` (strictly proper, continuous time, any stability)."""


def _plant(system, label="plant") -> Plant:
    """Validate a plant; unlike targets, plants may be unstable (that is why they are
    controlled), but they must be continuous time and strictly proper."""
    if isinstance(system, control.TransferFunction):
        system = control.ss(system)
    if isinstance(system, control.StateSpace):
        if not system.isctime():
            raise ValueError(f"{label}: discrete-time systems are not supported (dt={system.dt})")
        if np.any(np.asarray(system.D) != 0):
            raise ValueError(f"{label} has a nonzero feedthrough D; the loop needs a strictly "
                             "proper plant")
        A, B, C = system.A, system.B, system.C
    elif isinstance(system, (tuple, list)) and len(system) == 3:
        A, B, C = system
    else:
        raise ValueError(f"{label}: expected a control.StateSpace or an (A, B, C) tuple, got "
                         f"{type(system).__name__}")
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    n = A.shape[0]
    if A.shape != (n, n) or B.shape[0] != n or C.shape[1] != n:
        raise ValueError(f"{label}: inconsistent shapes A {A.shape}, B {B.shape}, C {C.shape}")
    for key, M in (("A", A), ("B", B), ("C", C)):
        if not np.all(np.isfinite(M)):
            raise ValueError(f"{label}: {key} has NaN or inf entries")
    return Plant(A, B, C)


def as_plants(plants, M=None, *, m=None, p=None) -> list[Plant]:
    """Validate a sequence of plants (a dict is taken in its order).

    Parameters
    ----------
    plants : sequence or dict of control.StateSpace or (A, B, C)
    M : int, optional
        Required number of plants (one per target).
    m, p : int, optional
        The controller's input and output sizes: each plant must have ``m`` outputs and
        ``p`` inputs.
    """
    if isinstance(plants, dict):
        plants = list(plants.values())
    if isinstance(plants, (control.StateSpace, Target)):
        plants = [plants]
    items = list(plants)
    if M is not None and len(items) != M:
        raise ValueError(f"need one plant per target: got {len(items)} plants for {M} targets")
    out = [_plant(P, f"plant {i}") for i, P in enumerate(items)]
    for i, P in enumerate(out):
        if m is not None and P.C.shape[0] != m:
            raise ValueError(f"plant {i} has {P.C.shape[0]} outputs but the controller has "
                             f"{m} inputs")
        if p is not None and P.B.shape[1] != p:
            raise ValueError(f"plant {i} has {P.B.shape[1]} inputs but the controller has "
                             f"{p} outputs")
    return out


def _loop_matrices(plant: Plant, A_K, B_K, C_K):
    A_p, B_p, C_p = plant
    n_K = A_K.shape[0]
    A = np.block([[A_p, B_p @ C_K], [B_K @ C_p, A_K]])
    B = np.vstack([B_p, np.zeros((n_K, B_p.shape[1]))])
    C = np.hstack([C_p, np.zeros((C_p.shape[0], n_K))])
    return A, B, C


def feedback_loop(plant, controller, name=None) -> control.StateSpace:
    """The loop of Fig. 2: plant and linear controller, impulse in ``w``, output ``y``.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
    controller : control.StateSpace, Target or (A_K, B_K, C_K)
        Strictly proper; its input is the plant output, its output the plant input.

    Returns
    -------
    control.StateSpace
        States ``[x_p; x_K]``, input ``w``, output ``y``; equal to
        ``control.feedback(plant, controller, sign=+1)``.
    """
    P = _plant(plant)
    A_K, B_K, C_K = as_target_any(controller)
    if B_K.shape[1] != P.C.shape[0] or C_K.shape[0] != P.B.shape[1]:
        raise ValueError(f"controller with {B_K.shape[1]} inputs and {C_K.shape[0]} outputs "
                         f"does not fit a plant with {P.B.shape[1]} inputs and "
                         f"{P.C.shape[0]} outputs")
    A, B, C = _loop_matrices(P, A_K, B_K, C_K)
    return control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1])), name=name)


def as_target_any(controller):
    """``(A, B, C)`` of a strictly proper controller, stable or not (a StateSpace, a
    tuple, or anything with ``A``, ``B``, ``C`` attributes, such as a prepared target)."""
    if isinstance(controller, Target):
        return controller
    if not isinstance(controller, (control.StateSpace, tuple, list)) and all(
            hasattr(controller, k) for k in "ABC"):
        controller = (controller.A, controller.B, controller.C)
    return _plant(controller, "controller")


def neural_loop(plant, neural: NeuralController, d=None, *, D=None, name=None):
    """The linearized neural loop: the plant with ``(-I + D W, B, C)``.

    Give either the bias ``d`` (the equilibrium is solved for, and ``D`` follows from
    it) or the gains ``D`` directly.
    """
    if (d is None) == (D is None):
        raise ValueError("give exactly one of the bias d and the gains D")
    if D is None:
        D = neural.gains(d)
    A_L = neural.linearized_matrix(D)
    return feedback_loop(plant, Target(A_L, neural.B, neural.C), name=name)


def loops(result, plants, *, desired=True):
    """The desired and the linearized neural loops of a :class:`~mtcontrol.fit.FitResult`.

    Returns
    -------
    list of (control.StateSpace, control.StateSpace) if ``desired`` else list of
    control.StateSpace
        Per task ``(desired loop, linearized neural loop)``.
    """
    plants = as_plants(plants, result.M)
    c = result.controller
    out = []
    for i, (P, t) in enumerate(zip(plants, result.targets)):
        lin = neural_loop(P, c, D=result.D[i], name=f"neural_loop[{i}]")
        out.append((feedback_loop(P, t, name=f"desired_loop[{i}]"), lin) if desired else lin)
    return out


def loop_poles(loop) -> np.ndarray:
    """Poles of a loop (eigenvalues of its ``A``), sorted by decreasing real part."""
    A = loop.A if isinstance(loop, control.StateSpace) else np.asarray(loop, dtype=float)
    lam = np.linalg.eigvals(A)
    return lam[np.argsort(-lam.real)]


def spectral_abscissa(loop) -> float:
    """The largest real part of the loop's poles; the loop is stable iff it is < 0."""
    return float(loop_poles(loop)[0].real)


# ---------------------------------------------------------------------------------------
# Impulse responses
# ---------------------------------------------------------------------------------------

def _time_grid(T):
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
    T = _time_grid(T)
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


def _blowup_event(n_p, limit):
    """A terminal event for ``solve_ivp``: the plant state leaves ``|x_p| <= limit``."""
    def event(t, s):
        return limit - np.max(np.abs(s[:n_p]))
    event.terminal = True
    return event


def nonlinear_impulse_response(plant, neural: NeuralController, d, T, *, size=1e-3,
                               input=0, x_eq=None, rtol=1e-8, atol=1e-10, blowup=1e3,
                               method="Radau") -> np.ndarray:
    """Impulse response of the loop with the *nonlinear* neural controller, per unit size.

    The loop is ``x_p' = A_p x_p + B_p (C x - C x_eq + w)``,
    ``x' = -x + Phi(W x + d) + B C_p x_p``, started at rest (``x_p = 0``,
    ``x = x_eq``).  An impulse of size ``size`` in ``w`` is the state jump
    ``x_p(0+) = size B_p e_input``.  The controller is integrated in the deviation
    ``dx = x - x_eq`` (the same dynamics, ``dx' = -dx + Phi(z + W dx) - Phi(z) + B y``
    with ``z = W x_eq + d``), so that tolerances are relative to the response rather
    than to ``x_eq``.  The result is divided by ``size``: for small impulses it
    approaches the linearized loop's impulse response, with an error of order ``size``.

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
    neural : NeuralController
    d : (N,) array_like
        Bias of the task.
    T : 1-D array
        Output times (from 0).
    size : float
        Impulse size; the nonlinearity shows in the response as it grows.
    x_eq : (N,) array_like, optional
        Equilibrium for ``d`` (default: solved for by
        :meth:`~mtcontrol.controller.NeuralController.equilibrium`; pass the fit's own
        ``x_eq`` when the equilibrium may not be unique).
    rtol, atol : float
        Integrator tolerances; ``atol`` is scaled by ``size``.
    blowup : float
        The run stops when ``max |x_p| / size`` exceeds ``blowup`` times its initial
        value; later samples are ``nan`` (the loop diverged).
    method : str
        A stiff method of :func:`scipy.integrate.solve_ivp` (the aircraft loop has a
        pole near -526); the analytic Jacobian is supplied.

    Returns
    -------
    (len(T), p) ndarray
        ``y(t) / size``, ``nan`` after a divergence.

    Raises
    ------
    RuntimeError
        If the integrator fails for another reason.
    """
    P = _plant(plant)
    T = _time_grid(T)
    if not (size > 0 and np.isfinite(size)):
        raise ValueError(f"size must be a positive finite number, got {size!r}")
    d = np.asarray(d, dtype=float)
    if x_eq is None:
        x_eq = neural.equilibrium(d)
    z = neural.pre_activation(x_eq, d)
    n_p = P.A.shape[0]
    s0 = np.concatenate([size * P.B[:, input], np.zeros(neural.N)])
    scale = max(np.max(np.abs(s0[:n_p])), size)
    sol = _integrate(P, neural, z, s0, (T[0], T[-1]), T, rtol=rtol, atol=atol,
                     blowup=blowup * scale, method=method)
    out = np.full((T.size, P.C.shape[0]), np.nan)
    out[:sol.t.size] = (P.C @ sol.y[:n_p]).T / size
    return out


def _integrate(P: Plant, neural: NeuralController, z, s0, t_span, t_eval, *, rtol, atol,
               blowup, method):
    """Integrate the nonlinear loop in deviation coordinates ``[x_p; x - x_eq]``.

    ``z = W x_eq + d`` is the active task's pre-activation at equilibrium.  The
    controller part is ``dx' = -dx + Phi(z + W dx) - Phi(z) + B C_p x_p`` (evaluated
    without cancellation) and the command ``C dx``.  Absolute tolerances are set per
    component from the linearized loop's peak magnitudes from ``s0``: the states'
    scales differ by many orders of magnitude.  Stops (``status == 1``) when
    ``max |x_p|`` exceeds ``blowup``.
    """
    A_p, B_p, C_p = P
    n_p, N = A_p.shape[0], neural.N
    W, Bn, Cn = neural.W, neural.B, neural.C
    sig_z, phi_z = sigmoid(z), softplus(z)
    top = np.hstack([A_p, B_p @ Cn])
    left = Bn @ C_p

    def rhs(t, s):
        xp, dx = s[:n_p], s[n_p:]
        return np.concatenate([A_p @ xp + B_p @ (Cn @ dx),
                               -dx + _softplus_increment(z, W @ dx, sig_z, phi_z)
                               + left @ xp])

    def jac(t, s):
        D = sigmoid(z + W @ s[n_p:])
        return np.vstack([top, np.hstack([left, -np.eye(N) + D[:, None] * W])])

    A_lin = np.vstack([top, np.hstack([left, -np.eye(N) + sig_z[:, None] * W])])
    peaks = _state_peaks(A_lin, np.asarray(s0, dtype=float), t_span)
    sol = scipy.integrate.solve_ivp(rhs, t_span, s0, method=method, t_eval=t_eval, jac=jac,
                                    rtol=rtol, atol=np.maximum(atol * peaks, 1e-300),
                                    events=_blowup_event(n_p, blowup))
    if sol.status == -1:
        raise RuntimeError(f"nonlinear loop integration failed: {sol.message}")
    return sol


def _softplus_increment(z, s, sig_z, phi_z):
    """``Phi(z + s) - Phi(z)`` without cancellation for small ``s``:
    ``log1p(sigmoid(z) expm1(s))``; the plain difference where ``|s| > 1``."""
    small = np.abs(s) <= 1.0
    with np.errstate(over="ignore", invalid="ignore"):
        accurate = np.log1p(sig_z * np.expm1(np.where(small, s, 0.0)))
    return np.where(small, accurate, softplus(z + s) - phi_z)


def _state_peaks(A, x0, t_span):
    """``max_t |x(t)|`` per component for ``x' = A x``, ``x(0) = x0``, on a grid (a
    component that stays 0 gets a tiny positive scale)."""
    E = scipy.linalg.expm(A * (t_span[-1] - t_span[0]) / 400.0)
    x, peak = x0.copy(), np.abs(x0)
    for _ in range(400):
        x = E @ x
        peak = np.maximum(peak, np.abs(x))
    return np.where(peak > 0, peak, np.max(peak) * 1e-12 + 1e-300)


def pre_activation_peak(plant, neural: NeuralController, D, T, *, input=0) -> float:
    """Peak of ``max_h |(W dx(t))_h|`` in the linearized neural loop per unit impulse.

    It says how far a unit impulse in ``w`` pushes the controller's pre-activations
    from their equilibrium values; the softplus bends over a unit of pre-activation, so
    an impulse of size ``delta / pre_activation_peak(...)`` keeps the nonlinear loop
    within ``delta`` of its linearization's operating point (to first order).
    """
    loop = neural_loop(plant, neural, D=D)
    T = _time_grid(T)
    n_p = _plant(plant).A.shape[0]
    A, B = np.asarray(loop.A), np.asarray(loop.B)[:, input]
    E = scipy.linalg.expm(A * (T[1] - T[0])) if np.allclose(np.diff(T), T[1] - T[0]) else None
    x, peak = B.copy(), 0.0
    for k in range(1, T.size):
        x = E @ x if E is not None else scipy.linalg.expm(A * T[k]) @ B
        peak = max(peak, float(np.max(np.abs(neural.W @ x[n_p:]))))
    return peak


# ---------------------------------------------------------------------------------------
# Task switching
# ---------------------------------------------------------------------------------------

@dataclass
class SwitchingRun:
    """The result of :func:`simulate_switching`.

    Attributes
    ----------
    t : (K,) ndarray
        Times (segment ends appear twice: once as the end of a segment, once as the
        start of the next).
    y : (K, p) ndarray
        Plant output of the loop with the nonlinear neural controller.
    x : (K, N) ndarray
        Its controller state.
    u : (K, m_p) ndarray
        Its command ``C x - C x_eq,i`` (without the impulses).
    segment : (K,) ndarray of int
        Index of the active task at each sample.
    switch_times : (S,) ndarray
        Instants at which plant and bias change.
    tasks : list of int
        Active task per segment.
    y_desired : (K_d, p) ndarray or None
        Plant output of the same experiment with the desired linear controllers (their
        state, too, is carried over at the switches), at the times ``t_desired``.
    t_desired : (K_d,) ndarray or None
    diverged_at : float or None
        Time at which the neural loop's plant state left ``|x_p| <= blowup`` (the run
        stops there), or None.
    """

    t: np.ndarray
    y: np.ndarray
    x: np.ndarray
    u: np.ndarray
    segment: np.ndarray
    switch_times: np.ndarray
    tasks: list
    y_desired: np.ndarray | None = None
    t_desired: np.ndarray | None = None
    diverged_at: float | None = None


def simulate_switching(neural: NeuralController, biases, plants, tasks, switch_times, t_end,
                       *, impulse=0.0, input=0, controllers=None, points=400,
                       rtol=1e-8, atol=1e-10, blowup=1e3, method="Radau") -> SwitchingRun:
    """One run in which the plant changes at given instants and the controller switches
    only its bias.

    Segment ``k`` runs task ``tasks[k]`` on ``[switch_times[k-1], switch_times[k])``:
    plant ``plants[tasks[k]]`` with the nonlinear neural controller of bias
    ``biases[tasks[k]]`` and command ``C x - C x_eq[tasks[k]]``.  At a switch the
    controller state ``x`` is carried over unchanged (only ``d`` changes, as in the
    paper's architecture), and so is the plant state: the plants of the Fig. 2 example
    all have the state (angle, angular rate), so the physical state is continuous
    (plants of different sizes are rejected).  The run starts at rest in task
    ``tasks[0]`` (``x_p = 0``, ``x = x_eq``); an impulse of size ``impulse`` enters the
    plant input at the start of every segment, so each segment shows a response as well
    as the switching transient itself.

    Parameters
    ----------
    neural : NeuralController
    biases : (M, N) array_like
        One bias per task.
    plants : sequence of control.StateSpace
        One plant per task.
    tasks : sequence of int
        Active task per segment (``len(switch_times) + 1`` entries).
    switch_times : sequence of float
        Increasing instants in ``(0, t_end)``.
    t_end : float
    impulse : float
        Size of the impulse at the start of each segment (0: none).
    controllers : sequence of control.StateSpace, optional
        The desired linear controllers; if given, the same experiment is run with them
        (their state carried over at the switches) for comparison.
    points : int
        Output samples per segment.
    blowup : float
        The neural run stops (``diverged_at`` is set) when ``max |x_p|`` exceeds it: the
        paper gives no stability guarantee for the nonlinear loop, and a switch can
        throw it out of its basin of attraction.

    Returns
    -------
    SwitchingRun
    """
    biases = np.atleast_2d(np.asarray(biases, dtype=float))
    M = biases.shape[0]
    if biases.shape[1] != neural.N:
        raise ValueError(f"biases must have shape (M, {neural.N}), got {biases.shape}")
    plants = as_plants(plants, M, m=neural.m, p=neural.p)
    sizes = {P.A.shape[0] for P in plants}
    if len(sizes) != 1:
        raise ValueError(f"plants of different state sizes {sorted(sizes)}: the plant state "
                         "cannot be carried over a switch")
    switch_times = np.asarray(switch_times, dtype=float).reshape(-1)
    tasks = [int(k) for k in tasks]
    if len(tasks) != switch_times.size + 1:
        raise ValueError(f"need len(switch_times) + 1 = {switch_times.size + 1} tasks, got "
                         f"{len(tasks)}")
    bad = [k for k in tasks if not 0 <= k < M]
    if bad:
        raise ValueError(f"task index {bad[0]} out of range for {M} tasks")
    edges = np.concatenate([[0.0], switch_times, [float(t_end)]])
    if np.any(np.diff(edges) <= 0):
        raise ValueError("switch_times must be increasing and inside (0, t_end)")
    x_eq = np.array([neural.equilibrium(d) for d in biases])
    n_p = plants[0].A.shape[0]

    z_eq = np.array([neural.pre_activation(x, d) for x, d in zip(x_eq, biases)])
    ts, ys, xs, us, seg = [], [], [], [], []
    x_p, x = np.zeros(n_p), x_eq[tasks[0]].copy()
    diverged = None
    for k, task in enumerate(tasks):
        P = plants[task]
        x_p = x_p + impulse * P.B[:, input]
        # Deviation from the new task's equilibrium: x itself is carried over.
        s0 = np.concatenate([x_p, x - x_eq[task]])
        sol = _integrate(P, neural, z_eq[task], s0, (edges[k], edges[k + 1]),
                         np.linspace(edges[k], edges[k + 1], points), rtol=rtol, atol=atol,
                         blowup=blowup, method=method)
        t_k, y_k = sol.t, sol.y
        if sol.status == 1:      # keep the state at the divergence event as the last sample
            t_k = np.append(t_k, sol.t_events[0][0])
            y_k = np.hstack([y_k, sol.y_events[0][0][:, None]])
        dx = y_k[n_p:]
        ts.append(t_k)
        ys.append((P.C @ y_k[:n_p]).T)
        xs.append((dx + x_eq[task][:, None]).T)
        us.append((neural.C @ dx).T)
        seg.append(np.full(t_k.size, k))
        if sol.status == 1:
            diverged = float(sol.t_events[0][0])
            break
        x_p, x = sol.y[:n_p, -1], sol.y[n_p:, -1] + x_eq[task]
    run = SwitchingRun(np.concatenate(ts), np.vstack(ys), np.vstack(xs), np.vstack(us),
                       np.concatenate(seg), switch_times, tasks, diverged_at=diverged)
    if controllers is not None:
        run.t_desired, run.y_desired = _linear_switching(plants, controllers, tasks, edges,
                                                         impulse, input, points)
    return run


def _linear_switching(plants, controllers, tasks, edges, impulse, input, points):
    ctrl = [as_target_any(c) for c in controllers]
    if len(ctrl) != len(plants):
        raise ValueError(f"need one controller per plant: got {len(ctrl)} for {len(plants)}")
    sizes = {c.A.shape[0] for c in ctrl}
    if len(sizes) != 1:
        raise ValueError("desired controllers of different state sizes cannot carry their "
                         "state over a switch")
    n_p = plants[0].A.shape[0]
    state = np.zeros(n_p + ctrl[0].A.shape[0])
    ts, ys = [], []
    for k, task in enumerate(tasks):
        A, _, C = _loop_matrices(plants[task], *ctrl[task])
        state = state.copy()
        state[:n_p] += impulse * plants[task].B[:, input]
        t = np.linspace(edges[k], edges[k + 1], points)
        E = scipy.linalg.expm(A * (t[1] - t[0]))
        out = np.empty((t.size, C.shape[0]))
        out[0] = C @ state
        for j in range(1, t.size):
            state = E @ state
            out[j] = C @ state
        ts.append(t)
        ys.append(out)
    return np.concatenate(ts), np.vstack(ys)


# ---------------------------------------------------------------------------------------
# The closed-loop objective
# ---------------------------------------------------------------------------------------

def _kron_sum(A, B):
    """The operator ``X -> A X + X B`` as a matrix on row-major ``vec(X)``.

    ``A`` (..., n, n) and ``B`` (..., m, m) broadcast; the result is
    ``(..., n m, n m)``, ``A kron I + I kron B^T``.
    """
    n, m = A.shape[-1], B.shape[-1]
    lead = np.broadcast_shapes(A.shape[:-2], B.shape[:-2])
    op = np.zeros(lead + (n, m, n, m))
    op += np.einsum("...ij,kl->...ikjl", A, np.eye(m))
    op += np.einsum("ij,...kl->...ikjl", np.eye(n), np.swapaxes(B, -1, -2))
    return op.reshape(lead + (n * m, n * m))


def _solve_kron(op, rhs, n, m):
    """Solve ``op vec(X) = vec(rhs)`` for ``X`` (..., n, m, r) given rhs (..., n, m, r)."""
    lead = np.broadcast_shapes(op.shape[:-2], rhs.shape[:-3])
    r = rhs.shape[-1]
    b = np.broadcast_to(rhs, lead + (n, m, r)).reshape(lead + (n * m, r))
    return np.linalg.solve(np.broadcast_to(op, lead + op.shape[-2:]), b).reshape(lead + (n, m, r))


@dataclass(frozen=True)
class _Group:
    """Tasks whose loops have equal sizes, with their constant matrices stacked.

    ``tasks`` are the task indices; ``A_p`` (g, n_p, n_p), ``B_p``, ``C_p`` the plants;
    ``A_d`` (g, n_d, n_d, shifted), ``B_d``, ``C_d`` the desired loops, ``C_n`` the
    neural loops' output matrices; ``BnBn``, ``CnCn``, ``BdBn``, ``CdCn`` the
    right-hand sides of the Gramian equations; ``h2`` the desired loops' (shifted)
    squared norms.
    """

    tasks: np.ndarray
    A_p: np.ndarray
    B_p: np.ndarray
    C_p: np.ndarray
    A_d: np.ndarray
    C_d: np.ndarray
    C_n: np.ndarray
    BnBn: np.ndarray
    CnCn: np.ndarray
    BdBn: np.ndarray
    CdCn: np.ndarray
    h2: np.ndarray


class ClosedLoopObjective(MultiTaskObjective):
    """The multi-task H2 distance between desired and neural closed loops.

    For task ``i`` with plant ``(A_p, B_p, C_p)`` and desired controller
    ``(A_i, B_i, C_i)`` the desired loop is ``A_d = [[A_p, B_p C_i], [B_i C_p, A_i]]``
    and the linearized neural loop ``A_n = [[A_p, B_p C], [B C_p, -I + D_i W]]``, both
    with input ``B_p`` into the plant and output ``C_p`` (the closed loop of Fig. 2).
    The cost is::

        J = sum_i w_i || (A_d - s I, B_d, C_d) - (A_n - s I, B_n, C_n) ||_H2^2
            + mu sum_i tr P_i

    with the *stability shift* ``s`` (0: the plain closed-loop H2 error; ``s > 0``
    discounts by ``e^{-2 s t}``, which makes the cost finite for loops whose poles lie
    left of ``s``) and an optional *barrier* ``mu >= 0`` (``P_i`` the Gramian of
    ``(A_n,i - s I, I, I)``, which grows without bound as any pole of loop ``i``
    approaches ``s``); the continuation of :func:`fit_closed_loop` uses both to reach
    the stable set from an unstable start.  The cost is ``inf`` where some neural loop
    has a pole with real part ``>= s`` or some ``-I + D_i W`` is not Hurwitz (the
    controller must stay stable on its own, as the desired controllers are).

    The error system is block diagonal as in Theorem 2, so with ``P12``, ``P22``,
    ``Q12``, ``Q22`` its Gramian blocks, ``G = Q12^T P12 + Q22 P22`` is
    ``(1/2) dJ_i/dA_n`` and the chain rule through ``A_n`` gives
    ``dJ/dC = 2 B_p^T G_12``, ``dJ/dB = 2 G_21 C_p^T``, ``dJ/dW = 2 D_i G_22`` and
    ``dJ/d(D_i)_h = 2 (G_22 W^T)_hh`` (``G_jk`` the plant/controller blocks).

    The coordinates (``theta = [W, B, C, zeta]``, ``z = z_max tanh(zeta / z_max)``)
    and the interface are those of :class:`~mtcontrol.objective.MultiTaskObjective`,
    so :func:`mtcontrol.fit.batch_bfgs` drives it.  The Gramian blocks are solved in
    Kronecker form, vectorized over the batch and over tasks of equal loop size: the
    loops are small (plant plus controller states).

    Parameters
    ----------
    targets : sequence
        The desired controllers (stable, strictly proper).
    plants : sequence of control.StateSpace
        One plant per target, ``m`` outputs and ``p`` inputs.
    N : int
    weights : None, "relative" or (M,) array_like
        ``None``: ones; ``"relative"``: ``w_i = 1 / ||desired loop i||^2`` (at
        ``s = 0``), so that each term is a relative squared error -- the desired loops'
        norms differ by five orders of magnitude on the Fig. 2 plants.
    z_max : float
    shift : float
        The stability shift ``s``; must exceed every desired loop's spectral abscissa.
    barrier : float
        The barrier weight ``mu``.
    """

    def __init__(self, targets, plants, N, *, weights=None, z_max=20.0, shift=0.0,
                 barrier=0.0):
        super().__init__(targets, N, weights=None, z_max=z_max)
        self.plants = as_plants(plants, self.M, m=self.m, p=self.p)
        self.shift = float(shift)
        self.barrier = float(barrier)
        if not np.isfinite(self.shift):
            raise ValueError(f"shift must be finite, got {shift!r}")
        if not (self.barrier >= 0 and np.isfinite(self.barrier)):
            raise ValueError(f"barrier must be a nonnegative number, got {barrier!r}")
        desired, norms0 = [], []
        for i, (P, t) in enumerate(zip(self.plants, self.targets)):
            A_d, B_d, C_d = _loop_matrices(P, t.A, t.B, t.C)
            abscissa = np.linalg.eigvals(A_d).real.max()
            if abscissa >= min(0.0, self.shift):
                raise ValueError(f"desired loop {i} (plant {i} with target {i}) is not stable "
                                 f"enough: largest pole real part {abscissa:.6g} "
                                 f"(shift {self.shift:g})")
            norms0.append(h2_squared(A_d, B_d, C_d))
            desired.append((A_d - self.shift * np.eye(A_d.shape[0]), B_d, C_d))
        self.desired_h2_squared = np.array(norms0)
        if isinstance(weights, str) and weights == "relative":
            self.weights = 1.0 / self.desired_h2_squared
        elif isinstance(weights, str):
            raise ValueError(f"weights must be None, 'relative' or an array, got {weights!r}")
        else:
            from .objective import resolve_weights
            self.weights = resolve_weights(weights, self.targets)
        self._groups = self._make_groups(desired)

    def _make_groups(self, desired):
        keys = {}
        for i, (P, (A_d, _, _)) in enumerate(zip(self.plants, desired)):
            keys.setdefault((P.A.shape[0], A_d.shape[0]), []).append(i)
        groups = []
        for tasks in keys.values():
            st = lambda f: np.stack([f(i) for i in tasks])  # noqa: E731
            B_n = st(lambda i: np.vstack([self.plants[i].B,
                                          np.zeros((self.N, self.plants[i].B.shape[1]))]))
            C_n = st(lambda i: np.hstack([self.plants[i].C,
                                          np.zeros((self.plants[i].C.shape[0], self.N))]))
            B_d = st(lambda i: desired[i][1])
            C_d = st(lambda i: desired[i][2])
            A_d = st(lambda i: desired[i][0])
            T = lambda X: np.swapaxes(X, -1, -2)  # noqa: E731
            groups.append(_Group(
                np.array(tasks), st(lambda i: self.plants[i].A), st(lambda i: self.plants[i].B),
                st(lambda i: self.plants[i].C), A_d, C_d, C_n,
                B_n @ T(B_n), T(C_n) @ C_n, B_d @ T(B_n), T(C_d) @ C_n,
                np.array([h2_squared(A_d[j], B_d[j], C_d[j]) for j in range(len(tasks))])))
        return groups

    def with_shift(self, shift, barrier=0.0) -> "ClosedLoopObjective":
        """The same objective with another stability shift and barrier (weights kept)."""
        return ClosedLoopObjective(self.targets, self.plants, self.N, weights=self.weights,
                                   z_max=self.z_max, shift=shift, barrier=barrier)

    def _group_loops(self, g: _Group, W, B, C, A_L):
        """``A_n`` of the group's tasks, (K, g, n_p + N, n_p + N), unshifted."""
        K = W.shape[0]
        top = np.concatenate([np.broadcast_to(g.A_p, (K,) + g.A_p.shape),
                              np.einsum("gpm,kmn->kgpn", g.B_p, C)], axis=3)
        bottom = np.concatenate([np.einsum("knm,gma->kgna", B, g.C_p), A_L[:, g.tasks]], axis=3)
        return np.concatenate([top, bottom], axis=2)

    def neural_loop_matrices(self, thetas) -> list:
        """``A_n`` of every task's neural loop: a list of (K, n_p + N, n_p + N) arrays."""
        W, B, C, z = self.unpack(np.atleast_2d(thetas))
        A_L = -np.eye(self.N) + sigmoid(z)[..., :, None] * W[:, None]
        out = [None] * self.M
        for g in self._groups:
            A_n = self._group_loops(g, W, B, C, A_L)
            for j, i in enumerate(g.tasks):
                out[i] = A_n[:, j]
        return out

    def abscissae(self, thetas) -> np.ndarray:
        """Largest real part of each neural loop's poles, shape (K, M) (unshifted)."""
        return np.stack([np.linalg.eigvals(A).real.max(axis=-1)
                         for A in self.neural_loop_matrices(thetas)], axis=1)

    def evaluate(self, thetas, *, return_task_costs=False):
        """Costs and gradients for a batch of parameter vectors (see the class docstring).

        Returns ``(costs (K,), grads (K, P))`` and, with ``return_task_costs``, the
        unweighted per-loop errors ``(K, M)``; ``inf`` cost (``nan`` gradient) where
        infeasible.
        """
        thetas = np.asarray(thetas, dtype=float)
        single = thetas.ndim == 1
        thetas = np.atleast_2d(thetas)
        K, N, M = thetas.shape[0], self.N, self.M
        finite = np.all(np.isfinite(thetas), axis=1)
        W, B, C, z = self.unpack(np.where(finite[:, None], thetas, 0.0))
        D = sigmoid(z)
        A_L = -np.eye(N) + D[..., :, None] * W[:, None]
        feasible = finite & np.all(np.linalg.eigvals(A_L).real.max(-1) < -HURWITZ_MARGIN, 1)
        loops = [self._group_loops(g, W, B, C, A_L) for g in self._groups]
        for A_n in loops:
            feasible &= np.all(np.linalg.eigvals(A_n).real.max(-1)
                               < self.shift - HURWITZ_MARGIN, axis=1)
        task = np.full((K, M), np.inf)
        grads = np.full((K, self.n_params), np.nan)
        extra = np.zeros(K)
        idx = np.flatnonzero(feasible)
        if idx.size:
            gW = np.zeros((idx.size, N, N))
            gB = np.zeros((idx.size, N, self.m))
            gC = np.zeros((idx.size, self.p, N))
            gD = np.zeros((idx.size, M, N))
            for g, A_n in zip(self._groups, loops):
                J, G, b = self._group_terms_safe(g, A_n[idx])
                task[idx[:, None], g.tasks] = J
                extra[idx] += self.barrier * b
                w2 = 2.0 * self.weights[g.tasks]
                n_p = g.A_p.shape[1]
                G22 = G[..., n_p:, n_p:]
                gC += np.einsum("g,gam,kgan->kmn", w2, g.B_p, G[..., :n_p, n_p:])
                gB += np.einsum("g,kgna,gpa->knp", w2, G[..., n_p:, :n_p], g.C_p)
                gW += np.einsum("g,kgh,kghl->khl", w2, D[idx][:, g.tasks], G22)
                gD[:, g.tasks] = w2[None, :, None] * np.einsum("kghl,khl->kgh", G22, W[idx])
            gz = gD * D[idx] * (1.0 - D[idx])
            if not np.isinf(self.z_max):
                gz = gz * (1.0 - (z[idx] / self.z_max) ** 2)
            k = idx.size
            grads[idx] = np.concatenate([gW.reshape(k, -1), gB.reshape(k, -1),
                                         gC.reshape(k, -1), gz.reshape(k, -1)], axis=1)
        costs = np.full(K, np.inf)
        costs[idx] = task[idx] @ self.weights + extra[idx]
        bad = ~np.isfinite(costs) | ~np.all(np.isfinite(grads), axis=1)
        costs[bad], grads[bad], task[bad] = np.inf, np.nan, np.inf
        if single:
            costs, grads, task = costs[0], grads[0], task[0]
        if return_task_costs:
            return costs, grads, task
        return costs, grads

    def _group_terms_safe(self, g: _Group, A_n):
        """:meth:`_group_terms`, row by row where the batched solve hits a singular
        operator (possible in floating point for huge ``W``); such rows get ``nan``."""
        try:
            return self._group_terms(g, A_n)
        except np.linalg.LinAlgError:
            parts = []
            for k in range(A_n.shape[0]):
                try:
                    parts.append(self._group_terms(g, A_n[k:k + 1]))
                except np.linalg.LinAlgError:
                    n, G = len(g.tasks), A_n.shape[-1]
                    parts.append((np.full((1, n), np.nan), np.full((1, n, G, G), np.nan),
                                  np.full(1, np.nan)))
            return tuple(np.concatenate(x) for x in zip(*parts))

    def _group_terms(self, g: _Group, A_n):
        """Errors (k, g), ``G`` (k, g, n, n) with the barrier's part folded in, and the
        barrier's ``sum tr P`` (k,) for a batch of (unshifted) neural loops ``A_n``."""
        n, n_d = A_n.shape[-1], g.A_d.shape[-1]
        An = A_n - self.shift * np.eye(n)
        AnT = np.swapaxes(An, -1, -2)
        # P22: An X + X An^T = -Bn Bn^T;  Q22: An^T X + X An = -Cn^T Cn  (one batched solve,
        # with the barrier's identity right-hand sides as extra columns).
        op22 = _kron_sum(np.stack([An, AnT]), np.stack([AnT, An]))
        rhs = [-g.BnBn, -g.CnCn]
        if self.barrier:
            eye = np.broadcast_to(-np.eye(n), g.BnBn.shape)
            rhs = [np.stack([r, eye], axis=-1) for r in rhs]
        else:
            rhs = [r[..., None] for r in rhs]
        X22 = _solve_kron(op22, np.stack(rhs)[:, None], n, n)
        P22, Q22 = X22[0, ..., 0], X22[1, ..., 0]
        # P12: A_d X + X An^T = -B_d B_n^T;  Q12: A_d^T X + X An = C_d^T C_n.
        op12 = _kron_sum(np.stack([g.A_d, np.swapaxes(g.A_d, -1, -2)])[:, None],
                         np.stack([AnT, An]))
        X12 = _solve_kron(op12, np.stack([-g.BdBn, g.CdCn])[:, None, ..., None], n_d, n)
        P12, Q12 = X12[0, ..., 0], X12[1, ..., 0]
        J = (g.h2 - 2.0 * np.einsum("gpa,kgab,gpb->kg", g.C_d, P12, g.C_n)
             + np.einsum("gpa,kgab,gpb->kg", g.C_n, P22, g.C_n))
        G = np.swapaxes(Q12, -1, -2) @ P12 + Q22 @ P22
        b = np.zeros(A_n.shape[0])
        if self.barrier:
            PI, QI = X22[0, ..., 1], X22[1, ..., 1]
            b = np.trace(PI, axis1=-2, axis2=-1).sum(axis=1)
            G = G + (self.barrier / self.weights[g.tasks])[None, :, None, None] * (QI @ PI)
        return J, G, b


# ---------------------------------------------------------------------------------------
# The closed-loop-aware fit
# ---------------------------------------------------------------------------------------

def _stabilize(objective: ClosedLoopObjective, theta, *, stage_iter, max_stages, callback):
    """Continuation in the stability shift from a point whose loops may be unstable.

    With ``alpha`` the largest pole real part of the neural loops, the objective shifted
    by ``s > alpha`` is finite.  Its matching term alone can settle with a weakly
    observable pole just right of the axis (the aircraft loop does), so each stage adds
    the barrier ``mu sum_i tr P_i`` (:class:`ClosedLoopObjective`), which grows without
    bound as any pole approaches ``s``.  ``mu`` starts equal to the matching term and
    grows tenfold whenever a stage fails to move ``alpha`` by a tenth of its distance
    to 0.  The shift never increases, and every accepted iterate keeps ``alpha`` below
    it, so ``alpha`` stays under a non-increasing bound.

    Returns
    -------
    theta : ndarray or None
        A point with every loop stable, or None after ``max_stages`` stages.
    used : int
        BFGS iterations spent.
    """
    from .fit import batch_bfgs

    used, factor, shift, last = 0, 1.0, np.inf, None
    for _ in range(max_stages + 1):
        alpha = float(objective.abscissae(theta).max())
        if alpha < 0 and np.isfinite(objective.evaluate(theta)[0]):
            return theta, used
        if last is not None and alpha > last - 0.1 * abs(last):
            factor *= 10.0
        last = alpha
        shift = min(shift, alpha + max(0.05, 0.5 * abs(alpha)))
        c0 = objective.with_shift(shift).evaluate(theta)[0]
        b0 = objective.with_shift(shift, 1.0).evaluate(theta)[0] - c0
        if not (np.isfinite(c0) and np.isfinite(b0)) or b0 <= 0:
            return None, used
        staged = objective.with_shift(shift, barrier=factor * max(c0, 1e-12) / b0)
        run = batch_bfgs(staged, theta[None], maxiter=stage_iter, callback=callback)
        used += int(run.nit[0])
        theta = run.x[0]
    return None, used


def fit_closed_loop(targets, plants, N, *, seed=0, maxiter=2000, restarts=8, weights=None,
                    z_max=20.0, init=None, progress=False, stage_iter=30, max_stages=12,
                    open_loop_maxiter=None):
    """Fit the neural controller so that its closed loops match the desired closed loops.

    Minimizes the :class:`ClosedLoopObjective` (the H2 distance between the loop of
    plant ``i`` with target ``i`` and the loop of plant ``i`` with the linearized neural
    controller of task ``i``), which is finite only while every neural loop is stable;
    the line search rejects any step that leaves that set, so from a stabilizing start
    every accepted iterate -- and the result -- keeps every loop stable.

    Starts: without ``init``, an open-loop fit (the paper's objective with relative
    weights ``w_i = 1 / ||Sigma_i^D||^2``, ``restarts`` random starts, all kept); with
    ``init``, those points only.  Starts whose loops are unstable are first brought into
    the stable set by a continuation in the stability shift (:func:`_stabilize`), and
    dropped if that fails.  All stabilized starts are refined together by BFGS and the
    one with the lowest closed-loop cost is returned.

    Parameters
    ----------
    targets : sequence
        The desired controllers.
    plants : sequence or dict of control.StateSpace
        One plant per target.
    N : int
    seed, maxiter, restarts, z_max, init, progress
        As in :func:`mtcontrol.fit.fit`; ``maxiter`` bounds the closed-loop BFGS.
    weights : None, "relative" or (M,) array_like
        Weights of the closed-loop terms (see :class:`ClosedLoopObjective`); the
        recorded open-loop cost uses the same specification on the controllers.
    stage_iter, max_stages : int
        BFGS iterations per continuation stage and the most stages per start.
    open_loop_maxiter : int, optional
        Iterations of the open-loop start fit (default ``maxiter``).

    Returns
    -------
    FitResult
        ``cost`` and ``task_costs`` are the controllers' (open-loop) H2 errors, as for
        every fit; ``method`` is ``"closed-loop"`` and ``info`` holds ``objective``
        (``"closed-loop"``), ``closed_loop_cost``, ``closed_loop_errors`` (unweighted
        per loop), ``closed_loop_relative_errors`` (over ``||desired loop||^2``),
        ``closed_loop_abscissa`` (largest pole real part per loop),
        ``closed_loop_stable``, ``closed_loop_weights``, ``plants`` (their ``A, B, C``),
        ``stabilized_starts`` and ``start_costs``.  If no start could be stabilized,
        the best open-loop start is returned with ``success = False``, a message
        saying so and ``closed_loop_stable = False``.
    """
    from .fit import (_check_positive_int, _result, batch_bfgs, initial_point, progress_callback,
                      random_starts)

    start_time = time.perf_counter()
    N = _check_positive_int("N", N)
    objective = ClosedLoopObjective(targets, plants, N, weights=weights, z_max=z_max)
    open_obj = MultiTaskObjective(objective.targets, N, weights=weights, z_max=z_max)
    rng = np.random.default_rng(seed)

    with progress_callback(progress, f"closed-loop fit N={N} M={objective.M}", None) as callback:
        if init is not None:
            inits = init if isinstance(init, (list, tuple)) else [init]
            starts = np.vstack([initial_point(open_obj, i)[None] for i in inits])
        else:
            # The unweighted open-loop cost ignores targets of small norm (the aircraft's
            # LQG has ||Sigma^D||^2 = 0.007 against 40-56), so start from relative weights.
            warm = MultiTaskObjective(objective.targets, N, weights="relative", z_max=z_max)
            run = batch_bfgs(warm, random_starts(warm, restarts, rng),
                             maxiter=open_loop_maxiter or maxiter, callback=callback)
            starts = run.x
        stabilized, used = [], 0
        for theta in starts:
            th, nit = _stabilize(objective, theta, stage_iter=stage_iter,
                                 max_stages=max_stages, callback=callback)
            used += nit
            if th is not None:
                stabilized.append(th)
        if stabilized:
            run = batch_bfgs(objective, np.vstack(stabilized), maxiter=maxiter,
                             callback=callback)
            best = int(np.argmin(run.cost))
            theta, converged, nit = run.x[best], bool(run.converged[best]), int(run.nit[best])
            history, start_costs = run.history, run.cost.tolist()
        else:
            costs = open_obj.evaluate(starts)[0]
            best = int(np.argmin(costs))
            theta, converged, nit, history = starts[best], False, 0, []
            start_costs = []

    info = closed_loop_info(objective, theta)
    info.update({"stabilized_starts": len(stabilized), "starts": len(starts),
                 "start_costs": start_costs, "continuation_iterations": used,
                 "restarts": restarts, "maxiter": maxiter})
    result = _result(open_obj, theta, "closed-loop", seed, converged, nit, history,
                     start_time, info=info)
    if not stabilized:
        result.success = False
        result.message = ("no start could be brought to a controller that stabilizes every "
                          "loop; returned the best open-loop start, whose loops are NOT all "
                          f"stable (largest pole real parts {np.round(info['closed_loop_abscissa'], 4).tolist()})")
    return result


def closed_loop_info(objective: ClosedLoopObjective, theta) -> dict:
    """Closed-loop diagnostics of one parameter vector (recorded in ``FitResult.info``)."""
    alpha = objective.abscissae(theta)[0]
    cost, _, errors = objective.evaluate(theta, return_task_costs=True)
    return {
        "objective": "closed-loop",
        "closed_loop_cost": float(cost),
        "closed_loop_errors": np.asarray(errors, dtype=float).tolist(),
        "closed_loop_relative_errors": (np.asarray(errors) / objective.desired_h2_squared).tolist(),
        "closed_loop_abscissa": alpha.tolist(),
        "closed_loop_stable": bool(np.all(alpha < 0)),
        "closed_loop_weights": objective.weights.tolist(),
        "plants": [{"A": P.A.tolist(), "B": P.B.tolist(), "C": P.C.tolist()}
                   for P in objective.plants],
    }


def loop_errors(result, plants) -> dict:
    """Per-loop closed-loop diagnostics of a :class:`~mtcontrol.fit.FitResult`.

    For every task: the squared H2 distance between the desired loop (plant with
    target) and the linearized neural loop, its ratio to the desired loop's squared
    norm, and the largest pole real part of the neural loop.  Unlike
    :class:`ClosedLoopObjective`, each loop is judged on its own: an unstable loop gets
    an infinite error without hiding the others.

    Returns
    -------
    dict
        ``errors``, ``relative_errors``, ``abscissa`` (lists, one per task), ``stable``
        (all loops stable).
    """
    errors, relative, abscissa = [], [], []
    for desired, neural in loops(result, plants):
        alpha = spectral_abscissa(neural)
        abscissa.append(alpha)
        A_d, B_d, C_d = (np.asarray(M, dtype=float) for M in (desired.A, desired.B, desired.C))
        norm = h2_squared(A_d, B_d, C_d)
        if alpha >= 0:
            errors.append(np.inf)
            relative.append(np.inf)
            continue
        A_n, B_n, C_n = (np.asarray(M, dtype=float) for M in (neural.A, neural.B, neural.C))
        e = h2_squared(scipy.linalg.block_diag(A_d, A_n), np.vstack([B_d, B_n]),
                        np.hstack([C_d, -C_n]))
        errors.append(max(e, 0.0))
        relative.append(max(e, 0.0) / norm)
    return {"errors": errors, "relative_errors": relative, "abscissa": abscissa,
            "stable": bool(np.all(np.array(abscissa) < 0))}
