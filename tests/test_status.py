"""Why a fit stopped (issue 23, trap 4): the optimizers record a reason per run, the
results map it to a status that tells the cases apart, ``success`` is true only for a
fit that converged, and a fit that stops short warns."""

import json
import warnings

import numpy as np
import pytest

import mtcontrol
from mtcontrol import ConvergenceWarning, FitResult
from mtcontrol.fitting.results import STATUS_MESSAGES, stop_status
from mtcontrol.optimize.drivers import (
    STOP_REASONS,
    batch_bfgs,
    batch_gradient_descent,
    batch_trust_region,
)


class Quadratic:
    """``f(x) = |x - 1|^2``."""

    def evaluate(self, X):
        X = np.atleast_2d(X)
        return np.sum((X - 1.0) ** 2, axis=1), 2.0 * (X - 1.0)


class Pinned(Quadratic):
    """Feasible only at ``x0``: every step is rejected."""

    def __init__(self, x0):
        self.x0 = np.asarray(x0, dtype=float)

    def evaluate(self, X):
        f, g = super().evaluate(X)
        return np.where(np.all(np.atleast_2d(X) == self.x0, axis=1), f, np.inf), g


def test_every_optimizer_says_why_each_run_stopped():
    x0 = np.zeros((2, 3))
    done = batch_bfgs(Quadratic(), x0, maxiter=100)
    assert list(done.reason) == ["gtol", "gtol"] and done.converged.all()
    short = batch_bfgs(Quadratic(), x0, maxiter=1)
    assert list(short.reason) == ["maxiter", "maxiter"] and not short.converged.any()
    # Every step leaves the feasible set: no step decreases the cost.
    edge = batch_bfgs(Pinned(np.zeros(3)), np.zeros((1, 3)), maxiter=50)
    assert list(edge.reason) == ["stalled"] and not edge.converged.any()
    gd = batch_gradient_descent(Pinned(np.zeros(3)), np.zeros((1, 3)), maxiter=50)
    assert list(gd.reason) == ["stalled"] and not gd.converged.any()
    starts = np.array([1.0, 10.0, 20.0, 30.0])[:, None] * np.ones(3)
    tr = batch_trust_region(Quadratic(), starts, maxiter=100, prune=[(1, 1)])
    assert list(tr.reason) == ["gtol", "gtol", "pruned", "pruned"]
    assert list(tr.converged) == [True, True, False, False]
    assert set(STOP_REASONS) >= set(tr.reason) | set(edge.reason) | set(short.reason)


def test_the_status_tells_maxiter_and_a_stalled_search_apart():
    # Before: status 1, "maxiter reached or the line search could not decrease the cost".
    full = stop_status(False, "maxiter", 212, 300)
    stalled = stop_status(False, "stalled", 7, 2000)
    assert full[0] == 1 and "maxiter = 300 reached (212 steps accepted)" in full[1]
    assert stalled[0] == 5 and stalled[1].startswith(STATUS_MESSAGES[5])
    assert "maxiter" not in stalled[1] and "line search" not in full[1]
    assert stop_status(True, "ftol", 40)[1] == (f"converged after 40 iterations: "
                                                f"{STOP_REASONS['ftol']}")
    assert stop_status(False, "pruned", 3)[0] == 6


def test_a_fit_that_stops_short_warns_and_is_not_a_success(tmp_path):
    targets = mtcontrol.random_targets(2, 2, seed=0)
    with pytest.warns(ConvergenceWarning, match="status 1: not converged: maxiter = 5"):
        short = mtcontrol.fit(targets, 2, restarts=2, maxiter=5)
    assert (short.success, short.status) == (False, 1)
    assert short.message.startswith("not converged: maxiter = 5 reached")
    with warnings.catch_warnings():
        warnings.simplefilter("error", ConvergenceWarning)
        done = mtcontrol.fit([([[-1.0]], [[1.0]], [[1.0]])], 1, method="bfgs", restarts=1,
                             maxiter=2000)
    assert (done.success, done.status) == (True, 0)
    assert done.message.startswith(f"converged after {done.nit} iterations: ")
    # The status code is kept by a file; a file of mtcontrol 0.2 still loads.
    assert FitResult.load(short.save(tmp_path / "r.json")).status == 1
    data = json.loads((tmp_path / "r.json").read_text())
    data["message"] = "not converged after 5 iterations: maxiter reached or the line search"
    (tmp_path / "old.json").write_text(json.dumps(data))
    assert FitResult.load(tmp_path / "old.json").status == 1


def test_adapt_warns_when_it_stops_short():
    result = mtcontrol.fit(mtcontrol.random_targets(2, 2, seed=0), 2, restarts=2, maxiter=20)
    with pytest.warns(ConvergenceWarning, match="AdaptResult status 1"):
        adapted = mtcontrol.adapt(result, mtcontrol.random_targets(1, 2, seed=5)[0],
                                  restarts=2, maxiter=2)
    assert adapted.status == 1 and not adapted.success and "maxiter = 2" in adapted.message
