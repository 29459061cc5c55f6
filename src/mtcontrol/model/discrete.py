"""The fitted network as a sampled controller.

The fitted network as a sampled controller, in the precision hardware runs it.
"""

from __future__ import annotations

import math

import numpy as np

from .._validation import check_positive_float
from ..exceptions import InvalidInputError

__all__ = ["DiscreteController", "DTYPES"]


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
        """The arrays as lists, with ``dt`` and the type.

        The arrays as lists (what a microcontroller needs), with ``dt`` and the type.
        """
        return {"dtype": self.dtype.__name__, "dt": self.dt, "method": "rk4",
                "W": self.W.tolist(), "B": self.B.tolist(), "C": self.C.tolist(),
                "biases": self.biases.tolist(), "offsets": self.offsets.tolist(),
                "x_eq": self.x_eq.tolist()}

    def c_source(self, name="mtcontrol") -> str:
        """A self-contained C file that runs the controller.

        A self-contained C file: the arrays and ``<name>_step`` (RK4, input held) and
        ``<name>_command``, in ``float`` or ``double`` (``float16`` has no C type).
        """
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
