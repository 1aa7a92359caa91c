"""core/safety.py: the boundary checks, stamp gate, bounded command and rate limiter."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_nacfb.core.frames import pitch_yaw_from_quaternion, quaternion_from_pitch_yaw
from auv_nacfb.core.safety import (
    CAUSES,
    RateLimiter,
    RefusalLog,
    Refused,
    SafetySettings,
    StampGate,
    bounded_command,
    check_envelope,
    check_finite,
    unit_quaternion,
)

SETTINGS = SafetySettings.defaults()
STATE = [10.0, -5.0, 2.0, 0.1, 0.7, 1.5, 0.1, -0.1, 0.02, -0.03]


def test_refused_names_cause_field_value_and_limit() -> None:
    """The one line names the field, the value and the limit; the cause is a known one."""
    refusal = Refused('non_finite', 'pose.pose.position.x', math.nan, 'must be finite')
    assert str(refusal) == 'pose.pose.position.x = nan: must be finite'
    with pytest.raises(ValueError, match='unknown refusal cause'):
        Refused('bogus', 'f', 1, 'x')


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
def test_check_finite_refuses_the_first_non_finite_field(value: float) -> None:
    """NaN and both infinities are refused, naming the field."""
    with pytest.raises(Refused) as info:
        check_finite((('a', 1.0), ('b', value), ('c', math.nan)))
    assert (info.value.cause, info.value.field) == ('non_finite', 'b')


def test_unit_quaternion_passes_a_unit_one_bit_for_bit() -> None:
    """The plant's own quaternions (unit to rounding) are passed on exactly as sent."""
    for theta, psi in ((0.0, 0.0), (0.3, -2.9), (-1.2, 3.1)):
        q = tuple(quaternion_from_pitch_yaw(np.float64(theta), np.float64(psi)).tolist())
        assert unit_quaternion('q', q, SETTINGS.quaternion_tolerance) == q


def test_unit_quaternion_renormalises_within_the_tolerance() -> None:
    """A norm of 1.005 is rounding of the sender: the decoded attitude is the true one."""
    q = quaternion_from_pitch_yaw(np.float64(0.4), np.float64(1.0))
    theta, psi = pitch_yaw_from_quaternion(np.array(unit_quaternion('q', tuple(q * 1.005),
                                                                   0.01)))
    assert (float(theta), float(psi)) == pytest.approx((0.4, 1.0), abs=1e-12)


@pytest.mark.parametrize('scale', [2.0, 0.0, 0.5, 1.02])
def test_unit_quaternion_refuses_beyond_the_tolerance(scale: float) -> None:
    """2q decodes a wrong yaw (1.816 rad for 1.0); zero has no attitude: both refused."""
    q = quaternion_from_pitch_yaw(np.float64(0.0), np.float64(1.0)) * scale
    with pytest.raises(Refused) as info:
        unit_quaternion('pose.pose.orientation', tuple(q), 0.01)
    assert info.value.cause == 'quaternion'
    assert 'within 0.01 of 1' in str(info.value)


@pytest.mark.parametrize(('index', 'value', 'field'), [
    (0, 1e300, 'x'), (2, -2e5, 'z'), (5, 11.0, '|(u, v, w)|'), (8, 6.0, 'q'), (9, -5.5, 'r')])
def test_check_envelope_refuses_implausible_states(index: int, value: float,
                                                   field: str) -> None:
    """Position, speed and angular rate beyond the envelope are refused, naming the limit."""
    state = list(STATE)
    state[index] = value
    with pytest.raises(Refused) as info:
        check_envelope(state, SETTINGS)
    assert (info.value.cause, info.value.field) == ('envelope', field)
    assert 'safety.max_' in info.value.limit
    check_envelope(STATE, SETTINGS)   # the state itself is plausible


def test_stamp_gate_orders_a_stream() -> None:
    """New stamps pass, exact repeats are recognised, everything else is refused."""
    gate = StampGate(future_tolerance_ns=500_000_000)
    now = 10_000_000_000
    assert gate.check(1_000, 'a', now) is True
    assert gate.check(1_000, 'a', now) is False             # the plant's re-publication
    for ns, content, cause in ((1_000, 'b', 'stamp_duplicate'), (999, 'a', 'stamp_backwards'),
                               (now + 600_000_000, 'c', 'stamp_future')):
        with pytest.raises(Refused) as info:
            gate.check(ns, content, now)
        assert info.value.cause == cause
    assert gate.check(now + 400_000_000, 'd', now) is True  # within the tolerance


def test_a_refused_future_stamp_does_not_block_the_real_stream() -> None:
    """One odometry 10 s ahead is refused; the real ones that follow are all accepted."""
    gate = StampGate(future_tolerance_ns=500_000_000)
    now = 100_000_000_000
    gate.check(now, 0, now)
    with pytest.raises(Refused):
        gate.check(now + 10_000_000_000, 1, now)
    for k in range(1, 600):
        assert gate.check(now + k * 10_000_000, k, now + k * 10_000_000)


def test_refusal_log_counts_every_refusal_and_throttles_lines_per_cause() -> None:
    """Counts are exact; a line is due once per cause per throttle interval."""
    log = RefusalLog(throttle=5.0)
    nan = Refused('non_finite', 'x', math.nan, 'must be finite')
    frame = Refused('frame_id', 'header.frame_id', 'map', "must be 'world_ned'")
    due = [log.add(nan, t) for t in (0.0, 1.0, 4.9, 5.0, 6.0)]
    assert due == [True, False, False, True, False]
    assert log.add(frame, 6.0) is True
    assert log.counts['non_finite'] == 5 and log.counts['frame_id'] == 1 and log.total == 6
    assert set(log.counts) == set(CAUSES)


def test_bounded_command_clips_and_refuses_non_finite() -> None:
    """Commands are clipped to the actuator limits; a NaN is an error, never passed on."""
    assert bounded_command([1.0, -2.0, 3.0], [10.0, 10.0, 10.0]) == ([1.0, -2.0, 3.0], False)
    assert bounded_command([4234.0, -1087.0, 5.0], [500.0, 100.0, 100.0]) == (
        [500.0, -100.0, 5.0], True)
    with pytest.raises(ValueError, match='not finite'):
        bounded_command([math.nan, 0.0, 0.0], [1.0, 1.0, 1.0])


def test_rate_limiter_starts_from_the_applied_wrench_and_releases() -> None:
    """From the applied wrench the command moves at most rate * 2 tau_max per second."""
    tau_max = (500.0, 100.0, 100.0)
    limiter = RateLimiter(rate=2.0, tau_max=tau_max)
    assert limiter.limit([1.0, 2.0, 3.0], 0.01) == [1.0, 2.0, 3.0]   # not started: as is
    limiter.start([-400.0, 0.0, 0.0])
    first = limiter.limit([432.0, 50.0, 0.0], 0.01)
    assert first == pytest.approx([-380.0, 4.0, 0.0])
    for i, limit in enumerate(tau_max):      # the bound: 5 % of the range
        assert abs(first[i] - [-400.0, 0.0, 0.0][i]) <= 0.05 * 2 * limit
    steps = 1
    while limiter.active:
        previous = limiter.last
        out = limiter.limit([432.0, 50.0, 0.0], 0.01)
        if previous is not None:
            for i, limit in enumerate(tau_max):
                assert abs(out[i] - previous[i]) <= 2.0 * 2 * limit * 0.01 + 1e-9
        steps += 1
    # 832 N at 20 N per step: 41 bound steps (820 N), then 1 s (100 steps) in which the
    # limit never binds, the first of them reaching 432 N
    assert out == [432.0, 50.0, 0.0] and steps == 41 + 100


def test_rate_limiter_holds_a_seeded_law_that_starts_inside_the_limit() -> None:
    """A law that starts at the applied wrench and then runs away is still rate-limited.

    The bumpless take-over seeds the law so that its first command is the applied wrench:
    the limit does not bind on that step, but the law moves away from it afterwards.
    """
    limiter = RateLimiter(rate=2.0, tau_max=(1000.0, 300.0, 300.0))
    limiter.start([0.0, 0.0, 0.0])
    outs = [limiter.limit(wanted, 0.01)
            for wanted in ([0.0, 0.0, 0.0], [115.0, 0.7, -5.4], [600.0, 50.0, -90.0])]
    assert outs == [[0.0, 0.0, 0.0], [40.0, 0.7, -5.4], [80.0, 12.7, -17.4]]
    assert limiter.active
