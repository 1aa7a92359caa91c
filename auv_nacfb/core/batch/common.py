"""What every batched module shares: the unsupported-option error and per-run parameters."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class BatchUnsupported(ValueError):
    """A structural option the batched engine does not batch (or that differs across runs).

    The message is one line naming the parameter, e.g.
    ``controller.nacfb.adaptation = composite is not batched``; the planner runs such
    scenarios with the scalar engine.
    """


def uniform(values: Sequence[float]) -> float | np.ndarray:
    """Return one float when all N ``values`` are equal, else an (N,) float64 array.

    A parameter identical across the runs broadcasts as a plain float (cheaper), with the
    same floats as the array.
    """
    arr = np.array(values, dtype=float)
    first = arr[0]
    if np.all(arr == first) and np.all(np.signbit(arr) == np.signbit(first)):
        return float(first)
    return arr
