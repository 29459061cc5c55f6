"""Reading and writing target sets as JSON.

Schema of a targets file: a JSON list of objects ``{"A": [[...]], "B": [[...]],
"C": [[...]]}`` (row-major nested lists; an optional ``"D"`` must be all zeros and an
optional ``"name"`` labels the target), or an object ``{"targets": [...]}`` holding
such a list.  A :class:`~mtcontrol.results.FitResult` file is also accepted: its
targets are read.
"""

from __future__ import annotations

from pathlib import Path

from ._serialize import atomic_write_text, dumps, read_json
from .exceptions import InvalidInputError
from .targets import Target, as_targets

__all__ = ["load_targets", "load_target", "save_targets", "targets_to_json", "read_json",
           "write_json"]


def load_targets(path) -> list[Target]:
    """Read and validate targets from a JSON file (schema in the module docstring).

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file.

    Returns
    -------
    list of Target

    Raises
    ------
    ValueError
        If the file cannot be read or parsed, or a target is invalid; the message
        names the file and the offending target.
    """
    path = Path(path)
    data = read_json(path, "targets file")
    if isinstance(data, dict) and "targets" in data:
        data = data["targets"]
    if not isinstance(data, list):
        raise InvalidInputError(f"targets file {path}: expected a list of {{A, B, C}} objects")
    for i, item in enumerate(data):
        if not isinstance(item, dict):
            raise InvalidInputError(
                f"targets file {path}: target {i} is not an object with A, B, C")
    try:
        return as_targets(data)
    except ValueError as exc:
        raise InvalidInputError(f"targets file {path}: {exc}") from None


def targets_to_json(targets) -> list[dict]:
    """Targets as the JSON-ready list of ``{A, B, C}`` objects."""
    return [{"A": t.A.tolist(), "B": t.B.tolist(), "C": t.C.tolist()} for t in as_targets(targets)]


def save_targets(path, targets) -> Path:
    """Write targets to ``path`` in the schema that :func:`load_targets` reads.

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file (written atomically).
    targets : sequence
        Systems as :func:`mtcontrol.as_targets` accepts them.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    return atomic_write_text(path, dumps(targets_to_json(targets)))


def load_target(path) -> Target:
    """The single target of a JSON file (one ``{A, B, C}`` object or a one-element list).

    Raises
    ------
    InvalidInputError
        If the file cannot be read or does not hold exactly one valid target; the
        message names the file.
    """
    path = Path(path)
    data = read_json(path, "target file")
    if isinstance(data, dict) and "targets" in data:
        data = data["targets"]
    if isinstance(data, dict) and "format" in data:
        raise InvalidInputError(f"target file {path} is an {data['format']!r} file, not a "
                                "target")
    if isinstance(data, dict):
        data = [data]
    if not isinstance(data, list) or len(data) != 1 or not isinstance(data[0], dict):
        raise InvalidInputError(f"target file {path}: expected one {{A, B, C}} object or a "
                         f"one-element list of them")
    try:
        return as_targets(data)[0]
    except ValueError as exc:
        raise InvalidInputError(f"target file {path}: {exc}") from None


def write_json(path, obj) -> Path:
    """Write ``obj`` as strict JSON, atomically (non-finite numbers as ``"inf"``,
    ``"-inf"``, ``"nan"``; parents created); returns the path written."""
    return atomic_write_text(path, dumps(obj))
