"""The disturbances of eq (47) for N runs, drawn block by block: GaussMarkov.sequence, per run.

Run i's disturbance is ``GaussMarkov(params[i], dt).sequence(default_rng(seeds[i]),
n_steps)``, bit for bit: the same a = exp(-dt/T) and b = K sqrt((1 - a^2) / (2 T)) (computed
by that class), the same normals (each run's own Generator, drawn step-major as (rows, 5) as
the scalar code does; a Generator's ``standard_normal`` drawn in consecutive chunks gives the
numbers of one big draw, test/test_batch_plant.py checks it) and the same recursion
d[k+1] = a d[k] + b n[k] on every element. Only one block of normals is held at a time, so a
1000-run, 20000-step study never allocates the (n_steps, 5, N) array.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_nacfb.core.disturbance import DisturbanceParams, GaussMarkov
from auv_nacfb.core.vehicle import N_DISTURBANCE


class BatchDisturbance:
    """d_k of eq (47) for N runs, handed out in consecutive blocks of steps.

    Parameters
    ----------
    params : sequence of DisturbanceParams
        K, T and ``enabled`` of each run (a disabled run's disturbance is zero and draws no
        normals, as in the scalar code).
    seeds : sequence of int
        Each run's ``sim.seed`` (its Generator is ``np.random.default_rng(seed)``).
    dt : float
        Step, s (the same for every run).
    n_steps : int
        Steps of a run: d_0 .. d_{n_steps - 1} (d_0 = 0, the paper's runs start undisturbed).
    """

    def __init__(self, params: Sequence[DisturbanceParams], seeds: Sequence[int], dt: float,
                 n_steps: int) -> None:
        if len(params) != len(seeds) or len(params) == 0:
            raise ValueError(f'params and seeds must be non-empty and of equal length, got '
                             f'{len(params)} and {len(seeds)}')
        if n_steps < 0:
            raise ValueError(f'n_steps must be >= 0, got {n_steps}')
        self.n_runs = len(params)
        self.n_steps = int(n_steps)
        self.dt = float(dt)
        self.params = tuple(params)
        self.seeds = tuple(int(seed) for seed in seeds)
        models = [GaussMarkov(p, self.dt) for p in self.params]
        self.enabled = np.array([model.enabled for model in models], dtype=bool)
        # (5, N) coefficients; a disabled run gets a = b = 0 and zero normals: exact +0.0
        self._a = np.zeros((N_DISTURBANCE, self.n_runs))
        self._b = np.zeros((N_DISTURBANCE, self.n_runs))
        for i, model in enumerate(models):
            if model.enabled:
                self._a[:, i] = model.a
                self._b[:, i] = model.b
        self._restart()

    def _restart(self) -> None:
        """Start every run's Generator and the recursion again at k = 0."""
        self._rngs = [np.random.default_rng(seed) if on else None
                      for seed, on in zip(self.seeds, self.enabled.tolist(), strict=True)]
        self._value = np.zeros((N_DISTURBANCE, self.n_runs))   # d_{next - 1}
        self._next = 0

    def block(self, start: int, count: int) -> np.ndarray:
        """Return d_k for k in [start, start + count) as a (count, 5, N) array.

        Blocks must be consecutive (``start`` is where the previous one ended; ``start = 0``
        starts again). A block crossing the end of the run is cut there, like slicing the
        scalar sequence: its first axis is ``min(count, n_steps - start)`` long.

        Raises
        ------
        ValueError
            If ``start`` is neither 0 nor the end of the previous block, or ``count`` < 0.
        """
        if count < 0:
            raise ValueError(f'count must be >= 0, got {count}')
        if start == 0 and self._next != 0:
            self._restart()
        if start != self._next:
            raise ValueError(f'start must continue the previous block at {self._next}, got '
                             f'{start}')
        end = max(min(start + count, self.n_steps), start)
        out = np.empty((end - start, N_DISTURBANCE, self.n_runs))
        if end == start:
            return out
        first = start
        if start == 0:   # d_0 = 0
            out[0] = 0.0
            first = 1
        rows = end - first   # normals n[first - 1 .. end - 2]
        if rows > 0:
            # each run's normals contiguous (its draw of (rows, 5), flat), then one transpose
            per_run = np.zeros((self.n_runs, rows * N_DISTURBANCE))
            for i, rng in enumerate(self._rngs):
                if rng is not None:
                    rng.standard_normal(out=per_run[i])
            noise = per_run.T.reshape(rows, N_DISTURBANCE, self.n_runs)
            a, b = self._a, self._b
            value = self._value
            for j in range(rows):   # d[k+1] = a d[k] + b n[k] (GaussMarkov.sequence)
                value = a * value + b * noise[j]
                out[first - start + j] = value
            self._value = value
        self._next = end
        return out
