"""The crash-safe store of a sweep's rows: ``results.jsonl`` (one ``fsync``'d line per
finished fit), its lock, and ``results.csv`` (see :mod:`mtcontrol.sweep`).

A line counts only if it is complete: it ends with a newline, parses, and is a valid
row (:func:`mtcontrol._rows.row_problem`).  An incomplete *last* line is what a kill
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
import os
import stat
import warnings
from pathlib import Path

from ._rows import row_problem
from ._serialize import atomic_write_text, check_output_dir, jsonable, parse_int
from .exceptions import InvalidInputError

__all__ = ["TASK_FIELDS", "ROW_FIELDS", "JSONL_NAME", "CSV_NAME", "LOCK_NAME", "STORE_FILES",
           "ResultStore", "row_key", "rows_equal", "sort_key", "read_store", "scan_rows",
           "row_json", "csv_text"]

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
    """The task key of a row (``bound`` is recorded as whether a bound was asked for)."""
    return tuple(row[f] for f in TASK_FIELDS[:-1]) + (row["bound"] is not None,)


def rows_equal(a: dict, b: dict) -> bool:
    """Whether two rows agree in every field but the wall time ``seconds``."""
    return ({k: v for k, v in a.items() if k != "seconds"}
            == {k: v for k, v in b.items() if k != "seconds"})


def sort_key(row: dict) -> tuple:
    # None (a fit default) sorts before any number; strings among strings.
    return tuple((0, "") if v is None else (1, v) for v in row_key(row))


class ResultStore:
    """The rows of a sweep directory, in ``results.jsonl``; use as a context manager.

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
        """Add a row and make it durable: one ``write`` of the whole line, then ``fsync``."""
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
