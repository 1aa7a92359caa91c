"""Controllers behind one interface (base.Controller), chosen by name."""

from __future__ import annotations

from typing import TYPE_CHECKING

from auv_nacfb.core import validate as cv
from auv_nacfb.core.controllers.base import Controller
from auv_nacfb.core.errors import ConfigError

if TYPE_CHECKING:
    from auv_nacfb.core.scenario import Scenario


def nominal_model(scenario: Scenario):
    """Return the vehicle model a controller believes in (``controller.nominal_*_scale``).

    Inertias are the true ones times ``nominal_inertia_scale`` (model-error studies, e.g.
    0.7 or 1.3); damping coefficients (used by SMC and backstepping only) times
    ``nominal_damping_scale``. The actuator limits are known exactly.
    """
    from auv_nacfb.core.vehicle import VehicleParams

    ctrl = scenario.controller_config
    i_scale = cv.number(ctrl, 'nominal_inertia_scale', 'controller', low=0.1, high=10.0)
    d_scale = cv.number(ctrl, 'nominal_damping_scale', 'controller', low=0.0, high=10.0)
    r_scale = cv.number(ctrl, 'nominal_restoring_scale', 'controller', low=0.0, high=10.0)
    v = scenario.vehicle
    return VehicleParams(
        m11=v.m11 * i_scale, m22=v.m22 * i_scale, m33=v.m33 * i_scale,
        m55=v.m55 * i_scale, m66=v.m66 * i_scale,
        restoring_moment=v.restoring_moment * r_scale,
        damping_linear=tuple(c * d_scale for c in v.damping_linear),
        damping_quadratic=tuple(c * d_scale for c in v.damping_quadratic),
        damping_cubic=tuple(c * d_scale for c in v.damping_cubic),
        tau_max=v.tau_max)


def make_controller(scenario: Scenario, name: str | None = None) -> Controller:
    """Build the controller ``name`` (default: ``controller.type``) for a scenario."""
    name = name or scenario.controller_type
    ctrl = scenario.controller_config
    nominal = nominal_model(scenario)
    dt = scenario.sim.dt
    if name == 'nacfb':
        from auv_nacfb.core.controllers.nacfb import NacfbController, NacfbParams
        return NacfbController(NacfbParams.from_config(cv.section(ctrl, 'nacfb', 'controller')),
                               nominal, dt)
    if name == 'smc':
        from auv_nacfb.core.controllers.smc import SmcController, SmcParams
        return SmcController(SmcParams.from_config(cv.section(ctrl, 'smc', 'controller')),
                             nominal, dt)
    if name == 'backstepping':
        from auv_nacfb.core.controllers.backstepping import (
            BacksteppingController,
            BacksteppingParams,
        )
        return BacksteppingController(
            BacksteppingParams.from_config(cv.section(ctrl, 'backstepping', 'controller')),
            nominal, dt)
    raise ConfigError('controller.type', name, 'must be one of nacfb, smc, backstepping')


__all__ = ['Controller', 'make_controller', 'nominal_model']
