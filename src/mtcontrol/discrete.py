"""The fitted network as a sampled controller, in the precision hardware runs it.

:class:`DiscreteController` (from :meth:`mtcontrol.FitResult.discretize`) holds the
network's *absolute* state ``x`` -- not its deviation from ``x_eq`` -- in a chosen
floating-point type, and advances it by one fixed step of the classical Runge-Kutta
method with the input held over the step (zero-order hold): state and arithmetic in
``dtype``.  Its command is ``C x - offset_i``, the offset calibrated on the equilibrium
the discrete network actually holds in that precision (the fixed point of its own step),
so that a network at rest commands exactly zero.  :meth:`DiscreteController.c_source`
writes the arrays and the step as C.

:func:`simulate_discrete` closes the loop with a plant discretized exactly (zero-order
hold, float64), as a sampled-data implementation runs, and :func:`state_digits`
measures how many significant digits the state must carry for a loop to stay within a
tolerance of its linearization (by rounding the state to that many digits at every
step).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from ._validation import check_index, check_positive_float, check_positive_int, check_sign
from .exceptions import InvalidInputError
from .loops import as_plants, feedback_loop, neural_loop, result_sign
from .lti import impulse_response, spectral_abscissa

__all__ = ["DiscreteController", "simulate_discrete", "loop_deviation", "state_digits",
           "DTYPES"]

#: The floating-point types a discrete controller computes in.
DTYPES = (np.float16, np.float32, np.float64)

#: Steps of the fixed-point iteration that calibrates the equilibrium.
_EQUILIBRIUM_STEPS = 200_000


def _softplus(s):
    """``log(1 + e^s)`` in the type of ``s`` (``logaddexp`` keeps it exact for large ``s``)."""
    return np.logaddexp(np.zeros_like(s), s)


class DiscreteController:
    """The network as a sampled controller with state and arithmetic in ``dtype``.

    Parameters
    ----------
    W, B, C : array_like
        The network (paper eq. 1).
    biases : (M, N) array_like
        One bias per task.
    x_eq : (M, N) array_like
        The tasks' equilibria (the starting guesses of the calibration).
    dt : float
        Sample time.
    dtype : numpy floating type
        ``np.float64``, ``np.float32`` or ``np.float16``.

    Attributes
    ----------
    W, B, C, biases : ndarray
        In ``dtype``.
    x_eq : (M, N) ndarray
        The equilibria the discrete network holds (fixed points of :meth:`step` with
        ``u = 0``, in ``dtype``).
    offsets : (M, p) ndarray
        ``C x_eq`` in ``dtype``: a network at rest commands zero.
    dt : float
    dtype : type
    """

    def __init__(self, W, B, C, biases, x_eq, dt, dtype=np.float32):
        if dtype not in DTYPES:
            raise InvalidInputError(f"dtype must be one of {[t.__name__ for t in DTYPES]}, "
                                    f"got {dtype!r}")
        self.dtype = dtype
        self.dt = check_positive_float("dt", dt)
        self.W, self.B, self.C = (np.asarray(M, dtype=dtype) for M in (W, B, C))
        self.biases = np.atleast_2d(np.asarray(biases, dtype=dtype))
        self._h = dtype(self.dt)
        self.x_eq = np.stack([self._calibrate(np.asarray(x, dtype=dtype), k)
                              for k, x in enumerate(np.atleast_2d(x_eq))])
        self.offsets = np.stack([self.C @ x for x in self.x_eq])

    @property
    def N(self) -> int:
        """The controller order."""
        return self.W.shape[0]

    @property
    def M(self) -> int:
        """The number of tasks."""
        return self.biases.shape[0]

    def _rate(self, x, drive, d):
        return -x + _softplus(self.W @ x + d) + drive

    def step(self, x, u, task):
        """The state one sample later: RK4 over ``dt`` with the input ``u`` held.

        Parameters
        ----------
        x : (N,) array_like
            The absolute state (converted to ``dtype``).
        u : (m,) array_like
            The controller's input over the step (the plant output).
        task : int
            The active task (its bias).

        Returns
        -------
        (N,) ndarray of ``dtype``
        """
        x = np.asarray(x, dtype=self.dtype)
        drive = self.B @ np.asarray(u, dtype=self.dtype)
        d, h = self.biases[task], self._h
        k1 = self._rate(x, drive, d)
        k2 = self._rate(x + h / 2 * k1, drive, d)
        k3 = self._rate(x + h / 2 * k2, drive, d)
        k4 = self._rate(x + h * k3, drive, d)
        return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def step_batch(self, X, U, task):
        """:meth:`step` for a batch of states ``X`` (L, N) and inputs ``U`` (L, m)."""
        X = np.asarray(X, dtype=self.dtype)
        drive = np.asarray(U, dtype=self.dtype) @ self.B.T
        d, h, Wt = self.biases[task], self._h, self.W.T

        def rate(Z):
            return -Z + _softplus(Z @ Wt + d) + drive

        k1 = rate(X)
        k2 = rate(X + h / 2 * k1)
        k3 = rate(X + h / 2 * k2)
        k4 = rate(X + h * k3)
        return X + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    def command(self, x, task):
        """``C x - offset_task`` (in ``dtype``): the controller's output."""
        return self.C @ np.asarray(x, dtype=self.dtype) - self.offsets[task]

    def _calibrate(self, x, task):
        """The fixed point of :meth:`step` with ``u = 0`` near ``x``: iterated until it
        repeats, or the iterate of smallest change after many steps (a limit cycle of
        the last bits)."""
        zero = np.zeros(self.B.shape[1], dtype=self.dtype)
        best, change = x, math.inf
        for _ in range(_EQUILIBRIUM_STEPS):
            nxt = self.step(x, zero, task)
            delta = float(np.max(np.abs(nxt.astype(float) - x.astype(float))))
            if delta == 0.0:
                return nxt
            if delta < change:
                best, change = nxt, delta
            x = nxt
        return best

    def to_dict(self) -> dict:
        """The arrays as lists (what a microcontroller needs), with ``dt`` and the type."""
        return {"dtype": self.dtype.__name__, "dt": self.dt, "method": "rk4",
                "W": self.W.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
                "biases": self.biases.tolist(), "offsets": self.offsets.tolist(),
                "x_eq": self.x_eq.tolist()}

    def c_source(self, name="mtcontrol") -> str:
        """A self-contained C file: the arrays and ``<name>_step`` (RK4, input held) and
        ``<name>_command``, in ``float`` or ``double`` (``float16`` has no C type)."""
        if self.dtype == np.float16:
            raise InvalidInputError("float16 has no C type; use float32 or float64")
        ctype = "float" if self.dtype == np.float32 else "double"
        suffix = "f" if ctype == "float" else ""
        fmt = "{:.9g}" if ctype == "float" else "{:.17g}"

        def literal(v):
            text = fmt.format(float(v))
            return (text if any(c in text for c in ".eEn") else text + ".0") + suffix

        def arr(values):
            return "{" + ", ".join(literal(v) for v in np.ravel(values)) + "}"

        N, m, p, M = self.N, self.B.shape[1], self.C.shape[0], self.M
        log = "log1p" + suffix
        exp = "exp" + suffix
        return f"""/* Generated by mtcontrol: the network x' = -x + softplus(W x + d) + B u,
   y = C x, sampled with dt = {self.dt!r} (RK4, input held); state and arithmetic in
   {ctype}. */
#include <math.h>
#define {name.upper()}_N {N}
#define {name.upper()}_M {m}
#define {name.upper()}_P {p}
#define {name.upper()}_TASKS {M}
static const {ctype} {name}_W[{N * N}] = {arr(self.W)};
static const {ctype} {name}_B[{N * m}] = {arr(self.B)};
static const {ctype} {name}_C[{p * N}] = {arr(self.C)};
static const {ctype} {name}_bias[{M * N}] = {arr(self.biases)};
static const {ctype} {name}_offset[{M * p}] = {arr(self.offsets)};
static const {ctype} {name}_x_eq[{M * N}] = {arr(self.x_eq)};

static {ctype} {name}_softplus({ctype} s) {{
    return s > 0 ? s + {log}({exp}(-s)) : {log}({exp}(s));
}}

static void {name}_rate(const {ctype} *x, const {ctype} *drive, const {ctype} *d,
                        {ctype} *r) {{
    for (int i = 0; i < {N}; ++i) {{
        {ctype} s = d[i];
        for (int j = 0; j < {N}; ++j) s += {name}_W[i * {N} + j] * x[j];
        r[i] = -x[i] + {name}_softplus(s) + drive[i];
    }}
}}

/* x <- the state one sample later, for the input u held over the step. */
void {name}_step({ctype} *x, const {ctype} *u, int task) {{
    const {ctype} h = {literal(self.dt)};
    const {ctype} *d = {name}_bias + task * {N};
    {ctype} drive[{N}], k1[{N}], k2[{N}], k3[{N}], k4[{N}], t[{N}];
    for (int i = 0; i < {N}; ++i) {{
        drive[i] = 0;
        for (int j = 0; j < {m}; ++j) drive[i] += {name}_B[i * {m} + j] * u[j];
    }}
    {name}_rate(x, drive, d, k1);
    for (int i = 0; i < {N}; ++i) t[i] = x[i] + h / 2 * k1[i];
    {name}_rate(t, drive, d, k2);
    for (int i = 0; i < {N}; ++i) t[i] = x[i] + h / 2 * k2[i];
    {name}_rate(t, drive, d, k3);
    for (int i = 0; i < {N}; ++i) t[i] = x[i] + h * k3[i];
    {name}_rate(t, drive, d, k4);
    for (int i = 0; i < {N}; ++i) x[i] += h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
}}

/* y <- C x - offset: the command, zero at rest. */
void {name}_command(const {ctype} *x, int task, {ctype} *y) {{
    for (int i = 0; i < {p}; ++i) {{
        y[i] = -{name}_offset[task * {p} + i];
        for (int j = 0; j < {N}; ++j) y[i] += {name}_C[i * {N} + j] * x[j];
    }}
}}
"""


def _plant_step(plant, dt):
    """The plant's exact zero-order-hold step ``x+ = Phi x + Gamma u`` (float64)."""
    A, B = np.asarray(plant.A, dtype=float), np.asarray(plant.B, dtype=float)
    n, m = A.shape[0], B.shape[1]
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((m, n + m))]]) * dt)
    return E[:n, :n], E[:n, n:]


def simulate_discrete(controller: DiscreteController, plant, task, impulse, t_end, *,
                      input=0, digits=None, blowup=1e6, sign=1):
    """The sampled-data loop: the plant (exact ZOH, float64) with the discrete network.

    At every sample the plant output ``y = C_p x_p`` enters the network, whose state
    advances by :meth:`DiscreteController.step`; the command ``C x - offset`` (converted
    to float64) is held over the next sample.  The run starts at rest (``x_p = 0``,
    ``x`` the network's calibrated equilibrium) with an impulse of size ``impulse`` into
    plant input ``input`` (``x_p(0+) = impulse B_p e_input``).

    Parameters
    ----------
    controller : DiscreteController
        The network.
    plant : control.StateSpace or (A, B, C)
        The plant.
    task : int
        The active task.
    impulse : float
        Size of the impulse.
    t_end : float
        End of the run (samples at ``0, dt, 2 dt, ...``).
    input : int
        Plant input of the impulse.
    digits : int or sequence of int, optional
        Round the state to this many significant decimal digits after every step (an
        emulation of a narrower number format); a sequence runs one loop per entry, side
        by side.
    blowup : float
        A run stops once ``max |x_p|`` exceeds ``blowup`` times its initial value (its
        remaining outputs are ``nan``).
    sign : {1, -1}
        The loop convention: the plant input is ``sign`` times the command
        (:mod:`mtcontrol.loops`).

    Returns
    -------
    t : (K,) ndarray
        Sample times.
    y : (K, p) ndarray, or (L, K, p) for a sequence of ``digits``
        Plant outputs.
    """
    P = as_plants([plant])[0]
    sign = check_sign(sign)
    task = check_index("task", task, controller.M, "tasks")
    input = check_index("input", input, P.B.shape[1], "plant inputs")
    levels = [None] if digits is None or np.isscalar(digits) else list(digits)
    if np.isscalar(digits):
        levels = [digits]
    levels = [None if d is None else check_positive_int("digits", d) for d in levels]
    Phi, Gamma = _plant_step(P, controller.dt)
    steps = int(round(check_positive_float("t_end", t_end) / controller.dt))
    t = controller.dt * np.arange(steps + 1)
    L = len(levels)
    y = np.full((L, steps + 1, P.C.shape[0]), np.nan)
    x_p = np.tile(impulse * P.B[:, input], (L, 1))
    limit = blowup * max(float(np.max(np.abs(x_p))), 1e-300)
    x = np.tile(controller.x_eq[task], (L, 1))
    rounded = np.array([d is not None for d in levels])
    quanta = np.array([0 if d is None else d for d in levels], dtype=float)[rounded, None]
    alive = np.ones(L, dtype=bool)
    for k in range(steps + 1):
        out = x_p @ P.C.T
        y[alive, k] = out[alive]
        u = sign * (x @ controller.C.T - controller.offsets[task]).astype(float)
        x_p = x_p @ Phi.T + u @ Gamma.T
        x = controller.step_batch(x, out, task)
        if rounded.any():
            x[rounded] = _round_significant(x[rounded], quanta)
        alive &= np.all(np.isfinite(x), axis=1) & (np.max(np.abs(x_p), axis=1) <= limit)
        if not alive.any():
            break
        x_p[~alive] = 0.0
        x[~alive] = controller.x_eq[task]
    return t, (y if digits is not None and not np.isscalar(digits) else y[0])


def _round_significant(x, digits):
    """``x`` rounded to ``digits`` significant decimal digits (broadcast), entry by
    entry."""
    v = x.astype(float)
    with np.errstate(divide="ignore"):
        exponent = np.floor(np.log10(np.abs(v)))
    quantum = 10.0 ** (np.where(np.isfinite(exponent), exponent, 0.0) - digits + 1)
    return (np.round(v / quantum) * quantum).astype(x.dtype)


def loop_deviation(result, plant, task, controller: DiscreteController, impulse, t_end,
                   *, input=0, digits=None, sign=None):
    """``max |y - y_linearized| / max |y_linearized|`` of the sampled-data loop
    (:func:`simulate_discrete`) against the continuous linearized loop at the sample
    times; ``inf`` where a run diverged.  A sequence of ``digits`` gives one deviation
    each.

    Parameters
    ----------
    result : FitResult
        The fit (its linearization is the reference).
    plant : control.StateSpace or (A, B, C)
        The plant.
    task : int
        The task.
    controller : DiscreteController
        The discrete network.
    impulse : float
        Size of the impulse.
    t_end : float
        Length of the run.
    input : int
        Plant input of the impulse.
    digits : int or sequence of int, optional
        As in :func:`simulate_discrete`.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.loops.result_sign`).

    Returns
    -------
    float or (L,) ndarray
    """
    sign = result_sign(result, sign)
    t, y = simulate_discrete(controller, plant, task, impulse, t_end, input=input,
                             digits=digits, sign=sign)
    lin = neural_loop(plant, result.controller, D=result.D[task], sign=sign)
    y_l = impulse * impulse_response(lin, t, input=input)
    Y = y if y.ndim == 3 else y[None]
    with np.errstate(invalid="ignore"):
        dev = np.max(np.abs(Y - y_l), axis=(1, 2)) / np.max(np.abs(y_l))
    dev = np.where(np.any(np.isnan(Y), axis=(1, 2)), np.inf, dev)
    return dev if y.ndim == 3 else float(dev[0])


def state_digits(result, plants, *, output=0.05, controllers=None, dt=1e-3, t_end=10.0,
                 tol=0.01, input=0, impulses=None, sign=None):
    """The significant digits each loop's absolute network state must carry.

    For task ``i`` the sampled-data loop (:func:`simulate_discrete`, float64 with the
    state rounded to ``k`` significant digits after every step, ``k = 3..16`` side by
    side) runs at the impulse ``impulses[i]`` -- by default the one whose desired loop
    (plant ``i`` with ``controllers[i]``, default the fit's targets) peaks at ``output``
    -- and the result is the smallest ``k`` from which on it stays within ``tol`` of the
    linearized loop; 17 means not even float64 does, ``inf`` marks an unstable loop.

    Parameters
    ----------
    result : FitResult
        The fit in the realization to judge.
    plants : sequence of control.StateSpace or (A, B, C)
        One plant per task.
    output : float
        Desired-loop output peak (rad) that sets the impulse.
    controllers : sequence, optional
        The desired controllers (default: the fit's targets).
    dt : float
        Sample time.
    t_end : float
        Length of the runs.
    tol : float
        Relative deviation allowed.
    input : int
        Plant input of the impulses.
    impulses : (M,) array_like, optional
        The impulses instead of ``output``.
    sign : {1, -1}, optional
        The loop convention (default: the one the fit recorded,
        :func:`mtcontrol.loops.result_sign`).

    Returns
    -------
    (M,) ndarray
    """
    sign = result_sign(result, sign)
    P = as_plants(plants, result.M, m=result.controller.m, p=result.controller.p)
    controllers = result.targets if controllers is None else list(controllers)
    T = np.linspace(0.0, t_end, 1001)
    if impulses is None:
        impulses = [output / np.max(np.abs(impulse_response(feedback_loop(Pi, K, sign=sign), T,
                                                            input=input)))
                    for Pi, K in zip(P, controllers)]
    c = result.controller
    network = DiscreteController(c.W, c.B, c.C, result.bias, result.x_eq, dt, np.float64)
    levels = np.arange(3, 17)
    out = np.full(result.M, np.inf)
    for i, Pi in enumerate(P):
        if spectral_abscissa(neural_loop(Pi, c, D=result.D[i], sign=sign)) >= 0:
            continue
        dev = loop_deviation(result, Pi, i, network, impulses[i], t_end, input=input,
                             digits=levels, sign=sign)
        ok = dev <= tol
        # The smallest k from which every larger one holds too.
        failing = np.flatnonzero(~ok)
        out[i] = 17 if not ok[-1] else levels[failing[-1] + 1] if failing.size else levels[0]
    return out
