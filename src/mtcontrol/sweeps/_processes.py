"""Worker processes that die with their driver, stop when it is interrupted, and are
replaced when one dies; signals that end a command the way Ctrl-C does.

A worker of a ``forkserver`` pool is a child of the fork server, not of the process
that runs the sweep (the driver), so neither ``os.getppid()`` nor a parent-death signal
tells it that the driver is gone.  After a SIGKILL of the driver nothing would stop it:
it would finish its fit, then block on its queue for ever.  :func:`watch_driver`, run
by every worker at its start, ends the worker within :data:`WATCH_INTERVAL` seconds of
the driver's death; the fork server and the resource tracker then exit by themselves
(their pipes from the driver and the workers close).

:func:`run_in_pool` runs the pool.  Workers ignore SIGINT (Ctrl-C reaches the whole
process group; the driver decides), so an interrupted driver stops them itself: at
once, without waiting for their running calls, whose results would be discarded.  A
worker that dies (a ``kill -9``, the out-of-memory killer) breaks a
:class:`~concurrent.futures.ProcessPoolExecutor`; its unfinished calls then run again
in a new pool, at most :data:`POOL_RESTARTS` times, as a Dask scheduler reschedules the
tasks of a lost worker.

:func:`interruptions` makes SIGTERM and SIGHUP end a command like Ctrl-C
(:class:`Interrupted`, a ``KeyboardInterrupt``, so that every ``finally`` runs and the
workers are stopped) and ignores a second signal while that cleanup runs.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
import time
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool

from ..exceptions import TaskError

__all__ = ["WATCH_INTERVAL", "POOL_RESTARTS", "STOP_TIMEOUT", "Interrupted", "driver_alive",
           "watch_driver", "start_worker", "run_in_pool", "interruptions", "signal_name"]


def driver_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:  # a killed driver whose parent has not reaped it yet is a zombie
        with open(f"/proc/{pid}/stat", "rb") as fh:
            return fh.read().rsplit(b")", 1)[1].split()[0] != b"Z"
    except (OSError, IndexError):
        return True


#: Seconds between a worker's checks that its driver is alive.
WATCH_INTERVAL = 0.5

#: How many times :func:`run_in_pool` replaces its workers after one died (Dask's
#: ``allowed-failures`` default) before it gives up.
POOL_RESTARTS = 3

#: Seconds an interrupted pool's workers get to exit after SIGTERM before SIGKILL.
STOP_TIMEOUT = 2.0


def watch_driver(pid: int, interval: float = WATCH_INTERVAL) -> None:
    """A daemon thread that ends this worker once the driver ``pid`` is gone.  A worker
    forks from the fork server, not from the driver, so it cannot use ``os.getppid()``
    or a parent-death signal; after a SIGKILL of the driver no one would otherwise tell
    it to stop (it would finish its fit, then block for ever)."""
    def watch():
        while driver_alive(pid):
            time.sleep(interval)
        os._exit(1)
    threading.Thread(target=watch, name="mtcontrol-driver-watch", daemon=True).start()


def start_worker(pid: int) -> None:
    """Pool initializer: ignore Ctrl-C (the driver stops the workers) and watch the
    driver ``pid`` (:func:`watch_driver`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    watch_driver(pid)


def signal_name(signum: int) -> str:
    """``"SIGKILL"`` for 9."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def _death(processes) -> str:
    """How the pool's dead workers ended, in words."""
    codes = [p.exitcode for p in processes.values() if p.exitcode not in (None, 0)]
    # The pool itself SIGTERMs the others once one died: that one is the cause.
    causes = [c for c in codes if c != -signal.SIGTERM] or codes
    if not causes:
        return "ended"
    code = causes[0]
    return f"was killed by {signal_name(-code)}" if code < 0 else f"exited with code {code}"


def _stop(pool: ProcessPoolExecutor, processes) -> None:
    """Stop the workers now (SIGTERM, SIGKILL after :data:`STOP_TIMEOUT` s), then the
    pool; Ctrl-C is held off meanwhile so that a second one cannot leave them running."""
    shield = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if shield else None
    try:
        for p in processes.values():
            with contextlib.suppress(Exception):
                p.terminate()
        deadline = time.monotonic() + STOP_TIMEOUT
        for p in processes.values():
            with contextlib.suppress(Exception):
                p.join(max(0.0, deadline - time.monotonic()))
                if p.exitcode is None:
                    p.kill()
        pool.shutdown(wait=True, cancel_futures=True)
    finally:
        if shield:
            signal.signal(signal.SIGINT, old)


def run_in_pool(function, items, workers: int, context, *, describe=str,
                warn=None) -> Iterator:
    """Yield ``(item, future)`` for ``function(item)`` over ``items`` as the calls end,
    in ``workers`` processes of the multiprocessing ``context``.

    Each worker runs :func:`start_worker`.  When the generator is closed or an
    exception leaves it (an interrupt, a failed call that the caller raises), the
    workers are stopped at once.  When a worker dies, the calls that had not ended
    run again in a new pool; ``warn(message)`` is told each time.  After
    :data:`POOL_RESTARTS` replacements :class:`~mtcontrol.exceptions.TaskError` is
    raised, naming up to three of the calls left (``describe(item)``).
    """
    pending = list(items)
    restarts = 0
    while pending:
        pool = ProcessPoolExecutor(max_workers=min(workers, len(pending)), mp_context=context,
                                   initializer=start_worker, initargs=(os.getpid(),))
        processes, finished = {}, False
        try:
            futures = {pool.submit(function, item): index for index, item in enumerate(pending)}
            processes = dict(pool._processes or {})  # all started at the first submit
            done = set()
            try:
                for future in as_completed(futures):
                    if isinstance(future.exception(), BrokenProcessPool):
                        raise future.exception()
                    done.add(futures[future])
                    yield pending[futures[future]], future
            except BrokenProcessPool:
                # Calls that ended before the break still count.
                for future, index in futures.items():
                    if index not in done and future.done() and future.exception() is None:
                        done.add(index)
                        yield pending[index], future
                restarts += 1
                left = [item for i, item in enumerate(pending) if i not in done]
                how = _death(processes)
                if restarts > POOL_RESTARTS:
                    names = "; ".join(describe(item) for item in left[:3])
                    raise TaskError(
                        f"a worker process {how}, for the {POOL_RESTARTS + 1}th time "
                        f"({len(left)} fits left, such as {names}); perhaps a fit needs more "
                        "memory than the machine has (use fewer --workers); fits finished "
                        "so far are saved; run the same command again to resume") from None
                if warn is not None:
                    warn(f"a worker process {how}; running the {len(left)} unfinished fits "
                         f"again in new workers (replacement {restarts} of {POOL_RESTARTS})")
                pending = left
                continue
            finished = True
            pending = []
        finally:
            if finished:
                pool.shutdown(wait=True)
            else:
                _stop(pool, processes)


class Interrupted(KeyboardInterrupt):
    """A signal that ends a command the way Ctrl-C does; ``signum`` says which."""

    def __init__(self, signum: int):
        super().__init__(signal_name(signum))
        self.signum = signum


#: The signals :func:`interruptions` handles.
SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                if hasattr(signal, name))


@contextlib.contextmanager
def interruptions(*, exiting: bool = False):
    """While active (in the main thread; elsewhere it does nothing): SIGINT, SIGTERM and
    SIGHUP raise :class:`Interrupted`; once one did, further ones are ignored, so a
    second Ctrl-C cannot cut the cleanup short.  A signal ignored when this starts (``nohup``, a
    background job's SIGINT) stays ignored.  With ``exiting`` (a program about to exit)
    they stay ignored after an interruption, through the interpreter's own exit.
    Yields the list of signals received."""
    received = []

    def handler(signum, frame):
        if not received:
            received.append(signum)
            raise Interrupted(signum)
        received.append(signum)

    old = {}
    if threading.current_thread() is threading.main_thread():  # elsewhere: no handlers
        for signum in SIGNALS:
            if signal.getsignal(signum) is not signal.SIG_IGN:
                old[signum] = signal.signal(signum, handler)
    try:
        yield received
    finally:
        for signum, previous in old.items():
            signal.signal(signum, signal.SIG_IGN if exiting and received else previous)
