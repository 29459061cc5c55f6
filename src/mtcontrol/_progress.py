"""Progress bars over optimizer iterations."""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np

__all__ = ["progress_callback"]


@contextmanager
def progress_callback(enabled: bool, desc: str, total=None):
    """A tqdm bar over optimizer iterations, as an optimizer ``callback(it, costs)``.

    Yields ``None`` (no callback) when ``enabled`` is false; the bar shows the best cost.
    """
    if not enabled:
        yield None
        return
    from tqdm.auto import tqdm
    with tqdm(total=total, desc=desc, unit="it", leave=False) as bar:
        def callback(it, costs):
            bar.update(1)
            bar.set_postfix(cost=f"{np.min(costs):.4g}")
        yield callback
