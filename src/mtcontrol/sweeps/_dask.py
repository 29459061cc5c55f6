"""The Dask backend of the sweeps: connecting to a scheduler, and waiting for results
with every way a cluster can fail turned into one :class:`~mtcontrol.exceptions.ClusterError`.

``distributed`` is imported only when a cluster is used (it is an optional extra).
Three faults are told apart, each within about ``timeout`` seconds: the scheduler does
not answer (a wrong address, nothing listening), the cluster has no worker (none was
started, or every one died), and the connection to the scheduler is lost mid-sweep.
"""

from __future__ import annotations

import contextlib
import logging
import math
import re
import time

from ..exceptions import ClusterError, InvalidInputError, MissingDependencyError

__all__ = ["DASK_TIMEOUT", "check_address", "connect", "cluster", "wait_for_results",
           "check_workers"]

#: Seconds to wait for a scheduler to answer, and for a worker to appear when the
#: cluster has none, before giving up.
DASK_TIMEOUT = 10.0

_ADDRESS = re.compile(r"^(?:(?P<scheme>[a-z][a-z0-9+.-]*)://)?"
                      r"(?P<host>\[[0-9a-fA-F:.]+\]|[^:/\[\]]+)(?::(?P<port>[^:/]*))?/?$")


def check_address(address) -> str:
    """``address`` (``[tcp://]HOST[:PORT]``) if its form and port are valid.

    Only ``tcp://`` is taken: ``tls://`` needs credentials that an address cannot
    carry, ``inproc://`` reaches only a scheduler in this process, and ``http://``
    and the like are not Dask protocols (connect with a ``distributed.Client`` of
    your own for those).
    """
    if not isinstance(address, str) or not address.strip():
        raise InvalidInputError(f"scheduler address must be a string such as "
                                f"tcp://HOST:8786, got {address!r}")
    match = _ADDRESS.match(address.strip())
    if match is None:
        raise InvalidInputError(f"scheduler address {address!r} is not of the form "
                                "tcp://HOST:PORT")
    if match["scheme"] not in (None, "tcp"):
        raise InvalidInputError(
            f"scheduler address {address!r}: the protocol {match['scheme']}:// is not "
            "supported; give tcp://HOST:PORT (for tls:// or others pass a "
            "distributed.Client)")
    port = match["port"]
    if port is not None and (not port.isdigit() or not 1 <= int(port) <= 65535):
        raise InvalidInputError(f"scheduler address {address!r}: port must be an integer "
                                f"in 1..65535, got {port!r}")
    return address.strip()


def _distributed():
    try:
        import distributed
    except ImportError as exc:
        raise MissingDependencyError("a Dask scheduler needs dask.distributed: "
                                     "pip install 'mtcontrol[dask]'") from exc
    return distributed


def connect(scheduler, timeout: float = DASK_TIMEOUT):
    """``(client, own)``: a ``distributed.Client`` for ``scheduler`` (an address or a
    client) and whether this call created it (and so must close it)."""
    distributed = _distributed()
    if isinstance(scheduler, distributed.Client):
        return scheduler, False
    address = check_address(scheduler)
    if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
        raise InvalidInputError(f"timeout must be a positive number of seconds, got {timeout!r}")
    try:
        client = distributed.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, TypeError, ValueError) as exc:
        raise ClusterError(f"cannot reach the Dask scheduler at {address} within "
                           f"{timeout:g} s ({' '.join(str(exc).split()) or type(exc).__name__})"
                           ) from None
    return client, True


@contextlib.contextmanager
def cluster(scheduler, timeout: float = DASK_TIMEOUT):
    """A connected client for ``scheduler`` (see :func:`connect`), closed on exit if it
    was created here.  While it is open, ``distributed``'s own log messages (tracebacks
    of its reconnection attempts) are silenced: its faults reach the caller as one
    :class:`ClusterError`."""
    _distributed()  # its loggers exist (with their configured levels) once imported
    loggers = [logging.getLogger(name) for name in list(logging.root.manager.loggerDict)
               if name == "distributed" or name.startswith("distributed.")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        client, own = connect(scheduler, timeout)
        try:
            yield client
        finally:
            if own:
                with contextlib.suppress(Exception):
                    client.close(timeout=2)
    finally:
        for logger, level in zip(loggers, levels):
            logger.setLevel(level)


def _workers(client) -> int:
    return len(client.scheduler_info().get("workers", {}))


def wait_for_results(client, calls, *, timeout: float = DASK_TIMEOUT, poll: float = 0.5):
    """Submit ``calls`` (pairs ``(label, (function, argument))``) and yield
    ``(label, future)`` as they finish.

    Raises :class:`ClusterError` when the scheduler connection is lost, or when the
    cluster has had no worker for ``timeout`` seconds while results are pending.
    Unfinished futures are cancelled on exit.
    """
    calls = list(calls)
    check_workers(client)
    futures = [client.submit(fn, arg, pure=False) for _, (fn, arg) in calls]
    label = {f.key: lab for f, (lab, _) in zip(futures, calls)}
    pending = list(futures)
    idle_since = None
    try:
        while pending:
            done = [f for f in pending if f.done()]
            if not done:
                time.sleep(poll)
            _check_connected(client)
            pending = [f for f in pending if not any(f is d for d in done)]
            for future in done:
                yield label[future.key], future
            if done or _workers(client) > 0:
                idle_since = None
            elif idle_since is None:
                idle_since = time.monotonic()
            elif time.monotonic() - idle_since > timeout:
                raise ClusterError(
                    f"the Dask cluster at {client.scheduler.address} has had no worker "
                    f"for {timeout:g} s ({len(pending)} fits waiting): start workers "
                    "(dask worker ADDRESS) or check why they died (their log: a worker "
                    "that cannot import mtcontrol dies when given a fit); fits finished "
                    "so far are saved; run the same command again to resume")
    finally:
        if client.status == "running":
            client.cancel([f for f in futures if not f.done()])


_PROBE = """
def probe():
    try:
        import mtcontrol.sweeps.runner
    except BaseException as exc:
        return f"{type(exc).__name__}: {exc}"
    return None
"""


def _probe():
    # Built from source text so that it pickles by value: a worker that cannot import
    # mtcontrol can still run it (a function of this module would not deserialize).
    namespace = {"__name__": "mtcontrol_worker_probe"}
    exec(_PROBE, namespace)
    return namespace["probe"]


def check_workers(client) -> None:
    """Raise :class:`ClusterError` naming a worker of ``client``'s cluster that cannot
    import mtcontrol: such a worker dies on the first fit it is given, and its error
    stays in its own log."""
    try:
        answers = client.run(_probe(), on_error="return")
    except Exception:  # noqa: BLE001 - no answer: the wait's own checks report it
        return
    for worker, answer in sorted(answers.items()):
        if isinstance(answer, BaseException):
            answer = f"{type(answer).__name__}: {answer}"
        if answer is not None:
            raise ClusterError(
                f"the Dask worker {worker} cannot import mtcontrol ({answer}): install "
                "mtcontrol in the workers' environment and restart them; nothing was run")


def _check_connected(client):
    """Raise :class:`ClusterError` if the client has lost its scheduler."""
    if client.status != "running":
        raise ClusterError(f"lost the connection to the Dask scheduler (client "
                           f"{client.status}); fits finished so far are saved; run the "
                           "same command again to resume")
