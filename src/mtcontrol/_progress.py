"""Progress bars: the one rule for when they show, and the bar over optimizer iterations.

The rule (:func:`show_progress`): ``progress=True`` shows a bar, ``False`` hides it and
``None`` shows it only when standard error is a terminal, so that a log file never
fills with carriage-return updates.  The command line passes ``None`` unless
``--progress`` or ``--no-progress`` is given.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager

import numpy as np

__all__ = ["show_progress", "progress_callback", "status"]


def show_progress(progress) -> bool:
    """Whether to draw a bar: ``progress`` if it is a bool, else whether stderr is a TTY."""
    if progress is None:
        stream = sys.stderr
        return bool(stream is not None and hasattr(stream, "isatty") and stream.isatty())
    return bool(progress)


@contextmanager
def progress_callback(enabled, desc: str, total=None):
    """A tqdm bar over optimizer iterations, as an optimizer ``callback(it, costs)``.

    Yields ``None`` (no callback) when :func:`show_progress` ``(enabled)`` is false; the
    bar shows the best cost.
    """
    if not show_progress(enabled):
        yield None
        return
    from tqdm.auto import tqdm
    with tqdm(total=total, desc=desc, unit="it", leave=False, file=sys.stderr) as bar:
        def callback(it, costs):
            bar.update(1)
            bar.set_postfix(cost=f"{np.min(costs):.4g}")
        yield callback


def status(enabled, text: str) -> None:
    """One line on stderr announcing a set-up phase (only where a bar would show), so a
    long preparation before the first iteration is not silent."""
    if show_progress(enabled):
        print(f"{text} ...", file=sys.stderr, flush=True)
