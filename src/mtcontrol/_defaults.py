"""Default values used in more than one place, each written once."""

from __future__ import annotations

__all__ = ["Z_MAX", "Z_MAX_LIMIT", "WEIGHT_LIMIT", "HURWITZ_MARGIN", "SEARCH_GAIN_PENALTY",
           "BLOWUP", "SIM_RTOL", "SIM_ATOL", "STIFF_METHOD", "METHODS", "DEFAULT_METHOD",
           "DEFAULT_OUTPUT", "CHUNK_ENTRIES"]

#: Bound on the pre-activations, ``|z_i| < Z_MAX``.  Larger ``z`` saturates ``D`` into
#: 0/1 masks and makes ``x_eq = softplus(z)`` and the command offset ``C x_eq`` huge;
#: 20 keeps ``D`` within 2e-9 of the ends of the open interval (0, 1).
Z_MAX = 20.0

#: Weight of the conditioning term (the network's balanced size,
#: :meth:`mtcontrol.objective.coordinates.NetworkCoordinates.gain`) with which the closed-loop
#: fit searches, before relaxing it to the requested ``gain_penalty``; chosen by
#: measurement over seeds and plant sets (``benchmarks/closed_loop_quality.py``).
SEARCH_GAIN_PENALTY = 1e-5

#: Largest finite bound on the pre-activations a fit takes (beyond it use ``inf``):
#: the coordinates scale ``z_max`` by about 14, and products of such numbers overflow
#: float64 from about 1e154 on (as for the targets' entries).
Z_MAX_LIMIT = 1e150

#: Largest task weight a fit takes: the optimizers square weighted costs and their
#: gradients, which overflow float64 from about 1e154 on.
WEIGHT_LIMIT = 1e150

#: A matrix whose spectral abscissa is above ``-HURWITZ_MARGIN`` counts as unstable.
HURWITZ_MARGIN = 1e-9

#: A simulated loop has diverged once its plant state exceeds this many times its
#: initial size.
BLOWUP = 1e3

#: Tolerances and method of the nonlinear closed-loop simulations (stiff: the aircraft
#: loop has a pole near -526).
SIM_RTOL = 1e-8
SIM_ATOL = 1e-10
STIFF_METHOD = "Radau"

#: The optimizers of :func:`fit`.
METHODS = ("multistart", "bfgs", "paper-gd")

#: The method of :func:`fit` when none is given.
DEFAULT_METHOD = METHODS[0]

#: Plant-output size (rad) the default realization makes every loop's linear range cover.
DEFAULT_OUTPUT = 0.05

#: The batched objective (:class:`mtcontrol.objective.batched.MultiTaskObjective`)
#: works through a batch in chunks of at most this many entries ``K * M * N^2`` of the
#: linearizations, and the memory estimate of a fit counts them: its temporaries
#: (eigenvector matrices, their inverses, the Gramian factors) take about 15 such arrays,
#: so a chunk needs about 15 MiB whatever the batch, and stays in cache (measurements in
#: ``benchmarks/RESULTS.md``).  Chunking changes no gradient; a cost by at most an ulp,
#: as any batch size does, through the product with the weights.
CHUNK_ENTRIES = 2 ** 17
