"""A complete, validated run description built from the merged configuration mapping."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core import validate as cv
from auv_nacfb.core.disturbance import DisturbanceParams
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.paths import Path, desired_path_points, make_path
from auv_nacfb.core.vehicle import N_STATE, VehicleParams

CONTROLLER_TYPES = ('nacfb', 'smc', 'backstepping')


@dataclass(frozen=True)
class SimParams:
    """``sim`` section: step, horizon, seed, initial state and the pitch safety bound."""

    dt: float
    duration: float
    seed: int
    initial_state: tuple[float, ...]
    max_abs_pitch: float

    @classmethod
    def from_config(cls, sec: Mapping, prefix: str = 'sim') -> SimParams:
        """Validate the ``sim`` section."""
        dt = cv.number(sec, 'dt', prefix, low=0.0, high=1.0, low_open=True)
        duration = cv.number(sec, 'duration', prefix, low=0.0, high=1e6, low_open=True)
        if duration < dt:
            raise ConfigError(f'{prefix}.duration', duration, f'must be >= sim.dt = {dt:g} s')
        max_pitch = cv.number(sec, 'max_abs_pitch', prefix, low=0.0, high=math.pi / 2,
                              low_open=True, high_open=True)
        x0 = cv.vector(sec, 'initial_state', prefix, N_STATE)
        if abs(x0[3]) >= max_pitch:
            raise ConfigError(f'{prefix}.initial_state[3]', x0[3],
                              f'pitch must be inside (-{max_pitch:g}, {max_pitch:g}) rad')
        return cls(dt=dt, duration=duration, seed=cv.integer(sec, 'seed', prefix),
                   initial_state=x0, max_abs_pitch=max_pitch)

    @property
    def n_steps(self) -> int:
        """Number of control steps (rows of the log): t = 0, dt, ..., duration."""
        return int(round(self.duration / self.dt)) + 1


@dataclass(frozen=True)
class GuidanceParams:
    """``guidance`` section: virtual target speed and where it starts on the path."""

    reference_speed: float
    initial_parameter: float | None   # None: the point of the path nearest the vehicle

    @classmethod
    def from_config(cls, sec: Mapping, prefix: str = 'guidance') -> GuidanceParams:
        """Validate the ``guidance`` section."""
        start = sec.get('initial_parameter', None)
        if start == 'nearest':
            start = None
        elif start is not None:
            start = cv.check_number(f'{prefix}.initial_parameter', start)
        elif 'initial_parameter' not in sec:
            raise ConfigError(f'{prefix}.initial_parameter', None,
                              'required parameter is missing (a number or "nearest")')
        return cls(reference_speed=cv.number(sec, 'reference_speed', prefix, low=0.0,
                                             high=20.0, low_open=True),
                   initial_parameter=start)


@dataclass(frozen=True)
class Scenario:
    """Everything a run needs. ``config`` keeps the merged mapping it came from."""

    sim: SimParams
    vehicle: VehicleParams
    path: Path
    guidance: GuidanceParams
    disturbance: DisturbanceParams
    controller_type: str
    controller_config: Mapping
    config: Mapping

    @classmethod
    def from_config(cls, config: Mapping) -> Scenario:
        """Validate a merged configuration (see config/*.yaml) into a Scenario."""
        dist = cv.section(config, 'disturbance')
        ctrl = cv.section(config, 'controller')
        scenario = cls(
            sim=SimParams.from_config(cv.section(config, 'sim')),
            vehicle=VehicleParams.from_config(cv.section(config, 'vehicle')),
            path=make_path(cv.section(config, 'path')),
            guidance=GuidanceParams.from_config(cv.section(config, 'guidance')),
            disturbance=DisturbanceParams(
                gain=cv.vector(dist, 'gain', 'disturbance', 5, low=0.0),
                time_constant=cv.vector(dist, 'time_constant', 'disturbance', 5, low=0.0,
                                        low_open=True),
                enabled=cv.boolean(dist, 'enabled', 'disturbance')),
            controller_type=cv.choice(ctrl, 'type', 'controller', CONTROLLER_TYPES),
            controller_config=ctrl,
            config=config)
        from auv_nacfb.core.controllers import make_controller  # validates the gains now
        make_controller(scenario)
        return scenario

    def initial_path_parameter(self) -> float:
        """Where P starts: the configured parameter, or the path point nearest the vehicle."""
        start = self.guidance.initial_parameter
        if start is None:
            return self.path.nearest_parameter(np.asarray(self.sim.initial_state[:3]))
        return min(max(start, self.path.s_min), self.path.s_max)

    def desired_path_points(self) -> np.ndarray:
        """Return the desired path over the part P travels in the run (bag, viewers, plots)."""
        return desired_path_points(self.path, self.initial_path_parameter(),
                                   self.guidance.reference_speed, self.sim.duration)
