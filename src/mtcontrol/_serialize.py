"""Strict JSON and atomic file writes, for every file mtcontrol writes.

The one rule for numbers that JSON cannot hold: a non-finite float is written as the
string ``"inf"``, ``"-inf"`` or ``"nan"`` (never the non-standard tokens ``Infinity``
or ``NaN``), and :func:`as_float` reads those strings back.  Every file is written
to a unique temporary name in its own directory and renamed over the destination, so
a reader never sees half a file and concurrent writers do not collide.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .exceptions import InvalidInputError

__all__ = ["jsonable", "dumps", "as_float", "atomic_write_text", "read_json",
           "check_output_file", "check_output_dir"]

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}


def _float(x: float):
    if math.isfinite(x):
        return x
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")


def jsonable(obj):
    """``obj`` with arrays as lists, numpy scalars as Python ones and non-finite floats
    as the strings ``"inf"``, ``"-inf"``, ``"nan"``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.floating, np.integer, np.bool_)):
        obj = obj.item()
    if isinstance(obj, float):
        return _float(obj)
    return obj


def dumps(obj, *, indent=1) -> str:
    """Strict JSON text of :func:`jsonable` ``(obj)``."""
    return json.dumps(jsonable(obj), indent=indent, allow_nan=False)


def as_float(value, field: str) -> float:
    """A float read from JSON: a number, or one of ``"inf"``, ``"-inf"``, ``"nan"``."""
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidInputError(f"{field} must be a number, got {value!r}")
    return float(value)


def _writable_directory(directory: Path, option: str) -> None:
    """Raise unless a file can be created in ``directory`` (or, if it does not exist yet,
    in its nearest existing ancestor, where the missing folders will be created).

    The probe creates and removes a real temporary file: permission bits say nothing
    for root, and nothing about read-only file systems.
    """
    existing = directory
    while not existing.exists() and existing != existing.parent:
        if existing.is_symlink():  # a dangling link where a folder should be
            raise InvalidInputError(f"{option}: {existing} is a broken symbolic link")
        existing = existing.parent
    if not existing.is_dir():
        raise InvalidInputError(f"{option}: {existing} is not a directory")
    try:
        fd, probe = tempfile.mkstemp(prefix=".mtcontrol-probe.", dir=existing)
    except OSError as exc:
        raise InvalidInputError(f"{option}: cannot write in {existing} "
                                f"({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path, option: str = "output") -> Path:
    """Check, before any work, that :func:`atomic_write_text` can write ``path``.

    Returns the path a save will write (symbolic links resolved).  Raises
    :class:`~mtcontrol.exceptions.InvalidInputError` naming ``option`` when the path
    is a directory or another non-regular file (a FIFO, a device), a read-only file,
    or lies under something that is not a writable directory.
    """
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: empty path")
    real = Path(os.path.realpath(path))
    if real.is_dir():
        raise InvalidInputError(f"{option}: {path} is a directory; give a file name")
    if real.exists():
        if not real.is_file():
            raise InvalidInputError(f"{option}: {path} exists and is not a regular file; "
                                    "not replacing it")
        if not real.stat().st_mode & 0o222 or not os.access(real, os.W_OK):
            raise InvalidInputError(f"{option}: {path} is read-only; not replacing it")
    _writable_directory(real.parent, option)
    return real


def check_output_dir(path, option: str = "output directory") -> Path:
    """Check, before any work, that ``path`` is (or can be created as) a writable
    directory; returns it.  Errors name ``option``."""
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: empty path")
    real = Path(os.path.realpath(path))
    if real.exists() and not real.is_dir():
        raise InvalidInputError(f"{option}: {path} exists and is not a directory")
    _writable_directory(real, option)
    return Path(path)


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (parents created); returns the path.

    A symbolic link is written through to its target.  Anything at the path that is not
    a regular file (a directory, a FIFO, a device) is refused rather than replaced.
    """
    path = Path(os.path.realpath(path))
    if path.exists() and not path.is_file():
        raise InvalidInputError(f"{path} exists and is not a regular file; not replacing it")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o7777)
        else:
            umask = os.umask(0)
            os.umask(umask)
            os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    return path


def read_json(path, what: str):
    """Parse a JSON file; errors name ``what`` and the path."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InvalidInputError(f"cannot read {what} {path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"{what} {path} is not UTF-8 text: {exc.reason}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{what} {path} is not valid JSON: {exc}") from None
