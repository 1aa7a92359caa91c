"""Tests of auv_nacfb.core.vehicle and core.integrate: eqs (3), (4), (48) and RK4."""

import math

import numpy as np
import pytest
from test_frames import rot_y, rot_z

from auv_nacfb.config import resolve_config
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.frames import body_to_world
from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.vehicle import (
    PSI,
    THETA,
    U,
    VehicleParams,
    X,
    Y,
    Z,
    derivatives,
    plant_step,
    rate_constants,
    saturate,
    unknown_dynamics,
)

SEEDS = (0, 1, 2, 3, 4)
ZERO_D = np.zeros(5)
ZERO_TAU = np.zeros(3)
U0 = 1.5  # m/s


@pytest.fixture(scope='module')
def vehicle_section() -> dict:
    """Return the default ``vehicle`` section (config/vehicle.yaml)."""
    return resolve_config()['vehicle']


@pytest.fixture(scope='module')
def params(vehicle_section) -> VehicleParams:
    """Return the default vehicle."""
    return VehicleParams.from_config(vehicle_section)


def random_state(rng: np.random.Generator) -> np.ndarray:
    """Draw a state with |theta| < 1.2 rad and velocities of a few m/s, rad/s."""
    x = np.empty(10)
    x[:3] = rng.uniform(-50.0, 50.0, 3)
    x[3] = rng.uniform(-1.2, 1.2)
    x[4] = rng.uniform(-math.pi, math.pi)
    x[5:] = rng.uniform(-2.0, 2.0, 5)
    return x


def f_eq48(k: float, index: int, p: VehicleParams) -> float:
    """Eq (48) written out: delta_1 k + delta_2 |k| k + delta_3 k^3."""
    return (p.damping_linear[index] * k + p.damping_quadratic[index] * abs(k) * k
            + p.damping_cubic[index] * k ** 3)


@pytest.mark.parametrize('seed', SEEDS)
def test_kinematics_rows_are_rz_ry_times_body_velocity(params, seed):
    """Eq (3): (x, y, z)' = Rz(psi) Ry(theta) (u, v, w), theta' = q, psi' = r / cos(theta)."""
    rng = np.random.default_rng(seed)
    x = random_state(rng)
    dx = derivatives(0.0, x, rng.normal(size=3), rng.normal(size=5), params)
    theta, psi = x[3], x[4]
    expected = rot_z(psi) @ rot_y(theta) @ x[5:8]
    np.testing.assert_allclose(dx[:3], expected, rtol=1e-12, atol=1e-12)
    assert dx[3] == pytest.approx(x[8], rel=1e-15)
    np.testing.assert_allclose(dx[4], x[9] / math.cos(theta), rtol=1e-12)


@pytest.mark.parametrize('seed', SEEDS)
def test_dynamics_rows_follow_eq4(params, seed):
    """Eq (4), written out term by term; d enters as -d/m."""
    rng = np.random.default_rng(100 + seed)
    x = random_state(rng)
    tau = rng.uniform(-300.0, 300.0, 3)
    d = rng.uniform(-20.0, 20.0, 5)
    p = params
    _, _, _, theta, _, u, v, w, q, r = x
    tau_u, tau_q, tau_r = tau
    d_u, d_v, d_w, d_q, d_r = d
    expected = [
        p.m22 / p.m11 * v * r - p.m33 / p.m11 * w * q - f_eq48(u, 0, p) + tau_u / p.m11
        - d_u / p.m11,
        -p.m11 / p.m22 * u * r - f_eq48(v, 1, p) - d_v / p.m22,
        p.m11 / p.m33 * u * q - f_eq48(w, 2, p) - d_w / p.m33,
        (p.m33 - p.m11) / p.m55 * u * w - f_eq48(q, 3, p)
        - p.restoring_moment * math.sin(theta) / p.m55 + tau_q / p.m55 - d_q / p.m55,
        (p.m11 - p.m22) / p.m66 * u * v - f_eq48(r, 4, p) + tau_r / p.m66 - d_r / p.m66,
    ]
    np.testing.assert_allclose(derivatives(0.0, x, tau, d, params)[5:], expected,
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize('channel, mass_name', [(0, 'm11'), (1, 'm22'), (2, 'm33'),
                                                (3, 'm55'), (4, 'm66')])
def test_disturbance_decelerates_by_d_over_m(params, channel, mass_name):
    """A positive d_k lowers the k-th acceleration by exactly d_k / m (the sign of eq 4)."""
    x = np.array([0.0, 0.0, 0.0, 0.1, 0.2, 1.0, 0.2, -0.1, 0.05, -0.03])
    d = np.zeros(5)
    d[channel] = 7.0
    change = derivatives(0.0, x, ZERO_TAU, d, params) - derivatives(0.0, x, ZERO_TAU, ZERO_D,
                                                                   params)
    expected = np.zeros(10)
    expected[5 + channel] = -7.0 / getattr(params, mass_name)
    np.testing.assert_allclose(change, expected, atol=1e-14)


@pytest.mark.parametrize('k', [-3.0, -1.5, -0.2, 0.0, 0.4, 1.0, 2.5])
@pytest.mark.parametrize('index', range(5))
def test_unknown_dynamics_is_eq48_with_default_coefficients(params, k, index):
    """f_k(k) = 0.6 k + 0.3 |k| k + 0.2 k^3 with config/vehicle.yaml."""
    expected = 0.6 * k + 0.3 * abs(k) * k + 0.2 * k ** 3
    assert unknown_dynamics(k, index, params) == pytest.approx(expected, rel=1e-14, abs=1e-15)


@pytest.mark.parametrize('psi0', [0.0, 0.7, -2.0, 3.0])
def test_straight_steady_run_keeps_speed_and_heading(params, psi0):
    """tau_u = m11 f_u(u0), no other input: u stays u0 and the track is u0 t (cos, sin psi0)."""
    tau = np.array([params.m11 * unknown_dynamics(U0, 0, params), 0.0, 0.0])
    assert tau[0] == pytest.approx(215.0 * 2.25)
    x0 = np.array([3.0, -4.0, 7.0, 0.0, psi0, U0, 0.0, 0.0, 0.0, 0.0])
    x = x0.copy()
    dt, duration = 0.01, 20.0
    n = int(round(duration / dt))
    max_speed_error = 0.0
    for k in range(n):
        x = rk4_step(derivatives, k * dt, x, dt, tau, ZERO_D, params)
        max_speed_error = max(max_speed_error, abs(x[U] - U0))
    assert max_speed_error < 1e-9
    travelled = U0 * duration
    np.testing.assert_allclose(
        x[[X, Y, Z]], x0[:3] + travelled * np.array([math.cos(psi0), math.sin(psi0), 0.0]),
        atol=1e-7)
    np.testing.assert_allclose(x[[THETA, PSI]], [0.0, psi0], atol=1e-12)
    np.testing.assert_allclose(x[6:], 0.0, atol=1e-12)


@pytest.mark.parametrize('tau_u', [50.0, 300.0, 900.0])
def test_surge_speed_converges_to_the_root_of_the_damping_cubic(params, tau_u):
    """From rest, u -> the positive root of m11 (0.6 u + 0.3 u^2 + 0.2 u^3) = tau_u."""
    p = params
    roots = np.roots([p.damping_cubic[0], p.damping_quadratic[0], p.damping_linear[0],
                      -tau_u / p.m11])
    real = roots[np.abs(roots.imag) < 1e-12].real
    steady = float(real[real > 0.0][0])
    x = np.zeros(10)
    tau = np.array([tau_u, 0.0, 0.0])
    dt = 0.05
    for k in range(int(60.0 / dt)):  # slowest rate f_u'(u) >= 0.6 1/s: e^-36 left
        x = rk4_step(derivatives, k * dt, x, dt, tau, ZERO_D, p)
    assert x[U] == pytest.approx(steady, rel=1e-9)
    assert p.m11 * unknown_dynamics(x[U], 0, p) == pytest.approx(tau_u, rel=1e-8)


def _integrate(f, x0: np.ndarray, duration: float, dt: float, *args) -> np.ndarray:
    x = np.array(x0, dtype=float)
    for k in range(int(round(duration / dt))):
        x = rk4_step(f, k * dt, x, dt, *args)
    return x


def test_rk4_is_fourth_order_on_exponential_decay():
    """For x' = -x the error at t = 1 against e^-1 drops ~16x when dt halves."""
    def decay(t, x):
        return -x
    errors = [abs(_integrate(decay, np.array([1.0]), 1.0, dt)[0] - math.exp(-1.0))
              for dt in (0.2, 0.1, 0.05)]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 16.0, rtol=0.1)


def test_rk4_is_fourth_order_on_the_vehicle(params):
    """The vehicle under constant inputs: errors against a dt/8 reference drop ~16x."""
    x0 = np.array([0.0, 0.0, 0.0, 0.3, 0.5, 1.2, 0.3, -0.2, 0.2, -0.3])
    tau = np.array([400.0, 30.0, -40.0])
    d = np.array([5.0, -3.0, 2.0, 1.0, -1.0])
    steps = (0.2, 0.1, 0.05)
    reference = _integrate(derivatives, x0, 4.0, steps[-1] / 8, tau, d, params)
    errors = [np.linalg.norm(_integrate(derivatives, x0, 4.0, dt, tau, d, params) - reference)
              for dt in steps]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    np.testing.assert_allclose(ratios, 16.0, rtol=0.25)


def test_rk4_step_does_not_modify_its_input(params):
    """rk4_step returns a new array and leaves x as it was."""
    x = np.array([0.0, 0.0, 0.0, 0.3, 0.5, 1.2, 0.3, -0.2, 0.2, -0.3])
    before = x.copy()
    out = rk4_step(derivatives, 0.0, x, 0.1, np.array([100.0, 1.0, 1.0]), ZERO_D, params)
    np.testing.assert_array_equal(x, before)
    assert out is not x


@pytest.mark.parametrize('tau, expected', [
    ([0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ([999.0, -299.0, 299.0], [999.0, -299.0, 299.0]),
    ([1500.0, -301.0, 1e9], [1000.0, -300.0, 300.0]),
    ([-1e6, 300.0, -300.0], [-1000.0, 300.0, -300.0]),
])
def test_saturate_clips_to_tau_max(params, tau, expected):
    """|tau_u| <= 1000 N, |tau_q|, |tau_r| <= 300 N m; inside the limits tau is unchanged."""
    command = np.array(tau)
    before = command.copy()
    np.testing.assert_array_equal(saturate(command, params), expected)
    np.testing.assert_array_equal(command, before)


@pytest.mark.parametrize('key, value, match', [
    ('m11', -215.0, r'vehicle\.m11 = -215\.0: must be > 0'),
    ('m55', 0.0, r'vehicle\.m55 = 0\.0: must be > 0'),
    ('restoring_moment', -1.0, r'vehicle\.restoring_moment = -1\.0: must be >= 0'),
    ('damping_linear', [0.6, 0.6, 0.6, 0.6], r'vehicle\.damping_linear = .*list of 5'),
    ('damping_cubic', [0.2, 0.2, -0.2, 0.2, 0.2],
     r'vehicle\.damping_cubic\[2\] = -0\.2: must be >= 0'),
    ('tau_max', [1000.0, 300.0], r'vehicle\.tau_max = .*list of 3'),
    ('tau_max', [1000.0, 0.0, 300.0], r'vehicle\.tau_max\[1\] = 0\.0: must be > 0'),
    ('m22', 'heavy', r'vehicle\.m22 = .heavy.: must be a finite number'),
])
def test_from_config_rejects_bad_values_naming_the_parameter(vehicle_section, key, value,
                                                             match):
    """A bad value raises ConfigError with the dotted name, the value and the range."""
    section = dict(vehicle_section, **{key: value})
    with pytest.raises(ConfigError, match=match):
        VehicleParams.from_config(section)


@pytest.mark.parametrize('key', ['m11', 'm66', 'restoring_moment', 'damping_quadratic',
                                 'tau_max'])
def test_from_config_reports_a_missing_key(vehicle_section, key):
    """A missing key is reported as missing, with its dotted name."""
    section = {k: v for k, v in vehicle_section.items() if k != key}
    with pytest.raises(ConfigError, match=rf'vehicle\.{key} = None: required parameter'):
        VehicleParams.from_config(section)


def test_from_config_reads_the_default_file(params):
    """config/vehicle.yaml gives the Pettersen & Egeland vehicle."""
    assert (params.m11, params.m22, params.m33, params.m55, params.m66) == (
        215.0, 265.0, 265.0, 80.0, 80.0)
    assert params.tau_max == (1000.0, 300.0, 300.0)


# --- the plain-float kernel of the in-process loop -------------------------------------------

def numpy_derivatives(t, x, tau, d, p: VehicleParams) -> np.ndarray:
    """Return dx/dt as the replaced ``vehicle.derivatives`` wrote it (the reference)."""
    _, _, _, theta, psi, u, v, w, q, r = x.tolist()
    tau_u, tau_q, tau_r = tau.tolist()
    d_u, d_v, d_w, d_q, d_r = d.tolist()
    lin, quad, cub = p.damping_linear, p.damping_quadratic, p.damping_cubic
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    f = [lin[i] * k + quad[i] * abs(k) * k + cub[i] * k * k * k
         for i, k in enumerate((u, v, w, q, r))]
    x_dot, y_dot, z_dot = body_to_world(ct, st, cp, sp, u, v, w)
    return np.array((
        x_dot, y_dot, z_dot, q, r / ct,
        (p.m22 * v * r - p.m33 * w * q + tau_u - d_u) / p.m11 - f[0],
        (-p.m11 * u * r - d_v) / p.m22 - f[1],
        (p.m11 * u * q - d_w) / p.m33 - f[2],
        ((p.m33 - p.m11) * u * w - p.restoring_moment * st + tau_q - d_q) / p.m55 - f[3],
        ((p.m11 - p.m22) * u * v + tau_r - d_r) / p.m66 - f[4],
    ))


def random_inputs(rng: np.random.Generator):
    """Draw a state (|theta| < 1.2 rad), a wrench within the limits and a disturbance."""
    x = np.concatenate((rng.uniform(-50.0, 50.0, 3), [rng.uniform(-1.2, 1.2)],
                        [rng.uniform(-math.pi, math.pi)], rng.uniform(-2.0, 2.0, 5)))
    return x, rng.uniform((-1000.0, -300.0, -300.0), (1000.0, 300.0, 300.0)), \
        rng.normal(scale=3.0, size=5)


def test_derivatives_are_the_numpy_formulation_bit_for_bit(params):
    """vehicle.derivatives (now on vehicle.rates) returns the old function's floats."""
    rng = np.random.default_rng(7)
    for _ in range(500):
        x, tau, d = random_inputs(rng)
        assert derivatives(0.0, x, tau, d, params).tobytes() == \
            numpy_derivatives(0.0, x, tau, d, params).tobytes()


@pytest.mark.parametrize('dt', [0.01, 0.05, 0.2])
def test_plant_step_is_rk4_step_of_the_numpy_derivatives_bit_for_bit(params, dt):
    """plant_step (the loop's plant) = rk4_step(old derivatives) (what plant_sim computes)."""
    rng = np.random.default_rng(11)
    constants = rate_constants(params)
    for _ in range(300):
        x, tau, d = random_inputs(rng)
        reference = rk4_step(numpy_derivatives, 0.0, x, dt, tau, d, params)
        got = plant_step(x.tolist(), tau.tolist(), d.tolist(), constants, dt)
        assert isinstance(got, list) and len(got) == 10
        assert np.array(got).tobytes() == reference.tobytes()


def test_plant_step_changes_with_every_input(params):
    """A kernel that ignored tau, d or a state component would pass a zero-input check."""
    x, tau, d = random_inputs(np.random.default_rng(3))
    constants = rate_constants(params)
    base = plant_step(x.tolist(), tau.tolist(), d.tolist(), constants, 0.1)
    for vector, index in [(x, i) for i in range(3, 10)] + [(tau, i) for i in range(3)] + \
            [(d, i) for i in range(5)]:
        bumped = vector.copy()
        bumped[index] += 0.5
        args = [a.tolist() for a in ((bumped if vector is x else x),
                                     (bumped if vector is tau else tau),
                                     (bumped if vector is d else d))]
        assert plant_step(*args, constants, 0.1) != base
