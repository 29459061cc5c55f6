"""Bad values in files and arguments (reliability round three: D2-D4, D8, D10, D11,
D24-D28, D30-D32, D34): one line naming the file, field or argument, before any work."""

from __future__ import annotations

import json
import math
import warnings

import numpy as np
import pytest

import mtcontrol
from mtcontrol.cli.app import main
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.fitting.results import AdaptResult, FitResult
from mtcontrol.nonlinear.realization import linear_range, realize
from mtcontrol.nonlinear.switching import simulate_switching
from mtcontrol.objective.reference import evaluate_cost
from mtcontrol.paper.experiments import Task
from mtcontrol.sweeps.runner import read_rows, run_sweep
from test_reliability import assert_one_line_error

PLANT = ([[-1.0, 0.0], [0.0, -2.0]], [[1.0], [1.0]], [[1.0, 0.5]])
TASK = Task("t", 0, 1, 1, set_seed=0, seed=0, restarts=1, maxiter=2, bound=False)


@pytest.fixture(scope="module")
def fitted():
    return mtcontrol.fit(mtcontrol.random_targets(2, 2, seed=0), 2, seed=0, restarts=2,
                         maxiter=30)


def _cli_error(capsys, args, command, match):
    rc = main(args)
    captured = capsys.readouterr()
    assert_one_line_error((rc, captured.out, captured.err), command, match)
    return captured.err


TARGET = '{"A": [[-1]], "B": [[1]], "C": [[1]]}'


@pytest.mark.parametrize("text, match", [
    # D2: nested 100000 deep; D3: an integer beyond the float range; D4: over 4300 digits.
    ("[" * 100000 + "]" * 100000, "is nested too deeply to be read"),
    ('[{"A": [[-1' + "0" * 400 + ']], "B": [[1]], "C": [[1]]}]', "A has NaN or inf entries"),
    ('[{"A": [[-1' + "0" * 5000 + ']], "B": [[1]], "C": [[1]]}]', "A has NaN or inf entries"),
    # D24: strings, booleans and null are not numbers.
    ('[{"A": [["-1"]], "B": [[1]], "C": [[1]]}]',
     'target 0 A must be a matrix (a list of rows of numbers), but has an entry the string "-1"'),
    ('[{"A": [[-1]], "B": [[true]], "C": [[1]]}]', "target 0 B must be a matrix (a list of "
                                                   "rows of numbers), but has an entry true"),
    ('[{"A": null, "B": [[1]], "C": [[1]]}]', "target 0 A must be a matrix (a list of rows "
                                              "of numbers), got null"),
    ('[{"A": [[-1]], "B": [[1]]}]', "target 0 has no C"),
])
def test_d2_d3_d4_d24_a_bad_targets_file_is_one_line_naming_it(tmp_path, capsys, text, match):
    path = tmp_path / "t.json"
    path.write_text(text)
    for command in (["fit", str(path), "--order", "1"], ["bounds", str(path), "--order", "1"]):
        err = _cli_error(capsys, command, command[0], match)
        assert str(path) in err
    with pytest.raises(InvalidInputError, match="nested|NaN|matrix|has no"):
        mtcontrol.load_targets(path)


def test_d2_d3_result_files_and_sweep_rows(tmp_path, capsys, fitted):
    deep = tmp_path / "deep.json"
    deep.write_text('{"a": ' * 100000 + "1" + "}" * 100000)
    (tmp_path / "t.json").write_text(TARGET)
    _cli_error(capsys, ["adapt", str(deep), str(tmp_path / "t.json")], "adapt",
               f"FitResult {deep} is nested too deeply")
    for field, literal in (("cost", "1" + "0" * 400), ("W", "[[1" + "0" * 400 + ", 0], [0, 1]]"),
                           ("nit", "1" + "0" * 5000)):
        text = json.dumps(fitted.to_dict())
        data = json.loads(text)
        data[field] = "@"
        path = tmp_path / f"{field}.json"
        path.write_text(json.dumps(data).replace('"@"', literal))
        with pytest.raises(InvalidInputError, match=rf"field '{field}'") as info:
            FitResult.load(path)
        assert "\n" not in str(info.value) and str(path) in str(info.value)
    # A sweep row: a huge seconds value, and a line nested too deep, in the middle.
    run_sweep([TASK], tmp_path / "s", workers=0)
    store = tmp_path / "s" / "results.jsonl"
    good = store.read_text()
    row = json.loads(good)
    for bad, match in ((json.dumps(dict(row, seconds="@")).replace('"@"', "1" + "0" * 400),
                        "seconds must be a finite number >= 0, got inf"),
                       ("[" * 100000 + "]" * 100000, "nested too deeply")):
        store.write_text(bad + "\n" + good)
        with pytest.raises(InvalidInputError, match=rf"results.jsonl, line 1: .*{match}"):
            read_rows(tmp_path / "s")


@pytest.mark.filterwarnings("ignore:invalid value encountered in logaddexp")
def test_d8_a_saved_status_3_adapt_result_loads(tmp_path, fitted):
    target = mtcontrol.random_targets(1, 2, seed=3)[0]
    stuck = AdaptResult(fitted.controller, mtcontrol.as_target(target), np.full(2, np.nan),
                        math.inf, mtcontrol.h2_norm_squared(mtcontrol.as_target(target)), 20.0,
                        False, "no start is feasible", 0, 0.1, {}, status=3)
    back = AdaptResult.load(stuck.save(tmp_path / "a.json"))
    assert back.status == 3 and np.all(np.isnan(back.pre_activation))
    assert back.h2_error == math.inf


@pytest.mark.parametrize("changes, match", [
    ({"status": 99}, "field 'status' = 99 is not a status code"),
    ({"status": 0, "success": False}, "field 'success' = false contradicts field 'status' = 0"),
    ({"version": True}, "unsupported mtcontrol.FitResult version True"),
    ({"cost": 0.5}, r"field 'cost' = 0.5 does not match the cost of the stored controller "
                    r"\(0\.\d+"),
    ({"task_costs": [0.5, 0.5]}, r"field 'task_costs'\[0\] = 0.5 does not match the H2 error "
                                 r"of the stored controller \(0\.\d+"),
])
def test_d25_result_fields_are_checked_and_messages_show_plain_numbers(tmp_path, fitted,
                                                                        changes, match):
    data = fitted.to_dict()
    data.update(changes)
    path = tmp_path / "r.json"
    path.write_text(json.dumps(data))
    with pytest.raises(InvalidInputError, match=match) as info:
        FitResult.load(path)
    assert "np.float64" not in str(info.value)


def test_d10_random_targets_are_not_built_before_the_memory_guard(capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("the targets were drawn before the memory check")
    monkeypatch.setattr("mtcontrol.cli.common.random_targets", refuse)
    _cli_error(capsys, ["fit", "--random", "100000000", "--order", "2"], "fit",
               "this fit (M = 100000000, N = 2, 1 start, multistart) needs about")
    _cli_error(capsys, ["bounds", "--random", "100000000", "--order", "2"], "bounds",
               "the bounds of these 100000000 targets")


def test_d11_d26_simulation_arguments_are_checked_at_the_entry(fitted):
    plants = [PLANT, PLANT]
    for kwargs, match in (({"T": [0.0, math.nan, 2.0]}, "T must hold finite times"),
                          ({"tries": 0}, "tries must be a positive integer"),
                          ({"input": 5}, r"input = 5 is out of range: there are 1 plant inputs"),
                          ({"input": -1}, "input must be a nonnegative integer"),
                          ({"excursion": -1.0}, "excursion must be a positive number")):
        with pytest.raises(InvalidInputError, match=match):
            linear_range(fitted, plants, **kwargs)
    with pytest.raises(InvalidInputError, match="need one controller per task: got 1 for 2"):
        realize(fitted, plants, [PLANT])
    run = dict(impulse=1e-3, warn=False)
    for args, kwargs, match in (
            (([0, 1.7], [1.0], 2.0), {}, r"tasks\[1\] must be an integer, got 1.7"),
            (([0, 1], [1.0], 2.0), {"input": 5}, "input = 5 is out of range"),
            (([0, 1], [1.0], 2.0), {"input": -1}, "input must be a nonnegative integer"),
            (([0, 1], [1.0], 2.0), {"points": 1}, "points must be an integer >= 2"),
            (([0, 1], [1.0], math.nan), {}, "t_end must be a positive number, got nan"),
            (([0, 1], [1.0], 2.0), {"blowup": -1.0}, "blowup must be a positive number"),
            (([0, 1], [3.0], 2.0), {}, "switch_times must be finite, increasing and inside")):
        with pytest.raises(InvalidInputError, match=match):
            simulate_switching(fitted, plants, *args, **run, **kwargs)


def test_d27_fit_with_plants_checks_method_and_max_memory():
    targets = mtcontrol.random_targets(2, 2, seed=0)
    plants = [PLANT, PLANT]
    for kwargs, match in (({"method": "bfgs"}, "method='bfgs' applies to open-loop fits"),
                          ({"max_memory": "garbage"}, "max_memory must be 'auto'"),
                          ({"max_memory": 1}, r"needs about .* more than max_memory \(1 B\)")):
        with pytest.raises(InvalidInputError, match=match):
            mtcontrol.fit(targets, 2, plants=plants, restarts=1, maxiter=2, **kwargs)


def test_d28_entry_points_take_what_they_document(fitted):
    # One (A, B, C) tuple of lists is one target, as for as_targets' other forms.
    r = mtcontrol.fit(PLANT, 1, restarts=1, maxiter=3)
    assert r.M == 1
    init = fitted.to_dict()
    init["W"] = [[math.nan, 0.0], [0.0, 0.0]]
    with pytest.raises(InvalidInputError, match="init 0 has NaN or inf entries"):
        mtcontrol.fit(fitted.targets, 2, restarts=1, maxiter=2,
                      init={k: init[k] for k in ("W", "B", "C", "pre_activation")})
    task = Task("t", np.int64(0), np.int64(2), np.int64(1), set_seed=np.int64(0),
                seed=np.int64(0), restarts=np.int64(1), maxiter=np.int64(2))
    assert type(task.M) is int and task == Task("t", 0, 2, 1, set_seed=0, seed=0, restarts=1,
                                                maxiter=2)
    with pytest.raises(InvalidInputError, match="seed must be a nonnegative integer, got -1"):
        mtcontrol.random_targets(2, seed=-1)
    c = fitted.controller
    with pytest.raises(InvalidInputError, match=r"D must hold gains in \[0, 1\]"):
        evaluate_cost(c.W, c.B, c.C, np.full((2, 2), 2.0), fitted.targets)


def test_d30_demo_memory_error_names_its_own_option_and_leaves_no_folder(tmp_path, capsys):
    out = tmp_path / "demo"
    err = _cli_error(capsys, ["demo", "--order", "1000", "--out", str(out)], "demo",
                     "needs about")
    assert "--max-memory GIB" in err
    assert not out.exists()
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    assert "--max-memory GIB" in capsys.readouterr().out


def test_d31_values_that_overflow_float64_are_refused_without_warnings(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _cli_error(capsys, ["fit", "--random", "3", "--order", "2", "--z-max", "1e308"], "fit",
                   "--z-max must be at most 1e+150 (or inf for no bound), got 1e+308")
        targets = mtcontrol.random_targets(3, 2, seed=0)
        with pytest.raises(InvalidInputError, match=r"weights\[0\] = 1e\+300 must be"):
            mtcontrol.fit(targets, 2, weights=[1e300, 1.0, 1.0], restarts=1, maxiter=2)
        with pytest.raises(InvalidInputError, match="z_max must be at most"):
            mtcontrol.fit(targets, 2, z_max=1e308, restarts=1, maxiter=2)


def test_d32_sweep_entry_points_refuse_what_they_cannot_use(tmp_path):
    with pytest.raises(InvalidInputError, match="run_sweep got no tasks"):
        run_sweep([], tmp_path / "empty")
    assert not (tmp_path / "empty").exists()
    with pytest.raises(InvalidInputError, match="directory must be a path, got NoneType"):
        run_sweep([TASK], None)
    (tmp_path / "file").write_text("x")
    with pytest.raises(InvalidInputError, match="is not a directory"):
        read_rows(tmp_path / "file")
    with pytest.raises(InvalidInputError, match="holds no sweep results"):
        read_rows(tmp_path)


def test_d34_grid_options_of_a_figure_not_run_are_refused(capsys, tmp_path):
    _cli_error(capsys, ["reproduce", "fig3", "--sizes", "3", "--out", str(tmp_path / "a")],
               "reproduce", "--sizes sets the numbers of targets M of fig4 and fig5, and fig3 "
                            "does not run it")
    _cli_error(capsys, ["reproduce", "fig5", "--orders", "2", "--out", str(tmp_path / "b")],
               "reproduce", "--orders sets the controller orders N of fig3")
    assert not (tmp_path / "a").exists()
