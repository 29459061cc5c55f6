"""Resumable parallel sweeps: tasks and executors.

Resumable parallel sweeps of fits: tasks, a crash-safe result store, and executors.

A sweep is a list of :class:`Task` objects, one fit each (a set of random targets, a
number of targets ``M``, a controller order ``N``, a method and a seed).
:func:`run_sweep` runs the tasks that its output directory does not hold yet and
appends one row per finished fit to ``results.jsonl`` there.

Rows
    A row (:meth:`Task.run`) holds the task's fields, the fitted ``cost``, the per-task
    ``task_costs``, the trivial cost ``sum_i ||Sigma_i^D||^2`` (what ``C = 0``
    achieves), the Theorem 3 ``bound``, ``success``, ``nit`` and the wall time
    ``seconds``.  Everything but ``seconds`` is a function of the task alone: it does
    not depend on the backend, the number of workers or the order of completion.

Store (:class:`ResultStore`)
    Each row is one JSON line written with a single ``write`` and ``fsync``'d, by the
    driver process only (workers return rows; they never touch the files, so a Dask
    cluster needs no shared file system).  A line counts only if it is complete: it
    ends with a newline, parses, and has every row field.  An incomplete *last* line is
    what a kill leaves behind; it is cut off (with a warning) and its task is run
    again.  An unreadable line anywhere else is not a kill's doing, so it is an error,
    never silently skipped (:mod:`mtcontrol.sweeps.store`).  A lock file keeps two sweeps
    from writing one directory.  When a sweep completes, ``results.jsonl`` is
    rewritten in canonical order (sorted by the task fields) and ``results.csv`` is
    written next to it, so a sweep that was killed and resumed ends with the same
    files as one that was not (but for ``seconds``).

Backends
    ``workers=0``: in this process, serially.  ``workers=K >= 1``: a local
    :class:`concurrent.futures.ProcessPoolExecutor` of ``K`` processes (``forkserver``
    start, so threads of the parent are not forked; one BLAS thread per worker, see
    :data:`WORKER_ENVIRONMENT`); each worker watches the driver and exits within a
    second of its death, even after a SIGKILL (:mod:`mtcontrol.sweeps._processes`), and the
    fork server and resource tracker follow.  An interrupted sweep (Ctrl-C, SIGTERM)
    stops its workers at once; a worker that dies is replaced and its unfinished fits
    run again, up to 3 times.  As with any ``multiprocessing`` code, a script that
    calls :func:`run_sweep` with several workers needs an
    ``if __name__ == "__main__":`` guard.  ``scheduler="tcp://HOST:PORT"``
    (or a ``distributed.Client``): an existing Dask cluster, through
    ``dask.distributed`` (the optional extra ``mtcontrol[dask]``); its workers must be
    able to import ``mtcontrol``.  An unreachable scheduler, a cluster without workers
    and a lost scheduler end the sweep within ``timeout`` s (:mod:`mtcontrol.sweeps._dask`).

When nothing ran (an unreachable cluster, a failed first fit) the store removes the
empty files it created.

Rows are keyed by the task fields, not by the code version: after changing the fit,
use a fresh directory.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import multiprocessing.forkserver
import operator
import os
import sys
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path

from .._progress import show_progress
from .._serialize import check_output_dir
from .._validation import check_integer
from ..exceptions import ClusterError, InvalidInputError, TaskError
from ._dask import DASK_TIMEOUT, cluster, wait_for_results
from ._processes import run_in_pool
from .store import (
    JSONL_NAME,
    STORE_FILES,
    ResultStore,
    read_store,
    row_key,
    scan_rows,
    sort_key,
)

__all__ = ["run_sweep", "run_task", "read_rows", "default_workers"]


#: What a sweep needs of a task besides its ``key`` (the tuple of its
#: :data:`TASK_FIELDS`): :class:`mtcontrol.paper.experiments.Task` has them.
TASK_METHODS = ("run", "describe", "expected_cost")


def run_task(task) -> dict:
    """Module-level entry point for the workers: ``task.run()``."""
    return task.run()


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


# ---------------------------------------------------------------------------------------
# Executors: each yields rows as the tasks finish.
# ---------------------------------------------------------------------------------------

def _run_serial(tasks) -> Iterator[dict]:
    for task in tasks:
        yield _checked(task, task.run)


def _checked(task, call, *args):
    try:
        return call(*args)
    except ClusterError:
        raise
    except Exception as exc:
        raise TaskError(f"task {task.describe()} failed: {exc}") from exc


#: Set (where unset) in the fork server the workers fork from: the parallelism is
#: across fits, so one BLAS thread per worker (as Dask's nanny does for its workers).
WORKER_ENVIRONMENT = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                      "MKL_NUM_THREADS": "1"}


@contextlib.contextmanager
def _environment(values):
    added = [k for k in values if k not in os.environ]
    os.environ.update({k: values[k] for k in added})
    try:
        yield
    finally:
        for k in added:
            os.environ.pop(k, None)


def _run_processes(tasks, workers) -> Iterator[dict]:
    context = multiprocessing.get_context("forkserver")
    # The fork server imports the package once (with single-threaded BLAS); each worker
    # then forks from it, ready to fit.  It stays up for later sweeps of this process.
    context.set_forkserver_preload(["mtcontrol.sweeps.runner"])
    with _environment(WORKER_ENVIRONMENT):
        multiprocessing.forkserver.ensure_running()
    for task, future in run_in_pool(run_task, tasks, workers, context,
                                    describe=operator.methodcaller("describe"),
                                    warn=_warn_worker_died):
        yield _checked(task, future.result)


def _warn_worker_died(message):
    warnings.warn(message, RuntimeWarning, stacklevel=2)


def _run_dask(tasks, client, timeout) -> Iterator[dict]:
    calls = [(task, (run_task, task)) for task in tasks]
    for task, future in wait_for_results(client, calls, timeout=timeout):
        yield _checked(task, future.result)


def _executor(tasks, workers, client, timeout):
    if client is not None:
        return _run_dask(tasks, client, timeout)
    if workers == 0:
        return _run_serial(tasks)
    return _run_processes(tasks, min(workers, len(tasks)))


class _Progress:
    """A tqdm bar over the whole sweep, weighted by :meth:`Task.expected_cost` so that
    its ETA accounts for long and short fits; the count of fits is in its postfix."""

    def __init__(self, tasks, pending, enabled):
        from tqdm.auto import tqdm
        self.total, self.done = len(tasks), len(tasks) - len(pending)
        weight = sum(t.expected_cost() for t in tasks)
        left = sum(t.expected_cost() for t in pending)
        self.bar = tqdm(total=weight, initial=weight - left, desc="sweep", smoothing=0.1,
                        bar_format="{desc} {percentage:3.0f}%|{bar}| "
                                   "[{elapsed}<{remaining}{postfix}]",
                        dynamic_ncols=True, disable=not show_progress(enabled),
                        file=sys.stderr, postfix=f"{self.done}/{self.total} fits")

    def update(self, task, row):
        self.done += 1
        self.bar.set_postfix_str(f"{self.done}/{self.total} fits, last: {task.experiment} "
                                 f"set {task.set_index} M={task.M} N={task.N} "
                                 f"J={row['cost']:.3g}", refresh=False)
        self.bar.update(task.expected_cost())

    def close(self):
        self.bar.close()


def run_sweep(tasks: Sequence, directory, *, workers: int | None = None,
              scheduler=None, progress: bool | None = False,
              timeout: float = DASK_TIMEOUT) -> list[dict]:
    """Run the tasks that ``directory`` does not hold yet; return every task's row.

    Parameters
    ----------
    tasks : sequence of Task
        Distinct tasks.
    directory : path
        Where ``results.jsonl`` and ``results.csv`` live (see the module docstring).
        Rows already there for these tasks are reused, rows for other tasks are kept.
    workers : int, optional
        Local worker processes (default: all cores).  0 runs the fits in this process,
        one after the other (with this process's BLAS threads, which can be much slower
        on a loaded machine than one BLAS thread per worker).
    scheduler : str or distributed.Client, optional
        Address of a running Dask scheduler (``"tcp://HOST:PORT"``) or a client; the
        tasks then run on that cluster and ``workers`` must not be given.
    progress : bool or None
        Show a tqdm bar with an ETA over the whole sweep (``None``: only on a terminal).
    timeout : float
        With ``scheduler``: seconds to wait for the scheduler to answer, and for a
        worker while the cluster has none, before a
        :class:`~mtcontrol.exceptions.ClusterError`.

    Raises
    ------
    TaskError
        If a fit fails (rows finished before it are kept).
    ClusterError
        If the scheduler cannot be reached, has no worker or is lost; when it cannot
        be reached, nothing is written to ``directory``.

    Returns
    -------
    list of dict
        One row per task, in the order of ``tasks``.
    """
    tasks = list(tasks)
    if not tasks:
        raise InvalidInputError("run_sweep got no tasks: give at least one Task")
    if not isinstance(directory, (str, os.PathLike)):
        raise InvalidInputError(f"directory must be a path, got {type(directory).__name__}")
    check_output_dir(directory, "directory", files=STORE_FILES)
    for i, task in enumerate(tasks):
        if not all(callable(getattr(task, a, None)) for a in TASK_METHODS) or not hasattr(
                task, "key"):
            raise InvalidInputError(f"tasks[{i}] is not a sweep task such as "
                                    f"mtcontrol.paper.experiments.Task (got "
                                    f"{type(task).__name__})")
    seen = {}
    for i, task in enumerate(tasks):
        if task.key in seen:
            raise InvalidInputError(
                f"tasks[{i}] repeats tasks[{seen[task.key]}] ({task.describe()})")
        seen[task.key] = i
    if scheduler is not None and workers is not None:
        raise InvalidInputError(
            "give either workers (local processes) or scheduler (Dask), not both")
    if workers is None:
        workers = default_workers()
    check_integer("workers", workers, 0, "run_sweep")
    if scheduler is None:
        return _sweep(tasks, directory, workers, None, timeout, progress)
    # Connected before the store is opened: an unreachable cluster leaves nothing behind.
    with cluster(scheduler, timeout) as client:
        return _sweep(tasks, directory, workers, client, timeout, progress)


def _sweep(tasks, directory, workers, client, timeout, progress):
    with ResultStore(directory) as store:
        # Largest first: with K workers the sweep then ends on short fits, not long ones.
        pending = sorted((t for t in tasks if t.key not in store.rows),
                         key=lambda t: -t.expected_cost())
        by_key = {t.key: t for t in pending}
        bar = _Progress(tasks, pending, progress)
        try:
            if pending:
                with contextlib.closing(_executor(pending, workers, client,
                                                  timeout)) as results:
                    for row in results:
                        store.append(row)
                        bar.update(by_key[row_key(row)], row)
        finally:
            bar.close()
        store.finalize()
        return [store.rows[t.key] for t in tasks]


def read_rows(directory) -> list[dict]:
    """The complete rows of a sweep directory, in canonical order.

    Read-only: it takes no lock and leaves an incomplete last line (an interrupted
    sweep's) in place, skipping it; a bad line before the last raises ``ValueError``,
    and so does a ``directory`` that is not one or holds no ``results.jsonl``.
    """
    if not isinstance(directory, (str, os.PathLike)):
        raise InvalidInputError(f"directory must be a path, got {type(directory).__name__}")
    if not Path(directory).is_dir():
        what = "does not exist" if not os.path.lexists(directory) else "is not a directory"
        raise InvalidInputError(f"{directory} {what}: give the directory of a sweep")
    path = Path(directory) / JSONL_NAME
    if not os.path.lexists(path):
        raise InvalidInputError(f"{directory} holds no sweep results (no {JSONL_NAME})")
    rows, _, _ = scan_rows(read_store(path), path)
    return sorted(rows, key=sort_key)
