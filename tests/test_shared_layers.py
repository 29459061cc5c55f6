"""The shared layers: strict JSON and atomic writes (_serialize), argument checks
(_validation), and the results' files built on them."""

import json
import math
import os

import numpy as np
import pytest

from mtcontrol import fit, random_targets
from mtcontrol._serialize import as_float, atomic_write_text, dumps, jsonable
from mtcontrol._validation import check_positive_float, check_positive_int, check_seed
from mtcontrol.exceptions import InvalidInputError
from mtcontrol.fitting.results import FitResult


def strict_loads(text):
    """json.loads that refuses the non-standard tokens Infinity, -Infinity and NaN."""
    def refuse(token):
        raise AssertionError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=refuse)


# -- strict JSON -------------------------------------------------------------------

def test_non_finite_numbers_become_strings_and_come_back():
    data = {"a": math.inf, "b": [-math.inf, np.float64("nan"), 1.5],
            "c": np.array([np.inf, 2.0]), "d": np.float32(-np.inf), 3: np.int64(7)}
    out = jsonable(data)
    assert out == {"a": "inf", "b": ["-inf", "nan", 1.5], "c": ["inf", 2.0], "d": "-inf",
                   "3": 7}
    text = dumps(data)
    assert "Infinity" not in text and "NaN" not in text
    back = strict_loads(text)
    assert as_float(back["a"], "a") == math.inf
    assert as_float(back["b"][0], "b") == -math.inf
    assert math.isnan(as_float(back["b"][1], "b"))
    assert as_float(back["b"][2], "b") == 1.5 and as_float(back["3"], "3") == 7.0


@pytest.mark.parametrize("value", ["Infinity", "infinity", None, True, [1.0], "1.0"])
def test_as_float_refuses_anything_but_numbers_and_the_three_strings(value):
    with pytest.raises(InvalidInputError, match="cost must be a number"):
        as_float(value, "cost")


# -- atomic writes -------------------------------------------------------------------

def test_atomic_write_creates_parents_and_leaves_no_temporary_file(tmp_path):
    path = atomic_write_text(tmp_path / "a" / "b.json", "one")
    assert path.read_text() == "one"
    atomic_write_text(path, "two")                      # replaces an existing file
    assert path.read_text() == "two"
    assert os.listdir(path.parent) == ["b.json"]


def test_atomic_write_goes_through_a_symlink_to_its_target(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    atomic_write_text(link, "new")
    assert link.is_symlink() and os.readlink(link) == str(target)   # the link survives
    assert target.read_text() == "new"
    assert sorted(os.listdir(tmp_path)) == ["link.json", "real.json"]


def test_atomic_write_refuses_a_directory_and_a_fifo(tmp_path):
    (tmp_path / "dir").mkdir()
    with pytest.raises(InvalidInputError, match="not a regular file"):
        atomic_write_text(tmp_path / "dir", "x")
    os.mkfifo(tmp_path / "fifo")
    with pytest.raises(InvalidInputError, match="not a regular file"):
        atomic_write_text(tmp_path / "fifo", "x")        # must not block opening it
    assert sorted(os.listdir(tmp_path)) == ["dir", "fifo"]
    assert os.listdir(tmp_path / "dir") == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "r.json"
    path.write_text("old")
    with pytest.raises(TypeError):
        atomic_write_text(path, 12345)                   # fails while writing
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["r.json"]

    def no_rename(src, dst):
        raise OSError("simulated failure of the rename")
    monkeypatch.setattr(os, "replace", no_rename)
    with pytest.raises(OSError, match="simulated"):
        atomic_write_text(path, "new")                   # fails at the last step
    assert path.read_text() == "old" and os.listdir(tmp_path) == ["r.json"]


# -- argument checks ----------------------------------------------------------------

@pytest.mark.parametrize("value", [None, "abc", "3", [3], True])
def test_a_wrong_type_is_a_type_error(value):
    with pytest.raises(TypeError, match="restarts must be an integer"):
        check_positive_int("restarts", value)


@pytest.mark.parametrize("value", [0, -1, 2.5, math.nan, math.inf, -math.inf])
def test_a_wrong_value_is_a_value_error(value):
    with pytest.raises(ValueError, match="restarts must be") as exc:
        check_positive_int("restarts", value)
    assert isinstance(exc.value, InvalidInputError)


def test_integral_floats_are_accepted_as_ints():
    for value in (3.0, np.float64(3.0), np.int64(3), 3):
        out = check_positive_int("restarts", value)
        assert out == 3 and type(out) is int
    assert check_seed("seed", 0) == 0 and check_seed("seed", 0.0) == 0
    with pytest.raises(ValueError, match="nonnegative"):
        check_seed("seed", -1)


def test_positive_floats():
    assert check_positive_float("z_max", 2) == 2.0
    assert check_positive_float("z_max", math.inf, allow_inf=True) == math.inf
    for bad in (0, -1.0, math.nan, math.inf):
        with pytest.raises(InvalidInputError, match="z_max must be a positive number"):
            check_positive_float("z_max", bad)
    for bad in (None, "abc", False):
        with pytest.raises(TypeError):
            check_positive_float("z_max", bad)


# -- the results' files --------------------------------------------------------------

def test_a_fit_result_with_infinite_cost_saves_strict_json_and_is_refused_on_load(tmp_path):
    result = fit(random_targets(2, seed=0), 1, seed=0, restarts=1, maxiter=3)
    result.cost = math.inf
    result.task_costs = np.array([math.inf, 1.0])
    result.info["restart_costs"] = [math.inf, math.nan]
    path = result.save(tmp_path / "r.json")
    text = path.read_text()
    data = strict_loads(text)                            # RFC 8259 JSON: no Infinity/NaN
    assert data["cost"] == "inf" and data["task_costs"] == ["inf", 1.0]
    # A fit's cost is finite, so the loader (which recomputes it) refuses this file ...
    with pytest.raises(ValueError, match="field 'task_costs' must be a finite number, got inf"):
        FitResult.load(path)
    # ... and reads back a genuine one whose diagnostics hold non-finite numbers.
    genuine = fit(random_targets(2, seed=0), 1, seed=0, restarts=1, maxiter=3)
    genuine.info["restart_costs"] = [math.inf, math.nan]
    back = FitResult.load(genuine.save(tmp_path / "g.json"))
    assert back.cost == genuine.cost
    np.testing.assert_array_equal(back.controller.W, genuine.controller.W)
    assert back.info["restart_costs"] == ["inf", "nan"]  # info is kept as written


def test_atomic_write_keeps_an_existing_files_mode_and_gives_a_new_one_the_umask(tmp_path):
    old = tmp_path / "old.json"
    old.write_text("x")
    old.chmod(0o600)
    atomic_write_text(old, "y")
    assert old.stat().st_mode & 0o777 == 0o600           # not mkstemp's 0o600 by accident:
    old.chmod(0o640)                                     # a second mode must survive too
    atomic_write_text(old, "z")
    assert old.stat().st_mode & 0o777 == 0o640
    umask = os.umask(0o022)
    try:
        new = atomic_write_text(tmp_path / "new.json", "x")
    finally:
        os.umask(umask)
    assert new.stat().st_mode & 0o777 == 0o644           # like open(): 0o666 & ~umask
