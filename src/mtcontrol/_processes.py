"""Worker processes that die with their driver.

A worker of a ``forkserver`` pool is a child of the fork server, not of the process
that runs the sweep (the driver), so neither ``os.getppid()`` nor a parent-death signal
tells it that the driver is gone.  After a SIGKILL of the driver nothing would stop it:
it would finish its fit, then block on its queue for ever.  :func:`watch_driver`, the
pool's initializer, ends the worker within :data:`WATCH_INTERVAL` seconds of the
driver's death; the fork server and the resource tracker then exit by themselves
(their pipes from the driver and the workers close).
"""

from __future__ import annotations

import os
import threading
import time

__all__ = ["WATCH_INTERVAL", "driver_alive", "watch_driver"]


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


def watch_driver(pid: int, interval: float = WATCH_INTERVAL) -> None:
    """Pool initializer: a daemon thread that ends the worker once the driver ``pid``
    is gone.  A worker forks from the fork server, not from the driver, so it cannot
    use ``os.getppid()`` or a parent-death signal; after a SIGKILL of the driver no one
    would otherwise tell it to stop (it would finish its fit, then block for ever)."""
    def watch():
        while driver_alive(pid):
            time.sleep(interval)
        os._exit(1)
    threading.Thread(target=watch, name="mtcontrol-driver-watch", daemon=True).start()
