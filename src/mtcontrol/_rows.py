"""Validation of the result rows of a sweep, as read back from ``results.jsonl``.

A row counts as complete only if every field has its type and range and the row is
consistent (one finite, nonnegative error per target, summing to the cost).  A row
that parses but fails these checks was not left by a kill (a kill leaves a truncated
last line), so the store reports it with its file and line instead of reusing it.
"""

from __future__ import annotations

import math

from .fitting import METHODS

__all__ = ["row_problem"]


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
    """What is wrong with ``row`` (a parsed JSON line), or ``None`` if it is a complete,
    valid row with every name of ``fields``."""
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
