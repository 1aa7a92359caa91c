"""Batched NACFB (core/controllers/nacfb.py) - work in progress."""

from __future__ import annotations

from collections.abc import Sequence

from auv_nacfb.core.batch.base import BatchController
from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.controllers.base import Controller


class BatchNacfbController(BatchController):
    """Placeholder until the transcription lands."""

    name = 'nacfb'

    def __init__(self, controllers: Sequence[Controller]) -> None:
        raise BatchUnsupported('controller.type = nacfb is not batched yet')

    def initial_state(self, x, err):  # noqa: D102
        raise NotImplementedError

    def step(self, z, x, err):  # noqa: D102
        raise NotImplementedError
