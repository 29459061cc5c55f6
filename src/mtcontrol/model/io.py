"""Reading and writing target sets as JSON.

Schema of a targets file: a JSON list of objects ``{"A": [[...]], "B": [[...]],
"C": [[...]]}`` (row-major nested lists; an optional ``"D"`` must be all zeros and an
optional ``"name"`` labels the target), or an object ``{"targets": [...]}`` holding
such a list.  A :class:`~mtcontrol.fitting.results.FitResult` file is also accepted: its
targets are read.  A plants file (:func:`load_plants`) has the same schema (or
``{"plants": [...]}``); its systems may be unstable.
"""

from __future__ import annotations

from pathlib import Path

from .._serialize import atomic_write_text, dumps, json_matrix_problem, read_json
from ..exceptions import InvalidInputError
from .targets import Plant, Target, as_plant, as_targets

__all__ = ["load_targets", "load_target", "save_targets", "targets_to_json", "write_json",
           "read_target_objects", "targets_from_objects", "target_object_problem",
           "target_sizes", "load_plants"]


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
    return targets_from_objects(read_target_objects(path), path)


def read_target_objects(path, kind: str = "target") -> list[dict]:
    """The target objects of a targets file, their form checked.

    The target objects of a targets file, as parsed, their form checked: a list of
    ``{A, B, C}`` objects whose matrices are lists of numbers (not strings, ``true`` or
    ``null``).  :func:`targets_from_objects` validates them as systems.

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file.
    kind : {"target", "plant"}
        What the file holds (its key ``kind + "s"``, and how errors name it).

    Returns
    -------
    list of dict
    """
    path = Path(path)
    data = read_json(path, f"{kind}s file")
    if isinstance(data, dict) and f"{kind}s" in data:
        data = data[f"{kind}s"]
    if not isinstance(data, list):
        raise InvalidInputError(f"{kind}s file {path}: expected a list of {{A, B, C}} "
                                "objects")
    if not data:
        raise InvalidInputError(f"{kind}s file {path} holds no {kind}s (an empty list)")
    for i, item in enumerate(data):
        problem = target_object_problem(item)
        if problem:
            raise InvalidInputError(f"{kind}s file {path}: {kind} {i} {problem}")
    return data


def load_plants(path) -> list[Plant]:
    """Read and validate plants from a JSON file.

    Read and validate plants from a JSON file (the targets' schema; stable or not).

    Parameters
    ----------
    path : str or os.PathLike
        The JSON file.

    Returns
    -------
    list of Plant
    """
    objects = read_target_objects(path, "plant")
    try:
        return [as_plant(o, f"plant {i}") for i, o in enumerate(objects)]
    except ValueError as exc:
        raise InvalidInputError(f"plants file {path}: {exc}") from None


def target_object_problem(item) -> str | None:
    """What keeps a parsed JSON ``item`` from being a target object, or ``None``."""
    if not isinstance(item, dict):
        return "is not an object with A, B, C"
    missing = [k for k in "ABC" if k not in item]
    if missing:
        return f"has no {missing[0]} (need A, B, C)"
    for key in ("A", "B", "C", "D"):
        problem = json_matrix_problem(item[key]) if key in item else None
        if problem:
            return f"{key} {problem}"
    return None


def target_sizes(objects) -> tuple[list[int], int, int]:
    """State sizes, inputs and outputs of checked target objects.

    ``(state sizes, inputs, outputs)`` of checked target objects (those of the first
    for the inputs and outputs), read without building the systems.
    """
    first = objects[0]
    return ([_shape(t["A"])[0] for t in objects], _shape(first["B"])[1],
            _shape(first["C"], row=True)[0])


def _shape(value, row=False) -> tuple[int, int]:
    # As as_system reads a matrix: a number is 1 x 1, a flat list a column (a row for C).
    if not isinstance(value, list):
        return 1, 1
    if value and isinstance(value[0], list):
        return len(value), len(value[0])
    return (1, len(value)) if row else (len(value), 1)


def targets_from_objects(objects, path) -> list[Target]:
    """Targets validated from parsed target objects.

    Targets validated from the objects :func:`read_target_objects` read from ``path``.
    """
    try:
        return as_targets(objects)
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
    """The single target of a JSON file.

    The single target of a JSON file (one ``{A, B, C}`` object or a one-element list).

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
    problem = target_object_problem(data[0])
    if problem:
        raise InvalidInputError(f"target file {path}: the target {problem}")
    try:
        return as_targets(data)[0]
    except ValueError as exc:
        raise InvalidInputError(f"target file {path}: {exc}") from None


def write_json(path, obj) -> Path:
    """Write an object as strict JSON, atomically.

    Write ``obj`` as strict JSON, atomically (non-finite numbers as ``"inf"``,
    ``"-inf"``, ``"nan"``; parents created); returns the path written.
    """
    return atomic_write_text(path, dumps(obj))
