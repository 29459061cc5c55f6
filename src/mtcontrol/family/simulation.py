"""The nonlinear network in closed loop while the family parameter varies.

:func:`simulate_family` runs the loop of the time-varying plant ``plant_of(theta(t))``
with the fitted network itself, its bias moved along the schedule:

    x_p' = A_p(theta) x_p + B_p(theta) (C x - C x_eq(theta) + w),   y = C_p(theta) x_p,
    x'   = -x + Phi(W x + d(theta)) + B y,
    d(theta) = z(theta) - W Phi(z(theta)),   x_eq(theta) = Phi(z(theta))   (Theorem 1).

What moves with ``theta``:

* the bias ``d(theta(t))``, so that the network's equilibrium is ``x_eq(theta)`` and
  its linearization ``-I + D(theta) W``; the network state is never reset;
* the command offset, the network's output at rest.  At a fixed ``theta`` it is
  ``C x_eq(theta)``; while ``theta`` moves, the network's state lags its moving
  equilibrium by about ``-(-I + D W)^-1 x_eq'(theta) theta'``, and ``C`` amplifies the
  lag into a command the plant feels as a disturbance proportional to ``theta'``.  So
  the default offset (``offset="trajectory"``) is ``C xbar(t)``, with ``xbar`` the
  network's own unforced trajectory under the same bias schedule (``xbar' = -xbar +
  Phi(W xbar + d(theta(t)))`` from ``x_eq(theta(0))``, run beside the network, as the
  ``"ramp"`` switching mechanism does, :mod:`mtcontrol.nonlinear.switching`): the command is then
  zero without input.  ``offset="equilibrium"`` subtracts ``C x_eq(theta(t))`` and
  ``offset="fixed"`` keeps ``C x_eq(theta(0))`` (a step ``C (x_eq(theta(t)) -
  x_eq(theta(0)))`` into the plant), for comparison.

The plant is what it is: the member at ``theta(t)``, its state (in the family's common
coordinates) carried through.

The loop is integrated in deviations that stay small: ``q = xbar - x_eq(theta(t))``,
``q' = -q + Phi(z + W q) - Phi(z) - sigmoid(z) z'(theta) theta'(t)`` (the last term the
equilibrium's own motion), and ``e = x - xbar``, ``e' = -e + Phi(z + W q + W e) -
Phi(z + W q) + B y``.  With a constant ``theta``, ``q = 0`` and this is the fixed-task
loop of :func:`mtcontrol.nonlinear.simulation.nonlinear_impulse_response`.
"""

from __future__ import annotations

import control
import numpy as np
import scipy.integrate
import scipy.interpolate

from .._defaults import BLOWUP, SIM_ATOL, SIM_RTOL, STIFF_METHOD
from .._validation import check_choice, check_index, check_positive_float, check_positive_int
from ..activation import sigmoid, softplus, softplus_increment
from ..exceptions import InvalidInputError
from ..model.iosys import signal_labels
from ..model.targets import as_plant
from .result import FamilyResult

__all__ = ["FamilyRun", "simulate_family", "parameter_path", "OFFSETS"]

#: The command offsets of :func:`simulate_family` (module docstring).
OFFSETS = ("trajectory", "equilibrium", "fixed")


class FamilyRun(control.TimeResponseData):
    """The result of :func:`simulate_family`, a ``control.TimeResponseData``.

    Signals (signal first, then time, as in python-control and
    :class:`mtcontrol.nonlinear.switching.SwitchingRun`): outputs ``y[i]``, the plant outputs;
    inputs ``u[i]``, the command ``C x - offset`` (without the impulse); states
    ``plant_x[i]`` and ``neural_x[i]`` (the network's absolute state).

    Parameters
    ----------
    t : (K,) ndarray
        Times.
    y : (p, K) ndarray
        Plant outputs.
    x : (n_p + N, K) ndarray
        The plant's state, then the network's absolute state.
    u : (m_p, K) ndarray
        The command.
    nplant : int
        The plant's state size ``n_p``.
    theta : (K,) ndarray
        The family parameter.
    bias : (N, K) ndarray
        The bias ``d(theta(t))`` the network ran with.
    offset : (m_p, K) ndarray
        The command offset subtracted from ``C x``.
    x_ref : (N, K) ndarray
        The network's unforced trajectory ``xbar`` under the bias schedule.
    diverged_at : float or None
        Time at which the plant state left ``|x_p| <= blowup`` (the run stops), or None.
    """

    def __init__(self, t, y, x, u, *, nplant, theta, bias, offset, x_ref, diverged_at=None):
        N = x.shape[0] - nplant
        super().__init__(t, y, x, u, output_labels=signal_labels("y", y.shape[0]),
                         input_labels=signal_labels("u", u.shape[0]),
                         state_labels=signal_labels("plant_x", nplant)
                         + signal_labels("neural_x", N),
                         title="Plant family, parameter varying", sysname="scheduled network")
        self.nplant = int(nplant)
        self.theta = np.asarray(theta, dtype=float)
        self.bias, self.offset, self.x_ref = bias, offset, x_ref
        self.diverged_at = diverged_at

    @property
    def network_states(self) -> np.ndarray:
        """The network's absolute state, ``(N, K)``."""
        return self.x[self.nplant:]


def parameter_path(theta, t_end):
    """``theta(t)`` and its rate ``theta'(t)`` as callables.

    Parameters
    ----------
    theta : float, callable or (times, values)
        A constant; a callable ``theta(t)`` (its rate by central differences); or
        samples, interpolated by a monotone cubic (PCHIP, so that the path does not
        overshoot the samples) and held constant outside them.
    t_end : float
        The end of the run (for the difference step).

    Returns
    -------
    path, rate : callable
    """
    if callable(theta):
        h = 1e-6 * t_end

        def rate(t):
            return (float(theta(t + h)) - float(theta(t - h))) / (2.0 * h)
        return (lambda t: float(theta(t))), rate
    if np.ndim(theta) == 0:
        value = float(theta)
        if not np.isfinite(value):
            raise InvalidInputError(f"theta must be finite, got {theta!r}")
        return (lambda t: value), (lambda t: 0.0)
    try:
        times, values = (np.asarray(a, dtype=float).reshape(-1) for a in theta)
    except (TypeError, ValueError):
        raise InvalidInputError("theta must be a number, a callable or (times, values)") \
            from None
    if times.size != values.size or times.size < 2 or np.any(np.diff(times) <= 0) or \
            not (np.all(np.isfinite(times)) and np.all(np.isfinite(values))):
        raise InvalidInputError("theta samples must be (times, values) of equal length >= 2, "
                                "finite, with strictly increasing times")
    spline = scipy.interpolate.PchipInterpolator(times, values, extrapolate=False)
    slope = spline.derivative()

    def path(t):
        return float(spline(np.clip(t, times[0], times[-1])))

    def rate(t):
        return float(slope(t)) if times[0] < t < times[-1] else 0.0
    return path, rate


def simulate_family(result: FamilyResult, plant_of, theta, t_end, *, impulse=1e-3, input=0,
                    points=500, offset="trajectory", rtol=SIM_RTOL, atol=SIM_ATOL,
                    blowup=BLOWUP, method=STIFF_METHOD) -> FamilyRun:
    """Simulate the network while the family parameter varies.

    Simulate the nonlinear network in closed loop with the family member
    ``plant_of(theta(t))`` while ``theta`` varies, the bias moved along the schedule
    (module docstring: what moves with ``theta`` and what does not).

    The run starts at rest at ``theta(0)`` (``x_p = 0``, ``x = x_eq(theta(0))``) with an
    impulse of size ``impulse`` into the plant input ``input``.

    Parameters
    ----------
    result : FamilyResult
        The family fit.
    plant_of : callable
        ``plant_of(theta)``: the member, with the same state size (and coordinates)
        for every ``theta``.
    theta : float, callable or (times, values)
        The parameter's path (:func:`parameter_path`).
    t_end : float
        End of the run.
    impulse : float
        Size of the impulse at ``t = 0`` (0: none).
    input : int
        Which plant input it enters.
    points : int
        Output samples.
    offset : {"trajectory", "equilibrium", "fixed"}
        The command offset subtracted from ``C x`` (:data:`OFFSETS`, module docstring).
    rtol, atol : float
        Integrator tolerances; ``atol`` is scaled by ``impulse`` for the plant state and
        the network's deviation from its reference (by 1 without an impulse).
    blowup : float
        The run stops when ``max |x_p|`` exceeds ``blowup`` times the initial plant state
        (or ``blowup`` for no impulse).
    method : str
        A stiff method of :func:`scipy.integrate.solve_ivp`.

    Returns
    -------
    FamilyRun
    """
    if not isinstance(result, FamilyResult):
        raise InvalidInputError(f"result must be a FamilyResult, got {type(result).__name__}")
    if not callable(plant_of):
        raise InvalidInputError("plant_of must be a callable theta -> plant")
    check_choice("offset", offset, OFFSETS)
    t_end = check_positive_float("t_end", t_end)
    points = check_positive_int("points", points, minimum=2)
    blowup = check_positive_float("blowup", blowup)
    if not (impulse >= 0 and np.isfinite(impulse)):
        raise InvalidInputError(f"impulse must be a finite number >= 0, got {impulse!r}")
    path, rate = parameter_path(theta, t_end)
    first = as_plant(plant_of(path(0.0)), "plant_of(theta(0))")
    input = check_index("input", input, first.B.shape[1], "plant inputs")
    c = result.controller
    W, Bn, Cn, N, n_p = c.W, c.B, c.C, c.N, first.A.shape[0]
    sched, coef, z_max = result.schedule, result.coefficients, result.z_max
    x_eq0 = softplus(result.pre_activations(path(0.0))[0])

    memo = {}

    def network_at(t):
        """``z``, ``dz/dtheta`` and the plant at time ``t`` (the last ``theta``'s kept:
        the integrator asks for the right-hand side and the Jacobian at one point)."""
        th = path(t)
        if th not in memo:
            z = result.pre_activations(th)[0]
            dzeta = (sched.basis_derivative(th) @ coef)[0]
            dz = dzeta * (1.0 - (z / z_max) ** 2) if np.isfinite(z_max) else dzeta
            P = as_plant(plant_of(th), f"plant_of({th:g})")
            if P.A.shape[0] != n_p:
                raise InvalidInputError(f"plant_of({th:g}) has {P.A.shape[0]} states, the "
                                        f"member at theta(0) {n_p}")
            memo.clear()
            memo[th] = z, dz, P
        return memo[th]

    def command(z, e, q):
        if offset == "trajectory":
            return Cn @ e
        if offset == "equilibrium":
            return Cn @ (e + q)
        return Cn @ (e + q) + Cn @ (softplus(z) - x_eq0)

    def rhs(t, s):
        xp, e, q = s[:n_p], s[n_p:n_p + N], s[n_p + N:]
        z, dz, (A_p, B_p, C_p) = network_at(t)
        zq = z + W @ q
        return np.concatenate([
            A_p @ xp + B_p @ command(z, e, q),
            -e + softplus_increment(zq, W @ e) + Bn @ (C_p @ xp),
            -q + softplus_increment(z, W @ q) - sigmoid(z) * dz * rate(t)])

    def jac(t, s):
        z, _, (A_p, B_p, C_p) = network_at(t)
        zq = z + W @ s[n_p + N:]
        D_e, D_q = sigmoid(zq + W @ s[n_p:n_p + N]), sigmoid(zq)
        C_q = np.zeros((n_p, N)) if offset == "trajectory" else B_p @ Cn
        return np.block([[A_p, B_p @ Cn, C_q],
                         [Bn @ C_p, -np.eye(N) + D_e[:, None] * W, (D_e - D_q)[:, None] * W],
                         [np.zeros((N, n_p)), np.zeros((N, N)), -np.eye(N) + D_q[:, None] * W]])

    s0 = np.concatenate([impulse * first.B[:, input], np.zeros(2 * N)])
    limit = blowup * (np.max(np.abs(s0[:n_p])) if impulse > 0 else 1.0)

    def escaped(t, s):
        return limit - np.max(np.abs(s[:n_p]))
    escaped.terminal = True
    T = np.linspace(0.0, t_end, points)
    # The plant state and e scale with the impulse, q with the schedule's motion.
    scale = np.concatenate([np.full(n_p + N, impulse if impulse > 0 else 1.0), np.ones(N)])
    sol = scipy.integrate.solve_ivp(rhs, (0.0, t_end), s0, method=method, t_eval=T, jac=jac,
                                    rtol=rtol, atol=atol * scale, events=escaped)
    if sol.status == -1:
        raise RuntimeError(f"family loop integration failed: {sol.message}")
    return _run(result, plant_of, path, sol, n_p, offset, x_eq0)


def _run(result, plant_of, path, sol, n_p, offset, x_eq0):
    """The :class:`FamilyRun` of a solution."""
    c = result.controller
    N = c.N
    theta = np.array([path(t) for t in sol.t])
    z = result.pre_activations(theta)
    d, x_eq = c.bias_for_pre_activation(z)
    e, q = sol.y[n_p:n_p + N].T, sol.y[n_p + N:].T
    x_ref = x_eq + q
    # The command from the deviations, as integrated: C x_eq may be large.
    u = {"trajectory": e, "equilibrium": e + q,
         "fixed": e + q + x_eq - x_eq0}[offset] @ c.C.T
    reference = {"trajectory": x_ref, "equilibrium": x_eq,
                 "fixed": np.broadcast_to(x_eq0, x_eq.shape)}[offset]
    y = np.array([as_plant(plant_of(th)).C @ xp for th, xp in zip(theta, sol.y[:n_p].T)])
    diverged = float(sol.t_events[0][0]) if sol.status == 1 else None
    states = np.vstack([sol.y[:n_p], (x_ref + e).T])
    return FamilyRun(sol.t, y.reshape(theta.size, -1).T, states, u.T, nplant=n_p,
                     theta=theta, bias=d.T, offset=(reference @ c.C.T).T, x_ref=x_ref.T,
                     diverged_at=diverged)
