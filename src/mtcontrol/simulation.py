"""Simulations of the nonlinear neural controller in closed loop: impulse responses and
task switching.

The loops follow the conventions of :mod:`mtcontrol.loops` (the paper's Fig. 2); the
command of the neural controller is ``u = C x - C x_eq + w``.

:func:`nonlinear_impulse_response` integrates one loop with the network itself,
:func:`pre_activation_peak` says how far a unit impulse pushes the pre-activations, and
:func:`simulate_segments` runs one experiment in which the plant changes at given
instants and the controller changes only its bias.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.integrate
import scipy.linalg

from ._defaults import BLOWUP, SIM_ATOL, SIM_RTOL, STIFF_METHOD
from ._validation import (
    check_index,
    check_positive_float,
    check_positive_int,
    check_sign,
    check_times,
)
from .activation import sigmoid, softplus, softplus_increment
from .controller import NeuralController
from .exceptions import InvalidInputError
from .loops import as_controller, as_plants, loop_matrices, neural_loop
from .lti import time_grid
from .targets import Plant, as_plant

__all__ = ["nonlinear_impulse_response", "ImpulseResponse", "pre_activation_peak",
           "SwitchingRun", "desired_response", "simulate_segments", "check_segments",
           "linear_switching"]


def _blowup_event(n_p, limit):
    """A terminal event for ``solve_ivp``: the plant state leaves ``|x_p| <= limit``."""
    def event(t, s):
        return limit - np.max(np.abs(s[:n_p]))
    event.terminal = True
    return event


def nonlinear_impulse_response(plant, neural: NeuralController, d, T, *, size=1e-3,
                               input=0, x_eq=None, rtol=SIM_RTOL, atol=SIM_ATOL, blowup=BLOWUP,
                               method=STIFF_METHOD, sign=1):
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
    input : int
        Which plant input the impulse enters.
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
    sign : {1, -1}
        The loop convention: the command is ``sign (C x - C x_eq) + w``
        (:mod:`mtcontrol.loops`).

    Returns
    -------
    ImpulseResponse
        A ``control.TimeResponseData``: ``y`` (p, len(T)) is ``y(t) / size``, ``nan``
        after a divergence (``diverged_at``), ``x`` the plant state and the network's
        deviation from ``x_eq``, per unit size.

    Raises
    ------
    RuntimeError
        If the integrator fails for another reason.
    """
    P = as_plant(plant)
    neural = _signed_network(neural, sign)
    T = time_grid(check_times("T", T))
    if not (size > 0 and np.isfinite(size)):
        raise InvalidInputError(f"size must be a positive finite number, got {size!r}")
    input = check_index("input", input, P.B.shape[1], "plant inputs")
    check_positive_float("blowup", blowup)
    d = np.asarray(d, dtype=float)
    if x_eq is None:
        x_eq = neural.equilibrium(d)
    z = neural.pre_activation(x_eq, d)
    n_p = P.A.shape[0]
    s0 = np.concatenate([size * P.B[:, input], np.zeros(neural.N)])
    scale = max(np.max(np.abs(s0[:n_p])), size)
    sol = _integrate(P, neural, z, s0, (T[0], T[-1]), T, rtol=rtol, atol=atol,
                     blowup=blowup * scale, method=method)
    out = np.full((P.C.shape[0], T.size), np.nan)
    out[:, :sol.t.size] = (P.C @ sol.y[:n_p]) / size
    states = np.full((s0.size, T.size), np.nan)
    states[:, :sol.t.size] = sol.y / size
    return ImpulseResponse(T, out, states, nplant=n_p, size=size,
                           diverged_at=float(sol.t_events[0][0]) if sol.status == 1 else None)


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
                               -dx + softplus_increment(z, W @ dx, sig_z, phi_z)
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


def _state_peaks(A, x0, t_span):
    """``max_t |x(t)|`` per component for ``x' = A x``, ``x(0) = x0``, on a grid (a
    component that stays 0 gets a tiny positive scale)."""
    E = scipy.linalg.expm(A * (t_span[-1] - t_span[0]) / 400.0)
    x, peak = x0.copy(), np.abs(x0)
    for _ in range(400):
        x = E @ x
        peak = np.maximum(peak, np.abs(x))
    return np.where(peak > 0, peak, np.max(peak) * 1e-12 + 1e-300)


def _signed_network(neural: NeuralController, sign) -> NeuralController:
    """The network whose output is the plant input for the convention ``sign``."""
    return neural if check_sign(sign) == 1 else NeuralController(neural.W, neural.B,
                                                                  -neural.C)


def pre_activation_peak(plant, neural: NeuralController, D, T, *, input=0, sign=1) -> float:
    """Peak of ``max_h |(W dx(t))_h|`` in the linearized neural loop per unit impulse.

    It says how far a unit impulse in ``w`` pushes the controller's pre-activations
    from their equilibrium values; the softplus bends over a unit of pre-activation, so
    an impulse of size ``delta / pre_activation_peak(...)`` keeps the nonlinear loop
    within ``delta`` of its linearization's operating point (to first order).

    Parameters
    ----------
    plant : control.StateSpace or (A, B, C)
        The plant.
    neural : NeuralController
        The network.
    D : (N,) array_like
        The task's gains.
    T : 1-D array
        Time grid.
    input : int
        Plant input of the impulse.
    sign : {1, -1}
        The loop convention (:func:`mtcontrol.loops.feedback_loop`).

    Returns
    -------
    float
    """
    loop = neural_loop(plant, neural, D=D, sign=sign)
    T = time_grid(check_times("T", T))
    n_p = as_plant(plant).A.shape[0]
    input = check_index("input", input, np.asarray(loop.B).shape[1], "plant inputs")
    A, B = np.asarray(loop.A), np.asarray(loop.B)[:, input]
    E = scipy.linalg.expm(A * (T[1] - T[0])) if np.allclose(np.diff(T), T[1] - T[0]) else None
    x, peak = B.copy(), 0.0
    for k in range(1, T.size):
        x = E @ x if E is not None else scipy.linalg.expm(A * T[k]) @ B
        peak = max(peak, float(np.max(np.abs(neural.W @ x[n_p:]))))
    return peak


def check_segments(tasks, switch_times, t_end, M: int):
    """``(tasks, switch_times, t_end)`` of a switching run, checked: one task index
    ``0 <= k < M`` per segment (integers: ``1.7`` is refused), finite switch times
    increasing inside ``(0, t_end)``, a finite ``t_end > 0``."""
    t_end = check_positive_float("t_end", t_end)
    try:
        switch_times = np.asarray(switch_times, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidInputError("switch_times must be a sequence of numbers") from None
    tasks = [check_index(f"tasks[{i}]", k, M, "tasks") for i, k in enumerate(tasks)]
    if len(tasks) != switch_times.size + 1:
        raise InvalidInputError(f"need len(switch_times) + 1 = {switch_times.size + 1} tasks, "
                                f"got {len(tasks)}")
    edges = np.concatenate([[0.0], switch_times, [t_end]])
    if not np.all(np.isfinite(switch_times)) or np.any(np.diff(edges) <= 0):
        raise InvalidInputError(f"switch_times must be finite, increasing and inside (0, "
                                f"t_end = {t_end:g}), got {switch_times.tolist()}")
    return tasks, switch_times, t_end


def _labels(prefix, n):
    return [f"{prefix}[{i}]" for i in range(n)]


class ImpulseResponse(control.TimeResponseData):
    """The response of one loop with the nonlinear network
    (:func:`nonlinear_impulse_response`), a ``control.TimeResponseData``.

    Its outputs are the plant outputs ``y[i]`` per unit impulse (``nan`` after a
    divergence), its states those of the plant (``plant_x[i]``) and the deviation of
    the network from its equilibrium (``neural_dx[i]``), per unit impulse too; it has no
    input signal (the impulse is the initial plant state, as in
    ``control.impulse_response``).  ``t, y = response``, ``response.outputs``,
    ``response.plot()`` and ``response.to_pandas()`` work as for python-control's
    responses.

    Parameters
    ----------
    time : (K,) ndarray
        Times.
    outputs : (p, K) ndarray
        Plant outputs per unit impulse.
    states : (n_p + N, K) ndarray
        Plant states and network deviations per unit impulse.
    nplant : int
        The plant's state size ``n_p``.
    size : float
        The impulse's size.
    diverged_at : float, optional
        Time at which the run stopped because the loop diverged.
    """

    def __init__(self, time, outputs, states, *, nplant, size, diverged_at=None):
        N = states.shape[0] - nplant
        super().__init__(time, outputs, states, issiso=outputs.shape[0] == 1,
                         output_labels=_labels("y", outputs.shape[0]),
                         state_labels=_labels("plant_x", nplant) + _labels("neural_dx", N),
                         title="Impulse response of the loop with the nonlinear network",
                         sysname="nonlinear_loop", plot_inputs=False)
        self.nplant = int(nplant)
        self.size = float(size)
        self.diverged_at = diverged_at



class SwitchingRun(control.TimeResponseData):
    """The result of :func:`simulate_segments` and
    :func:`mtcontrol.simulate_switching`, a ``control.TimeResponseData``.

    Signals (indexed signal first, then time, as in python-control): outputs ``y[i]``,
    the plant outputs; inputs ``u[i]``, the command ``sign (C x - C x_eq,i)`` that the
    network sends to the plant (the impulses, state jumps of the plant, not included);
    states ``plant_x[i]`` and ``neural_x[i]`` (the network's absolute state).  So
    ``run.outputs``, ``run.plot()``, ``run.to_pandas()`` and ``t, y = run`` work as for
    ``control.input_output_response``.

    Attributes
    ----------
    t : (K,) ndarray
        Times (segment ends appear twice: once as the end of a segment, once as the
        start of the next).
    y : (p, K) ndarray
        Plant outputs of the loop with the nonlinear neural controller.
    u : (m_p, K) ndarray
        Its command.
    x : (n_p + N, K) ndarray
        The plant's state, then the network's (:attr:`network_states`).
    segment : (K,) ndarray of int
        Index of the active task's segment at each sample.
    switch_times : (S,) ndarray
        Instants at which plant and bias change.
    tasks : list of int
        Active task per segment.
    desired : control.TimeResponseData or None
        The same experiment with the desired linear controllers (their state, too,
        carried over at the switches): outputs ``y[i]`` on its own times.
    diverged_at : float or None
        Time at which the neural loop's plant state left ``|x_p| <= blowup`` (the run
        stops there), or None.
    mechanism : str
        How the controller switched (``"bias"``: bias alone, state kept; ``"transfer"``:
        bias and bumpless state transfer; ``"matched"``: bias and the state mapped to the
        new task; ``"ramp"``: the bias ramped).
    risks : list of dict
        What was known about each transition before the run
        (:func:`mtcontrol.switching.transition_risks`).
    bias : (N, K) ndarray
        The bias the network ran with at each sample (enough, with the plants and the
        resets, to simulate the run again).
    resets : list of dict
        The state resets of the mechanism, ``{"time", "from_task", "to_task", "jump"}``
        (``jump`` the change of the network state); empty for a bias-only mechanism
        (:data:`mtcontrol.switching.BIAS_ONLY`).
    nplant : int
        The plant's state size.

    Parameters
    ----------
    t : (K,) ndarray
        Times.
    y : (p, K) ndarray
        Plant outputs.
    x : (n_p + N, K) ndarray
        Plant and network states.
    u : (m_p, K) ndarray
        Commands.
    nplant : int
        The plant's state size.
    segment : (K,) ndarray of int
        Segment index per sample.
    switch_times : (S,) ndarray
        Switch instants.
    tasks : list of int
        Task per segment.
    diverged_at : float, optional
        Time of the divergence.
    mechanism : str
        The switching mechanism.
    bias : (N, K) ndarray, optional
        The bias per sample.
    resets : list of dict, optional
        The state resets.
    """

    def __init__(self, t, y, x, u, *, nplant, segment, switch_times, tasks, diverged_at=None,
                 mechanism="bias", bias=None, resets=None):
        N = x.shape[0] - nplant
        super().__init__(t, y, x, u, output_labels=_labels("y", y.shape[0]),
                         input_labels=_labels("u", u.shape[0]),
                         state_labels=_labels("plant_x", nplant) + _labels("neural_x", N),
                         title=f"Task switching, mechanism {mechanism!r}",
                         sysname=f"network ({mechanism})")
        self.nplant = int(nplant)
        self.segment = np.asarray(segment)
        self.switch_times = np.asarray(switch_times, dtype=float)
        self.tasks = list(tasks)
        self.diverged_at = diverged_at
        self.mechanism = mechanism
        self.bias = bias
        self.resets = [] if resets is None else list(resets)
        self.risks = []
        self.desired = None

    @property
    def network_states(self) -> np.ndarray:
        """The network's absolute state, ``(N, K)``."""
        return self.x[self.nplant:]



def desired_response(t, y) -> control.TimeResponseData:
    """The switching run with the desired controllers as a ``control.TimeResponseData``
    (outputs ``y[i]``; ``y`` is ``(p, K)``).

    Parameters
    ----------
    t : (K,) ndarray
        Times.
    y : (p, K) ndarray
        Plant outputs.

    Returns
    -------
    control.TimeResponseData
    """
    return control.TimeResponseData(t, y, issiso=y.shape[0] == 1,
                                    output_labels=_labels("y", y.shape[0]),
                                    title="Task switching, desired controllers",
                                    sysname="desired_run", plot_inputs=False)


def simulate_segments(neural: NeuralController, biases, plants, tasks, switch_times, t_end,
                      *, impulse=0.0, input=0, controllers=None, points=400,
                      rtol=SIM_RTOL, atol=SIM_ATOL, blowup=BLOWUP,
                      method=STIFF_METHOD, transfer=False, x_eq=None,
                      state_map=None) -> SwitchingRun:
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
    input : int
        Which plant input the impulses enter.
    controllers : sequence of control.StateSpace, optional
        The desired linear controllers; if given, the same experiment is run with them
        (their state carried over at the switches) for comparison.
    points : int
        Output samples per segment.
    rtol, atol : float
        Integrator tolerances.
    blowup : float
        The neural run stops (``diverged_at`` is set) when ``max |x_p|`` exceeds it: the
        paper gives no stability guarantee for the nonlinear loop, and a switch can
        throw it out of its basin of attraction.
    method : str
        A stiff method of :func:`scipy.integrate.solve_ivp`.
    transfer : bool
        Bumpless transfer: at a switch the controller state jumps by
        ``x_eq,new - x_eq,old``, so that its deviation from the active equilibrium (and
        with it the command) is carried over instead of the state itself
        (:func:`mtcontrol.simulate_switching`, mechanism ``"transfer"``).
    x_eq : (M, N) array_like, optional
        The tasks' equilibria (default: solved for from ``biases``; pass a fit's own
        ``x_eq`` when an equilibrium may not be unique).
    state_map : callable, optional
        With ``transfer``: ``state_map(i, j, dx)`` is the deviation the network starts
        task ``j`` with when it leaves task ``i`` with deviation ``dx`` (default: ``dx``
        itself; :func:`mtcontrol.switching.matched_state_maps`).

    Returns
    -------
    SwitchingRun
        Its ``desired`` is the run with ``controllers``, if given.
    """
    biases = np.atleast_2d(np.asarray(biases, dtype=float))
    M = biases.shape[0]
    if biases.shape[1] != neural.N:
        raise InvalidInputError(f"biases must have shape (M, {neural.N}), got {biases.shape}")
    plants = as_plants(plants, M, m=neural.m, p=neural.p)
    sizes = {P.A.shape[0] for P in plants}
    if len(sizes) != 1:
        raise InvalidInputError(f"plants of different state sizes {sorted(sizes)}: the plant state "
                         "cannot be carried over a switch")
    tasks, switch_times, t_end = check_segments(tasks, switch_times, t_end, M)
    input = check_index("input", input, plants[0].B.shape[1], "plant inputs")
    points = check_positive_int("points", points, minimum=2)
    blowup = check_positive_float("blowup", blowup)
    edges = np.concatenate([[0.0], switch_times, [t_end]])
    x_eq = (np.array([neural.equilibrium(d) for d in biases]) if x_eq is None
            else np.asarray(x_eq, dtype=float).reshape(M, neural.N))
    n_p = plants[0].A.shape[0]

    z_eq = np.array([neural.pre_activation(x, d) for x, d in zip(x_eq, biases)])
    ts, ys, xs, us, seg = [], [], [], [], []
    x_p, x, dx = np.zeros(n_p), x_eq[tasks[0]].copy(), np.zeros(neural.N)
    diverged, resets = None, []
    for k, task in enumerate(tasks):
        P = plants[task]
        x_p = x_p + impulse * P.B[:, input]
        # Integrated as the deviation from the active equilibrium, so that the readout
        # C dx never sees the rounding of x_eq.  Bumpless transfer keeps the deviation
        # itself; the bare bias switch keeps x, whose deviation from the new
        # equilibrium is then x - x_eq[task].
        if transfer and k:
            dx0 = dx if state_map is None else state_map(tasks[k - 1], task, dx)
            resets.append({"time": float(edges[k]), "from_task": int(tasks[k - 1]),
                           "to_task": int(task), "jump": (dx0 + x_eq[task] - x).tolist()})
        else:
            dx0 = x - x_eq[task]
        s0 = np.concatenate([x_p, dx0])
        sol = _integrate(P, neural, z_eq[task], s0, (edges[k], edges[k + 1]),
                         np.linspace(edges[k], edges[k + 1], points), rtol=rtol, atol=atol,
                         blowup=blowup, method=method)
        t_k, y_k = sol.t, sol.y
        if sol.status == 1:      # keep the state at the divergence event as the last sample
            t_k = np.append(t_k, sol.t_events[0][0])
            y_k = np.hstack([y_k, sol.y_events[0][0][:, None]])
        dx = y_k[n_p:]
        ts.append(t_k)
        ys.append(P.C @ y_k[:n_p])
        xs.append(np.vstack([y_k[:n_p], dx + x_eq[task][:, None]]))
        us.append(neural.C @ dx)
        seg.append(np.full(t_k.size, k))
        if sol.status == 1:
            diverged = float(sol.t_events[0][0])
            break
        x_p, dx = sol.y[:n_p, -1], sol.y[n_p:, -1]
        x = dx + x_eq[task]
    segment = np.concatenate(seg)
    run = SwitchingRun(np.concatenate(ts), np.hstack(ys), np.hstack(xs), np.hstack(us),
                       nplant=n_p, segment=segment, switch_times=switch_times, tasks=tasks,
                       diverged_at=diverged,
                       mechanism=("bias" if not transfer else "transfer" if state_map is None
                                  else "matched"),
                       bias=biases[np.asarray(tasks)[segment]].T, resets=resets)
    if controllers is not None:
        run.desired = desired_response(*linear_switching(plants, controllers, tasks, edges,
                                                         impulse, input, points))
    return run


def linear_switching(plants, controllers, tasks, edges, impulse, input, points):
    """The switching run with linear controllers, their state carried over: ``(t, y)``
    with ``y`` of shape ``(p, K)``."""
    ctrl = [as_controller(c) for c in controllers]
    if len(ctrl) != len(plants):
        raise InvalidInputError(f"need one controller per plant: got {len(ctrl)} for {len(plants)}")
    sizes = {c.A.shape[0] for c in ctrl}
    if len(sizes) != 1:
        raise InvalidInputError("desired controllers of different state sizes cannot carry their "
                         "state over a switch")
    n_p = plants[0].A.shape[0]
    state = np.zeros(n_p + ctrl[0].A.shape[0])
    ts, ys = [], []
    for k, task in enumerate(tasks):
        A, _, C = loop_matrices(plants[task], *ctrl[task])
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
    return np.concatenate(ts), np.vstack(ys).T

