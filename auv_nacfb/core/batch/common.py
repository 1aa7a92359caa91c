"""What every module of the batched engine shares: its refusal and the per-run value rule."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class BatchUnsupported(ValueError):
    """A scenario option the batched engine does not step (run such scenarios scalar).

    The message is one line naming the parameter, e.g.
    ``controller.nacfb.adaptation = composite is not batched``. Also raised when a
    structural option differs between the runs of one batch.
    """


def uniform(values: Sequence[float]) -> float | np.ndarray:
    """Return one per-run parameter: a float when all N values are equal, else (N,) float64.

    A plain float broadcasts against (N,) arrays with the same IEEE result per element and is
    faster. The values are compared bit for bit (0.0 and -0.0 differ: they can give zeros of
    different sign downstream), so the float is exactly each run's value.

    Parameters
    ----------
    values : sequence of float
        One value per run (N >= 1).

    Returns
    -------
    float or np.ndarray
        ``float(values[0])`` or ``np.array(values, dtype=float)`` (contiguous, a copy).
    """
    array = np.array(values, dtype=float)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f'values must be a non-empty sequence of floats, got shape '
                         f'{array.shape}')
    bits = array.view(np.int64)
    if bool(np.all(bits == bits[0])):
        return float(array[0])
    return array
