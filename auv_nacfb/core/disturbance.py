"""Environmental disturbances, eq (47): d + T d_dot = K w.

Each component is a first-order Gauss-Markov process driven by continuous-time Gaussian
white noise w of unit intensity (E[w(t) w(t')] = delta(t - t')). Its stationary variance is
K^2 / (2 T). The exact discretisation over a step dt (no Euler error, any dt) is::

    d[k+1] = a d[k] + K sqrt((1 - a^2) / (2 T)) n[k],   a = exp(-dt / T),  n[k] ~ N(0, 1)

The noise comes from an explicit ``numpy.random.Generator`` seeded from the configuration,
drawn one (5,) vector per step, so a run is the same whoever steps it (batch or ROS node).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core.validate import Param, declare

#: The ``disturbance`` section (config/paper_spiral.yaml).
DISTURBANCE_PARAMETERS = declare(
    Param('enabled', 'bool', '', 'eq (47) disturbances on/off'),
    Param('gain', 'double[]', 'N sqrt(s), N m sqrt(s)', 'K of eq (47) for u, v, w, q, r',
          length=5, low=0.0),
    Param('time_constant', 'double[]', 's', 'T of eq (47) for u, v, w, q, r', length=5,
          low=0.0, low_open=True),
)


@dataclass(frozen=True)
class DisturbanceParams:
    """K (N s^0.5 or N m s^0.5, see the module doc) and T (s) of eq (47), for u, v, w, q, r.

    The initial disturbance is zero: the paper's runs start undisturbed.
    """

    gain: tuple[float, ...]
    time_constant: tuple[float, ...]
    enabled: bool = True

    @classmethod
    def from_config(cls, section: Mapping, prefix: str = 'disturbance') -> DisturbanceParams:
        """Validate the ``disturbance`` section (:data:`DISTURBANCE_PARAMETERS`)."""
        p = DISTURBANCE_PARAMETERS
        return cls(gain=p['gain'].read(section, prefix),
                   time_constant=p['time_constant'].read(section, prefix),
                   enabled=p['enabled'].read(section, prefix))


class GaussMarkov:
    """Exact discretisation of eq (47) for a fixed step ``dt``."""

    def __init__(self, params: DisturbanceParams, dt: float) -> None:
        self.params = params
        k = np.asarray(params.gain, dtype=float)
        tc = np.asarray(params.time_constant, dtype=float)
        self.a = np.exp(-dt / tc)
        self.b = k * np.sqrt((1.0 - self.a ** 2) / (2.0 * tc))
        self.stationary_std = k / np.sqrt(2.0 * tc)
        self.enabled = params.enabled

    def step(self, d: np.ndarray, noise: np.ndarray) -> np.ndarray:
        """d[k+1] from d[k] and one standard normal draw ``noise`` (5,)."""
        if not self.enabled:
            return np.zeros_like(d)
        return self.a * d + self.b * noise

    def sequence(self, rng: np.random.Generator, n_steps: int) -> np.ndarray:
        """d[0..n_steps-1] in one go: the same numbers as stepping with one draw per step.

        The recursion d[k+1] = a d[k] + b n[k] runs on plain floats, channel by channel:
        the arithmetic of :meth:`step` bit for bit, and no filter library to import (the
        ``scipy.signal.lfilter`` it replaces cost ~0.5 s of import in every first run).
        """
        d = np.zeros((n_steps, len(self.a)))
        if not self.enabled or n_steps < 2:
            return d
        noise = rng.standard_normal((n_steps - 1, len(self.a)))
        for i, (a, b) in enumerate(zip(self.a.tolist(), self.b.tolist(), strict=True)):
            value = 0.0
            channel = [value]
            append = channel.append
            for draw in noise[:, i].tolist():
                value = a * value + b * draw
                append(value)
            d[:, i] = channel
        return d
