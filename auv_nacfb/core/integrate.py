"""Fixed-step integration, kept apart from the models it integrates."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

Derivative = Callable[..., np.ndarray]


def rk4_step(f: Derivative, t: float, x: np.ndarray, dt: float, *args: object) -> np.ndarray:
    """One classical fourth-order Runge-Kutta step of ``dx/dt = f(t, x, *args)``.

    ``args`` (inputs, disturbances, parameters) are held constant over the step (zero-order
    hold), which is how a sampled-data controller drives a plant. Returns a new array; ``x``
    is not modified. Local error O(dt^5).
    """
    half = 0.5 * dt
    k1 = f(t, x, *args)
    k2 = f(t + half, x + half * k1, *args)
    k3 = f(t + half, x + half * k2, *args)
    k4 = f(t + dt, x + dt * k3, *args)
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
