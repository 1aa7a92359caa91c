"""The interface of a batched controller (core/batch/controllers.py has the registry).

Its own module so that each batched controller (core/batch/nacfb.py, smc.py, ...) can
subclass it while the registry imports them all, without an import cycle.
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import Any

import numpy as np

from auv_nacfb.core.controllers.base import COMMON_TELEMETRY, Controller


class BatchController(abc.ABC):
    """N runs' controllers of one type stepped together (core/batch/controllers.py)."""

    name: str = ''
    telemetry_labels: tuple[str, ...] = COMMON_TELEMETRY

    @abc.abstractmethod
    def __init__(self, controllers: Sequence[Controller]) -> None:
        """Read the N runs' parameters, nominal models and period from ``controllers``."""

    @abc.abstractmethod
    def initial_state(self, x: np.ndarray, err: Any) -> Any:
        """Return the controller states at the first measurement ``x`` (10, N), fresh start."""

    @abc.abstractmethod
    def step(self, z: Any, x: np.ndarray, err: Any
             ) -> tuple[Any, tuple[np.ndarray, np.ndarray, np.ndarray], tuple]:
        """(next state, commanded tau as 3 (N,) arrays, telemetry in telemetry_labels order).

        Telemetry entries are (N,) arrays or floats (a value equal in every run).
        """
