"""Switching tasks: the mechanisms side by side.

A network fitted to the pendulum and the pendulum with friction switches from
one to the other at 3 s. Each run is a ``control.TimeResponseData``: its
``plot`` shows the plant output and the command, and ``run.desired`` is the run
with the desired controllers. The bias-only switch keeps the network's state,
which sits far from the new task's equilibrium; the other mechanisms move it
(the user guide's "The network as a nonlinear controller" explains each).
"""

import warnings

import matplotlib.pyplot as plt

import mtcontrol

plants = mtcontrol.benchmark_plants()
controllers = mtcontrol.benchmark_controllers(plants)
names = ["pendulum", "pendulum_friction"]
P, K = [plants[n] for n in names], [controllers[n] for n in names]
with warnings.catch_warnings():
    warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
    result = mtcontrol.fit_closed_loop(K, P, 2, restarts=4, maxiter=60,
                                       open_loop_maxiter=60).rescaled(2.0 ** 16)

fig, ax = plt.subplots(figsize=(8, 3.2))
for mechanism, style in (("matched", "-"), ("transfer", "-."), ("bias", ":")):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", mtcontrol.UnsafeSwitchWarning)
        run = mtcontrol.simulate_switching(result, P, [0, 1], [3.0], 6.0,
                                           impulse=1e-3, controllers=K,
                                           mechanism=mechanism)
    track = mtcontrol.tracking(run)
    outcome = ("diverges" if run.diverged_at is not None
               else f"within {max(track['error']):.1%} of the desired run")
    print(f"{mechanism:>8}: {outcome}")
    ax.plot(run.time, run.outputs, style, label=f"{mechanism}: {outcome}")
ax.plot(run.desired.time, run.desired.outputs, color="0.6", lw=3, zorder=0,
        label="desired controllers")
ax.set_xlabel("t (s)")
ax.set_ylabel("plant output (rad)")
ax.legend(frameon=False, fontsize=8)
fig.tight_layout()
