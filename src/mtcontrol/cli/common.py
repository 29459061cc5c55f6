"""Helpers shared by the subcommands: reading targets, output paths, printing."""

from __future__ import annotations

import argparse
import math
import sys
import textwrap

from .._serialize import atomic_write_text, check_output_dir, check_output_file
from .._validation import check_positive_float, check_positive_int, check_seed
from ..exceptions import InvalidInputError, MtcontrolError
from ..model.io import read_target_objects, target_sizes, targets_from_objects
from ..model.targets import as_targets, random_targets


class StandardOutputError(MtcontrolError):
    """Standard output cannot be written (a full disk, ``> /dev/full``)."""


#: The file name that means standard output (``--out -``, ``--json -``).
STDOUT = "-"


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """The help of every command: an option's default is shown once, where it is a
    value and its help does not already state it (never "(default: None)"), and a
    description or epilog laid out in lines keeps its lines."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "default" in text or action.default in (None, False, argparse.SUPPRESS):
            return text
        return super()._get_help_string(action)

    def _fill_text(self, text, width, indent):
        if "\n" in text:
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return textwrap.fill(" ".join(text.split()), width, initial_indent=indent,
                             subsequent_indent=indent)


def add_target_arguments(parser) -> None:
    """``TARGETS.json`` positional or ``--random M`` (with ``--states`` and ``--target-seed``)."""
    parser.add_argument("targets", nargs="?", metavar="TARGETS.json",
                        help="JSON file: a list of {\"A\": [[..]], \"B\": [[..]], \"C\": [[..]]} "
                             "objects (row-major nested lists; strictly proper, stable)")
    parser.add_argument("--random", type=int, metavar="M",
                        help="instead of a file, draw M random stable SISO targets as "
                             "control.rss does (seeded by --target-seed)")
    parser.add_argument("--states", type=int, default=2, metavar="n",
                        help="state size of each random target (default 2, as in the paper)")
    parser.add_argument("--target-seed", type=int, default=0, metavar="S",
                        help="seed of the random targets (default 0)")


def add_common_arguments(parser) -> None:
    """``--progress`` / ``--no-progress`` (default: a bar only on a terminal) and
    ``--debug`` (also accepted before the subcommand)."""
    parser.add_argument("--progress", dest="progress", action="store_const", const=True,
                        default=None, help="show progress bars even when stderr is not a "
                                           "terminal (default: only on a terminal)")
    parser.add_argument("--no-progress", dest="progress", action="store_const", const=False,
                        help="never show progress bars")
    parser.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the Python traceback of an error")


#: Integer options checked by :func:`check_options`: name -> smallest value.
INTEGER_OPTIONS = {"seed": 0, "target_seed": 0, "order": 1, "restarts": 1, "maxiter": 1,
                   "random": 1, "states": 1, "workers": 0, "sets": 1}


def check_options(args) -> None:
    """Check the integer options a command has (when given), naming the option."""
    for name, minimum in INTEGER_OPTIONS.items():
        value = getattr(args, name, None)
        if value is not None:
            check_positive_int(f"--{name.replace('_', '-')}", value, minimum)


def output_file(path, option: str, inputs=()):
    """``path`` checked as a file a save can write (``None`` and ``-``, standard output,
    pass); call before any work.  ``inputs`` are ``(name, path)`` pairs of the files the
    command reads: the output may not be one of them."""
    if path is None or path == STDOUT:
        return path
    return check_output_file(path, option, inputs=inputs)


def one_standard_output(**paths) -> None:
    """Refuse two options that both write to standard output (``-``)."""
    piped = [f"--{name.replace('_', '-')}" for name, path in paths.items() if path == STDOUT]
    if len(piped) > 1:
        raise InvalidInputError(f"{' and '.join(piped)} are all '-' (standard output): "
                                "give all but one of them a file name")


def save_documents(documents) -> list:
    """Write each ``(path, JSON text)`` whose path is a file name, atomically; returns
    the files written (``None`` and ``-`` are skipped)."""
    return [atomic_write_text(path, text) for path, text in documents
            if path not in (None, STDOUT)]


def finish(report: str, documents, saved) -> None:
    """Print the command's ``report`` and the files ``saved`` -- or, when a document's
    path is ``-``, that document alone, so that standard output is JSON."""
    piped = [text for path, text in documents if path == STDOUT]
    if piped:
        emit(piped[0], saved)
    else:
        emit(report + "".join(f"\nsaved {path}" for path in saved), saved)


def max_memory(gib):
    """``--max-memory`` in bytes for :func:`mtcontrol.fit` (``"auto"`` when not given)."""
    if gib is None:
        return "auto"
    check_positive_float("--max-memory", gib, allow_inf=True)
    return None if math.isinf(gib) else gib * 2.0 ** 30


def input_files(args):
    """``(name, path)`` of the targets file a command reads, if any (for
    :func:`output_file`'s ``inputs``)."""
    return [("TARGETS.json", args.targets)] if getattr(args, "targets", None) else []


def output_dir(path, option: str, files=()):
    """``path`` checked as a directory in which the command can write ``files`` (names);
    call before any work."""
    if path == STDOUT:
        raise InvalidInputError(f"{option}: '-' (standard output) names a file, and this "
                                "command writes a directory of files; give a directory")
    return check_output_dir(path, option, files=files)


def read_targets(args, check_sizes=None):
    """The targets of ``TARGETS.json`` or ``--random M``.  ``check_sizes(state_sizes,
    inputs, outputs)`` (a memory guard) runs before the targets are built; its
    ``state_sizes`` is a list, or ``{n: M}`` for random targets."""
    if (args.targets is None) == (args.random is None):
        raise ValueError("give either a TARGETS.json file or --random M (exactly one)")
    if args.random is not None:
        M = check_positive_int("--random", args.random)
        n = check_positive_int("--states", args.states)
        seed = check_seed("--target-seed", args.target_seed)
        if check_sizes is not None:
            check_sizes({n: M}, 1, 1)
        return as_targets(random_targets(M, n, seed=seed))
    objects = read_target_objects(args.targets)
    if check_sizes is not None:
        check_sizes(*target_sizes(objects))
    return targets_from_objects(objects, args.targets)


def emit(text: str, saved=()) -> None:
    """Print ``text`` on standard output, now (after any file was saved: results come
    first).  A failure names standard output and the files ``saved``."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        raise
    except OSError as exc:
        files = ", ".join(str(p) for p in saved)
        raise StandardOutputError(
            f"cannot write to standard output ({exc.strerror or exc})"
            + (f"; saved {files} before" if files else "")) from None


def flush_stdout() -> None:
    """Flush standard output (:func:`emit`'s errors)."""
    try:
        sys.stdout.flush()
    except BrokenPipeError:
        raise
    except OSError as exc:
        raise StandardOutputError(f"cannot write to standard output ({exc.strerror or exc})"
                                  ) from None


def format_table(headers, rows) -> str:
    """A plain aligned text table; floats get 4 significant digits."""
    def cell(v):
        if isinstance(v, float):
            return "inf" if math.isinf(v) else f"{v:.4g}"
        return str(v)
    cells = [[cell(v) for v in row] for row in rows]
    widths = [max(len(h), *(len(r[j]) for r in cells)) if cells else len(h)
              for j, h in enumerate(headers)]
    lines = ["  ".join(h.rjust(w) for h, w in zip(headers, widths)),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in cells]
    return "\n".join(lines)
