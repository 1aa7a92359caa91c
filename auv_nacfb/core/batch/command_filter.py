"""N runs' command filters (core/command_filter.py, eq (16)) stepped together.

:class:`BatchCommandFilter` is :class:`~auv_nacfb.core.command_filter.CommandFilter`'s fixed
step transcribed to arrays: the same zero-order-hold coefficients (read from each run's own
scalar filter, so per-run omega_n, zeta, limits and rate limits may differ), the same
expressions in the same order. It involves no transcendental function at run time (the
coefficients are the scalar filters' own floats), so a batched step equals the scalar step
bit for bit (test/test_batch_nacfb.py checks it with ``==``).

State layout: a pair ``(value, rate)`` of (n, N) float64 arrays, row i = channel i of every
run: the scalar ``[[x_cf, x_cf_dot], ...]`` with the run axis last. ``value[i]`` and
``rate[i]`` are the (N,) x_cf and x_cf_dot of channel i. States are never mutated.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.command_filter import CommandFilter

#: (value, rate): (n, N) arrays each.
FilterState = tuple[np.ndarray, np.ndarray]


def _rows(arrays: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
    """Return n (N,) arrays (or an (n, N) array) as one (n, N) float64 array."""
    if isinstance(arrays, np.ndarray) and arrays.ndim == 2:
        return arrays
    return np.array(arrays, dtype=float)


class BatchCommandFilter:
    """The n-channel command filters of N runs, fixed step ``dt`` only.

    Parameters
    ----------
    filters : the N runs' scalar :class:`CommandFilter` (same channel count and ``dt``)

    Raises
    ------
    BatchUnsupported
        If a filter is not a :class:`CommandFilter` (the NACFB bypass), or the channel
        counts or steps differ.
    """

    def __init__(self, filters: Sequence[CommandFilter]) -> None:
        first = filters[0]
        for f in filters:
            if type(f) is not CommandFilter:
                raise BatchUnsupported(f'command filter {type(f).__name__} is not batched')
            if f.dt != first.dt:
                raise BatchUnsupported('sim.dt differs across the runs of a batch')
            if len(f.spec.omega_n) != len(first.spec.omega_n):
                raise BatchUnsupported('command filter channel count differs across runs')
        self.dt = float(first.dt)
        self.n_channels = len(first.spec.omega_n)

        def stack(get) -> np.ndarray:   # (n, N) from each run's (n,) constants
            return np.ascontiguousarray(np.array([get(f) for f in filters], dtype=float).T)

        self.lower = stack(lambda f: f.spec.lower)
        self.upper = stack(lambda f: f.spec.upper)
        self.rate_limit = stack(lambda f: f.spec.rate_limit)
        self.p00 = stack(lambda f: f._phi[:, 0, 0])
        self.p01 = stack(lambda f: f._phi[:, 0, 1])
        self.p10 = stack(lambda f: f._phi[:, 1, 0])
        self.p11 = stack(lambda f: f._phi[:, 1, 1])
        self.g0 = stack(lambda f: f._gamma[:, 0])
        self.g1 = stack(lambda f: f._gamma[:, 1])
        self.decay = stack(lambda f: f._decay)
        self.rate_gain = stack(lambda f: f._rate_gain)
        self.two_zw = stack(lambda f: np.array(f._two_zw))
        # a channel of any run rate-limited: the rate-limited mode is evaluated (masked);
        # otherwise the step is the linear update alone, as the scalar filter's
        self.rate_limited = bool(np.isfinite(self.rate_limit).any())

    def initial_state(self, value: Sequence[np.ndarray] | np.ndarray) -> FilterState:
        """Filter states at rest on ``value`` (n (N,) arrays), clipped to the limits."""
        x = np.clip(_rows(value), self.lower, self.upper)
        return x, np.zeros_like(x)

    def outputs(self, state: FilterState, command: Sequence[np.ndarray] | np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(x_cf, x_cf_dot, x_cf_ddot), (n, N) each: ``CommandFilter.outputs`` transcribed."""
        x, xd = state
        target = np.minimum(np.maximum(_rows(command), self.lower), self.upper)
        rate_cmd = self.rate_gain * (target - x)
        if self.rate_limited:   # clipping to +-inf changes no number, NaN included
            rate_cmd = np.minimum(np.maximum(rate_cmd, -self.rate_limit), self.rate_limit)
        return x, xd, self.two_zw * (rate_cmd - xd)

    def step(self, state: FilterState, command: Sequence[np.ndarray] | np.ndarray
             ) -> FilterState:
        """Filter states after one step of ``dt`` with ``command`` (n (N,) arrays) held.

        ``CommandFilter.step(state, command)`` (fixed step) per run, bit for bit. New
        arrays; ``state`` is not modified.
        """
        x, xd = state
        xc = _rows(command)
        # min(max(xc, lower), upper) as the scalar's conditional expressions (NaN and
        # signed zeros alike)
        clipped = np.where(self.lower > xc, self.lower, xc)
        target = np.where(self.upper < clipped, self.upper, clipped)
        value = self.p00 * x + self.p01 * xd + self.g0 * target
        rate = self.p10 * x + self.p11 * xd + self.g1 * target
        if not self.rate_limited:
            return value, rate
        with np.errstate(invalid='ignore', over='ignore'):
            # scalar: min(max(..)) clip (same floats as above) and the rate-limit test;
            # |desired| > inf never holds, NaN > limit neither: those take the linear step
            desired = self.rate_gain * (target - x)
            on_limit = np.abs(desired) > self.rate_limit
            if not on_limit.any():
                return value, rate
            limited = np.copysign(self.rate_limit, desired)
            gap = xd - limited
            value_rl = x + limited * self.dt + gap * (1.0 - self.decay) / self.two_zw
            rate_rl = limited + gap * self.decay
        return np.where(on_limit, value_rl, value), np.where(on_limit, rate_rl, rate)
