"""Switching a fitted network between its tasks in closed loop.

The paper's architecture switches the bias alone: at a switch from task ``i`` to task
``j`` the controller state is still ``x_eq,i``, so the command ``C x - C x_eq,j`` jumps
by ``C (x_eq,i - x_eq,j)`` and the network travels to ``x_eq,j`` through intermediate
gains ``D``.  Measured on the Fig. 2 fits, both are fatal: the jump is thousands of
times the linear range, and on the straight path from ``z_i`` to ``z_j`` the frozen
loops of the new plant are unstable for most pairs of tasks.
:func:`transition_risks` computes these facts for the transitions of a run, and
:func:`simulate_switching` warns about them before it simulates.

Mechanisms (``mechanism=``):

``"matched"`` (default)
    Bias switch with the network state *mapped to the new task*: the deviation ``dx``
    from the old equilibrium becomes ``M_ij dx`` from the new one, with ``M_ij`` the
    least-squares map through the desired controllers' state
    (:func:`matched_state_maps`).  A network only approximates each desired
    controller's transfer function, not its state: carried over unchanged, the
    deviation means something else to the new task's dynamics, and the loop after the
    switch leaves the desired switched loop, several times farther with ``dx`` kept than
    with it mapped (``benchmarks/RESULTS.md``, section 7).  The map needs only
    the network's own state (not the plant's); the command jumps by ``C (M_ij - I) dx``.
``"transfer"``
    Bias switch with *bumpless transfer*, the standard remedy of switched control: at
    the switch the network state jumps by ``x_eq,j - x_eq,i``, so that its deviation
    from the active equilibrium, and with it the command, is continuous.  The network
    never visits the intermediate gains, and each segment runs the new task's loop
    from the carried-over plant state and controller deviation.  The state jump is the
    one the bias switch asks the network to make slowly; it is made at once (a reset
    of the state, with no change of ``W``, ``B``, ``C``).
``"ramp"``
    The bias alone, moved smoothly along the straight pre-activation path from task
    ``i``'s equilibrium to task ``j``'s over ``ramp`` seconds (``d(t) = z(t) - W
    Phi(z(t))``, Theorem 1 along the path), the state never reset.  The command is
    ``C (x - xbar(t))``, ``xbar`` the network's own trajectory with no input under the
    same bias schedule (an output offset that follows the bias, as ``C x_eq,i`` does
    at rest).  :func:`slow_ramp_time` gives the ramp time above which a frozen-time
    Lyapunov argument keeps the ramp stable -- when every frozen loop of the new plant
    along the path is stable; when some is not, no ramp time is safe, and the run is
    warned about.
``"bias"``
    The bias alone, switched at once, the state kept (the paper's architecture, for
    comparison).

:data:`BIAS_ONLY` names the mechanisms that change nothing but the bias.
"""

from __future__ import annotations

import warnings

import control
import numpy as np
import scipy.integrate
import scipy.linalg

from .._defaults import BLOWUP, SIM_ATOL, SIM_RTOL, STIFF_METHOD
from .._validation import check_choice, check_index, check_positive_float, check_positive_int
from ..activation import sigmoid, softplus, softplus_increment
from ..exceptions import InvalidInputError, UnsafeSwitchWarning
from ..h2 import balancing_exponents, scale_realization
from ..lti import hurwitz, is_hurwitz, spectral_abscissa
from ..model.controller import NeuralController
from ..model.feedback import (
    as_controller,
    as_plants,
    check_desired_loops,
    loop_matrices,
    neural_loop,
    positive,
    result_sign,
    signed,
)
from ..model.iosys import signal_labels
from .simulation import integrate_loop, pre_activation_peak

__all__ = ["MECHANISMS", "DEFAULT_MECHANISM", "BIAS_ONLY", "EXCURSION", "DEFAULT_RAMP",
           "transition_risks", "matched_state_maps", "slow_ramp_time", "simulate_switching",
           "tracking", "SwitchingRun", "desired_response", "simulate_segments",
           "check_segments", "linear_switching"]

#: The switching mechanisms (module docstring).
MECHANISMS = ("matched", "transfer", "ramp", "bias")

DEFAULT_MECHANISM = "matched"

#: The mechanisms that change only the bias (no state reset).
BIAS_ONLY = ("ramp", "bias")

#: Ramp time of the ``"ramp"`` mechanism when none is given and the slow-variation
#: condition gives none (some frozen loop on the path is unstable), in seconds.
DEFAULT_RAMP = 0.5

#: Points of the straight pre-activation path ``z_i -> z_j`` whose frozen loops are checked.
PATH_POINTS = 21

#: Pre-activation excursion beyond which a loop is taken to leave its linear range when
#: the range itself is not given.  The softplus bends over about a unit, but the loop
#: amplifies the bend: the 1% linear range of :func:`mtcontrol.linear_range` ends at
#: excursions of 2e-3 to 1e-2 on the Fig. 2 fits.
EXCURSION = 1e-2


def _path_abscissa(neural, plant, z_from, z_to, points=PATH_POINTS):
    """Largest pole real part of the loops of ``plant`` with the linearizations frozen
    along the straight path ``z(l) = z_from + l (z_to - z_from)``, ``0 <= l <= 1``."""
    return max(spectral_abscissa(neural_loop(plant, neural,
                                             D=sigmoid(z_from + lam * (z_to - z_from))))
               for lam in np.linspace(0.0, 1.0, points))


def _ramp(t, t0, length):
    """The ramp's progress ``lambda(t)`` in [0, 1] (a half cosine, so that the bias and
    its rate are continuous), and its rate."""
    if length <= 0 or t >= t0 + length:
        return 1.0, 0.0
    if t <= t0:
        return 0.0, 0.0
    phase = np.pi * (t - t0) / length
    return 0.5 - 0.5 * np.cos(phase), 0.5 * np.pi / length * np.sin(phase)


def slow_ramp_time(result, plant, i, j, *, points=PATH_POINTS, sign=None) -> float:
    """The ramp time above which the ``"ramp"`` mechanism is stable.

    The ramp time from task ``i`` to task ``j`` above which the ``"ramp"`` mechanism
    is stable by a frozen-time Lyapunov argument, ``inf`` if some frozen loop is not.

    Along the path ``z(l) = z_i + l (z_j - z_i)`` the frozen loop of ``plant`` with the
    gains ``sigmoid(z(l))`` has the state matrix ``A(l)``; with ``A(l)^T P(l) + P(l)
    A(l) = -I``, ``V = e^T P(l) e`` decreases along the ramp's deviations whenever
    ``|dl/dt| ||dP/dl|| < 1``.  The half-cosine ramp of length ``T`` has
    ``max |dl/dt| = pi / (2 T)``, so ``T > (pi / 2) max_l ||dP/dl||`` suffices.

    Parameters
    ----------
    result : FitResult
        The fit.
    plant : control.StateSpace or (A, B, C)
        The plant of task ``j`` (it runs from the switch on).
    i, j : int
        The tasks.
    points : int
        Points of the path.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    float
    """
    result = positive(result, sign)
    c, z = result.controller, result.pre_activation
    lams = np.linspace(0.0, 1.0, points)
    Ps = []
    for lam in lams:
        A = np.asarray(neural_loop(plant, c, D=sigmoid(z[i] + lam * (z[j] - z[i]))).A)
        if not is_hurwitz(A):
            return np.inf
        Ps.append(scipy.linalg.solve_continuous_lyapunov(A.T, -np.eye(A.shape[0])))
    rate = max(np.linalg.norm(b - a, 2) for a, b in zip(Ps[:-1], Ps[1:])) * (points - 1)
    return 0.5 * np.pi * rate


def _default_ramp(result, plants, i, j):
    T = slow_ramp_time(result, plants[j], i, j)
    return T if np.isfinite(T) else DEFAULT_RAMP


def _simulate_ramp(result, plants, tasks, edges, impulse, input, points, blowup, ramp,
                   rtol, atol):
    """The ``"ramp"`` mechanism: integrated as ``[x_p; xbar; e]`` with ``e = x - xbar``
    (the same system as the absolute state, written so that the command ``C e`` keeps
    its digits), the bias following :func:`_ramp` after each switch."""
    c = result.controller
    W, Bn, Cn, z = c.W, c.B, c.C, result.pre_activation
    N, n_p = c.N, plants[0].A.shape[0]

    def schedule(t, k):
        j = tasks[k]
        if k == 0:
            return z[j], np.zeros(N)
        i = tasks[k - 1]
        lam, rate = _ramp(t, edges[k], ramp[k])
        return z[i] + lam * (z[j] - z[i]), rate * (z[j] - z[i])

    def bias(t, k):
        zz = schedule(t, k)[0]
        return zz - W @ softplus(zz)

    ts, ys, xs, us, seg, bs = [], [], [], [], [], []
    x_p, xbar, e = np.zeros(n_p), result.x_eq[tasks[0]].copy(), np.zeros(N)
    diverged = None
    for k, task in enumerate(tasks):
        A_p, B_p, C_p = plants[task]
        x_p = x_p + impulse * B_p[:, input]

        def rhs(t, s, k=k, A_p=A_p, B_p=B_p, C_p=C_p):
            xp, xb, ee = s[:n_p], s[n_p:n_p + N], s[n_p + N:]
            d = bias(t, k)
            zb = W @ xb + d
            phi = softplus(zb)
            return np.concatenate([A_p @ xp + B_p @ (Cn @ ee), -xb + phi,
                                   -ee + softplus_increment(zb, W @ ee, sigmoid(zb), phi)
                                   + Bn @ (C_p @ xp)])

        def jac(t, s, k=k, A_p=A_p, B_p=B_p, C_p=C_p):
            xb, ee = s[n_p:n_p + N], s[n_p + N:]
            d = bias(t, k)
            Db, De = sigmoid(W @ xb + d), sigmoid(W @ (xb + ee) + d)
            Z = np.zeros
            return np.block([
                [A_p, Z((n_p, N)), B_p @ Cn],
                [Z((N, n_p)), -np.eye(N) + Db[:, None] * W, Z((N, N))],
                [Bn @ C_p, (De - Db)[:, None] * W, -np.eye(N) + De[:, None] * W]])

        s0 = np.concatenate([x_p, xbar, e])
        # Absolute tolerances per component: the plant state by its size, the unforced
        # trajectory by its own, the deviation by what the plant output drives into it.
        plant_size = max(float(np.max(np.abs(x_p))), 1e-300)
        drive = max(float(np.max(np.abs(Bn))) * float(np.max(np.abs(C_p))) * plant_size,
                    float(np.max(np.abs(e), initial=0.0)), 1e-300)
        scale = np.concatenate([np.full(n_p, plant_size), np.maximum(np.abs(xbar), 1e-12),
                                np.full(N, drive)])
        t_eval = np.linspace(edges[k], edges[k + 1], points)

        def event(t, s):
            return blowup - np.max(np.abs(s[:n_p]))
        event.terminal = True
        try:
            with np.errstate(over="ignore", invalid="ignore"):
                sol = scipy.integrate.solve_ivp(
                    rhs, (edges[k], edges[k + 1]), s0, method="Radau", t_eval=t_eval,
                    jac=jac, rtol=rtol, atol=np.maximum(atol * scale, 1e-300),
                    max_step=max(ramp[k], 1e-3) / 20 if k else np.inf, events=event)
        except ValueError:  # the state overflowed between two checks of the event
            diverged = float(edges[k])
            break
        ts.append(sol.t)
        ys.append(C_p @ sol.y[:n_p])
        xs.append(np.vstack([sol.y[:n_p], sol.y[n_p:n_p + N] + sol.y[n_p + N:]]))
        us.append(Cn @ sol.y[n_p + N:])
        seg.append(np.full(sol.t.size, k))
        bs.append(np.array([bias(t, k) for t in sol.t]).reshape(-1, N).T)
        if sol.status == 1:
            diverged = float(sol.t_events[0][0])
            break
        if sol.status == -1:
            raise RuntimeError(f"ramp integration failed: {sol.message}")
        x_p, xbar, e = sol.y[:n_p, -1], sol.y[n_p:n_p + N, -1], sol.y[n_p + N:, -1]
    return SwitchingRun(np.concatenate(ts), np.hstack(ys), np.hstack(xs), np.hstack(us),
                        nplant=n_p, segment=np.concatenate(seg),
                        switch_times=np.asarray(edges[1:-1]), tasks=list(tasks),
                        diverged_at=diverged, mechanism="ramp", bias=np.hstack(bs),
                        resets=[])


def _joint_covariance(result, plant, i):
    """The stationary covariance of ``[desired loop state; neural loop state]`` for
    task ``i`` under a white disturbance at the plant input shared by both loops, and
    the indices of the desired controller's and the network's states in it."""
    t, c = result.targets[i], result.controller
    Ad, Bd, Cd = loop_matrices(plant, t.A, t.B, t.C)
    An, Bn, Cn = loop_matrices(plant, c.linearized_matrix(result.D[i]), c.B, c.C)
    A, B = scipy.linalg.block_diag(Ad, An), np.vstack([Bd, Bn])
    # In the balanced realization (exact): a realized network is badly scaled.
    e = balancing_exponents(A, B, np.hstack([Cd, -Cn]))
    Ab, Bb, _ = scale_realization(A, B, np.zeros((1, A.shape[0])), e)
    P = scipy.linalg.solve_continuous_lyapunov(Ab, -Bb @ Bb.T)
    P = np.ldexp(P, e[:, None] + e[None, :])
    n_p, n_d = plant.A.shape[0], Ad.shape[0]
    return P, np.arange(n_p, n_d), n_d + n_p + np.arange(c.N)


def matched_state_maps(result, plants, transitions, *, sign=None) -> dict:
    """The state maps of the ``"matched"`` mechanism, ``{(i, j): M_ij}`` (N x N).

    With ``Sigma_i`` the stationary covariance of the desired and the neural loop of
    task ``i`` driven by the same white disturbance, ``G_i = Sigma_Kx Sigma_xx^-1`` is
    the least-squares estimate of the desired controller's state ``x_K`` from the
    network's deviation, and ``H_j = Sigma_xK Sigma_KK^-1`` that of the deviation from
    ``x_K`` in task ``j``; the desired controllers carry ``x_K`` over a switch, so the
    network carries ``M_ij = H_j G_i``.  (The desired controllers must have equal state
    sizes, as for a switching run with them.)

    Parameters
    ----------
    result : FitResult
        The fit (its targets are the desired controllers).
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    transitions : iterable of (int, int)
        The switches ``(i, j)`` the maps are wanted for.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    dict
    """
    result = positive(result, sign)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    cov = {}
    maps = {}
    for i, j in transitions:
        for k in (i, j):
            if k not in cov:
                cov[k] = _joint_covariance(result, P[k], k)
        Si, Ki, Xi = cov[i]
        Sj, Kj, Xj = cov[j]
        G = np.linalg.solve(Si[np.ix_(Xi, Xi)], Si[np.ix_(Xi, Ki)]).T
        H = np.linalg.solve(Sj[np.ix_(Kj, Kj)], Sj[np.ix_(Kj, Xj)]).T
        maps[(i, j)] = H @ G
    return maps


def transition_risks(result, plants, tasks, *, impulse=0.0, input=0, ranges=None,
                     sign=None) -> list:
    """What is known, before simulating, about each segment of a switching run.

    For segment ``k`` (task ``j = tasks[k]``, entered from ``i = tasks[k-1]``):

    - ``abscissa``: the largest pole real part of the new loop (its linearization);
      ``>= 0`` is unsafe whatever the mechanism;
    - ``impulse_excursion``: how far the segment's impulse moves the pre-activations
      (``impulse`` times :func:`~mtcontrol.nonlinear.simulation.pre_activation_peak`); the
      impulse is unsafe beyond the task's linear range (``ranges``) or, without it,
      beyond the excursion :data:`EXCURSION`;
    - for the bare bias switch: ``kick_excursion = max |W (x_eq,i - x_eq,j)|``, how far
      the carried-over state sits from the new equilibrium in pre-activation units,
      ``command_step = max |C (x_eq,i - x_eq,j)|``, and ``path_abscissa``, the largest
      pole real part of the new plant's loop with the linearizations frozen along the
      straight path from ``z_i`` to ``z_j`` (the network passes through intermediate
      gains while it travels to ``x_eq,j``).

    Parameters
    ----------
    result : FitResult
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    tasks : sequence of int
        Active task per segment.
    impulse : float
        Impulse into the plant input at the start of each segment.
    input : int
        Plant input of the impulse.
    ranges : LinearRange, optional
        :func:`mtcontrol.linear_range` of ``result``: the impulse is then judged
        against each task's measured range.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.model.feedback.result_sign`).

    Returns
    -------
    list of dict
        One per segment: ``segment``, ``from`` (None for the first), ``to``, the figures
        above and ``unsafe``, a dict mechanism -> list of reasons (sentences; empty when
        nothing is known to go wrong).

    Examples
    --------
    >>> risks = transition_risks(result, plants, [1, 3, 2], impulse=4e-3)  # doctest: +SKIP
    >>> risks[1]["unsafe"]["bias"]                                        # doctest: +SKIP
    """
    result = positive(result, sign)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    tasks = [check_index(f"tasks[{i}]", k, result.M, "tasks") for i, k in enumerate(tasks)]
    input = check_index("input", input, P[0].B.shape[1], "plant inputs")
    c, z, x_eq = result.controller, result.pre_activation, result.x_eq
    T = np.linspace(0.0, 10.0, 1001)
    out = []
    for k, j in enumerate(tasks):
        i = tasks[k - 1] if k else None
        alpha = spectral_abscissa(neural_loop(P[j], c, D=result.D[j]))
        excursion = (float(impulse * pre_activation_peak(P[j], c, result.D[j], T, input=input))
                     if hurwitz(alpha) and impulse else 0.0)
        common = []
        if not hurwitz(alpha):
            common.append(f"the loop of task {j} is unstable (max Re = {alpha:+.3g})")
        if ranges is not None and hurwitz(alpha) and impulse > ranges.impulse[j]:
            common.append(f"the impulse {impulse:.3g} exceeds task {j}'s linear range "
                          f"{ranges.impulse[j]:.3g} (within {ranges.tol:g} of linear)")
        elif ranges is None and excursion > EXCURSION:
            common.append(f"the impulse {impulse:.3g} moves task {j}'s pre-activations by "
                          f"{excursion:.3g}, beyond the usual linear range (~{EXCURSION:g})")
        row = {"segment": k, "from": i, "to": j, "abscissa": float(alpha),
               "impulse_excursion": excursion,
               "unsafe": {mechanism: list(common) for mechanism in MECHANISMS}}
        if i is not None and i != j:
            jump = x_eq[i] - x_eq[j]
            row["kick_excursion"] = float(np.max(np.abs(c.W @ jump)))
            row["command_step"] = float(np.max(np.abs(c.C @ jump)))
            row["path_abscissa"] = float(_path_abscissa(c, P[j], z[i], z[j]))
            if row["kick_excursion"] > EXCURSION:
                row["unsafe"]["bias"].append(
                    f"the state kept from task {i} sits {row['kick_excursion']:.3g} "
                    f"(pre-activation units) from task {j}'s equilibrium: the command jumps "
                    f"by {row['command_step']:.3g}")
            if not hurwitz(row["path_abscissa"]):
                for mechanism in BIAS_ONLY:
                    row["unsafe"][mechanism].append(
                        f"on the way from task {i}'s gains to task {j}'s the frozen loops "
                        f"of plant {j} are unstable (max Re up to "
                        f"{row['path_abscissa']:+.3g})")
        out.append(row)
    return out


def simulate_switching(result, plants, tasks, switch_times, t_end, *, impulse=None,
                       controllers=None, mechanism=DEFAULT_MECHANISM, input=0, points=400,
                       blowup=None, warn=True, ranges=None, ramp=None,
                       sign=None) -> SwitchingRun:
    """A run in which the plant and the task change at given instants.

    Segment ``k`` runs task ``tasks[k]`` on ``[switch_times[k-1], switch_times[k])``:
    plant ``plants[tasks[k]]`` in closed loop with the *nonlinear* network of bias
    ``result.bias[tasks[k]]``; the plant state is carried over at the switches (the
    plants must have equal state sizes) and an impulse of size ``impulse`` enters the
    plant input at the start of every segment.  How the controller switches is
    ``mechanism`` (module docstring).  Before simulating, every segment known to be
    unsafe for the mechanism (:func:`transition_risks`) is reported with an
    :class:`~mtcontrol.exceptions.UnsafeSwitchWarning` that says why.

    Parameters
    ----------
    result : FitResult
        The fit (its ``controller``, ``bias`` and ``x_eq``).
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    tasks : sequence of int
        Active task per segment (``len(switch_times) + 1`` entries).
    switch_times : sequence of float
        Increasing instants in ``(0, t_end)``.
    t_end : float
        End of the run.
    impulse : float
        Size of the impulse at the start of each segment.
    controllers : sequence of control.StateSpace, optional
        The desired linear controllers, one per task: the same run with them (their
        state carried over) gives ``desired`` on the same grid.
    mechanism : {"matched", "transfer", "ramp", "bias"}
        Switching mechanism (module docstring).
    input : int
        Plant input of the impulses.
    points : int
        Output samples per segment.
    blowup : float, optional
        The neural run stops (``diverged_at``) once ``max |x_p|`` exceeds it (default
        1000 times the plant state the impulse sets).
    warn : bool
        Issue the warnings about unsafe segments.
    ranges : LinearRange, optional
        The linear range of ``result``, to judge the impulse by (:func:`transition_risks`).
    ramp : float, optional
        Ramp time of the ``"ramp"`` mechanism (s); default per switch the
        :func:`slow_ramp_time`, or :data:`DEFAULT_RAMP` where that is infinite.
    sign : {1, -1}, optional
        The loop convention of the network and of ``controllers`` (default: the one the
        fit recorded, :func:`mtcontrol.model.feedback.result_sign`); the run's command ``u`` is
        the plant input either way.

    Returns
    -------
    SwitchingRun
        A ``control.TimeResponseData`` (plant outputs ``y``, commands ``u``, plant and
        network states ``x``, signal by time) with ``desired`` (the run with
        ``controllers``, None without them), ``diverged_at`` (None if the run did not
        diverge), ``mechanism`` and ``risks``.

    Examples
    --------
    >>> run = simulate_switching(result, plants, [1, 3, 2], [5.0, 10.0], 15.0,
    ...                          impulse=4e-3, controllers=targets)  # doctest: +SKIP
    >>> run.diverged_at is None                                     # doctest: +SKIP
    True
    >>> run.plot()                                                  # doctest: +SKIP
    """
    if isinstance(result, NeuralController):
        raise InvalidInputError("simulate_switching needs the fit's result (a FitResult), not "
                                "a NeuralController: the bias-only run of a bare network is "
                                "mtcontrol.nonlinear.switching.simulate_segments")
    if impulse is None:
        raise InvalidInputError("simulate_switching needs impulse= (0 for none)")
    mechanism = check_choice("mechanism", mechanism, MECHANISMS)
    if not (np.isfinite(impulse) and impulse >= 0):
        raise InvalidInputError(f"impulse must be a finite number >= 0, got {impulse!r}")
    sign = result_sign(result, sign)
    result = positive(result, sign)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    if controllers is not None:
        controllers = list(controllers)
        if len(controllers) != len(P):
            raise InvalidInputError(f"need one controller per plant: got {len(controllers)} "
                                    f"for {len(P)}")
        check_desired_loops(P, controllers, sign)
        controllers = [signed(K, sign) for K in controllers]
    tasks, switch_times, t_end = check_segments(tasks, switch_times, t_end, result.M)
    input = check_index("input", input, P[0].B.shape[1], "plant inputs")
    points = check_positive_int("points", points, minimum=2)
    if blowup is not None:
        blowup = check_positive_float("blowup", blowup)
    risks = transition_risks(result, P, tasks, impulse=impulse, input=input, ranges=ranges)
    if warn:
        for r in risks:
            for reason in r["unsafe"][mechanism]:
                where = (f"switch {r['from']} -> {r['to']}" if r["from"] is not None
                         else f"segment 0 (task {r['to']})")
                warnings.warn(f"{where} is unsafe with mechanism {mechanism!r}: {reason}",
                              UnsafeSwitchWarning, stacklevel=2)
    if blowup is None:
        kick = max(float(np.max(np.abs(impulse * Pi.B[:, input]))) for Pi in P)
        blowup = BLOWUP * kick if kick > 0 else BLOWUP
    if mechanism == "ramp":
        if ramp is not None:
            ramp = check_positive_float("ramp", ramp)
        lengths = [0.0] + [ramp if ramp is not None else _default_ramp(result, P, i, j)
                           for i, j in zip(tasks[:-1], tasks[1:])]
        edges = np.concatenate([[0.0], switch_times, [t_end]])
        run = _simulate_ramp(result, P, tasks, edges, impulse, input, points, blowup,
                             lengths, SIM_RTOL, SIM_ATOL)
        if controllers is not None:
            run.desired = desired_response(*linear_switching(P, controllers, tasks, edges,
                                                             impulse, input, points))
        run.risks = risks
        return run
    state_map = None
    if mechanism == "matched":
        maps = matched_state_maps(result, P, zip(tasks[:-1], tasks[1:]))
        state_map = lambda i, j, dx: maps[(i, j)] @ dx  # noqa: E731
    run = simulate_segments(result.controller, result.bias, P, tasks, switch_times, t_end,
                            impulse=impulse, input=input, controllers=controllers,
                            points=points, blowup=blowup, transfer=mechanism != "bias",
                            x_eq=result.x_eq, state_map=state_map)
    run.risks = risks
    return run


def check_segments(tasks, switch_times, t_end, M: int):
    """The tasks, switch times and end of a switching run, checked.

    ``(tasks, switch_times, t_end)`` of a switching run, checked: one task index
    ``0 <= k < M`` per segment (integers: ``1.7`` is refused), finite switch times
    increasing inside ``(0, t_end)``, a finite ``t_end > 0``.
    """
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


class SwitchingRun(control.TimeResponseData):
    """The result of a switching run, a ``control.TimeResponseData``.

    The result of :func:`simulate_segments` and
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
        (:func:`mtcontrol.nonlinear.switching.transition_risks`).
    bias : (N, K) ndarray
        The bias the network ran with at each sample (enough, with the plants and the
        resets, to simulate the run again).
    resets : list of dict
        The state resets of the mechanism, ``{"time", "from_task", "to_task", "jump"}``
        (``jump`` the change of the network state); empty for a bias-only mechanism
        (:data:`mtcontrol.nonlinear.switching.BIAS_ONLY`).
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
        super().__init__(t, y, x, u, output_labels=signal_labels("y", y.shape[0]),
                         input_labels=signal_labels("u", u.shape[0]),
                         state_labels=(signal_labels("plant_x", nplant)
                                       + signal_labels("neural_x", N)),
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
    """The switching run with the desired controllers.

    The switching run with the desired controllers as a ``control.TimeResponseData``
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
                                    output_labels=signal_labels("y", y.shape[0]),
                                    title="Task switching, desired controllers",
                                    sysname="desired_run", plot_inputs=False)


def simulate_segments(neural: NeuralController, biases, plants, tasks, switch_times, t_end,
                      *, impulse=0.0, input=0, controllers=None, points=400,
                      rtol=SIM_RTOL, atol=SIM_ATOL, blowup=BLOWUP,
                      method=STIFF_METHOD, transfer=False, x_eq=None,
                      state_map=None) -> SwitchingRun:
    """A run that switches the plant and, at once, only the bias.

    One run in which the plant changes at given instants and the controller switches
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
        itself; :func:`mtcontrol.nonlinear.switching.matched_state_maps`).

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
        sol = integrate_loop(P, neural, z_eq[task], s0, (edges[k], edges[k + 1]),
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
    """The switching run with linear controllers.

    Their state carried over: ``(t, y)``
    with ``y`` of shape ``(p, K)``.
    """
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


def tracking(run: SwitchingRun, *, settle=1.0) -> dict:
    """How closely a switching run follows the desired switched loop.

    Per segment: ``desired_peak`` (``max |y_desired|`` over the segment, ``y_desired``
    the first output of ``run.desired``) and ``error`` (``max |y - y_desired|`` from
    ``settle`` seconds after the segment's start -- from its start for the first
    segment -- to its end, over ``desired_peak``); over the run: ``peak_ratio``
    (``max |y|`` over ``max |y_desired|``).

    Parameters
    ----------
    run : SwitchingRun
        With ``desired`` (simulated with ``controllers``).
    settle : float
        Seconds after each switch that are not judged.

    Returns
    -------
    dict
        ``desired_peak``, ``error`` (lists, one per segment; ``inf`` for a segment the
        run did not finish), ``peak_ratio`` (``inf`` once diverged), ``diverged_at``,
        ``settle``.

    Examples
    --------
    >>> tracking(run)["error"]  # doctest: +SKIP
    """
    if run.desired is None:
        raise InvalidInputError("the run has no desired run: simulate it with controllers=")
    y, y_d, t_d = run.y[0], run.desired.y[0], run.desired.t
    n = t_d.size // len(run.tasks)      # both runs sample each segment on the same grid
    peaks, errors = [], []
    for k in range(len(run.tasks)):
        rows = np.arange(k * n, (k + 1) * n)
        peak = float(np.max(np.abs(y_d[rows])))
        peaks.append(peak)
        judged = rows[t_d[rows] >= t_d[rows[0]] + (settle if k else 0.0)]
        if judged[-1] >= y.size or (run.diverged_at is not None and judged[-1] >= y.size - 1):
            errors.append(float("inf"))
            continue
        errors.append(float(np.max(np.abs(y[judged] - y_d[judged]))) / peak)
    ratio = (float(np.max(np.abs(y)) / np.max(np.abs(y_d))) if run.diverged_at is None
             else float("inf"))
    return {"desired_peak": peaks, "error": errors, "peak_ratio": ratio,
            "diverged_at": run.diverged_at, "settle": settle}
