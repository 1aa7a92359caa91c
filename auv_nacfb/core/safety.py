"""Safety logic shared by the nodes: input checks, stamp gates, bounded commands, modes.

Pure logic, no ROS: the nodes (``auv_nacfb.ros``) apply it at their boundary (the decoders
in ``ros/inputs.py``), so that a refused message never reaches the mathematics of the
core, and every command they publish is finite and within the actuator limits. The
settings are the ``safety`` section of the parameter files (``config/safety.yaml``); the
fault matrix they implement is in docs/safety.md.

Refusals carry a *cause* (one of :data:`CAUSES`), the field, the value and the limit, so a
node can count them by cause and log one line per cause naming all three.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from auv_nacfb.core import validate as cv
from auv_nacfb.core.errors import ConfigError

#: Why an input is refused (the counter names of every node's diagnostics).
CAUSES = ('non_finite', 'quaternion', 'frame_id', 'stamp_backwards', 'stamp_duplicate',
          'stamp_future', 'envelope', 'malformed')

#: The controller node's modes (docs/safety.md): waiting for its first valid inputs; closing
#: the loop; publishing the safe command (inputs lost); stopped by a non-finite state.
MODES = ('starting', 'active', 'safe', 'fault')

#: |norm - 1| of a quaternion that is a unit one to double precision (left as sent).
_ROUNDING = 8 * 2.0 ** -52

SAFETY_PARAMETERS = cv.declare(
    cv.Param('input_timeout', 'double', 's',
             'controller, guidance: without valid odometry (and path error) for this long '
             'the controller publishes the safe command (zero wrench) at the control rate',
             **cv.POSITIVE, high=60.0, default=0.5),
    cv.Param('command_timeout', 'double', 's',
             'plant_sim (realtime) and a vehicle driver: without a fresh wrench_cmd for this '
             'long apply zero; a command older than this is never applied',
             **cv.POSITIVE, high=60.0, default=0.2),
    cv.Param('max_step_timeouts', 'integer', '',
             'plant_sim (lockstep): consecutive sim.step_timeout expiries after which it gives '
             'up (exit code 5)', low=1, high=1_000_000, default=5),
    cv.Param('max_elapsed', 'double', 's',
             'cap of the time one controller step integrates over (the actual elapsed time '
             'between two odometry stamps, e.g. after a gap)', **cv.POSITIVE, high=60.0,
             default=0.1),
    cv.Param('future_tolerance', 'double', 's',
             'an input stamped further ahead of the node clock than this is refused',
             **cv.POSITIVE, high=3600.0, default=0.5),
    cv.Param('quaternion_tolerance', 'double', '',
             'an orientation with | |q| - 1 | up to this is renormalised, beyond it refused',
             low=0.0, high=0.5, default=0.01),
    cv.Param('max_abs_position', 'double', 'm',
             'plausibility envelope of odometry: |x|, |y|, |z| at most this',
             **cv.POSITIVE, default=1.0e5),
    cv.Param('max_speed', 'double', 'm/s',
             'plausibility envelope of odometry: |(u, v, w)| at most this',
             **cv.POSITIVE, default=10.0),
    cv.Param('max_angular_rate', 'double', 'rad/s',
             'plausibility envelope of odometry: |q|, |r| at most this',
             **cv.POSITIVE, default=5.0),
    cv.Param('restart_rate_limit', 'double', '1/s',
             'after a (re)start from the applied wrench or from the safe state, each command '
             'component changes by at most this fraction of its actuator range (2 tau_max) '
             'per second, until the limit has not bound for 1 s in a row',
             **cv.POSITIVE, default=2.0),
    cv.Param('diagnostics_period', 'double', 's',
             "period of every node's /diagnostics message", **cv.POSITIVE, high=60.0,
             default=1.0),
    cv.Param('log_throttle', 'double', 's',
             'a refusal is logged at most once per cause per this interval',
             **cv.POSITIVE, high=3600.0, default=5.0),
)


@dataclass(frozen=True)
class SafetySettings:
    """The validated ``safety`` section (see :data:`SAFETY_PARAMETERS` for each field)."""

    input_timeout: float
    command_timeout: float
    max_step_timeouts: int
    max_elapsed: float
    future_tolerance: float
    quaternion_tolerance: float
    max_abs_position: float
    max_speed: float
    max_angular_rate: float
    restart_rate_limit: float
    diagnostics_period: float
    log_throttle: float

    @classmethod
    def from_config(cls, config: Mapping) -> SafetySettings:
        """Validate the ``safety`` section of a configuration (defaults when absent)."""
        section = config.get('safety', {}) if isinstance(config, Mapping) else {}
        if not isinstance(section, Mapping):
            raise ConfigError('safety', section, 'must be a mapping of parameters')
        return cls(**cv.read_section(SAFETY_PARAMETERS, section, 'safety'))

    @classmethod
    def defaults(cls) -> SafetySettings:
        """Return the documented defaults."""
        return cls.from_config({})


class Refused(ValueError):
    """An input that must not reach the core: ``cause``, ``field``, ``value`` and ``limit``.

    ``str()`` is one line, e.g. ``pose.pose.position.x = nan: must be finite``.
    """

    def __init__(self, cause: str, field: str, value: object, limit: str) -> None:
        if cause not in CAUSES:
            raise ValueError(f'unknown refusal cause {cause!r}')
        self.cause = cause
        self.field = field
        self.value = value
        self.limit = limit
        super().__init__(f'{field} = {value!r}: {limit}')


def check_finite(fields: Sequence[tuple[str, float]]) -> None:
    """Refuse the first non-finite ``(field, value)`` (cause ``non_finite``)."""
    for field, value in fields:
        if not math.isfinite(value):
            raise Refused('non_finite', field, value, 'must be finite')


def unit_quaternion(field: str, q: Sequence[float], tolerance: float
                    ) -> tuple[float, float, float, float]:
    """Return ``q`` (x, y, z, w) renormalised, or refuse it (cause ``quaternion``).

    A norm within ``tolerance`` of 1 is rounding of the sender (renormalised); anything else
    (zero, 2q, a garbled message) is refused: decoding pitch and yaw from it would be wrong
    by an unknown amount.
    """
    norm = math.sqrt(sum(c * c for c in q))
    if not abs(norm - 1.0) <= tolerance:
        raise Refused('quaternion', field, round(norm, 9),
                      f'norm must be within {tolerance:g} of 1')
    if abs(norm - 1.0) <= _ROUNDING:   # a unit quaternion to double precision: as sent
        return tuple(q)  # type: ignore[return-value]
    return tuple(c / norm for c in q)  # type: ignore[return-value]


def check_envelope(state: Sequence[float], settings: SafetySettings) -> None:
    """Refuse a state outside the plausibility envelope (cause ``envelope``).

    ``state`` is ``[x, y, z, theta, psi, u, v, w, q, r]``; the envelope bounds |x|, |y|, |z|,
    the speed |(u, v, w)| and |q|, |r|.
    """
    limit = settings.max_abs_position
    for name, value in zip(('x', 'y', 'z'), state[:3], strict=True):
        if abs(value) > limit:
            raise Refused('envelope', name, value,
                          f'|{name}| must be <= safety.max_abs_position = {limit:g} m')
    u, v, w = state[5:8]
    speed = math.sqrt(u * u + v * v + w * w)
    if speed > settings.max_speed:
        raise Refused('envelope', '|(u, v, w)|', speed,
                      f'must be <= safety.max_speed = {settings.max_speed:g} m/s')
    for name, value in zip(('q', 'r'), state[8:10], strict=True):
        if abs(value) > settings.max_angular_rate:
            raise Refused('envelope', name, value,
                          f'|{name}| must be <= safety.max_angular_rate = '
                          f'{settings.max_angular_rate:g} rad/s')


class StampGate:
    """Order of one input stream: refuse stamps backwards, conflicting or from the future.

    :meth:`check` returns True for a new stamp (accepted, it becomes the last one) and
    False for an exact repeat (the same stamp and the same content: the plant re-publishes
    a step whose inputs went missing; the node answers it with its cached answer). It raises
    :class:`Refused` for a stamp older than the last accepted one (``stamp_backwards``), the
    last stamp with other content (``stamp_duplicate``), or a stamp more than
    ``future_tolerance_ns`` ahead of ``now_ns`` (``stamp_future``; not checked when
    ``now_ns`` is None). A refused message leaves the gate as it was, so one message
    stamped in the future does not block the real ones that follow.
    """

    def __init__(self, future_tolerance_ns: int, field: str = 'header.stamp') -> None:
        self.future_tolerance_ns = int(future_tolerance_ns)
        self.field = field
        self.last_ns: int | None = None
        self.last_content: object = None

    def check(self, ns: int, content: object, now_ns: int | None = None) -> bool:
        """Accept ``ns`` (True), recognise a repeat (False) or raise :class:`Refused`."""
        if now_ns is not None and ns > now_ns + self.future_tolerance_ns:
            raise Refused('stamp_future', self.field, ns * 1e-9,
                          f'more than safety.future_tolerance = '
                          f'{self.future_tolerance_ns * 1e-9:g} s ahead of the node clock '
                          f'({now_ns * 1e-9:.9f} s)')
        if self.last_ns is not None:
            if ns < self.last_ns:
                raise Refused('stamp_backwards', self.field, ns * 1e-9,
                              f'older than the last accepted stamp {self.last_ns * 1e-9:.9f} s')
            if ns == self.last_ns:
                if content == self.last_content:
                    return False
                raise Refused('stamp_duplicate', self.field, ns * 1e-9,
                              'the last accepted stamp with other content')
        self.last_ns = ns
        self.last_content = content
        return True

    def reset(self) -> None:
        """Forget the last stamp (a restart of the stream's source)."""
        self.last_ns = None
        self.last_content = None


class RefusalLog:
    """Refusals counted by cause; a line is due at most once per cause per ``throttle`` s.

    The throttle is kept per stream and cause (``stream``: the topic), so a NaN on one input
    does not hide the first NaN on another; the counts are the node's, over its streams.
    """

    def __init__(self, throttle: float) -> None:
        self.throttle = float(throttle)
        self.counts = {cause: 0 for cause in CAUSES}
        self._last_logged: dict[tuple[str, str], float] = {}

    def add(self, refusal: Refused, now: float, stream: str = '') -> bool:
        """Count ``refusal``; return True if it should be logged now (``now``: seconds)."""
        self.counts[refusal.cause] += 1
        key = (stream, refusal.cause)
        last = self._last_logged.get(key)
        if last is not None and now - last < self.throttle:
            return False
        self._last_logged[key] = now
        return True

    @property
    def total(self) -> int:
        """Return the number of refusals of every cause."""
        return sum(self.counts.values())


def bounded_command(tau: Sequence[float], tau_max: Sequence[float]) -> tuple[list[float], bool]:
    """Return ``tau`` clipped to ``[-tau_max, tau_max]`` and whether any component was clipped.

    A non-finite component raises ValueError: the caller must treat that as a fault, never
    publish it (a NaN would pass ``min``/``max`` unchanged).
    """
    out = []
    clipped = False
    for i, (value, limit) in enumerate(zip(tau, tau_max, strict=True)):
        if not math.isfinite(value):
            raise ValueError(f'tau[{i}] = {value!r} is not finite')
        bounded = min(max(value, -limit), limit)
        clipped = clipped or bounded != value
        out.append(bounded)
    return out, clipped


class RateLimiter:
    """Bound the change of a command per second (the bumpless re-entry of docs/safety.md).

    Started from the last applied wrench, :meth:`limit` moves each component towards the
    wanted command by at most ``rate * 2 tau_max * elapsed``. It is done (:attr:`active`
    False, out of the loop until started again) once it has passed the wanted command
    through unchanged for ``settle`` seconds in a row: a law seeded from the applied wrench
    (the bumpless take-over) starts inside the limit and moves away from it while the loop
    re-converges, so "not binding on the first step" is no sign of convergence.
    """

    def __init__(self, rate: float, tau_max: Sequence[float], settle: float = 1.0) -> None:
        self.rate = float(rate)
        self.tau_max = tuple(float(v) for v in tau_max)
        self.settle = float(settle)
        self.last: list[float] | None = None
        self._free = 0.0     # s the limit has not bound, in a row

    @property
    def active(self) -> bool:
        """Return True while the limiter bounds the command."""
        return self.last is not None

    def start(self, applied: Sequence[float]) -> None:
        """Start limiting from the wrench last applied to the vehicle."""
        self.last = [float(v) for v in applied]
        self._free = 0.0

    def window(self, elapsed: float) -> tuple[list[float], list[float]] | None:
        """Return the (lower, upper) a command may take after ``elapsed`` s, None if inactive.

        Within ``[-tau_max, tau_max]``: what the controller's anti-windup must not wind
        against (``Controller.step(..., limits=...)``).
        """
        if self.last is None:
            return None
        lower, upper = [], []
        for last, limit in zip(self.last, self.tau_max, strict=True):
            step = self.rate * 2.0 * limit * max(elapsed, 0.0)
            lower.append(max(last - step, -limit))
            upper.append(min(last + step, limit))
        return lower, upper

    def stop(self) -> None:
        """Stop limiting (the node left the loop: safe or fault)."""
        self.last = None

    def limit(self, wanted: Sequence[float], elapsed: float) -> list[float]:
        """Return ``wanted`` rate-limited from the last output over ``elapsed`` seconds."""
        if self.last is None:
            return list(wanted)
        out = []
        binding = False
        for last, want, limit in zip(self.last, wanted, self.tau_max, strict=True):
            step = self.rate * 2.0 * limit * max(elapsed, 0.0)
            value = min(max(want, last - step), last + step)
            binding = binding or value != want
            out.append(value)
        self._free = 0.0 if binding else self._free + max(elapsed, 0.0)
        self.last = None if self._free >= self.settle else out
        return out


class Freshness:
    """Watchdog of one input stream by the age of its latest stamp (the plant's commands).

    A value stamped ``stamp_ns`` is fresh at ``now_ns`` while ``now_ns - stamp_ns <=
    timeout_ns``; before the first value the age counts from ``start_ns`` (the start of the
    run). :meth:`update` returns ``'lost'`` when the stream goes stale (once per outage),
    ``'resumed'`` when a fresh value ends an outage, None otherwise; :attr:`outages` counts
    the outages, :attr:`stale_steps` the calls made while stale (the steps that applied the
    safe value instead).
    """

    def __init__(self, timeout_ns: int, start_ns: int = 0) -> None:
        self.timeout_ns = int(timeout_ns)
        self.start_ns = int(start_ns)
        self.stale = False
        self.outages = 0
        self.stale_steps = 0
        self.lost_at_ns: int | None = None   # now_ns when the current/last outage began

    def age_ns(self, now_ns: int, stamp_ns: int | None) -> int:
        """Return the age of the latest value (since the start when there is none), ns."""
        return now_ns - (self.start_ns if stamp_ns is None else stamp_ns)

    def fresh(self, now_ns: int, stamp_ns: int | None) -> bool:
        """Return True if a value stamped ``stamp_ns`` may still be applied at ``now_ns``."""
        return stamp_ns is not None and self.age_ns(now_ns, stamp_ns) <= self.timeout_ns

    def update(self, now_ns: int, stamp_ns: int | None) -> str | None:
        """Check the stream at ``now_ns``; return ``'lost'``, ``'resumed'`` or None."""
        if self.age_ns(now_ns, stamp_ns) <= self.timeout_ns:
            if self.stale:
                self.stale = False
                return 'resumed'
            return None
        self.stale_steps += 1
        if self.stale:
            return None
        self.stale = True
        self.outages += 1
        self.lost_at_ns = now_ns
        return 'lost'


def stopped_at(first_ns: int, last_ns: int, step_ns: int, n_steps: int) -> float | None:
    """Return t (s) of the last answered stamp if it is before the run's last step, else None.

    A follower node (guidance, disturbance generator) stopped by a signal tells an early stop
    from the end of the run by its last answered stamp: ``t = last_ns - first_ns`` (0 in
    lockstep, the first odometry in realtime); the run's last state is ``(n_steps - 1)``
    steps after the first, with half a step of slack for a realtime clock.
    """
    elapsed = last_ns - first_ns
    if elapsed + step_ns // 2 >= (n_steps - 1) * step_ns:
        return None
    return elapsed * 1e-9
