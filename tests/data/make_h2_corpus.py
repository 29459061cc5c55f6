"""Regenerate ``h2_corpus.json``: badly scaled H2-error cases with 50-digit references.

    python tests/data/make_h2_corpus.py tests/data/h2_corpus.json

Each case is a pair of systems ``(A1, B1, C1)`` (a target, or a desired closed loop)
and ``(A2, B2, C2)`` (a linearization of a fitted network, or its closed loop) taken
from fits of this project -- the fits where the Gramian solves lost digits -- and from
the same networks in other gauges ``(S^-1 W S, S^-1 B, C S)`` (``rescaled``), with the
reference value of ``||Sigma_1 - Sigma_2||_H2^2`` from :mod:`mpmath_reference` at 50
digits.  The fits are reproducible per seed only up to the machine's rounding, so the
corpus stores the matrices, not the recipe's output.
"""

import json
import sys
from pathlib import Path

import control
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
import mpmath_reference  # noqa: E402
import mtcontrol  # noqa: E402
from mtcontrol.model.feedback import loops  # noqa: E402
from mtcontrol.paper.plants import PLANT_NAMES, benchmark_controllers, benchmark_plants  # noqa: E402

#: The fits are made without the conditioning term, which keeps networks small: these
#: are the badly scaled networks the numerics must still get right.
UNPENALIZED = {"search_gain_penalty": 0.0}

GAUGES = {"as fitted": 1.0, "2^20": 2.0 ** 20,
          "[2^-10, 1, 2^10]": [2.0 ** -10, 1.0, 2.0 ** 10],
          "[2^-17, 2^3, 2^19]": [2.0 ** -17, 2.0 ** 3, 2.0 ** 19],
          "[1e-3, 1, 1e3]": [1e-3, 1.0, 1e3]}


def user_plants():
    """A DC motor, a mass-spring-damper and a double integrator, with LQG controllers
    designed the python-control way and negated to this project's sign (u = +K y)."""
    P = [control.ss([[0, 1], [0, -2]], [[0], [4]], [[1, 0]], 0),
         control.ss([[0, 1], [-2, -0.4]], [[0], [1]], [[1, 0]], 0),
         control.ss([[0, 1], [0, 0]], [[0], [1]], [[1, 0]], 0)]
    K = []
    for p in P:
        Kx, _, _ = control.lqr(p, np.eye(2), 1)
        L, _, _ = control.lqe(p.A, np.eye(2), p.C, np.eye(2), 0.01)
        K.append(control.ss(p.A - p.B @ Kx - L @ p.C, L, -Kx, 0))
    return P, K


def controller_cases(name, result):
    out = []
    for gauge, S in GAUGES.items():
        r = result.rescaled(S)
        c = r.controller
        for i, t in enumerate(r.targets):
            out.append({"name": f"{name}, gauge {gauge}, task {i}", "kind": "controller",
                        "first": [t.A, t.B, t.C],
                        "second": [c.linearized_matrix(r.D[i]), c.B, c.C]})
    return out


def loop_cases(name, result, plants, gauges=GAUGES):
    out = []
    for gauge, S in gauges.items():
        r = result.rescaled(S)
        for i, (desired, neural) in enumerate(loops(r, plants)):
            out.append({"name": f"{name} loop, gauge {gauge}, task {i}", "kind": "loop",
                        "first": [desired.A, desired.B, desired.C],
                        "second": [neural.A, neural.B, neural.C]})
    return out


def main(path):
    cases = []
    # Open-loop fit of 4 random targets: one task error is 1.7e8 times smaller than the
    # terms it is the difference of (the file mtcontrol fit wrote, which its loader
    # rejected).
    targets = mtcontrol.random_targets(4, n=2, seed=0)
    cases += controller_cases("fit(random_targets(4), N=3)",
                              mtcontrol.fit(targets, 3, seed=0))
    # The user case of the numerics issue: closed-loop fit, |C| ~ 1e3, |B| ~ 0.1.
    P, K = user_plants()
    user = mtcontrol.fit_closed_loop(K, P, 3, weights="relative", z_max=5.0, seed=0, **UNPENALIZED)
    cases += controller_cases("user closed-loop fit", user)
    cases += loop_cases("user closed-loop fit", user, P)
    # The demo's plants: the realized network (C scaled by 2^24) and its loops.
    plants = benchmark_plants()
    Kd = benchmark_controllers(plants)
    names = list(PLANT_NAMES)
    demo = mtcontrol.fit_closed_loop([Kd[n] for n in names], [plants[n] for n in names], 3,
                                     weights="relative", z_max=5.0, seed=0, **UNPENALIZED)
    cases += loop_cases("demo closed-loop fit", demo, [plants[n] for n in names],
                        {"2^24 (the realization)": 2.0 ** 24, "as fitted": 1.0})
    for case in cases:
        case["first"] = [np.asarray(X, dtype=float).tolist() for X in case["first"]]
        case["second"] = [np.asarray(X, dtype=float).tolist() for X in case["second"]]
        case["reference"] = mpmath_reference.h2_error(*case["first"], *case["second"])
        print(case["name"], case["reference"], flush=True)
    Path(path).write_text(json.dumps({"dps": 50, "cases": cases}, indent=None))


if __name__ == "__main__":
    main(sys.argv[1])
