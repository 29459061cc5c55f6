"""Bad inputs, bad files and size limits, each caught before any work with one message
naming the offending item (the in-process half of the reliability list; the process
half is ``test_reliability.py``)."""

from __future__ import annotations

import json
import math
import os
import tracemalloc

import control
import numpy as np
import pytest

import mtcontrol
from mtcontrol._serialize import dumps
from mtcontrol.cli.app import main
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.fitting._memory import check_fit_memory, fit_memory_estimate
from mtcontrol.fitting.budgets import default_budget
from mtcontrol.fitting.results import FitResult
from mtcontrol.h2 import h2_error
from mtcontrol.model.io import load_targets, save_targets
from mtcontrol.objective.batched import MultiTaskObjective
from mtcontrol.paper.experiments import Task
from mtcontrol.sweeps.runner import read_rows, run_sweep


@pytest.fixture(scope="module")
def fitted():
    targets = mtcontrol.random_targets(4, 2, seed=0)
    return mtcontrol.fit(targets, 2, seed=0, restarts=2, maxiter=30)


# -- 6. the memory guard -------------------------------------------------------------

def test_6_a_fit_too_large_is_refused_before_any_allocation_with_its_estimate():
    targets = mtcontrol.random_targets(3, 2, seed=0)
    with pytest.raises(InvalidInputError, match=r"needs about .* GiB of memory, more than "
                                                r"max_memory \(1 GiB\).*raise the limit"):
        mtcontrol.fit(targets, 1000, max_memory=2.0 ** 30)
    # The same fit at a small N passes the same limit.
    assert mtcontrol.fit(targets, 1, restarts=2, maxiter=3, max_memory=2.0 ** 30).N == 1


def test_6_the_cli_option_raises_or_lowers_the_limit(capsys):
    assert main(["fit", "--random", "3", "-N", "2", "--max-memory", "1e-6"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "needs about" in err and "--max-memory" in err
    assert main(["fit", "--random", "3", "-N", "2", "--max-memory", "-1"]) == 2
    assert "--max-memory must be a positive number" in capsys.readouterr().err


def test_6_the_estimate_tracks_the_measured_peak_of_the_arrays():
    # numpy reports its allocations to tracemalloc: the peak of a short fit (its first
    # finite-difference Hessian is the largest batch) against the estimate.
    targets = mtcontrol.random_targets(40, 2, seed=0)
    estimate = fit_memory_estimate([2] * 40, 2, 1, 1, 8, "multistart")
    tracemalloc.start()
    try:
        mtcontrol.fit(targets, 2, restarts=8, maxiter=2, max_memory=None)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert 0.5 < estimate / peak < 3.0, (estimate, peak)
    # Growing N or M on one optimizer path grows the estimate; the limit is checked
    # against it.
    assert fit_memory_estimate([2] * 10, 3, 1, 1, 8, "multistart") > fit_memory_estimate(
        [2] * 10, 2, 1, 1, 8, "multistart")
    assert fit_memory_estimate([2] * 50, 2, 1, 1, 8, "multistart") > estimate
    assert check_fit_memory([2] * 40, 2, 1, 1, 8, "multistart", None) == estimate


@pytest.mark.parametrize("M, N, limit_gib", [(1000, 2, 2), (50, 16, 1), (5, 32, 1)])
def test_6_default_fits_that_run_are_not_refused(M, N, limit_gib):
    # From 128 parameters on the finite differences take s + b gradients per start and
    # the objective evaluates in chunks: these fits peak at 0.25-1.1 GiB above the import
    # (benchmarks/memory_estimate.py); under the old all-at-once batches the estimate
    # of the (1000, 2) fit was over 100 GiB.
    restarts = default_budget(M, N)[0]
    assert fit_memory_estimate([2] * M, N, 1, 1, restarts, "multistart") < limit_gib * 2.0 ** 30


def test_6_an_impossible_order_is_still_refused_on_any_machine():
    assert fit_memory_estimate([2] * 3, 1000, 1, 1, 4, "multistart") > 2.0 ** 40


# -- 7. loaders validate shape, type and consistency ---------------------------------

def _tampered(tmp_path, fitted, **changes):
    data = fitted.to_dict()
    for key, value in changes.items():
        if value is KeyError:
            del data[key]
        else:
            data[key] = value
    path = tmp_path / "tampered.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("changes, match", [
    ({"W": KeyError}, "field 'W' is missing"),
    ({"pre_activation": "abc"}, "field 'pre_activation' must be a 2-D list of numbers"),
    ({"pre_activation": [[0.0, 0.0], [0.0, 0.0]]},
     r"field 'pre_activation' has shape \(2, 2\), expected \(4, 2\)"),
    ({"W": (5 * np.eye(2)).tolist()}, "is not Hurwitz"),
    ({"cost": 0.123}, "field 'cost' = 0.123 does not match"),
    ({"task_costs": [0.0, 0.0, 0.0, 0.0]}, r"field 'task_costs'\[0\]"),
    ({"task_costs": [1, 2]}, "field 'task_costs' must be a list of M = 4"),
    ({"success": "no"}, "field 'success' must be true or false"),
    ({"nit": 2.5}, "field 'nit' must be an integer"),
    ({"B": [[1.0, "x"]]}, "field 'B' must be a 2-D list of numbers"),
    ({"targets": [{"A": [[1.0]], "B": [[1.0]], "C": [[1.0]]}]}, "field 'targets'"),
    ({"weights": [1.0, 1.0, 1.0, -1.0]}, "field 'weights' must be positive"),
])
def test_7_fitresult_load_names_the_bad_field(tmp_path, fitted, changes, match):
    path = _tampered(tmp_path, fitted, **changes)
    with pytest.raises(InvalidInputError, match=match) as info:
        FitResult.load(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_7_genuine_results_round_trip(tmp_path, fitted):
    path = fitted.save(tmp_path / "r.json")
    back = FitResult.load(path)
    assert back.cost == fitted.cost
    np.testing.assert_array_equal(back.controller.W, fitted.controller.W)
    adapted = mtcontrol.adapt(fitted, mtcontrol.random_targets(1, 2, seed=5)[0], restarts=4)
    again = mtcontrol.AdaptResult.load(adapted.save(tmp_path / "a.json"))
    assert again.h2_error == adapted.h2_error
    data = adapted.to_dict()
    data["h2_error"] = adapted.h2_error / 2 + 1e-3
    with pytest.raises(InvalidInputError, match="field 'h2_error'"):
        mtcontrol.AdaptResult.from_dict(data)


def test_7_a_targets_list_is_not_a_result(tmp_path):
    save_targets(tmp_path / "t.json", mtcontrol.random_targets(2, 2, seed=0))
    with pytest.raises(InvalidInputError, match="not an mtcontrol.FitResult but a JSON list"):
        FitResult.load(tmp_path / "t.json")


def test_7_targets_files_name_the_file_and_target(tmp_path):
    bad = tmp_path / "latin1.json"
    bad.write_bytes(b'[{"A": [[-1]], "B": [[1]], "C": [["\xe9"]]}]')
    with pytest.raises(InvalidInputError, match="latin1.json is not UTF-8 text"):
        load_targets(bad)
    huge = tmp_path / "huge.json"
    huge.write_text('[{"A": [[-1]], "B": [[1e300]], "C": [[1]]}]')
    with pytest.raises(InvalidInputError, match=r"huge.json: target 0: B has an entry of "
                                                r"magnitude 1e\+300"):
        load_targets(huge)


# -- 8. sweep rows are validated on read ---------------------------------------------

TASK = Task("rel", 0, 2, 1, set_seed=0, seed=0, restarts=2, maxiter=10, bound=False)


@pytest.mark.parametrize("field, value, match", [
    ("cost", "nan", "cost must be a finite number"),
    ("cost", None, "cost must be a finite number"),
    ("N", "2", "N must be an integer >= 1"),
    ("success", "no", "success must be true or false"),
    ("task_costs", [0.1], "task_costs must be a list of M = 2"),
])
def test_8_a_bad_row_is_named_by_file_and_line_and_never_counted(tmp_path, field, value,
                                                                  match):
    (row,) = run_sweep([TASK], tmp_path, workers=0)
    path = tmp_path / "results.jsonl"
    good = path.read_text()
    path.write_text(json.dumps(dict(row, **{field: value})) + "\n" + good)
    for call in (lambda: run_sweep([TASK], tmp_path, workers=0), lambda: read_rows(tmp_path)):
        with pytest.raises(InvalidInputError,
                           match=rf"results.jsonl, line 1: not a valid result row: {match}"):
            call()
    assert path.read_text().endswith(good)  # nothing appended, nothing refitted
    # Removing the line repairs the directory; results.csv is rewritten from the rows.
    path.write_text(good)
    assert run_sweep([TASK], tmp_path, workers=0) == [row]
    csv_lines = (tmp_path / "results.csv").read_text().splitlines()
    assert len(csv_lines) == 2 and repr(row["cost"]) in csv_lines[1]


def test_8_a_read_only_store_is_reported_and_left_alone(tmp_path):
    run_sweep([TASK], tmp_path, workers=0)
    path = tmp_path / "results.jsonl"
    path.write_bytes(path.read_bytes() + b'{"experiment": "rel", "set_')  # a kill's tail
    before = path.read_bytes()
    path.chmod(0o444)
    try:
        with pytest.raises(InvalidInputError, match="results.jsonl is read-only"):
            run_sweep([TASK], tmp_path, workers=0)
    finally:
        path.chmod(0o644)
    assert path.read_bytes() == before  # no "removed N bytes" when nothing was removed


def test_8_rows_are_strict_json(tmp_path):
    (row,) = run_sweep([TASK], tmp_path, workers=0)
    text = (tmp_path / "results.jsonl").read_text()
    json.loads(text, parse_constant=lambda c: pytest.fail(f"non-standard token {c}"))


# -- 10. the small ones --------------------------------------------------------------

STATE_SPACE = control.ss([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]], [[1.0, 1.0]], 0)


@pytest.mark.parametrize("call, error, match", [
    (lambda: mtcontrol.fit([([[-1 + 1j]], [[1]], [[1]])], 1), InvalidInputError,
     "target 0: A has complex entries"),
    (lambda: mtcontrol.fit([([[-1e300]], [[1]], [[1]])], 1), InvalidInputError,
     "target 0: A has an entry of magnitude 1e\\+300"),
    (lambda: mtcontrol.fit([STATE_SPACE], None), TypeError, "N must be an integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], math.nan), InvalidInputError, "N must be an integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], math.inf), InvalidInputError, "N must be an integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], 1, seed="abc"), TypeError, "seed must be an integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], 1, seed=2.5), InvalidInputError,
     "seed must be an integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], 1, seed=-1), InvalidInputError,
     "seed must be a nonnegative integer"),
    (lambda: mtcontrol.fit([STATE_SPACE], 1, z_max="x"), TypeError, "z_max must be a number"),
    (lambda: mtcontrol.fit([([[-1e-12]], [[1]], [[1]])], 1), InvalidInputError,
     "target 0 is numerically marginal: eigenvalue -1e-12"),
])
def test_10_bad_arguments_are_named(call, error, match):
    with pytest.raises(error, match=match):
        call()


def test_10_a_single_statespace_is_a_target_set():
    result = mtcontrol.fit(STATE_SPACE, 1, restarts=2, maxiter=10)
    assert result.M == 1 and np.isfinite(result.cost)


@pytest.mark.parametrize("args, match", [
    (["demo", "--horizon", "inf"], "--horizon must be a positive number, got inf"),
    (["demo", "--delta", "inf"], "--delta must be a positive number, got inf"),
    (["fit", "--random", "2", "-N", "1", "--seed", "-1"], "--seed must be a nonnegative"),
    (["fit", "--random", "0", "-N", "1"], "--random must be a positive integer"),
    (["reproduce", "fig3", "--workers", "-1"], "--workers must be a nonnegative integer"),
])
def test_10_bad_options_are_one_line_naming_the_option(tmp_path, capsys, monkeypatch, args,
                                                       match):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
    assert os.listdir(tmp_path) == []


def test_10_h2_errors_are_never_negative_and_the_cost_is_their_sum():
    # A target the controller matches exactly: the error is zero up to rounding (the
    # eigenbasis path gave -2.8e-17 at scale 7); the doubtful value is recomputed on the
    # accurate path, which resolves it to within its error estimate of zero.
    target = ([[-2.0]], [[1.0]], [[1.0]])
    for scale in (1.0, 7.0, 0.1, 13.0):
        objective = MultiTaskObjective([target], 1, z_max=math.inf)
        W, B, C = np.array([[-2.0]]), np.array([[scale]]), np.array([[1.0 / scale]])
        theta = objective.pack(W, B, C, np.zeros((1, 1)))
        raw = objective.evaluate_tasks(theta)[2]
        accurate = h2_error(target, -np.eye(1) + 0.5 * W, B, C)
        result = FitResult.from_objective(objective, theta, method="bfgs", seed=0,
                                          converged=True, nit=1, history=[], start_time=0.0)
        assert 0.0 <= raw[0] < 1e-12 and abs(accurate.value) <= accurate.error
        assert result.task_costs[0] >= 0.0 and result.cost == result.task_costs[0]


def test_10_no_improvement_over_the_trivial_controller_is_said():
    objective = MultiTaskObjective([([[-1.0]], [[1.0]], [[1.0]])], 1)
    theta = objective.pack(np.array([[-1.0]]), np.array([[1.0]]), np.array([[0.0]]),
                           np.zeros((1, 1)))
    result = FitResult.from_objective(objective, theta, method="bfgs", seed=0, converged=True,
                                      nit=1, history=[], start_time=0.0)
    assert result.message.startswith("no improvement over the trivial controller C = 0")
    assert (result.status, result.success) == (4, False)


def test_10_non_finite_numbers_are_written_as_strings(tmp_path, fitted):
    text = dumps({"cost": math.inf, "x": [math.nan, -math.inf]})
    assert "Infinity" not in text and "NaN" not in text
    assert json.loads(text) == {"cost": "inf", "x": ["nan", "-inf"]}
    fitted.info["probe"] = math.inf
    try:
        saved = fitted.save(tmp_path / "r.json").read_text()
    finally:
        del fitted.info["probe"]
    assert '"probe": "inf"' in saved and "Infinity" not in saved
