"""The comparison controllers: sliding mode (smc) and backstepping with analytic derivatives."""

import copy
import math
import pathlib
import random

import numpy as np
import pytest

from auv_nacfb.config import load_parameter_files
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.controllers.backstepping import (
    coupling_vector_rates,
    error_rates,
)
from auv_nacfb.core.controllers.base import coupling_vectors
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.guidance import advance_parameter, path_errors
from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.core.vehicle import derivatives

ROOT = pathlib.Path(__file__).resolve().parents[1]
CONFIG_FILES = [ROOT / 'config' / name
                for name in ('vehicle.yaml', 'controllers.yaml', 'paper_spiral.yaml')]
CONTROLLERS = ('smc', 'backstepping')


@pytest.fixture(scope='module')
def base_config() -> dict:
    """Merge the repository's default configuration files (paper scenario)."""
    return load_parameter_files(CONFIG_FILES)


def scenario(base: dict, name: str, **overrides: object) -> Scenario:
    """Build the paper scenario with ``controller.type = name`` and ``a__b=value`` overrides."""
    cfg = copy.deepcopy(base)
    cfg['controller']['type'] = name
    for key, value in overrides.items():
        node = cfg
        *parents, leaf = key.split('__')
        for part in parents:
            node = node[part]
        node[leaf] = value
    return Scenario.from_config(cfg)


def exact_model(base: dict, name: str, **overrides: object) -> Scenario:
    """Build a scenario whose nominal model IS the plant, without disturbance."""
    return scenario(base, name, controller__nominal_damping_scale=1.0,
                    controller__nominal_restoring_scale=1.0, disturbance__enabled=False,
                    **overrides)


@pytest.mark.parametrize('name', CONTROLLERS)
def test_step_returns_finite_tau_and_labelled_telemetry(base_config, name):
    """A step gives 3 finite torques and one finite telemetry value per label."""
    sc = scenario(base_config, name)
    controller = sc.make_controller()
    x = list(sc.sim.initial_state)
    err = path_errors(sc.path, 0.0, x, sc.guidance.reference_speed)
    z = controller.initial_state(x, err)
    for _ in range(3):
        z, tau, telemetry = controller.step(z, x, err)
        assert tau.shape == (3,) and np.all(np.isfinite(tau))
        assert telemetry.shape == (len(controller.telemetry_labels),)
        assert np.all(np.isfinite(telemetry))
    assert controller.telemetry_labels[:16][-3:] == ('est_u', 'est_q', 'est_r')
    assert len(set(controller.telemetry_labels)) == len(controller.telemetry_labels)


@pytest.mark.parametrize('name', CONTROLLERS)
def test_short_closed_loop_converges_without_late_saturation(base_config, name):
    """60 s of the paper scenario: |(s, e, h)| < 1 m from 50 s on, actuators off the limits."""
    sc = scenario(base_config, name, sim__duration=60.0)
    result = run(sc)
    assert result.status == 'ok'
    log = result.log
    late = log.t >= 50.0
    distance = np.linalg.norm(log.path_error[late, :3], axis=1)
    assert distance.max() < 1.0
    assert np.all(np.abs(log.tau_cmd[late]) < np.asarray(sc.vehicle.tau_max))


def test_error_rates_are_the_time_derivative_of_the_guidance_errors(base_config):
    """error_rates(x) equals d/dt path_errors along the plant's flow (tiny central steps)."""
    sc = scenario(base_config, 'backstepping')
    path, u_r, vehicle = sc.path, sc.guidance.reference_speed, sc.vehicle
    rng = random.Random(1)
    delta = 1e-4
    for _ in range(20):
        x = np.array([rng.uniform(-20, 60), rng.uniform(-20, 60), rng.uniform(-10, 5),
                      rng.uniform(-0.6, 0.6), rng.uniform(-math.pi, math.pi),
                      rng.uniform(0.0, 2.0), rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                      rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4)])
        varpi = rng.uniform(0.0, 5.0)
        tau = np.array([300.0, 20.0, -20.0])
        d = np.zeros(5)
        ends = [path_errors(path, advance_parameter(path, varpi, u_r, sign * delta),
                            rk4_step(derivatives, 0.0, x, sign * delta, tau, d, vehicle).tolist(),
                            u_r) for sign in (1.0, -1.0)]
        numeric = [(a - b) / (2 * delta) for a, b in zip(ends[0][:3], ends[1][:3], strict=True)]
        rates = error_rates(x.tolist(), path_errors(path, varpi, x.tolist(), u_r))
        np.testing.assert_allclose(rates[:3], numeric, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize('theta_tilde', [0.3, 1e-5, 0.0])
def test_coupling_vector_rates_match_a_numerical_derivative(theta_tilde):
    """The analytic derivative of base.coupling_vectors, both branches (closed form/series)."""
    rng = random.Random(7)
    delta = 1e-6
    for _ in range(10):
        theta_c, psi_c = rng.uniform(-0.5, 0.5), rng.uniform(-1.4, 1.4)
        args = (theta_c + theta_tilde, psi_c + rng.choice((0.4, -2e-4, 0.0)), theta_c, psi_c)
        rates = [rng.uniform(-0.5, 0.5) for _ in range(4)]
        u_r = 1.5
        plus = coupling_vectors(*(a + delta * r for a, r in zip(args, rates, strict=True)), u_r)
        minus = coupling_vectors(*(a - delta * r for a, r in zip(args, rates, strict=True)), u_r)
        analytic = coupling_vector_rates(*args, u_r, *rates)
        for k in range(2):
            numeric = [(p - m) / (2 * delta) for p, m in zip(plus[k], minus[k], strict=True)]
            np.testing.assert_allclose(analytic[k], numeric, rtol=1e-6, atol=1e-8)


def _commands(controller, path, u_r, x, varpi):
    """(tau, telemetry) of the stateless backstepping controller at (x, varpi)."""
    err = path_errors(path, varpi, x.tolist(), u_r)
    _, tau, telemetry = controller.step(controller.initial_state(x, err), x.tolist(), err)
    return tau, telemetry


def _trajectory_states(sc: Scenario) -> list[tuple[np.ndarray, float]]:
    """(state, path parameter) samples of a simulated run, transient to steady."""
    log = run(sc).log
    samples = []
    for t in (1.0, 3.0, 6.0, 10.0, 15.0, 20.0, 30.0, 44.0):
        k = int(round(t / sc.sim.dt))
        samples.append((log.state[k], float(log.path_error[k, 10])))
    return samples


def _random_states(sc: Scenario, count: int = 12) -> list[tuple[np.ndarray, float]]:
    """States placed at random errors (|e|, |h| up to 2 m) around random path points."""
    rng = random.Random(3)
    samples = []
    for _ in range(count):
        varpi = rng.uniform(0.0, 10.0)
        (xd, yd, zd), (dx, dy, dz), _ = sc.path.derivatives(varpi)
        theta = -math.atan2(dz, math.hypot(dx, dy)) + rng.uniform(-0.3, 0.3)
        psi = math.atan2(dy, dx) + rng.uniform(-0.8, 0.8)
        s, e, h = rng.uniform(-10.0, 2.0), rng.uniform(-2.0, 2.0), rng.uniform(-2.0, 2.0)
        ct, st, cp, sp = math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi)
        offset = (cp * ct * s - sp * e + cp * st * h, sp * ct * s + cp * e + sp * st * h,
                  -st * s + ct * h)  # R_b^n (s, e, h)
        x = np.array([xd + offset[0], yd + offset[1], zd + offset[2], theta, psi,
                      rng.uniform(0.5, 1.9), rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2),
                      rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2)])
        samples.append((x, varpi))
    return samples


@pytest.mark.parametrize('source', ['trajectory', 'random'])
@pytest.mark.parametrize('exact', [True, False], ids=['exact-model', 'nominal-model'])
def test_backstepping_analytic_derivatives_match_the_flow(base_config, exact, source):
    """theta_c, psi_c, u_c (and, with an exact model, q_c, r_c) rates match finite differences.

    At each sample state the plant is integrated +-1e-4 s with the controller's own torque
    held and the commands are recomputed there. The stage-1 derivatives are kinematic (exact
    with any model); q_c_dot and r_c_dot use the nominal model's accelerations, so they match
    only when the nominal model is the plant (and the moments are not saturated). At the
    random states (large errors) the rate and actuator limits are lifted, so that q_c, r_c
    are not clipped and the designed accelerations are the plant's.
    """
    build = exact_model if exact else scenario
    unlimited = {} if source == 'trajectory' else {
        'vehicle__tau_max': [1e7, 1e7, 1e7],
        'controller__backstepping__limits__qr_limits': [1e3, 1e3]}
    sc = build(base_config, 'backstepping', sim__duration=45.0, **unlimited)
    controller = sc.make_controller()
    labels = controller.telemetry_labels
    pairs = [('theta_c', 'theta_c_dot'), ('psi_c', 'psi_c_dot'), ('u_c', 'u_cf_dot')]
    if exact:
        pairs += [('q_c', 'q_cf_dot'), ('r_c', 'r_cf_dot')]
    samples = _trajectory_states(sc) if source == 'trajectory' else _random_states(sc)
    path, u_r, vehicle = sc.path, sc.guidance.reference_speed, sc.vehicle
    tau_max = np.asarray(vehicle.tau_max)
    guard = controller.params.min_loop_factor
    delta = 1e-4
    checked = {cmd: 0 for cmd, _ in pairs}
    for x, varpi in samples:
        tau, tel = _commands(controller, path, u_r, x, varpi)
        applied = np.clip(tau, -tau_max, tau_max)
        ends = []
        for sign in (1.0, -1.0):
            xs = rk4_step(derivatives, 0.0, x, sign * delta, applied, np.zeros(5), vehicle)
            ends.append(_commands(controller, path, u_r, xs,
                                  advance_parameter(path, varpi, u_r, sign * delta))[1])
        loop_ok = min(1.0 - tel[labels.index('K_qq')], 1.0 - tel[labels.index('K_rr')]) > guard
        for cmd, rate in pairs:
            i, j = labels.index(cmd), labels.index(rate)
            if cmd in ('q_c', 'r_c') and (np.any(np.abs(tau[1:]) >= tau_max[1:]) or not loop_ok):
                continue  # the designed acceleration is not the real one there
            numeric = (ends[0][i] - ends[1][i]) / (2 * delta)
            assert tel[j] == pytest.approx(numeric, rel=1e-4, abs=1e-7), (cmd, x, varpi)
            checked[cmd] += 1
    assert min(checked.values()) >= 5, checked


@pytest.mark.parametrize('name, key, value, parameter', [
    ('smc', 'c_theta', -1.0, 'controller.smc.c_theta'),
    ('smc', 'boundary_layer', [0.1, 0.0, 0.05], 'controller.smc.boundary_layer[1]'),
    ('smc', 'rho_inertia', 1.0, 'controller.smc.rho_inertia'),
    ('smc', 'anti_windup', 'yes', 'controller.smc.anti_windup'),
    ('backstepping', 'chi_vel', [16.0, 8.0], 'controller.backstepping.chi_vel'),
    ('backstepping', 'min_loop_factor', 0.0, 'controller.backstepping.min_loop_factor'),
    ('backstepping', 'p2', [12.0, -6.0, 6.0], 'controller.backstepping.p2[1]'),
])
def test_bad_gains_raise_config_error_naming_the_parameter(base_config, name, key, value,
                                                           parameter):
    """A bad value stops the scenario build with a ConfigError naming parameter and value."""
    cfg = copy.deepcopy(base_config)
    cfg['controller']['type'] = name
    cfg['controller'][name][key] = value
    with pytest.raises(ConfigError) as info:
        Scenario.from_config(cfg)
    assert info.value.parameter == parameter
    assert parameter in str(info.value)


@pytest.mark.parametrize('name, section, key, value, parameter', [
    ('smc', 'filter', 'zeta', 1.5, 'controller.smc.filter.zeta'),
    ('backstepping', 'limits', 'u_limits', [2.0, 0.0], 'controller.backstepping.limits.u_limits'),
    ('backstepping', 'limits', 'theta_limit', 2.0,
     'controller.backstepping.limits.theta_limit'),
])
def test_bad_limits_raise_config_error(base_config, name, section, key, value, parameter):
    """The nested filter/limit sections are validated too."""
    cfg = copy.deepcopy(base_config)
    cfg['controller']['type'] = name
    cfg['controller'][name][section][key] = value
    with pytest.raises(ConfigError, match=parameter.replace('.', r'\.')):
        Scenario.from_config(cfg)
