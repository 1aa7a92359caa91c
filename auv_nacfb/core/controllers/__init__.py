"""Controllers behind one interface (base.Controller), chosen by name from a registry.

:data:`REGISTRY` maps each controller's name (``controller.type``) to its parameter class
(validated from the ``controller.<name>`` section) and its controller class, so a new
controller is one entry here; :data:`CONTROLLER_TYPES` (the CLI choices, the ROS parameter
choices, the sweep's check) comes from it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

from auv_nacfb.core.controllers.backstepping import (
    BACKSTEPPING_PARAMETERS,
    BacksteppingController,
    BacksteppingParams,
)
from auv_nacfb.core.controllers.base import Controller
from auv_nacfb.core.controllers.nacfb import NACFB_PARAMETERS, NacfbController, NacfbParams
from auv_nacfb.core.controllers.smc import SMC_PARAMETERS, SmcController, SmcParams
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.validate import Param
from auv_nacfb.core.vehicle import VehicleParams


class ControllerEntry(NamedTuple):
    """What the registry knows of one controller."""

    params: Any                        # class with from_config(section, prefix)
    controller: type[Controller]       # class(params, nominal, dt)
    parameters: Mapping[str, Param]    # declarations of its section (sub-sections dotted)


REGISTRY: dict[str, ControllerEntry] = {
    'nacfb': ControllerEntry(NacfbParams, NacfbController, NACFB_PARAMETERS),
    'smc': ControllerEntry(SmcParams, SmcController, SMC_PARAMETERS),
    'backstepping': ControllerEntry(BacksteppingParams, BacksteppingController,
                                    BACKSTEPPING_PARAMETERS),
}
#: Controller names, in the order the CLI and the docs list them.
CONTROLLER_TYPES: tuple[str, ...] = tuple(REGISTRY)


def entry(kind: str) -> ControllerEntry:
    """Return the registry entry of ``kind``, or raise ConfigError naming the choices."""
    if kind not in REGISTRY:
        raise ConfigError('controller.type', kind, 'must be one of ' + ', '.join(REGISTRY))
    return REGISTRY[kind]


def make_controller(kind: str, params: Any, nominal: VehicleParams, dt: float) -> Controller:
    """Build the controller ``kind`` from its parsed parameters, nominal model and period (s)."""
    return entry(kind).controller(params, nominal, dt)


__all__ = ['CONTROLLER_TYPES', 'REGISTRY', 'Controller', 'ControllerEntry', 'entry',
           'make_controller']
