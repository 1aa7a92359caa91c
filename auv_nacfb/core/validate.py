"""Validation of configuration values: each failure names parameter, value and valid range."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from auv_nacfb.core.errors import ConfigError

_MISSING = 'required parameter is missing'


def section(config: Mapping, key: str, prefix: str = '') -> Mapping:
    """Return the sub-mapping ``config[key]`` (its dotted name is ``prefix.key``)."""
    name = f'{prefix}.{key}' if prefix else key
    if not isinstance(config, Mapping) or key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if not isinstance(value, Mapping):
        raise ConfigError(name, value, 'must be a mapping of parameters')
    return value


def _range_text(low: float, high: float, low_open: bool, high_open: bool) -> str:
    if math.isinf(high) and math.isinf(low):
        return 'must be a finite number'
    if math.isinf(high):
        return f"must be {'>' if low_open else '>='} {low:g}"
    if math.isinf(low):
        return f"must be {'<' if high_open else '<='} {high:g}"
    lo = '(' if low_open else '['
    hi = ')' if high_open else ']'
    return f'must be in {lo}{low:g}, {high:g}{hi}'


def check_number(name: str, value: object, low: float = -math.inf, high: float = math.inf,
                 low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a float if it is a finite number within the range, else ConfigError."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        bounds = _range_text(low, high, low_open, high_open).removeprefix('must be ')
        valid = 'must be a finite number' + ('' if bounds == 'a finite number' else
                                             f' {bounds}')
        raise ConfigError(name, value, valid)
    value = float(value)
    too_low = value <= low if low_open else value < low
    too_high = value >= high if high_open else value > high
    if too_low or too_high:
        raise ConfigError(name, value, _range_text(low, high, low_open, high_open))
    return value


def number(config: Mapping, key: str, prefix: str, low: float = -math.inf,
           high: float = math.inf, low_open: bool = False, high_open: bool = False) -> float:
    """Read the finite float ``config[key]`` within a range."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    return check_number(name, config[key], low, high, low_open, high_open)


def vector(config: Mapping, key: str, prefix: str, length: int, low: float = -math.inf,
           high: float = math.inf, low_open: bool = False,
           high_open: bool = False) -> tuple[float, ...]:
    """Read a list of exactly ``length`` finite floats, each within the range."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) != length:
        raise ConfigError(name, value, f'must be a list of {length} numbers')
    return tuple(check_number(f'{name}[{i}]', v, low, high, low_open, high_open)
                 for i, v in enumerate(value))


def number_list(config: Mapping, key: str, prefix: str, min_length: int = 1) -> tuple[float, ...]:
    """Read a list of at least ``min_length`` finite floats."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if not isinstance(value, Sequence) or isinstance(value, str) or len(value) < min_length:
        raise ConfigError(name, value, f'must be a list of at least {min_length} numbers')
    return tuple(check_number(f'{name}[{i}]', v) for i, v in enumerate(value))


def integer(config: Mapping, key: str, prefix: str, low: int = 0,
            high: int = 2 ** 63 - 1) -> int:
    """Read an integer within [low, high]."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ConfigError(name, value, f'must be an integer in [{low}, {high}]')
    return value


def choice(config: Mapping, key: str, prefix: str, options: Sequence[str]) -> str:
    """Read a string that must be one of ``options``."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if value not in options:
        raise ConfigError(name, value, 'must be one of ' + ', '.join(options))
    return value


def boolean(config: Mapping, key: str, prefix: str) -> bool:
    """Read a true/false flag."""
    name = f'{prefix}.{key}'
    if key not in config:
        raise ConfigError(name, None, _MISSING)
    value = config[key]
    if not isinstance(value, bool):
        raise ConfigError(name, value, 'must be true or false')
    return value
