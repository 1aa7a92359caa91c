"""One source of parameter truth: the core validates with the declarations ROS describes."""

from __future__ import annotations

import math
import re

import pytest

from auv_nacfb.config import default_config_files, flatten, load_parameter_files, resolve_config
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.metrics import kpi_settings_from_config
from auv_nacfb.core.safety import SAFETY_PARAMETERS, SafetySettings
from auv_nacfb.core.scenario import PARAMETERS, Scenario

NODE_ONLY = {'sim.mode', 'sim.step_timeout', 'sim.startup_timeout',
             'sim.wait_for_odom_subscribers'} | {f'safety.{key}' for key in SAFETY_PARAMETERS}


def _validate(overrides: list[str]) -> None:
    config = resolve_config(overrides=overrides)
    Scenario.from_config(config)
    kpi_settings_from_config(config)


def _path_type(name: str) -> list[str]:
    parts = name.split('.')
    return [f'path.type={parts[1]}'] if parts[0] == 'path' and len(parts) == 3 else []


def _outside(param) -> list[tuple[str, float]]:
    """Values just outside each finite bound (the bound itself where it is open)."""
    values = []
    if math.isfinite(param.low):
        values.append(('low', param.low if param.low_open else param.low - 1e-3))
    if math.isfinite(param.high):
        values.append(('high', param.high if param.high_open else param.high + 1e-3))
    return values


def test_every_default_parameter_is_declared() -> None:
    """The default files hold only declared names (node-only ones are ros/params')."""
    names = set(flatten(load_parameter_files(default_config_files())))
    assert names - set(PARAMETERS) == NODE_ONLY


CASES = [(name, side, value) for name, param in PARAMETERS.items()
         if param.kind in ('double', 'double[]', 'number|string')
         for side, value in _outside(param)]


@pytest.mark.parametrize(('name', 'side', 'value'), CASES,
                         ids=[f'{n}-{s}' for n, s, _ in CASES])
def test_the_core_enforces_each_declared_bound(name: str, side: str, value: float) -> None:
    """A value on the wrong side of a declared bound is refused, naming the parameter."""
    param = PARAMETERS[name]
    default = flatten(resolve_config()).get(name, param.default if param.has_default else None)
    if param.kind == 'double[]':
        length = param.length or len(default)
        value = [value] + [float(v) for v in list(default)[1:length]] if default else [value]
        if name.endswith('u_limits') and side == 'low':
            value = [value[0], value[0] + 1.0]
    with pytest.raises(ConfigError, match='^' + re.escape(name) + r'(\[0\])? = '):
        _validate(_path_type(name) + [f'{name}={value!r}'])


def test_the_core_accepts_each_declared_bound_that_is_closed() -> None:
    """A closed bound itself is valid: the declaration and the check agree on both sides."""
    checked = 0
    for name, param in PARAMETERS.items():
        if param.kind != 'double' or name.startswith('metrics.'):
            continue
        for bound, is_open in ((param.low, param.low_open), (param.high, param.high_open)):
            if math.isfinite(bound) and not is_open:
                _validate(_path_type(name) + [f'{name}={float(bound)!r}'])
                checked += 1
    assert checked >= 5


def test_ros_descriptors_are_built_from_the_declarations() -> None:
    """Each node descriptor carries the declaration's range, unit and read-only flag."""
    params = pytest.importorskip('auv_nacfb.ros.params')
    for name, param in PARAMETERS.items():
        assert params.PARAMETERS[name] is param
        desc = params.descriptor(name, param)
        assert desc.read_only == param.read_only
        assert desc.description.startswith(param.description)
        if param.unit:
            assert desc.description.endswith(f'[{param.unit}]')
        if param.kind == 'double' and (math.isfinite(param.low) or math.isfinite(param.high)):
            (rng,) = desc.floating_point_range
            assert (rng.from_value, rng.to_value) == (param.low, param.high)
    vehicle = [n for n in PARAMETERS if n.startswith('vehicle.')]
    assert vehicle and all(params.descriptor(n, PARAMETERS[n]).read_only for n in vehicle)


def test_the_safety_defaults_file_holds_the_declared_defaults() -> None:
    """config/safety.yaml documents the defaults of core/safety.py, value for value."""
    assert SafetySettings.from_config(resolve_config()) == SafetySettings.defaults()


SAFETY_CASES = [(key, side, value) for key, param in SAFETY_PARAMETERS.items()
                if param.kind == 'double' for side, value in _outside(param)]


@pytest.mark.parametrize(('key', 'side', 'value'), SAFETY_CASES,
                         ids=[f'{k}-{s}' for k, s, _ in SAFETY_CASES])
def test_the_safety_section_enforces_each_declared_bound(key: str, side: str,
                                                          value: float) -> None:
    """A safety setting on the wrong side of its bound is refused, naming it."""
    with pytest.raises(ConfigError, match=re.escape(f'safety.{key} = ')):
        SafetySettings.from_config({'safety': {key: value}})


def test_nodes_know_every_declared_name_and_refuse_a_typo_with_the_closest() -> None:
    """The nodes' known names come from the declarations (no second list): typos are refused."""
    params = pytest.importorskip('auv_nacfb.ros.params')
    known = {name: 0 for name in (*params.PARAMETERS, *params.RCLPY_PARAMETERS,
                                  *params.RECORDER_PARAMETERS)}
    params.check_known({**known, 'qos_overrides./auv/odom.publisher.depth': 10})
    for typo, closest in (('sim.durration', 'sim.duration'), ('bag.pathh', 'bag.path'),
                          ('path.spiral.raduis', 'path.spiral.radius')):
        with pytest.raises(ConfigError, match=re.escape(f"did you mean '{closest}'?")):
            params.check_known({typo: 1.0})


def test_params_file_arguments_are_read_from_the_ros_arguments_only() -> None:
    """--params-file inside --ros-args ... --; the values of other ROS flags are skipped."""
    params = pytest.importorskip('auv_nacfb.ros.params')
    argv = ['node', '--params-file', 'not_ros.yaml', '--ros-args', '-r', '__node:=x',
            '--params-file', 'a.yaml', '-p', 'sim.dt:=0.01', '--', 'user', '--ros-args',
            '--log-level', 'debug', '--params-file', 'b.yaml']
    assert params.params_file_arguments(argv) == ['a.yaml', 'b.yaml']
