"""Strict JSON, bounded reads and careful file writes, for every file mtcontrol touches.

Numbers JSON cannot hold
    A non-finite float is written as the string ``"inf"``, ``"-inf"`` or ``"nan"``
    (never the non-standard tokens ``Infinity`` or ``NaN``), and :func:`as_float`
    reads those strings back.  On reading, an integer literal beyond the float range
    (or beyond Python's 4300-digit conversion limit) becomes a float (``inf``), so the
    checks downstream report it as a non-finite number instead of failing with an
    ``OverflowError``.

Reading (:func:`read_json`)
    Only regular files of at most :data:`MAX_JSON_BYTES` bytes are read: a device
    (``/dev/zero``) or a FIFO would be read for ever, and parsed JSON takes about 25
    times its size in memory.  A document nested too deeply for the parser is one
    error naming the file, not a ``RecursionError``.

Writing (:func:`atomic_write_bytes`, :func:`atomic_write_text`)
    The policy of ``docs/guide/files.rst``: a file is written to a unique temporary
    name in its own directory (at most :data:`TEMP_NAME_BYTES` bytes of the name are
    kept in it, so it never exceeds the file system's name limit), flushed and
    ``fsync``'d, then renamed over the destination, so a reader never sees half a
    file and concurrent writers do not collide.  A symbolic link is written through
    to its target; a file being replaced keeps its mode, owner and group.  Where a
    rename cannot keep them (the file has other hard links, or its owner or group
    cannot be given to the new file), the file is overwritten in place, like ``cp``
    or vim's ``backupcopy=auto``, with the new content kept in the temporary file
    until that has succeeded.  Never replaced: a read-only file (no write
    permission bit, or not writable by this process), a directory, a FIFO, a device,
    a symbolic link loop.
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import stat
import tempfile
from pathlib import Path

import numpy as np

from .exceptions import InvalidInputError

__all__ = ["jsonable", "dumps", "loads", "parse_int", "json_matrix_problem", "as_float",
           "atomic_write_text", "atomic_write_bytes", "read_json", "check_output_file",
           "check_output_dir", "check_current_directory", "MAX_JSON_BYTES", "TEMP_NAME_BYTES"]

_NON_FINITE = {"inf": math.inf, "-inf": -math.inf, "nan": math.nan}

#: Largest JSON file the loaders read (64 MiB): a targets file of a few thousand
#: targets or a fit result takes a few MB; parsed JSON needs about 25 times its size.
MAX_JSON_BYTES = 64 * 2 ** 20

#: Bytes of the destination's name kept in a temporary file's name
#: (``.NAME.XXXXXXXX.tmp``), so that it stays within the usual 255-byte limit.
TEMP_NAME_BYTES = 200

#: Integer literals with more digits than this are read as floats (they cannot be
#: exact floats anyway; from 310 digits on they are ``inf``).
_INT_DIGITS = 300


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


def parse_int(text: str):
    """``json.loads``' ``parse_int``: an int, or a float (``inf``) for a literal of more
    than 300 digits."""
    # float() has no digit limit and gives inf beyond the float range; int() would
    # raise past 4300 digits, and a huge int overflows wherever it meets a float.
    return int(text) if len(text) <= _INT_DIGITS else float(text)


def loads(text, what: str):
    """Parse JSON ``text`` (str or bytes); errors name ``what`` (a file, a line).

    Integer literals beyond the float range read as ``inf`` (module docstring).
    """
    try:
        return json.loads(text, parse_int=parse_int)
    except RecursionError:
        raise InvalidInputError(f"{what} is nested too deeply to be read (JSON "
                                "arrays or objects more than about 1000 levels deep)") from None
    except UnicodeDecodeError as exc:
        raise InvalidInputError(f"{what} is not UTF-8 text: {exc.reason}") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{what} is not valid JSON: {exc}") from None


def as_float(value, field: str) -> float:
    """A float read from JSON: a number, or one of ``"inf"``, ``"-inf"``, ``"nan"``."""
    if isinstance(value, str) and value in _NON_FINITE:
        return _NON_FINITE[value]
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InvalidInputError(f"{field} must be a number, got {value!r}")
    try:
        return float(value)
    except OverflowError:
        return math.copysign(math.inf, value)


def _is_json_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def json_matrix_problem(value) -> str | None:
    """What keeps parsed JSON ``value`` from being a matrix of numbers (a number, a list
    of numbers or a list of lists of numbers), or ``None``."""
    if _is_json_number(value):
        return None
    if not isinstance(value, list):
        return f"must be a matrix (a list of rows of numbers), got {_json_name(value)}"
    for row in value:
        for entry in (row if isinstance(row, list) else [row]):
            if not _is_json_number(entry):
                return (f"must be a matrix (a list of rows of numbers), but has an entry "
                        f"{_json_name(entry)}")
    return None


def _json_name(value) -> str:
    """A JSON value as a reader of the file would name it."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"the string {json.dumps(value)[:40]}"
    if isinstance(value, list):
        return "a nested list" if value else "[]"
    if isinstance(value, dict):
        return "an object"
    return repr(value)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def read_json(path, what: str):
    """Parse a JSON file; errors name ``what`` and the path.

    Only a regular file of at most :data:`MAX_JSON_BYTES` bytes is read (module
    docstring).
    """
    path = Path(path)
    try:
        # O_NONBLOCK: opening a FIFO does not wait for a writer (it is refused below).
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise InvalidInputError(f"cannot read {what} {path}: "
                                f"{exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        info = os.fstat(fd)
        mode, size = info.st_mode, info.st_size
        if not stat.S_ISREG(mode):
            raise InvalidInputError(f"{what} {path} is {_kind(mode)}, not a regular file; "
                                    "mtcontrol reads JSON from regular files only")
        if size > MAX_JSON_BYTES:
            raise InvalidInputError(
                f"{what} {path} is {size / 2 ** 20:.0f} MiB, more than the "
                f"{MAX_JSON_BYTES // 2 ** 20} MiB mtcontrol reads (parsed JSON takes about "
                "25 times its size in memory)")
        try:
            data = fh.read(MAX_JSON_BYTES + 1)
        except OSError as exc:
            raise InvalidInputError(f"cannot read {what} {path}: "
                                    f"{exc.strerror or exc}") from None
    if len(data) > MAX_JSON_BYTES:  # it grew while being read
        raise InvalidInputError(f"{what} {path} is larger than the "
                                f"{MAX_JSON_BYTES // 2 ** 20} MiB mtcontrol reads")
    return loads(data, f"{what} {path}")


# ---------------------------------------------------------------------------------------
# Output paths: checked before any work, by the same rules the writes apply.
# ---------------------------------------------------------------------------------------

def check_current_directory() -> None:
    """Raise unless the current directory still exists (relative paths need it)."""
    try:
        os.getcwd()
    except FileNotFoundError:
        raise InvalidInputError("the current directory no longer exists (it was deleted "
                                "or moved); cd to an existing directory") from None


def _resolved(path, option: str) -> Path:
    """``path`` with symbolic links resolved; refuses a link loop."""
    if not os.path.isabs(path):
        check_current_directory()
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InvalidInputError(f"{option}: {path} is a symbolic link loop "
                                    "(too many levels of symbolic links)") from None
        if exc.errno == errno.ENAMETOOLONG:
            raise InvalidInputError(f"{option}: {path}: file name too long") from None
    return Path(os.path.realpath(path))


def _file_problem(real: Path) -> str | None:
    """Why a save may not replace ``real`` (an existing path), or ``None``."""
    st = os.stat(real)
    if stat.S_ISDIR(st.st_mode):
        return "is a directory (not a regular file); give a file name"
    if not stat.S_ISREG(st.st_mode):
        return f"exists and is {_kind(st.st_mode)}, not a regular file; not replacing it"
    # The mode bits as well as access(): root may write any file, but a file its owner
    # made read-only is not one to replace silently.
    if not st.st_mode & 0o222 or not os.access(real, os.W_OK):
        return "is read-only; not replacing it"
    return None


def _check_name_lengths(real: Path, existing: Path, option: str, shown) -> None:
    name_max = os.pathconf(existing, "PC_NAME_MAX")
    path_max = os.pathconf(existing, "PC_PATH_MAX")
    for part in real.relative_to(existing).parts:
        if len(os.fsencode(part)) > name_max:
            raise InvalidInputError(f"{option}: {shown}: file name too long ("
                                    f"{len(os.fsencode(part))} bytes, at most {name_max})")
    if len(os.fsencode(str(real))) >= path_max:
        raise InvalidInputError(f"{option}: {shown}: path too long (at most {path_max} bytes)")


def _writable_directory(directory: Path, option: str) -> Path:
    """Raise unless a file can be created in ``directory`` (or, if it does not exist yet,
    in its nearest existing ancestor, where the missing folders will be created);
    returns that existing directory.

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
    return existing


def _same_file(a: os.stat_result, b: os.stat_result) -> bool:
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def check_output_file(path, option: str = "output", *, inputs=()) -> Path:
    """Check, before any work, that :func:`atomic_write_text` can write ``path``.

    Returns the path a save will write (symbolic links resolved).  Raises
    :class:`~mtcontrol.exceptions.InvalidInputError` naming ``option`` when the path
    ends with a slash, is a directory or another non-regular file (a FIFO, a device),
    a symbolic link loop, a read-only file, the same file as one of ``inputs`` (pairs
    ``(name, path)``: the files the command reads), has a name too long for the file
    system, or lies under something that is not a writable directory.
    """
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: empty path")
    text = os.fspath(path)
    if text.endswith(os.sep) or text.endswith(os.sep + "."):
        raise InvalidInputError(f"{option}: {text} names a directory (it ends with "
                                f"{os.sep!r}); give a file name")
    real = _resolved(path, option)
    if real.exists():
        problem = _file_problem(real)
        if problem:
            raise InvalidInputError(f"{option}: {path} {problem}")
        for name, source in inputs:
            with contextlib.suppress(OSError):
                if _same_file(os.stat(real), os.stat(source)):
                    raise InvalidInputError(
                        f"{option}: {path} is the input {name} ({source}); writing it "
                        "would replace the input: give another file name")
    existing = _writable_directory(real.parent, option)
    _check_name_lengths(real, existing, option, path)
    return real


def check_output_dir(path, option: str = "output directory", *, files=()) -> Path:
    """Check, before any work, that ``path`` is (or can be created as) a writable
    directory in which each of ``files`` (names) can be written; returns it.  Errors
    name ``option`` (and the file inside, for ``files``)."""
    if path is None or str(path) == "":
        raise InvalidInputError(f"{option}: empty path")
    real = _resolved(path, option)
    if real.exists() and not real.is_dir():
        raise InvalidInputError(f"{option}: {path} exists and is not a directory")
    existing = _writable_directory(real, option)
    _check_name_lengths(real, existing, option, path)
    for name in files:
        inside = Path(path) / name
        target = _resolved(inside, option)
        if target.exists():
            problem = _file_problem(target)
            if problem:
                raise InvalidInputError(f"{option}: {inside} {problem} (the command writes "
                                        f"{name} there; move it away or use another "
                                        f"{option})")
        elif os.path.islink(inside):  # dangling: the file is created at its target
            check_output_file(inside, option)
    return Path(path)


# ---------------------------------------------------------------------------------------
# Writes
# ---------------------------------------------------------------------------------------

def _destination(path) -> Path:
    """The regular file a save of ``path`` writes: links resolved, refusals raised."""
    text = os.fspath(path)
    if text.endswith(os.sep):
        raise InvalidInputError(f"{text} names a directory (it ends with {os.sep!r}); "
                                "give a file name")
    real = _resolved(path, "cannot save")
    if real.exists():
        problem = _file_problem(real)
        if problem:
            raise InvalidInputError(f"{real} {problem}")
    return real


def _temp_prefix(name: str) -> str:
    # Cut on bytes; fsdecode/fsencode round-trip a cut multibyte character exactly.
    return "." + os.fsdecode(os.fsencode(name)[:TEMP_NAME_BYTES]) + "."


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view):]
    os.fsync(fd)


def _fsync_directory(directory: Path) -> None:
    # Makes the rename durable; not every file system lets a directory be opened.
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _keep_attributes(tmp: str, old: os.stat_result | None) -> bool:
    """Give ``tmp`` the mode, owner and group of the file it replaces (a new file: ``0666``
    less the umask); ``False`` when the owner or group cannot be kept."""
    if old is None:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        return True
    new = os.stat(tmp)
    if (new.st_uid, new.st_gid) != (old.st_uid, old.st_gid):
        try:
            os.chown(tmp, old.st_uid, old.st_gid)
        except PermissionError:
            return False
    os.chmod(tmp, stat.S_IMODE(old.st_mode))  # after chown, which clears set-id bits
    return True


def _overwrite_in_place(path: Path, data: bytes, tmp: str) -> None:
    """Write ``data`` into the existing inode of ``path`` (its links, owner and mode
    stay); the new content is in ``tmp`` until this has succeeded."""
    try:
        fd = os.open(path, os.O_WRONLY)
        try:
            _write_all(fd, data)
            os.ftruncate(fd, len(data))
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError as exc:
        raise OSError(exc.errno, f"{exc.strerror}; overwriting it in place failed, the new "
                                 f"content is in {tmp}", str(path)) from None
    os.unlink(tmp)


def atomic_write_bytes(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` by the policy of the module docstring (parents
    created); returns the path written (symbolic links resolved).

    Raises
    ------
    InvalidInputError
        If the path is a read-only file, a directory, a FIFO, a device or a link loop.
    OSError
        If writing fails (a full disk, a file size limit); its ``filename`` is the
        destination, and the old file is intact.
    """
    path = _destination(path)
    old = os.stat(path) if path.exists() else None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path.name), suffix=".tmp",
                                   dir=path.parent)
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        try:
            _write_all(fd, data)
        finally:
            os.close(fd)
        in_place = old is not None and (old.st_nlink > 1 or not _keep_attributes(tmp, old))
        if old is None:
            _keep_attributes(tmp, None)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    if in_place:
        _overwrite_in_place(path, data, tmp)
        return path
    try:
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    _fsync_directory(path.parent)
    return path


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path``: :func:`atomic_write_bytes`."""
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    return atomic_write_bytes(path, text.encode("utf-8"))
