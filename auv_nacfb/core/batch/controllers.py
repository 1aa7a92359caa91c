"""The batched controllers behind one interface, chosen by name from a registry.

A batched controller steps the controllers of N runs of one scenario structure together
(core/controllers: the same law, with (N,) arrays for the floats)::

    bc = make_batch_controller([scenario_i.make_controller() for scenario_i in runs])
    z = bc.initial_state(x, err)             # x: (10, N), err: guidance.BatchPathErrors
    z, tau, telemetry = bc.step(z, x, err)   # once per control step dt

It is built from the N runs' scalar controllers (their parameters, nominal models and
period are read from them) and is the transcription of their ``initial_state`` (fresh start,
``applied=None``) and ``step_floats`` (fixed period, ``dt=None``, ``limits=None``: what
``closed_loop.run`` calls). Structural options it does not batch, or that differ across the
runs, raise :class:`~auv_nacfb.core.batch.common.BatchUnsupported`.

:class:`BatchController` (the interface) lives in core/batch/base.py and is re-exported
here; a batched controller module imports it from ``base`` (this module imports them all).
"""

from __future__ import annotations

from collections.abc import Sequence

from auv_nacfb.core.batch.backstepping import BatchBacksteppingController
from auv_nacfb.core.batch.base import BatchController
from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.batch.nacfb import BatchNacfbController
from auv_nacfb.core.batch.smc import BatchSmcController
from auv_nacfb.core.controllers.base import Controller

#: Batched controllers by name (``controller.type``).
REGISTRY: dict[str, type[BatchController]] = {
    'nacfb': BatchNacfbController,
    'smc': BatchSmcController,
    'backstepping': BatchBacksteppingController,
}


def make_batch_controller(controllers: Sequence[Controller]) -> BatchController:
    """Return the batched controller of the N runs' scalar ``controllers``.

    Raises
    ------
    BatchUnsupported
        The runs mix controller types, or the type has no batched version.
    """
    if not controllers:
        raise BatchUnsupported('a batch needs at least one run')
    kind = controllers[0].name
    for c in controllers:
        if c.name != kind:
            raise BatchUnsupported(f'controller.type differs across runs ({kind}, {c.name})')
    if kind not in REGISTRY:
        raise BatchUnsupported(f'controller.type = {kind} is not batched')
    return REGISTRY[kind](controllers)


__all__ = ['REGISTRY', 'BatchController', 'make_batch_controller']
