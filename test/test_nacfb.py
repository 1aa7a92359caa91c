"""Tests of the NACFB controller (eqs 14-41) alone and in the in-process closed loop.

Closed-loop scenarios other than the paper's spiral (each from an offset initial state, with
the paper's disturbances on). Feasibility: at u_r = 1.5 m/s the helix needs r = u_r / R ~
0.05 rad/s (limit 0.5) and a pitch of about 4.5 deg (limit 30); the line dives at
atan(0.3 / sqrt(2)) = 12 deg; the waypoint spline turns by at most ~0.05 rad/s and is
long enough (~270 m of chord) that P does not reach its end in the run.
"""

import dataclasses
import math

import numpy as np
import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.controllers.nacfb import NacfbController
from auv_nacfb.core.guidance import path_errors
from auv_nacfb.core.metrics import KpiSettings, compute_kpis
from auv_nacfb.core.scenario import Scenario

OTHER_PATHS = {
    'helix-port': (130.0, [
        'path.type=helix',
        'path.helix={centre: [0.0, 0.0, 0.0], radius: 30.0, pitch: 15.0, direction: port, '
        'start_angle: 0.0}',
        'guidance.initial_parameter=0.0',
        'sim.initial_state=[25.0, -8.0, -4.0, 0.0, -1.2, 0.0, 0.0, 0.0, 0.0, 0.0]']),
    'line-dive': (120.0, [
        'path.type=line',
        'path.line={start: [0.0, 0.0, 0.0], direction: [1.0, 1.0, 0.3]}',
        'guidance.initial_parameter=0.0',
        'sim.initial_state=[-5.0, 10.0, -3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]']),
    'waypoints': (130.0, [
        'path.type=waypoints',
        'path.waypoints={points: [0.0, 0.0, 5.0, 50.0, 10.0, 8.0, 100.0, 50.0, 12.0, 150.0, '
        '60.0, 16.0, 200.0, 30.0, 20.0, 250.0, 40.0, 22.0], boundary: natural}',
        'guidance.initial_parameter=0.0',
        'sim.initial_state=[-6.0, 8.0, 1.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0]']),
}
FINAL_DISTANCE = 1.0   # m
LATE_RMS = 0.3         # m, rms of e and h over the last 30 s
LATE_WINDOW = 30.0     # s


def scenario_for(overrides=()) -> Scenario:
    """Build the default (paper) configuration with overrides."""
    return Scenario.from_config(resolve_config(overrides=list(overrides)))


@pytest.fixture(scope='module')
def paper_scenario() -> Scenario:
    """Return the paper's spiral scenario, 80 s."""
    return scenario_for(['sim.duration=80.0'])


@pytest.fixture(scope='module')
def paper_run(paper_scenario):
    """Run the paper scenario in closed loop."""
    return run(paper_scenario)


def first_step_inputs(scenario: Scenario):
    """Return the initial measurement and guidance output of a scenario."""
    x = list(scenario.sim.initial_state)
    err = path_errors(scenario.path, 0.0, x, scenario.guidance.reference_speed)
    return x, err


def test_paper_spiral_converges_within_60_s(paper_scenario, paper_run):
    """Paper scenario, 80 s: |(s, e, h)| < 1 m for good within 60 s."""
    assert paper_run.status == 'ok'
    kpi = compute_kpis(paper_run.log, paper_scenario.vehicle.tau_max,
                       KpiSettings(convergence_radius=1.0, steady_window=(50.0, 80.0)))
    assert kpi['convergence_time_s'] is not None
    assert kpi['convergence_time_s'] <= 60.0
    assert kpi['rms']['e'] < LATE_RMS and kpi['rms']['h'] < LATE_RMS


@pytest.mark.parametrize('name', list(OTHER_PATHS))
def test_closed_loop_converges_on_other_paths(name):
    """Helix (port), diving line and waypoint spline from offsets: errors converge."""
    duration, overrides = OTHER_PATHS[name]
    scenario = scenario_for(overrides + [f'sim.duration={duration}'])
    result = run(scenario)
    assert result.status == 'ok'
    log = result.log
    assert log.t[-1] == pytest.approx(duration)
    s, e, h = (log.column(k) for k in ('s', 'e', 'h'))
    distance = np.sqrt(s ** 2 + e ** 2 + h ** 2)
    assert distance[0] > 5.0  # it really starts off the path
    assert distance[-1] < FINAL_DISTANCE
    late = log.t >= log.t[-1] - LATE_WINDOW
    assert math.sqrt(np.mean(e[late] ** 2)) < LATE_RMS
    assert math.sqrt(np.mean(h[late] ** 2)) < LATE_RMS
    assert np.all(log.column('u_r')[late] == pytest.approx(1.5))  # P still moving


#: The magnitude limits clip the filter's INPUT (Farrell et al.); the underdamped filter
#: (zeta = 0.95) output can overshoot a limit by its overshoot, ~1e-4 of the jump.
LIMIT_OVERSHOOT = 1e-3


@pytest.fixture(scope='module')
def deep_start_run():
    """Run 20 m above a level line: theta_c = atan(sigma_2 h) ~ 1.37 rad asks for > 30 deg."""
    scenario = scenario_for([
        'sim.duration=60.0', 'path.type=line',
        'path.line={start: [0.0, 0.0, 20.0], direction: [1.0, 0.0, 0.0]}',
        'guidance.initial_parameter=0.0',
        'sim.initial_state=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]'])
    return scenario, run(scenario)


@pytest.mark.parametrize('case', ['paper', 'deep_start'])
def test_filter_magnitude_limits_hold_in_telemetry(case, paper_scenario, paper_run,
                                                   deep_start_run):
    """u_cf stays in u_limits and |theta_cf| <= theta_limit (up to the filter overshoot)."""
    scenario, result = ((paper_scenario, paper_run) if case == 'paper' else deep_start_run)
    assert result.status == 'ok'
    filt = scenario.config['controller']['nacfb']['filter']
    log = result.log
    u_cf, theta_cf = log.column('u_cf'), log.column('theta_cf')
    low, high = filt['u_limits']
    theta_limit = filt['theta_limit']
    assert np.all(u_cf >= low - LIMIT_OVERSHOOT * (high - low))
    assert np.all(u_cf <= high + LIMIT_OVERSHOOT * (high - low))
    assert np.all(np.abs(theta_cf) <= theta_limit * (1 + LIMIT_OVERSHOOT))
    # the u limit is exercised in both runs (the start asks for more than 2 m/s) ...
    assert np.max(log.column('u_c')) > high
    assert np.max(u_cf) == pytest.approx(high, abs=1e-3)
    if case == 'deep_start':  # ... and the pitch limit in this one
        assert np.max(np.abs(log.column('theta_c'))) > 2 * theta_limit
        assert np.max(np.abs(theta_cf)) == pytest.approx(theta_limit, rel=1e-3)
        distance = np.sqrt(sum(log.column(k)[-1] ** 2 for k in ('s', 'e', 'h')))
        assert distance < FINAL_DISTANCE


def test_pitch_guard_stops_a_steep_dive():
    """sim.max_abs_pitch = 0.05 rad and a 30 deg dive: the run stops and says why."""
    scenario = scenario_for([
        'path.type=line', 'path.line={start: [0.0, 0.0, 0.0], direction: [1.0, 0.0, 0.6]}',
        'guidance.initial_parameter=0.0', 'sim.max_abs_pitch=0.05', 'sim.duration=60.0',
        'sim.initial_state=[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]'])
    result = run(scenario)
    assert 'max_abs_pitch' in result.status
    assert result.log.t[-1] < 60.0
    assert len(result.log.t) == result.log.n
    assert np.all(np.abs(result.log.column('theta')) < 0.05)


@pytest.mark.parametrize('field', ['damping_linear', 'damping_quadratic', 'damping_cubic',
                                   'restoring_moment', 'm22', 'm33'])
@pytest.mark.parametrize('factor', [100.0, math.nan])
def test_nacfb_does_not_read_the_damping_or_restoring_model(field, factor):
    """A nominal model with absurd (x100, NaN) f_k, restoring or m22/m33 gives the same tau."""
    scenario = scenario_for()
    nominal = scenario.controller.nominal_model(scenario.vehicle)
    value = getattr(nominal, field)
    absurd = (tuple(c * factor for c in value) if isinstance(value, tuple)
              else value * factor)
    params = scenario.controller.params['nacfb']
    reference = NacfbController(params, nominal, scenario.sim.dt)
    other = NacfbController(params, dataclasses.replace(nominal, **{field: absurd}),
                            scenario.sim.dt)
    x, err = first_step_inputs(scenario)
    z_ref, z_other = reference.initial_state(x, err), other.initial_state(x, err)
    for _ in range(3):
        z_ref, tau_ref, tel_ref = reference.step(z_ref, x, err)
        z_other, tau_other, tel_other = other.step(z_other, x, err)
        np.testing.assert_array_equal(tau_other, tau_ref)
        np.testing.assert_array_equal(tel_other, tel_ref)


def test_nacfb_closed_loop_ignores_the_nominal_damping_scale():
    """controller.nominal_damping_scale 0.5 vs 5.0: the NACFB runs are identical."""
    logs = [run(scenario_for(['sim.duration=3.0', f'controller.nominal_damping_scale={s}'])).log
            for s in (0.5, 5.0)]
    np.testing.assert_array_equal(logs[0].state, logs[1].state)
    np.testing.assert_array_equal(logs[0].tau_cmd, logs[1].tau_cmd)


def test_nacfb_uses_the_nominal_inertia():
    """The inertias m11, m55, m66 are part of its model: scaling them changes tau."""
    scenario = scenario_for()
    nominal = scenario.controller.nominal_model(scenario.vehicle)
    params = scenario.controller.params['nacfb']
    heavier = dataclasses.replace(nominal, m11=2 * nominal.m11, m55=2 * nominal.m55,
                                  m66=2 * nominal.m66)
    x, err = first_step_inputs(scenario)
    taus = []
    for model in (nominal, heavier):
        ctrl = NacfbController(params, model, scenario.sim.dt)
        z = ctrl.initial_state(x, err)
        z, _, _ = ctrl.step(z, x, err)
        taus.append(ctrl.step(z, x, err)[1])
    assert np.all(np.abs(taus[1] - taus[0]) > 1e-6)


def test_step_does_not_mutate_the_controller_state():
    """step(z) twice from the same z gives the same result, and z is unchanged."""
    scenario = scenario_for()
    ctrl = scenario.make_controller()
    x, err = first_step_inputs(scenario)
    z = ctrl.initial_state(x, err)
    z, _, _ = ctrl.step(z, x, err)  # non-trivial state: filters, alpha, weights moved
    z, _, _ = ctrl.step(z, x, err)
    snapshot = {f.name: np.array(getattr(z, f.name), dtype=float)
                for f in dataclasses.fields(z)}
    first = ctrl.step(z, x, err)
    second = ctrl.step(z, x, err)
    for f in dataclasses.fields(z):
        np.testing.assert_array_equal(np.array(getattr(z, f.name), dtype=float),
                                      snapshot[f.name])
        np.testing.assert_array_equal(np.array(getattr(first[0], f.name), dtype=float),
                                      np.array(getattr(second[0], f.name), dtype=float))
    np.testing.assert_array_equal(first[1], second[1])
    np.testing.assert_array_equal(first[2], second[2])
    assert np.any(first[0].weights != z.weights)
