"""A fitted network in a python-control loop.

One network of order 2 for two of the paper's plants, closed in a python-control
interconnection: ``to_nlsys`` names the network's signals so that
``control.interconnect`` connects it to a plant by name, and the parameter
``task`` selects the plant's task. The nonlinear loop and the linearized one
answer the same impulse.
"""

import warnings

import control
import matplotlib.pyplot as plt
import numpy as np

import mtcontrol

plants = mtcontrol.benchmark_plants()
controllers = mtcontrol.benchmark_controllers(plants)
names = ["pendulum", "bicycle"]
with warnings.catch_warnings():
    warnings.simplefilter("ignore", mtcontrol.ConvergenceWarning)
    result = mtcontrol.fit_closed_loop(
        [controllers[n] for n in names], [plants[n] for n in names], 2,
        restarts=4, maxiter=60, open_loop_maxiter=60)
network = result.rescaled(2.0 ** 16).to_nlsys()      # a wider linear range

T = np.linspace(0, 6, 301)
fig, axes = plt.subplots(1, 2, figsize=(8, 3), sharex=True)
for j, (name, ax) in enumerate(zip(names, axes)):
    P = control.ss(plants[name], name="plant")
    loop = control.interconnect([P, network], inplist=[], outlist=["y[0]"])
    size = 1e-3
    x0 = np.concatenate([size * np.ravel(P.B), result.x_eq[j]])
    nonlinear = control.input_output_response(
        loop, T, 0, x0, params={"task": j}, solve_ivp_method="Radau")
    linear = control.impulse_response(
        control.feedback(P, result.linearized()[j], sign=1), T)
    y = nonlinear.outputs["y[0]"] / size              # signals by name
    ax.plot(T, linear.outputs, color="tab:blue", lw=2.2,
            label="linearized loop")
    ax.plot(T, y, "k--", label="nonlinear network")
    ax.set_title(name)
    ax.set_xlabel("t (s)")
    gap = np.max(np.abs(y - linear.outputs))
    gap /= np.max(np.abs(linear.outputs))
    print(f"{name}: nonlinear within {gap:.2%} of the linearized loop")
axes[0].set_ylabel("plant output per unit impulse")
axes[0].legend(frameon=False)
fig.tight_layout()
