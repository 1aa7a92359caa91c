"""The one error type a bad configuration raises."""

from __future__ import annotations


class ConfigError(ValueError):
    """A configuration value is missing, of the wrong type or out of range.

    The message is one line naming the parameter, the value and the valid range,
    e.g. ``controller.nacfb.filter.zeta = 1.5: must be in (0, 1]``.
    """

    def __init__(self, parameter: str, value: object, valid: str) -> None:
        self.parameter = parameter
        self.value = value
        self.valid = valid
        super().__init__(f'{parameter} = {value!r}: {valid}')
