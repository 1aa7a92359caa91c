"""Latency samples of the plant's realtime loop, for ``python -m auv_nacfb.bench_realtime``.

Opt-in: with ``AUV_NACFB_LATENCY_FILE=<path>`` in its environment, ``plant_sim`` records on
the steady clock (``CLOCK_MONOTONIC``, integer ns) the publication time of each odometry
stamp, the receipt time of each ``/auv/wrench_cmd`` stamp and the time of each realtime
tick with whether the command it applied was the one stamped for the previous state. The
samples live in preallocated rings (the last :data:`CAPACITY` of each) and are written to
``<path>`` (``numpy.savez``) when the run ends. Without the variable every hook is a no-op.
"""

from __future__ import annotations

import os
import time

import numpy as np

#: Environment variable naming the file the samples are written to at the end of the run.
ENV_FILE = 'AUV_NACFB_LATENCY_FILE'
#: Samples kept per ring: 2**17 steps are 21 min at 100 Hz.
CAPACITY = 1 << 17


class _Ring:
    """Preallocated (CAPACITY, 2) int64 ring of (key, steady ns) rows."""

    def __init__(self) -> None:
        self.rows = np.zeros((CAPACITY, 2), dtype=np.int64)
        self.n = 0

    def add(self, key: int, ns: int) -> None:
        row = self.rows[self.n % CAPACITY]
        row[0] = key
        row[1] = ns
        self.n += 1

    def ordered(self) -> np.ndarray:
        """Return the rows held, oldest first."""
        if self.n <= CAPACITY:
            return self.rows[:self.n].copy()
        start = self.n % CAPACITY
        return np.concatenate((self.rows[start:], self.rows[:start]))


class LatencyRecorder:
    """Steady-clock samples of odometry publications, command receipts and ticks."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.published_at = _Ring()   # (odometry stamp ns, steady ns just before publish)
        self.received_at = _Ring()    # (wrench_cmd stamp ns, steady ns at the callback)
        self.ticks = _Ring()          # (1 if the command was fresh else 0, steady ns)
        self.written = False

    def published(self, stamp_ns: int) -> None:
        """Record that the odometry stamped ``stamp_ns`` is being published now."""
        self.published_at.add(stamp_ns, time.monotonic_ns())

    def received(self, stamp_ns: int) -> None:
        """Record that the command stamped ``stamp_ns`` arrived now."""
        self.received_at.add(stamp_ns, time.monotonic_ns())

    def tick(self, fresh: bool) -> None:
        """Record a realtime step; ``fresh``: its command was stamped for the previous state."""
        self.ticks.add(int(fresh), time.monotonic_ns())

    def write(self, step_ns: int) -> None:
        """Write the samples to the file (once; ``step_ns``: the plant's dt in ns)."""
        if self.written:
            return
        self.written = True
        with open(self.path, 'wb') as sink:
            np.savez(sink, published=self.published_at.ordered(),
                     received=self.received_at.ordered(), ticks=self.ticks.ordered(),
                     step_ns=np.int64(step_ns))


class _NoRecorder:
    """The recorder when no file is asked for: every hook does nothing."""

    def published(self, stamp_ns: int) -> None:
        """Do nothing."""

    def received(self, stamp_ns: int) -> None:
        """Do nothing."""

    def tick(self, fresh: bool) -> None:
        """Do nothing."""

    def write(self, step_ns: int) -> None:
        """Do nothing."""


def recorder_from_environment() -> LatencyRecorder | _NoRecorder:
    """Return a recorder writing to ``$AUV_NACFB_LATENCY_FILE``, or a no-op one."""
    path = os.environ.get(ENV_FILE)
    return LatencyRecorder(path) if path else _NoRecorder()
