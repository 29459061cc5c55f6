"""Reading and writing target sets as JSON.

Schema of a targets file: a JSON list of objects ``{"A": [[...]], "B": [[...]],
"C": [[...]]}`` (row-major nested lists; an optional ``"D"`` must be all zeros and an
optional ``"name"`` labels the target), or an object ``{"targets": [...]}`` holding
such a list.  A :class:`~mtcontrol.fit.FitResult` file is also accepted: its targets
are read.
"""

from __future__ import annotations

import json
from pathlib import Path


from .targets import Target, as_targets

__all__ = ["load_targets", "save_targets", "targets_to_json", "read_json"]


def read_json(path, what: str):
    """Parse a JSON file; errors name ``what`` and the path (``"cannot read targets file ..."``)."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {what} {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} {path} is not valid JSON: {exc}") from None


def load_targets(path) -> list[Target]:
    """Read and validate targets from a JSON file (schema in the module docstring).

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
        raise ValueError(f"targets file {path}: expected a list of {{A, B, C}} objects")
    for i, item in enumerate(data):
        if not isinstance(item, dict):
            raise ValueError(f"targets file {path}: target {i} is not an object with A, B, C")
    try:
        return as_targets(data)
    except ValueError as exc:
        raise ValueError(f"targets file {path}: {exc}") from None


def targets_to_json(targets) -> list[dict]:
    """Targets as the JSON-ready list of ``{A, B, C}`` objects."""
    return [{"A": t.A.tolist(), "B": t.B.tolist(), "C": t.C.tolist()} for t in as_targets(targets)]


def save_targets(path, targets) -> Path:
    """Write targets to ``path`` in the schema that :func:`load_targets` reads."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(targets_to_json(targets), indent=1))
    return path
