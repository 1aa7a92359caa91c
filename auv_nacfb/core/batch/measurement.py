"""The navigation solution of N runs (core/measurement.py), drawn block by block.

Run i's errors are ``measurement.error_sequence(params[i], dt, n_steps)``, bit for bit: its
Generator ``default_rng(params[i].seed)`` draws the (n, 10) white noise first, then the (10,)
initial bias, then the (n - 1, 10) bias innovations. To hand the errors out block by block
(never the (n, 10, N) array) each run keeps two Generators of that seed: one draws the noise
in consecutive chunks (the numbers of one big draw), the other is first moved past the
n x 10 noise normals (drawn in chunks and dropped) and then draws the initial bias and the
innovations in chunks. The bias recursion b_j = a b_{j-1} + s n_j and e_j = b_j + noise_j
are the scalar code's operations on every element.

:class:`BatchNavigation` is ``measurement.Navigation`` for N runs: y_k = x_m + e_m with
m = ``sample_index(k, latency, period)``; the latency and the navigation period must be the
same for every run of a batch (they are structure: ``BatchUnsupported`` otherwise).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.measurement import MeasurementParams, sample_index
from auv_nacfb.core.vehicle import N_STATE

#: Noise normals drawn per chunk while a bias Generator is moved past them (rows of 10).
_SKIP_ROWS = 4096


class BatchNavigation:
    """N runs' navigation errors and held solutions (module docstring).

    Parameters
    ----------
    params : sequence of MeasurementParams
        Each run's ``measurement`` section (enabled; the same latency and period).
    dt : float
        Control step, s.
    n_steps : int
        Steps of a run.
    """

    def __init__(self, params: Sequence[MeasurementParams], dt: float, n_steps: int) -> None:
        if not params:
            raise ValueError('params must hold at least one MeasurementParams')
        for name in ('latency_steps', 'period_steps'):
            if len({getattr(p, name) for p in params}) > 1:
                what = 'latency' if name == 'latency_steps' else 'rate'
                raise BatchUnsupported(f'measurement.{what} differs between the runs of a batch')
        self.n_runs = len(params)
        self.n_steps = int(n_steps)
        self.latency = params[0].latency_steps
        self.period = params[0].period_steps
        # (10, N) per-run constants of error_sequence
        self._noise_std = np.array([p.noise_std for p in params], dtype=float).T.copy()
        bias_std = np.array([p.bias_std for p in params], dtype=float)
        a = np.exp(-dt / np.array([p.bias_time_constant for p in params], dtype=float))
        self._a = a.T.copy()
        self._b = (bias_std * np.sqrt(1.0 - a * a)).T.copy()
        self._noise_rngs = [np.random.default_rng(p.seed) for p in params]
        self._bias_rngs = []
        first = np.empty((N_STATE, self.n_runs))
        for i, p in enumerate(params):
            rng = np.random.default_rng(p.seed)
            left = self.n_steps
            while left > 0:   # move past the noise normals, which error_sequence draws first
                rows = min(left, _SKIP_ROWS)
                rng.standard_normal((rows, N_STATE))
                left -= rows
            first[:, i] = rng.standard_normal(N_STATE) * bias_std[i]
            self._bias_rngs.append(rng)
        self._bias = first          # b_j of the last step handed out (b_0 before any)
        self._next = 0              # the next step whose error is drawn
        self._errors: np.ndarray | None = None   # the current block (count, 10, N)
        self._block_start = 0
        self._solutions: dict[int, np.ndarray] = {}

    def _draw(self, start: int, count: int) -> None:
        """Draw e_j for j in [start, start + count) (consecutive blocks only)."""
        if start != self._next:
            raise ValueError(f'blocks must be consecutive: expected step {self._next}, '
                             f'got {start}')
        count = max(0, min(count, self.n_steps - start))
        noise = np.empty((count, N_STATE, self.n_runs))
        innovations = np.empty((count, N_STATE, self.n_runs))
        rows = count - (1 if start == 0 else 0)   # b_0 needs no innovation
        for i in range(self.n_runs):
            noise[:, :, i] = self._noise_rngs[i].standard_normal((count, N_STATE))
            if rows > 0:
                innovations[count - rows:, :, i] = self._bias_rngs[i].standard_normal(
                    (rows, N_STATE))
        noise *= self._noise_std
        bias = self._bias
        errors = np.empty_like(noise)
        for j in range(count):
            if start + j > 0:   # error_sequence: value = a_i value + b_i draw
                bias = self._a * bias + self._b * innovations[j]
            errors[j] = bias + noise[j]
        self._bias = bias
        self._errors, self._block_start = errors, start
        self._next = start + count

    def errors(self, k: int) -> np.ndarray:
        """Return e_k (10, N), drawing the next block when step k is past the current one."""
        while self._errors is None or k >= self._block_start + len(self._errors):
            if self._next >= self.n_steps:
                raise IndexError(f'step {k} is past the run ({self.n_steps} steps)')
            self._draw(self._next, _SKIP_ROWS)
        return self._errors[k - self._block_start]

    def measure(self, k: int, x_true: np.ndarray) -> np.ndarray:
        """Record y_k from the true (10, N) state of step k; return the one delivered at k.

        ``Navigation.measure`` for N runs: called for k = 0, 1, 2, ... in order.
        """
        if k % self.period == 0:
            self._solutions[k] = x_true + self.errors(k)
        m = sample_index(k, self.latency, self.period)
        for old in [j for j in self._solutions if j < m]:
            del self._solutions[old]
        return self._solutions[m]
