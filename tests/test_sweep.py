"""The sweep: deterministic rows on every backend, the crash-safe store, kill and resume."""

import json
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mtcontrol import fit
from mtcontrol._defaults import DEFAULT_METHOD
from mtcontrol.bounds.upper import upper_bound
from mtcontrol.model.targets import as_targets, h2_norm_squared, random_targets
from mtcontrol.paper.experiments import Task, figure_tasks
from mtcontrol.sweeps.runner import read_rows, run_sweep
from mtcontrol.sweeps.store import ROW_FIELDS, ResultStore, row_key, rows_equal


def small_tasks(bound=True):
    # Cheap fits (few restarts and iterations): the sweep, not the fit, is under test.
    return [Task("tiny", s, M, N, set_seed=100 + s, seed=7 * s + N, restarts=2, maxiter=40,
                 bound=bound)
            for s in range(2) for M in (2, 3) for N in (1, 2)]


def strip(rows):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in rows]


@pytest.fixture(scope="module")
def serial_rows(tmp_path_factory):
    return run_sweep(small_tasks(), tmp_path_factory.mktemp("serial"), workers=0)


def test_a_row_is_the_fit_of_its_task(serial_rows):
    task, row = small_tasks()[3], serial_rows[3]
    targets = as_targets(random_targets(task.M, seed=task.set_seed))
    result = fit(targets, task.N, seed=task.seed, restarts=2, maxiter=40)
    assert row["cost"] == result.cost
    assert row["task_costs"] == list(result.task_costs)
    assert math.isclose(sum(row["task_costs"]), row["cost"], rel_tol=1e-12)
    assert row["trivial_cost"] == pytest.approx(sum(h2_norm_squared(t) for t in targets))
    assert (row["M"], row["N"], row["seed"], row["set_seed"]) == (task.M, task.N, task.seed,
                                                                  task.set_seed)
    assert set(row) == set(ROW_FIELDS)
    assert row["seconds"] > 0
    assert row["bound"] == upper_bound(targets, task.N).value


@pytest.mark.parametrize("workers", [1, 2])
def test_local_worker_processes_give_the_same_rows(serial_rows, tmp_path, workers):
    rows = run_sweep(small_tasks(), tmp_path, workers=workers)
    assert strip(rows) == strip(serial_rows)
    assert all(rows_equal(a, b) for a, b in zip(rows, serial_rows))


@pytest.mark.slow
def test_a_dask_cluster_gives_the_same_rows(serial_rows, tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        rows = run_sweep(small_tasks(), tmp_path, scheduler=cluster.scheduler_address)
        # Also through a Client object, reusing the finished rows.
        with distributed.Client(cluster) as client:
            again = run_sweep(small_tasks(), tmp_path, scheduler=client)
    assert strip(rows) == strip(serial_rows)
    assert again == rows


def test_finished_sweep_files_are_canonical_and_consistent(serial_rows, tmp_path):
    # Reversed task order: the rows come back in task order, the files in canonical order.
    tasks = small_tasks()[::-1]
    rows = run_sweep(tasks, tmp_path, workers=0)
    assert strip(rows) == strip(serial_rows[::-1])
    on_disk = [json.loads(line) for line in (tmp_path / "results.jsonl").read_text().splitlines()]
    assert strip(on_disk) == strip(serial_rows)
    assert read_rows(tmp_path) == on_disk
    csv_lines = (tmp_path / "results.csv").read_text().splitlines()
    assert csv_lines[0].split(",") == list(ROW_FIELDS)
    assert len(csv_lines) == 1 + len(tasks)


def test_a_rerun_reuses_every_row_without_fitting(serial_rows, tmp_path, monkeypatch):
    run_sweep(small_tasks(), tmp_path, workers=0)
    before = (tmp_path / "results.jsonl").read_bytes()

    def no_fit(self):
        raise AssertionError("a finished task was run again")
    monkeypatch.setattr(Task, "run", no_fit)
    rows = run_sweep(small_tasks(), tmp_path, workers=0)
    assert strip(rows) == strip(serial_rows)
    assert (tmp_path / "results.jsonl").read_bytes() == before


def test_rows_of_other_tasks_are_kept(serial_rows, tmp_path):
    tasks = small_tasks()
    run_sweep(tasks[:3], tmp_path, workers=0)
    rows = run_sweep(tasks[3:], tmp_path, workers=0)
    assert len(rows) == len(tasks) - 3
    assert strip(read_rows(tmp_path)) == strip(serial_rows)


@pytest.mark.parametrize("cut", ["half", "no-newline", "garbage"])
def test_a_corrupt_last_line_is_detected_and_redone(serial_rows, tmp_path, cut):
    run_sweep(small_tasks(), tmp_path, workers=0)
    path = tmp_path / "results.jsonl"
    lines = path.read_bytes().splitlines(keepends=True)
    last = lines[-1]
    tail = {"half": last[: len(last) // 2], "no-newline": last[:-1],
            "garbage": b"\x00" * 17 + b"\n"}[cut]
    path.write_bytes(b"".join(lines[:-1]) + tail)
    with pytest.warns(RuntimeWarning, match="interrupted sweep"):
        with ResultStore(tmp_path) as store:
            assert len(store.rows) == len(lines) - 1
            assert store.repaired == len(tail)
    # The cut is durable: the file now ends at the last complete row.
    assert path.read_bytes() == b"".join(lines[:-1])
    rows = run_sweep(small_tasks(), tmp_path, workers=0)
    assert strip(rows) == strip(serial_rows)
    assert len(path.read_bytes().splitlines()) == len(lines)


def test_a_corrupt_line_in_the_middle_is_an_error(tmp_path):
    run_sweep(small_tasks()[:3], tmp_path, workers=0)
    path = tmp_path / "results.jsonl"
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(lines[0] + b'{"cost": 1\n' + b"".join(lines[1:]))
    with pytest.raises(ValueError, match="line 2: not a complete result row"):
        run_sweep(small_tasks()[:3], tmp_path, workers=0)


def test_conflicting_duplicate_rows_are_an_error(tmp_path):
    rows = run_sweep(small_tasks()[:1], tmp_path, workers=0)
    path = tmp_path / "results.jsonl"
    changed = dict(rows[0], nit=rows[0]["nit"] + 1)
    with open(path, "a") as fh:
        fh.write(json.dumps(changed) + "\n")
    with pytest.raises(ValueError, match="two different rows for the same task"):
        with ResultStore(tmp_path):
            pass


def test_a_directory_in_use_is_refused(tmp_path):
    with ResultStore(tmp_path):
        with pytest.raises(ValueError, match="in use by another running sweep"):
            with ResultStore(tmp_path):
                pass
    with ResultStore(tmp_path):  # released on exit
        pass


def fake_row(i, cost):
    task = Task("fake", i % 3, 1 + i // 3, 1, set_seed=i, seed=i, bound=False)
    row = {f: getattr(task, f) for f in ROW_FIELDS if hasattr(task, f) and f != "bound"}
    # A valid row: one error per target, summing to the cost.
    row.update(cost=cost, bound=None, trivial_cost=1.0,
               task_costs=[cost / task.M] * task.M, success=True, nit=1, seconds=0.0)
    return row


@settings(max_examples=25, deadline=None)
@given(st.permutations(range(9)),
       st.lists(st.floats(min_value=1e-300, max_value=1e300), min_size=9, max_size=9))
def test_the_final_file_does_not_depend_on_completion_order(tmp_path_factory, order, costs):
    # Rows appended in any order end as the same bytes, and every float survives exactly.
    a, b = tmp_path_factory.mktemp("a"), tmp_path_factory.mktemp("b")
    for directory, sequence in ((a, range(9)), (b, order)):
        with ResultStore(directory) as store:
            for i in sequence:
                store.append(fake_row(i, costs[i]))
            store.finalize()
    assert (a / "results.jsonl").read_bytes() == (b / "results.jsonl").read_bytes()
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    with ResultStore(b) as store:
        assert sorted(r["cost"] for r in store.rows.values()) == sorted(costs)


def test_bad_arguments_are_refused_before_any_work(tmp_path):
    task = small_tasks()[0]
    with pytest.raises(ValueError, match=r"tasks\[1\] repeats tasks\[0\]"):
        run_sweep([task, task], tmp_path)
    with pytest.raises(ValueError, match=r"tasks\[0\] is not a sweep task"):
        run_sweep([("fig3", 0)], tmp_path)
    with pytest.raises(ValueError, match="workers must be an integer >= 0"):
        run_sweep([task], tmp_path, workers=-1)
    with pytest.raises(ValueError, match="not both"):
        run_sweep([task], tmp_path, workers=2, scheduler="tcp://127.0.0.1:1")
    assert not (tmp_path / "results.jsonl").exists()
    with pytest.raises(ValueError, match="N must be an integer >= 1"):
        Task("x", 0, 2, 0, set_seed=1, seed=1)
    with pytest.raises(ValueError, match="method must be one of"):
        Task("x", 0, 2, 1, set_seed=1, seed=1, method="adam")
    with pytest.raises(ValueError, match="restarts must be an integer >= 1"):
        Task("x", 0, 2, 1, set_seed=1, seed=1, restarts=0)


def test_the_largest_tasks_run_first(tmp_path, monkeypatch):
    order = []
    real = Task.run

    def run(self):
        order.append(self.expected_cost())
        return real(self)
    monkeypatch.setattr(Task, "run", run)
    tasks = small_tasks()
    run_sweep(tasks, tmp_path, workers=0)
    assert order == sorted(order, reverse=True) and len(order) == len(tasks)
    assert len(set(order)) > 1


def test_a_failing_task_names_itself_and_keeps_the_rows_before_it(tmp_path, monkeypatch):
    tasks = small_tasks()[:3]  # set 0: (M, N) = (2, 1), (2, 2), (3, 1)
    real = Task.run

    def run(self):
        if (self.M, self.N) == (2, 1):  # the smallest, so it runs last
            raise np.linalg.LinAlgError("boom")
        return real(self)
    monkeypatch.setattr(Task, "run", run)
    message = f"task tiny set 0 M=2 N=1 {DEFAULT_METHOD} failed: boom"
    with pytest.raises(RuntimeError, match=message):
        run_sweep(tasks, tmp_path, workers=0)
    assert sorted((r["M"], r["N"]) for r in read_rows(tmp_path)) == [(2, 2), (3, 1)]


# ---------------------------------------------------------------------------------------
# Kill and resume through the command line
# ---------------------------------------------------------------------------------------

CLI_ARGS = ["reproduce", "fig3", "--sets", "3", "--orders", "1", "2", "3",
            "--restarts", "2", "--maxiter", "150", "--no-progress", "--no-plots"]
CLI_TASKS = dict(sets=3, orders=[1, 2, 3], restarts=2, maxiter=150, bound=True)


def cli(out, *extra):
    args = CLI_ARGS + ["--out", str(out), *extra]
    return [sys.executable, "-m", "mtcontrol", *args]


@pytest.mark.slow
def test_a_sweep_killed_midway_resumes_to_the_rows_of_a_clean_run(tmp_path):
    tasks = figure_tasks(["fig3"], **CLI_TASKS)
    run_sweep(tasks, tmp_path / "clean", workers=0)
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONWARNINGS="ignore")
    proc = subprocess.Popen(cli(out, "--workers", "0"), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env=env)
    path = out / "results.jsonl"
    try:
        deadline = time.monotonic() + 120
        while not (path.exists() and path.read_bytes().count(b"\n") >= 2):
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
        assert proc.wait() == -signal.SIGKILL
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    partial = path.read_bytes().count(b"\n")
    assert 2 <= partial < len(tasks)
    done = subprocess.run(cli(out, "--workers", "2"), capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
    assert "Fig. 3" in done.stdout and "paper median" in done.stdout
    resumed = read_rows(out)
    assert len(resumed) == len(tasks)
    assert len({row_key(r) for r in resumed}) == len(tasks)
    assert strip(resumed) == strip(read_rows(tmp_path / "clean")) != []
    # The CSV, but for the wall times, is the clean run's too.
    assert csv_without_seconds(out) == csv_without_seconds(tmp_path / "clean")


def csv_without_seconds(directory):
    import csv
    with open(directory / "results.csv", newline="") as fh:
        table = list(csv.reader(fh))
    drop = table[0].index("seconds")
    return [row[:drop] + row[drop + 1:] for row in table]
