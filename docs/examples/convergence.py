"""Why did the fit stop?

``status`` and ``message`` say why a fit stopped, and a fit that stops short of
its convergence test issues a ``ConvergenceWarning``. Here the same fit runs
with a growing iteration budget: ``success`` is true only once it converges,
while the cost (the fit's quality) was already low before.
"""

import textwrap
import warnings

import matplotlib.pyplot as plt

import mtcontrol

targets = mtcontrol.random_targets(3, n=2, seed=4)
fig, ax = plt.subplots(figsize=(6.4, 3))
for maxiter in (20, 100, 2000):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", mtcontrol.ConvergenceWarning)
        result = mtcontrol.fit(targets, 2, seed=0, method="bfgs", restarts=4,
                               maxiter=maxiter)
    print(f"maxiter {maxiter:>4}: cost {result.cost:.3e}, status "
          f"{result.status}, success {result.success}, "
          f"{len(caught)} warning(s)")
    print(textwrap.fill(result.message, 76, initial_indent="    ",
                        subsequent_indent="    "))
    ax.semilogy(result.history,
                label=f"maxiter = {maxiter}: status {result.status}")
ax.set_xlabel("iteration")
ax.set_ylabel("best cost")
ax.legend(frameon=False)
fig.tight_layout()
