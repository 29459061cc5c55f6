"""The crash-safe store of a sweep's rows.

``results.jsonl`` (one ``fsync``'d line per
finished fit), its lock, and ``results.csv`` (see :mod:`mtcontrol.sweeps.runner`).

A line counts only if it is complete: it ends with a newline, parses, and is a valid
row (:func:`mtcontrol.sweeps.store.row_problem`).  An incomplete *last* line is what a kill
leaves behind; it is cut off (with a warning) and its task is run again.  An
unreadable line anywhere else is not a kill's doing, so it is an error, never silently
skipped.  The store's files must be regular files: a device such as ``/dev/full``
would be read for ever, a FIFO would block.  A write that fails (a full disk, a file
size limit) leaves no half line and names the file and how to resume.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import math
import os
import stat
import warnings
from pathlib import Path

from .._defaults import METHODS
from .._serialize import atomic_write_text, check_output_dir, jsonable, parse_int
from ..exceptions import InvalidInputError

__all__ = ["TASK_FIELDS", "ROW_FIELDS", "JSONL_NAME", "CSV_NAME", "LOCK_NAME",
           "STORE_FILES", "ResultStore", "row_key", "rows_equal", "sort_key", "read_store",
           "scan_rows", "row_json", "csv_text", "row_problem"]


def _is_int(v, minimum):
    return isinstance(v, int) and not isinstance(v, bool) and v >= minimum


def _is_number(v, *, finite=True, minimum=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    if finite and not math.isfinite(v):
        return False
    return minimum is None or v >= minimum


_INTS = {"set_index": 0, "M": 1, "N": 1, "set_seed": 0, "n": 1, "seed": 0, "nit": 0}


def row_problem(row, fields) -> str | None:
    """What is wrong with a row, or ``None``.

    What is wrong with ``row`` (a parsed JSON line), or ``None`` if it is a complete,
    valid row with every name of ``fields``.
    """
    if not isinstance(row, dict):
        return f"not a JSON object (got {type(row).__name__})"
    missing = [f for f in fields if f not in row]
    if missing:
        return f"missing field(s) {', '.join(missing)}"
    if not isinstance(row["experiment"], str) or not row["experiment"]:
        return f"experiment must be a nonempty string, got {row['experiment']!r}"
    for name, minimum in _INTS.items():
        if not _is_int(row[name], minimum):
            return f"{name} must be an integer >= {minimum}, got {row[name]!r}"
    for name in ("restarts", "maxiter"):
        if row[name] is not None and not _is_int(row[name], 1):
            return f"{name} must be null or an integer >= 1, got {row[name]!r}"
    if row["method"] not in METHODS:
        return f"method must be one of {METHODS}, got {row['method']!r}"
    if not isinstance(row["success"], bool):
        return f"success must be true or false, got {row['success']!r}"
    for name in ("cost", "trivial_cost", "seconds"):
        if not _is_number(row[name], minimum=0):
            return f"{name} must be a finite number >= 0, got {row[name]!r}"
    if row["bound"] is not None and not _is_number(row["bound"], minimum=0):
        return f"bound must be null or a finite number >= 0, got {row['bound']!r}"
    costs = row["task_costs"]
    if (not isinstance(costs, list) or len(costs) != row["M"]
            or not all(_is_number(c, minimum=0) for c in costs)):
        return (f"task_costs must be a list of M = {row['M']} finite numbers >= 0, "
                f"got {costs!r}")
    # Sweeps fit with the paper's unit weights, so the cost is the sum of the errors.
    if not math.isclose(sum(costs), row["cost"], rel_tol=1e-6, abs_tol=1e-12):
        return f"cost {row['cost']!r} is not the sum of task_costs ({sum(costs)!r})"
    return None


#: Fields of a :class:`Task`; together they identify a row.
TASK_FIELDS = ("experiment", "set_index", "M", "N", "method", "set_seed", "n", "seed",
               "restarts", "maxiter", "bound")

#: Columns of a row, in the order of ``results.csv``.
ROW_FIELDS = TASK_FIELDS[:-1] + ("cost", "bound", "trivial_cost", "task_costs", "success",
                                 "nit", "seconds")

JSONL_NAME = "results.jsonl"
CSV_NAME = "results.csv"
LOCK_NAME = ".results.lock"

#: The files a sweep writes in its directory.
STORE_FILES = (JSONL_NAME, CSV_NAME, LOCK_NAME)


def row_key(row: dict) -> tuple:
    """The task key of a row.

    The task key of a row (``bound`` is recorded as whether a bound was asked for).
    """
    return tuple(row[f] for f in TASK_FIELDS[:-1]) + (row["bound"] is not None,)


def rows_equal(a: dict, b: dict) -> bool:
    """Whether two rows agree in every field but the wall time ``seconds``."""
    return ({k: v for k, v in a.items() if k != "seconds"}
            == {k: v for k, v in b.items() if k != "seconds"})


def sort_key(row: dict) -> tuple:
    # None (a fit default) sorts before any number; strings among strings.
    return tuple((0, "") if v is None else (1, v) for v in row_key(row))


class ResultStore:
    """The rows of a sweep directory.

    The rows of a sweep directory, in ``results.jsonl``; use as a context manager.

    Entering takes an exclusive lock on the directory (``.results.lock``; the lock dies
    with its process, even on SIGKILL), reads every complete row and cuts off an
    incomplete last line (:attr:`repaired` is then the number of bytes removed).

    Parameters
    ----------
    directory : path
        Created if missing.

    Raises
    ------
    ValueError
        If another sweep holds the directory, if a line other than the last is not a
        complete row, or if two rows for the same task disagree.
    """

    def __init__(self, directory):
        self.directory = Path(directory)
        self.path = self.directory / JSONL_NAME
        self.rows: dict[tuple, dict] = {}
        self.repaired = 0
        self._lock = None
        self._fd = None

    def __enter__(self) -> ResultStore:
        if self.path.is_file() and not self.path.stat().st_mode & 0o222:
            # Checked by the mode bits as well: root may write any file, but a file
            # its owner made read-only is not one a sweep should modify.
            raise InvalidInputError(f"{self.path} is read-only: the sweep cannot append "
                                    "its rows (make it writable or use another --out)")
        check_output_dir(self.directory, "sweep directory", files=STORE_FILES)
        self._created_dir = not self.directory.exists()
        self._created_file = not self.path.exists()
        self._created_lock = not (self.directory / LOCK_NAME).exists()
        self.directory.mkdir(parents=True, exist_ok=True)
        import fcntl  # POSIX only: imported here so that the package loads everywhere
        self._lock = open(self.directory / LOCK_NAME, "a")
        try:
            fcntl.flock(self._lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self._lock.close()
            self._lock = None
            raise InvalidInputError(
                f"{self.directory} is in use by another running sweep") from None
        try:
            self._load()
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def __exit__(self, *exc):
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None
        if self._lock is not None:
            self._remove_if_unused()
            self._lock.close()  # releases the flock
            self._lock = None

    def _remove_if_unused(self):
        # Nothing ran (a failed first fit, an unreachable cluster): leave no empty
        # results.jsonl, lock file or directory of our own making behind.
        if self.rows or not self._created_file:
            return
        with contextlib.suppress(OSError):
            if self.path.stat().st_size == 0:
                self.path.unlink()
                if self._created_lock:
                    (self.directory / LOCK_NAME).unlink()
                if self._created_dir:
                    self.directory.rmdir()

    def _load(self):
        data = read_store(self.path)
        rows, good, why = scan_rows(data, self.path)
        if why:
            self._cut(good, len(data), rows, why)
        for number, row in enumerate(rows, start=1):
            self._add(row, number)

    def _cut(self, offset, size, rows, why):
        try:
            with open(self.path, "r+b") as fh:
                fh.truncate(offset)
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as exc:
            raise InvalidInputError(f"{self.path}: line {len(rows) + 1} {why} (left by an "
                                    f"interrupted sweep) but it cannot be removed: "
                                    f"{exc.strerror or exc}") from None
        # Said only once the bytes are really gone.
        warnings.warn(f"{self.path}: line {len(rows) + 1} {why} (left by an interrupted "
                      f"sweep); removed {size - offset} bytes, its fit will be run again",
                      RuntimeWarning, stacklevel=4)
        self.repaired = size - offset

    def _add(self, row, number=None):
        key = row_key(row)
        old = self.rows.get(key)
        if old is not None:
            if not rows_equal(old, row):
                where = f", line {number}" if number else ""
                raise InvalidInputError(f"{self.path}{where}: two different rows for the same task "
                                 f"{dict(zip(TASK_FIELDS, key))}")
            return
        self.rows[key] = row

    def append(self, row: dict) -> None:
        """Add a row and make it durable.

        Add a row and make it durable: one ``write`` of the whole line, then ``fsync``.
        """
        problem = row_problem(row, ROW_FIELDS)
        if problem:
            raise InvalidInputError(f"not a valid result row: {problem}")
        data = (row_json(row) + "\n").encode()
        size = os.fstat(self._fd).st_size
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(self._fd, view):]
            os.fsync(self._fd)
        except OSError as exc:
            with contextlib.suppress(OSError):  # no half line left behind
                os.ftruncate(self._fd, size)
            raise OSError(exc.errno, f"{exc.strerror}; the {len(self.rows)} fits finished "
                                     "before are saved in it: make room and run the same "
                                     "command again to resume", str(self.path)) from None
        self._add(row)

    def canonical_rows(self) -> list[dict]:
        """Every row, sorted by its task fields."""
        return sorted(self.rows.values(), key=sort_key)

    def finalize(self) -> None:
        """Rewrite ``results.jsonl`` in canonical order and write ``results.csv``.

        Both files are written to temporary names and renamed, so a kill during this
        step leaves the previous, complete file.  A failure names the file and how to
        resume.
        """
        rows = self.canonical_rows()
        text = "".join(row_json(r) + "\n" for r in rows)
        for path, content in ((self.path, text), (self.directory / CSV_NAME, csv_text(rows))):
            try:
                atomic_write_text(path, content)
            except OSError as exc:
                raise OSError(exc.errno, f"{exc.strerror}; all {len(rows)} fits are saved in "
                                         f"{self.path}: make room and run the same command "
                                         "again to write the final files",
                              exc.filename) from None
            if path == self.path:
                os.close(self._fd)  # the old inode may be gone; append to the new one
                self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)


def read_store(path: Path) -> bytes:
    """The bytes of a store file (empty if missing); it must be a regular file."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
    except FileNotFoundError:
        return b""
    except OSError as exc:
        raise InvalidInputError(f"cannot read {path}: {exc.strerror or exc}") from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fd).st_mode):  # /dev/full reads for ever, a FIFO blocks
            raise InvalidInputError(f"{path} is not a regular file; a sweep keeps its rows in "
                                    "a regular file (remove it or use another directory)")
        return fh.read()


def _parse_row(line: bytes):
    """``(row, None)``, or ``(None, None)`` for a line that is not JSON (what a kill
    leaves), or ``(None, problem)`` for a JSON line that is not a valid row."""
    try:
        row = json.loads(line, parse_int=parse_int)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return None, None
    except RecursionError:
        return None, "nested too deeply (JSON more than about 1000 levels deep)"
    problem = row_problem(row, ROW_FIELDS)
    return (None, problem) if problem else (row, None)


def scan_rows(data: bytes, path):
    """Split a store's bytes into complete rows.

    Returns ``(rows, good, why)``: ``good`` is the length of the prefix made of complete
    lines and ``why`` says what is wrong with the rest (``None`` if nothing).  Only the
    last line may be incomplete; a bad line before it raises ``ValueError``.
    """
    *lines, tail = data.split(b"\n")
    # ``tail`` is b"" when the data end with a newline; anything else is a last line
    # without its newline, incomplete by definition.
    rows, good = [], 0
    for number, line in enumerate(lines, start=1):
        row, problem = _parse_row(line)
        if problem:
            raise InvalidInputError(f"{path}, line {number}: not a valid result row: "
                                    f"{problem}; fix or remove the line")
        if row is None:
            if number == len(lines) and not tail:
                return rows, good, "is not a complete row"
            raise InvalidInputError(f"{path}, line {number}: not a complete result row "
                             "(only the last line can be left incomplete by a kill); "
                             "fix or remove the line")
        rows.append(row)
        good += len(line) + 1
    return rows, good, ("has no final newline" if tail else None)


def row_json(row: dict) -> str:
    """One row as a line of strict JSON."""
    return json.dumps(jsonable(row), separators=(",", ":"), allow_nan=False)


def csv_text(rows) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(ROW_FIELDS)
    for r in rows:
        writer.writerow(["" if r[f] is None else json.dumps(r[f]) if f == "task_costs"
                         else repr(r[f]) if isinstance(r[f], float) else r[f]
                         for f in ROW_FIELDS])
    return buf.getvalue()
