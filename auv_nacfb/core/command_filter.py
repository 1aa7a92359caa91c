"""Second-order command filter, eq (16) as corrected, with Farrell et al. (2009) limits.

Per channel, with the raw virtual command x_c and filter states (x_cf, x_cf_dot)::

    d/dt x_cf     = x_cf_dot
    d/dt x_cf_dot = 2 zeta w_n [ S_R( w_n / (2 zeta) (S_M(x_c) - x_cf) ) - x_cf_dot ]

S_M clips to the magnitude limits and S_R to the rate limit. Without limits this is
``x_cf_ddot = -2 zeta w_n x_cf_dot - w_n^2 (x_cf - x_c)``: eq (16) with its typo
(``v_cf_dot - v_c``) corrected (the design brief, section 7). The filter gives the virtual
command's value and its first two derivatives without differentiating anything
analytically.

Discretisation: x_c is held over a control step (zero-order hold). A channel whose rate limit
is inactive at the start of the step is advanced by the exact discretisation of the linear
filter (matrix exponential); a channel on its rate limit follows the exact solution of
``x_cf_ddot = 2 zeta w_n (+-R - x_cf_dot)``. The step response is exact at the samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class FilterSpec:
    """Parameters of an n-channel command filter.

    Attributes
    ----------
    omega_n : (n,) natural frequency, rad/s (> 0)
    zeta : (n,) damping ratio in (0, 1]
    lower, upper : (n,) magnitude limits of the command (may be -inf / inf)
    rate_limit : (n,) limit on |x_cf_dot| in units/s (inf = none)
    """

    omega_n: np.ndarray
    zeta: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    rate_limit: np.ndarray


class CommandFilter:
    """An n-channel command filter discretised for a fixed step ``dt``.

    The filter's state is an (n, 2) array [[x_cf, x_cf_dot], ...] owned by the caller.
    """

    def __init__(self, spec: FilterSpec, dt: float) -> None:
        self.spec = spec
        self.dt = dt
        n = len(spec.omega_n)
        self._phi = np.empty((n, 2, 2))
        self._gamma = np.empty((n, 2))
        for i, (wn, zeta) in enumerate(zip(spec.omega_n, spec.zeta, strict=True)):
            a = np.array(((0.0, 1.0, 0.0), (-wn * wn, -2.0 * zeta * wn, wn * wn),
                          (0.0, 0.0, 0.0)))
            m = expm(a * dt)  # augmented matrix: [Phi Gamma; 0 1]
            self._phi[i] = m[:2, :2]
            self._gamma[i] = m[:2, 2]
        self._decay = np.exp(-2.0 * spec.zeta * spec.omega_n * dt)
        self._rate_gain = spec.omega_n / (2.0 * spec.zeta)
        # plain-float copies for the scalar hot path
        self._phi_l = self._phi.tolist()
        self._gamma_l = self._gamma.tolist()
        self._decay_l = self._decay.tolist()
        self._rate_gain_l = self._rate_gain.tolist()
        self._rate_l = spec.rate_limit.astype(float).tolist()
        self._lower = spec.lower.astype(float).tolist()
        self._upper = spec.upper.astype(float).tolist()
        self._two_zw = (2.0 * spec.zeta * spec.omega_n).tolist()

    def initial_state(self, value: np.ndarray) -> np.ndarray:
        """Filter state at rest on ``value`` (clipped to the magnitude limits)."""
        state = np.zeros((len(self.spec.omega_n), 2))
        state[:, 0] = np.clip(value, self.spec.lower, self.spec.upper)
        return state

    def outputs(self, state: np.ndarray, command: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_cf, x_cf_dot, x_cf_ddot) at the start of the step for the held ``command``."""
        value, rate, accel = self.outputs_list(state.tolist(), command.tolist())
        return np.array(value), np.array(rate), np.array(accel)

    def outputs_list(self, state: list, command: list) -> tuple[list, list, list]:
        """:meth:`outputs` on Python lists (the controllers' hot path: n is 2 or 3)."""
        value, rate, accel = [], [], []
        for i, ((x, xd), xc) in enumerate(zip(state, command, strict=True)):
            target = min(max(xc, self._lower[i]), self._upper[i])
            rate_cmd = min(max(self._rate_gain_l[i] * (target - x), -self._rate_l[i]),
                           self._rate_l[i])
            value.append(x)
            rate.append(xd)
            accel.append(self._two_zw[i] * (rate_cmd - xd))
        return value, rate, accel

    def step(self, state: np.ndarray, command: np.ndarray) -> np.ndarray:
        """Filter state after one step of length ``dt`` with ``command`` held (new array)."""
        return np.array(self.step_list(state.tolist(), command.tolist()))

    def step_list(self, state: list, command: list) -> list:
        """:meth:`step` on Python lists: [[x_cf, x_cf_dot], ...] after one step."""
        out = []
        for i, ((x, xd), xc) in enumerate(zip(state, command, strict=True)):
            target = min(max(xc, self._lower[i]), self._upper[i])
            limit = self._rate_l[i]
            desired = self._rate_gain_l[i] * (target - x)
            if abs(desired) > limit:  # on the rate limit: exact solution of that mode
                rate = math.copysign(limit, desired)
                gap = xd - rate
                decay = self._decay_l[i]
                out.append([x + rate * self.dt + gap * (1.0 - decay) / self._two_zw[i],
                            rate + gap * decay])
            else:  # linear filter: exact zero-order-hold discretisation
                (p00, p01), (p10, p11) = self._phi_l[i]
                g0, g1 = self._gamma_l[i]
                out.append([p00 * x + p01 * xd + g0 * target, p10 * x + p11 * xd + g1 * target])
        return out


def step_response(t: np.ndarray, omega_n: float, zeta: float) -> np.ndarray:
    """Closed-form unit step response of the unlimited filter from rest (for tests/docs)."""
    if zeta < 1.0:
        wd = omega_n * math.sqrt(1.0 - zeta * zeta)
        phase = math.acos(zeta)
        return 1.0 - np.exp(-zeta * omega_n * t) * np.sin(wd * t + phase) / math.sqrt(
            1.0 - zeta * zeta)
    return 1.0 - np.exp(-omega_n * t) * (1.0 + omega_n * t)
