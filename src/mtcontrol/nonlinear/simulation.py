"""Impulse responses of the nonlinear network in closed loop.

Simulations of the nonlinear neural controller in closed loop: impulse responses and
task switching.

The loops follow the conventions of :mod:`mtcontrol.model.feedback` (the paper's Fig. 2); the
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

from .._defaults import BLOWUP, SIM_ATOL, SIM_RTOL, STIFF_METHOD
from .._validation import (
    check_index,
    check_positive_float,
    check_sign,
    check_times,
)
from ..activation import sigmoid, softplus, softplus_increment
from ..exceptions import InvalidInputError
from ..lti import time_grid
from ..model.controller import NeuralController
from ..model.feedback import neural_loop
from ..model.iosys import signal_labels
from ..model.targets import Plant, as_plant

__all__ = ["nonlinear_impulse_response", "ImpulseResponse", "pre_activation_peak",
           "integrate_loop"]


def _blowup_event(n_p, limit):
    """A terminal event for ``solve_ivp``: the plant state leaves ``|x_p| <= limit``."""
    def event(t, s):
        return limit - np.max(np.abs(s[:n_p]))
    event.terminal = True
    return event


def nonlinear_impulse_response(plant, neural: NeuralController, d, T, *, size=1e-3,
                               input=0, x_eq=None, rtol=SIM_RTOL, atol=SIM_ATOL, blowup=BLOWUP,
                               method=STIFF_METHOD, sign=1):
    """Impulse response of the loop with the nonlinear network.

    Impulse response of the loop with the *nonlinear* neural controller, per unit size.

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
        :meth:`~mtcontrol.model.controller.NeuralController.equilibrium`; pass the fit's own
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
        (:mod:`mtcontrol.model.feedback`).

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
    sol = integrate_loop(P, neural, z, s0, (T[0], T[-1]), T, rtol=rtol, atol=atol,
                     blowup=blowup * scale, method=method)
    out = np.full((P.C.shape[0], T.size), np.nan)
    out[:, :sol.t.size] = (P.C @ sol.y[:n_p]) / size
    states = np.full((s0.size, T.size), np.nan)
    states[:, :sol.t.size] = sol.y / size
    return ImpulseResponse(T, out, states, nplant=n_p, size=size,
                           diverged_at=float(sol.t_events[0][0]) if sol.status == 1 else None)


def integrate_loop(P: Plant, neural: NeuralController, z, s0, t_span, t_eval, *, rtol, atol,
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
        The loop convention (:func:`mtcontrol.model.feedback.feedback_loop`).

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


class ImpulseResponse(control.TimeResponseData):
    """The response of one loop with the nonlinear network.

    The response of one loop with the nonlinear network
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
                         output_labels=signal_labels("y", outputs.shape[0]),
                         state_labels=(signal_labels("plant_x", nplant)
                                       + signal_labels("neural_dx", N)),
                         title="Impulse response of the loop with the nonlinear network",
                         sysname="nonlinear_loop", plot_inputs=False)
        self.nplant = int(nplant)
        self.size = float(size)
        self.diverged_at = diverged_at


