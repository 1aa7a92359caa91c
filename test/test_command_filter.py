"""Tests of auv_nacfb.core.command_filter: eq (16) (corrected) with Farrell et al. limits."""

import cmath
import math

import numpy as np
import pytest

from auv_nacfb.core.command_filter import CommandFilter, FilterSpec, step_response

INF = math.inf
OMEGA_N = 20.0  # rad/s, the paper's value


def make_filter(zeta: float = 0.95, omega_n: float = OMEGA_N, lower: float = -INF,
                upper: float = INF, rate: float = INF, dt: float = 0.01) -> CommandFilter:
    """Build a one-channel filter."""
    return CommandFilter(FilterSpec(omega_n=np.array([omega_n]), zeta=np.array([zeta]),
                                    lower=np.array([lower]), upper=np.array([upper]),
                                    rate_limit=np.array([rate])), dt)


def simulate(filt: CommandFilter, commands, start: float = 0.0) -> np.ndarray:
    """(N + 1, 2) samples [x_cf, x_cf_dot] from rest at ``start``, one command per step."""
    state = filt.initial_state(np.array([start]))
    out = np.empty((len(commands) + 1, 2))
    out[0] = state[0]
    for k, command in enumerate(commands):
        state = filt.step(state, [float(command)])
        out[k + 1] = state[0]
    return out


@pytest.mark.parametrize('zeta', [0.3, 0.7, 0.95, 1.0])
@pytest.mark.parametrize('dt', [0.01, 0.05])
def test_unlimited_step_response_is_exact_at_the_samples(zeta, dt):
    """Unit step from rest: x_cf(k dt) equals the closed-form second-order response."""
    n = int(round(1.5 / dt))
    samples = simulate(make_filter(zeta, dt=dt), np.ones(n))
    t = dt * np.arange(n + 1)
    np.testing.assert_allclose(samples[:, 0], step_response(t, OMEGA_N, zeta), atol=1e-9)


@pytest.mark.parametrize('zeta', [0.7, 1.0])
def test_step_response_formula_solves_the_filter_ode(zeta):
    """step_response(t) satisfies x'' + 2 zeta w x' + w^2 (x - 1) = 0 with x(0) = x'(0) = 0."""
    t = np.linspace(0.0, 1.0, 2001)
    h = t[1] - t[0]
    x = step_response(t, OMEGA_N, zeta)
    xd = np.gradient(x, h, edge_order=2)
    xdd = np.gradient(xd, h, edge_order=2)
    residual = xdd + 2 * zeta * OMEGA_N * xd + OMEGA_N ** 2 * (x - 1.0)
    assert x[0] == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(residual[5:-5], 0.0, atol=2e-2 * OMEGA_N ** 2)


@pytest.mark.parametrize('zeta', [0.5, 0.95, 1.0])
def test_rate_output_is_the_derivative_of_the_value(zeta):
    """x_cf_dot equals the central difference of x_cf (to O(dt^2))."""
    dt = 1e-3
    t = dt * np.arange(600)
    commands = np.sin(3.0 * t) + 0.5 * (1.0 - np.cos(7.0 * t))  # smooth, 0 at t = 0
    samples = simulate(make_filter(zeta, dt=dt), commands)
    central = (samples[2:, 0] - samples[:-2, 0]) / (2 * dt)
    scale = np.max(np.abs(samples[:, 1]))
    np.testing.assert_allclose(samples[1:-1, 1], central, atol=2e-3 * scale)


@pytest.mark.parametrize('command, limit', [(2.0, 0.5), (-3.0, 0.5), (0.3, 0.5)])
def test_magnitude_limit_filters_the_clipped_command(command, limit):
    """S_M: the output is the step response to clip(command) and never leaves the limits."""
    dt = 0.01
    filt = make_filter(zeta=1.0, lower=-limit, upper=limit, dt=dt)
    n = 200
    samples = simulate(filt, np.full(n, command))
    target = min(max(command, -limit), limit)
    t = dt * np.arange(n + 1)
    np.testing.assert_allclose(samples[:, 0], target * step_response(t, OMEGA_N, 1.0),
                               atol=1e-9)
    assert np.max(np.abs(samples[:, 0])) <= limit + 1e-12
    assert samples[-1, 0] == pytest.approx(target, abs=1e-6)


def test_magnitude_limit_with_an_underdamped_filter_overshoots_only_by_its_damping():
    """With zeta = 0.95 the settled output stays within the limit up to the tiny overshoot."""
    limit, zeta = 0.5, 0.95
    samples = simulate(make_filter(zeta, lower=0.0, upper=limit), np.full(300, 5.0))
    overshoot = math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert np.max(samples[:, 0]) <= limit * (1 + overshoot) + 1e-12
    np.testing.assert_allclose(samples[150:, 0], limit, rtol=1e-4)


def test_initial_state_is_clipped_to_the_magnitude_limits():
    """The filter starts at rest on the clipped value."""
    filt = make_filter(lower=-0.2, upper=0.4)
    np.testing.assert_array_equal(filt.initial_state(np.array([3.0])), [[0.4, 0.0]])
    np.testing.assert_array_equal(filt.initial_state(np.array([-3.0])), [[-0.2, 0.0]])


@pytest.mark.parametrize('zeta', [0.7, 0.95, 1.0])
@pytest.mark.parametrize('rate', [0.5, 2.0])
def test_rate_limit_bounds_the_output_rate_and_ramps_a_large_step(zeta, rate):
    """S_R: |x_cf_dot| <= R and a large step is a ramp at R (exact solution of that mode)."""
    dt = 0.01
    step = 10.0
    n = int(round((step / rate + 5.0) / dt))  # the ramp, then 5 s to settle
    samples = simulate(make_filter(zeta, rate=rate, dt=dt), np.full(n, step))
    assert np.max(np.abs(samples[:, 1])) <= rate * (1 + 1e-12)
    # on the limit: x_cf'' = 2 zeta w (R - x_cf'), from rest
    a = 2 * zeta * OMEGA_N
    t = dt * np.arange(101)
    ramp = rate * t - rate * (1 - np.exp(-a * t)) / a
    np.testing.assert_allclose(samples[:101, 0], ramp, atol=1e-12)
    slope = np.diff(samples[50:101, 0]) / dt
    np.testing.assert_allclose(slope, rate, rtol=1e-6)
    assert samples[-1, 0] == pytest.approx(step, abs=1e-6)


@pytest.mark.parametrize('limits', [
    dict(), dict(lower=-0.3, upper=0.6), dict(rate=0.2), dict(lower=-1.0, upper=0.1, rate=0.5),
])
@pytest.mark.parametrize('x, xd, command', [
    (0.0, 0.0, 1.0), (0.2, -0.1, -2.0), (0.5, 0.4, 0.55), (-0.8, 0.0, 3.0),
])
def test_outputs_acceleration_is_the_filter_ode(limits, x, xd, command):
    """x_cf_ddot = 2 zeta w_n [S_R(w_n / (2 zeta) (S_M(x_c) - x_cf)) - x_cf_dot]."""
    zeta = 0.8
    filt = make_filter(zeta, **limits)
    lower, upper = limits.get('lower', -INF), limits.get('upper', INF)
    rate = limits.get('rate', INF)
    value, speed, accel = filt.outputs([[x, xd]], [command])
    target = min(max(command, lower), upper)
    rate_cmd = min(max(OMEGA_N / (2 * zeta) * (target - x), -rate), rate)
    np.testing.assert_allclose(accel, [2 * zeta * OMEGA_N * (rate_cmd - xd)], rtol=1e-12)
    np.testing.assert_array_equal(value, [x])
    np.testing.assert_array_equal(speed, [xd])
    if not limits:  # the corrected eq (16): -2 zeta w x' - w^2 (x - x_c)
        np.testing.assert_allclose(
            accel, [-2 * zeta * OMEGA_N * xd - OMEGA_N ** 2 * (x - command)], rtol=1e-12)


@pytest.mark.parametrize('omega', [1.0, 3.0, 8.0])
def test_slow_sinusoid_is_tracked_with_the_second_order_lag(omega):
    """Steady state: gain |H(j w)|, phase arg H(j w), H = w_n^2 / (s^2 + 2 z w_n s + w_n^2)."""
    zeta, dt = 0.95, 1e-3
    n = int(round(8.0 / dt))
    t = dt * np.arange(n + 1)
    # zero-order hold: the command held over [t_k, t_k + dt) is sampled at the midpoint
    samples = simulate(make_filter(zeta, dt=dt), np.sin(omega * (t[:-1] + 0.5 * dt)))
    late = t > 3.0
    basis = np.column_stack((np.sin(omega * t[late]), np.cos(omega * t[late])))
    (a, b), *_ = np.linalg.lstsq(basis, samples[late, 0], rcond=None)
    gain = OMEGA_N ** 2 / (OMEGA_N ** 2 - omega ** 2 + 2j * zeta * OMEGA_N * omega)
    assert math.hypot(a, b) == pytest.approx(abs(gain), rel=0.01)
    assert math.atan2(b, a) == pytest.approx(cmath.phase(gain), rel=0.02)


def test_channels_are_independent_and_step_does_not_mutate_the_state():
    """A 3-channel filter: each channel matches its 1-channel filter; inputs are unchanged."""
    spec = FilterSpec(omega_n=np.array([20.0, 5.0, 10.0]), zeta=np.array([0.95, 0.7, 1.0]),
                      lower=np.array([0.0, -0.5, -INF]), upper=np.array([2.0, 0.5, INF]),
                      rate_limit=np.array([INF, 0.3, INF]))
    filt = CommandFilter(spec, 0.01)
    state = [[1.0, 0.1], [0.0, -0.2], [0.3, 0.0]]
    command = [3.0, 0.4, -1.0]
    before = [list(pair) for pair in state]
    new = filt.step(state, command)
    assert state == before
    for i in range(3):
        single = make_filter(spec.zeta[i], spec.omega_n[i], spec.lower[i], spec.upper[i],
                             spec.rate_limit[i])
        assert new[i] == single.step(state[i:i + 1], command[i:i + 1])[0]


def test_unlimited_filter_fast_step_is_the_exact_linear_update():
    """A filter without rate limits steps by Phi x + Gamma clip(x_c): the general formula."""
    spec = FilterSpec(omega_n=np.array([20.0, 5.0]), zeta=np.array([0.95, 0.7]),
                      lower=np.array([0.0, -0.5]), upper=np.array([2.0, 0.5]),
                      rate_limit=np.full(2, math.inf))
    flt = CommandFilter(spec, 0.01)
    state = [[0.5, 0.1], [0.2, -0.3]]
    for command in ([1.0, 0.1], [5.0, -3.0], [-1.0, math.nan]):
        out = flt.step(state, command)
        for i, ((x, xd), xc) in enumerate(zip(state, command, strict=True)):
            target = min(max(xc, spec.lower[i]), spec.upper[i])
            (p00, p01), (p10, p11) = flt._phi[i].tolist()
            g0, g1 = flt._gamma[i].tolist()
            expected = [p00 * x + p01 * xd + g0 * target, p10 * x + p11 * xd + g1 * target]
            assert out[i] == expected or (math.isnan(target) and all(map(math.isnan, out[i])))


def test_zero_order_hold_is_expm_of_the_augmented_matrix_and_cached():
    """Phi, Gamma (kept per omega_n, zeta, dt) are expm([A B; 0 0] dt), bit for bit."""
    from scipy.linalg import expm

    from auv_nacfb.core.command_filter import zero_order_hold
    wn, zeta, dt = 20.0, 0.95, 0.013
    m = expm(np.array(((0.0, 1.0, 0.0), (-wn * wn, -2.0 * zeta * wn, wn * wn),
                       (0.0, 0.0, 0.0))) * dt)
    (phi0, phi1), gamma = zero_order_hold(wn, zeta, dt)
    assert [list(phi0), list(phi1), list(gamma)] == [m[0, :2].tolist(), m[1, :2].tolist(),
                                                     m[:2, 2].tolist()]
    assert zero_order_hold(wn, zeta, dt) is zero_order_hold(wn, zeta, dt)
    flt = CommandFilter(FilterSpec(omega_n=np.array([wn]), zeta=np.array([zeta]),
                                   lower=np.array([-np.inf]), upper=np.array([np.inf]),
                                   rate_limit=np.array([np.inf])), dt)
    assert flt._phi[0].tolist() == [list(phi0), list(phi1)]
