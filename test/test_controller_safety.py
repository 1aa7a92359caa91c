"""The controllers' safety additions without ROS: variable dt, anti-windup, seeds, faults.

docs/derivation.md "Addition A1" (variable step), "D10" (anti-windup of the integral and
adaptive states), "Addition A2" (bumpless take-over from an applied wrench).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.command_filter import CommandFilter, FilterSpec
from auv_nacfb.core.controllers.base import first_non_finite, winding
from auv_nacfb.core.guidance import path_errors
from auv_nacfb.core.safety import RateLimiter
from auv_nacfb.core.scenario import Scenario

CONTROLLERS = ('nacfb', 'smc', 'backstepping')
#: A state off the path, turned and moving: every term of the laws works.
STATE = [12.0, -4.0, 1.5, 0.1, 2.9, 1.2, 0.1, -0.05, 0.02, -0.03]


def setup(kind: str, overrides=()):
    """Return (controller, state, err) for the paper scenario with ``overrides``."""
    scenario = Scenario.from_config(resolve_config(overrides=list(overrides)))
    err = path_errors(scenario.path, scenario.initial_path_parameter(), STATE,
                      scenario.guidance.reference_speed)
    return scenario.make_controller(kind), list(STATE), err


def fields(z):
    """Return the state's fields as float arrays (nested lists included)."""
    return {f.name: np.asarray(getattr(z, f.name), dtype=float) for f in dataclasses.fields(z)}


def assert_same_bits(a, b):
    """Assert two controller states (or arrays) are equal bit for bit."""
    if dataclasses.is_dataclass(a):
        for (name, x), y in zip(fields(a).items(), fields(b).values(), strict=True):
            assert x.tobytes() == y.tobytes(), name
    else:
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


# --- variable step -------------------------------------------------------------------------------

@pytest.mark.parametrize('kind', CONTROLLERS)
def test_an_elapsed_time_of_exactly_dt_is_the_fixed_step_bit_for_bit(kind):
    """step(..., dt=controller.dt) and step(...) give identical states, tau and telemetry."""
    controller, x, err = setup(kind)
    z_fixed = z_var = controller.initial_state(x, err)
    for _ in range(20):
        z_fixed, tau_f, tel_f = controller.step(z_fixed, x, err)
        z_var, tau_v, tel_v = controller.step(z_var, x, err, dt=controller.dt)
        assert_same_bits(tau_f, tau_v)
        assert_same_bits(tel_f, tel_v)
    assert_same_bits(z_fixed, z_var)


@pytest.mark.parametrize('kind', ('nacfb', 'smc'))
def test_a_longer_elapsed_time_integrates_further(kind):
    """A step of 3 dt advances the integral states by three times the fixed step's change."""
    controller, x, err = setup(kind)
    z0 = controller.initial_state(x, err)
    for _ in range(5):   # the filters move off the measurement: u~, q~, r~ != 0
        z0, _, _ = controller.step(z0, x, err)
    z1, _, _ = controller.step(z0, x, err)
    z3, _, _ = controller.step(z0, x, err, dt=3 * controller.dt)
    name = 'integral' if kind == 'nacfb' else 'integral_u'
    change1 = np.asarray(getattr(z1, name)) - np.asarray(getattr(z0, name))
    change3 = np.asarray(getattr(z3, name)) - np.asarray(getattr(z0, name))
    assert np.any(change1 != 0.0)
    np.testing.assert_allclose(change3, 3 * change1, rtol=1e-12)


def test_command_filter_step_of_2dt_equals_two_steps_of_dt():
    """The filter is discretised exactly for any step: one 2 dt step = two dt steps."""
    spec = FilterSpec(omega_n=np.full(2, 20.0), zeta=np.full(2, 0.95),
                      lower=np.full(2, -math.inf), upper=np.full(2, math.inf),
                      rate_limit=np.full(2, math.inf))
    filt = CommandFilter(spec, 0.01)
    state, command = [[0.1, -0.3], [2.0, 0.5]], [1.0, -1.0]
    twice = filt.step(filt.step(state, command), command)
    np.testing.assert_allclose(filt.step(state, command, 0.02), twice, rtol=1e-12, atol=1e-14)
    assert filt.step(state, command, 0.01) == filt.step(state, command)


# --- anti-windup ---------------------------------------------------------------------------------

def stuck_run(kind: str, anti_windup: bool, steps: int = 3000):
    """Hold a vehicle at rest far behind P for 30 s: tau_u saturates all the time."""
    controller, _, _ = setup(kind, [f'controller.{kind}.anti_windup={str(anti_windup).lower()}'])
    scenario = Scenario.from_config(resolve_config())
    x = [-20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # the actuator cannot move it
    err = path_errors(scenario.path, scenario.initial_path_parameter(), x,
                      scenario.guidance.reference_speed)
    z = controller.initial_state(x, err)
    taus = []
    for _ in range(steps):
        z, tau, _ = controller.step(z, x, err)
        taus.append(tau)
    return z, np.array(taus), scenario.vehicle.tau_max


def test_nacfb_integral_weights_and_bounds_do_not_wind_up_against_saturation():
    """Saturated for 30 s: with anti-windup eps, W, eta stay bounded; without they grow."""
    z_aw, taus, tau_max = stuck_run('nacfb', True)
    z_no, _, _ = stuck_run('nacfb', False)
    assert np.all(taus[50:, 0] > tau_max[0])          # really saturated the whole time
    # with: the surge states stop where saturation began (eps_u: -0.004 m) ...
    assert abs(z_aw.integral[0]) < 0.2
    assert np.abs(z_aw.weights[0]).max() < 0.5
    assert z_aw.eta[0] < 10.0
    # ... without: eps_u integrates the 2 m/s error for 30 s (no bound at all); W_u and eta_u
    # go to the equilibria of their leakage, W ~ -u~ xi / delta and eta_0 + |u~| / kappa
    assert abs(z_no.integral[0]) > 50.0
    assert np.abs(z_no.weights[0]).max() > 5 * np.abs(z_aw.weights[0]).max()
    assert z_no.eta[0] == pytest.approx(7.0, abs=0.01)
    assert z_aw.eta[0] == pytest.approx(5.0, abs=0.01)


def test_smc_integral_does_not_wind_up_against_saturation():
    """SMC's eps_u: bounded with anti-windup, growing without."""
    z_aw, taus, tau_max = stuck_run('smc', True)
    z_no, _, _ = stuck_run('smc', False)
    assert np.all(taus[50:, 0] > tau_max[0])
    assert abs(z_aw.integral_u) < 0.2
    assert abs(z_no.integral_u) > 50.0


def test_anti_windup_holds_against_a_rate_limit_window_inside_the_actuator_range():
    """limits= narrower than tau_max (the node's re-entry rate limit): no winding against it."""
    controller, x, err = setup('nacfb')
    z = controller.initial_state(x, err)
    _, tau, _ = controller.step(z, x, err)
    assert abs(tau[0]) < controller.nominal.tau_max[0]   # not saturated by the actuator
    window = ([tau[0] - 500.0 if tau[0] > 0 else -1000.0, -300.0, -300.0],
              [tau[0] - 400.0 if tau[0] > 0 else 1000.0, 300.0, 300.0])
    z_free, _, _ = controller.step(z, x, err)
    z_held, _, _ = controller.step(z, x, err, limits=window)
    u_error = x[5] - z.filter1[0][0]
    assert winding(tau, [u_error, 0.0, 0.0], *window)[0] == (u_error < 0)
    if u_error < 0:
        assert z_held.integral[0] == z.integral[0] != z_free.integral[0]


def test_winding_is_the_sign_test_of_d10_for_symmetric_limits():
    """|tau| > tau_max and tau k~ < 0, nothing else."""
    lower, upper = (-10.0, -10.0), (10.0, 10.0)
    assert winding((11.0, -11.0), (-1.0, 1.0), lower, upper) == [True, True]
    assert winding((11.0, -11.0), (1.0, -1.0), lower, upper) == [False, False]
    assert winding((9.0, -9.0), (-1.0, 1.0), lower, upper) == [False, False]


def test_rate_limiter_window_is_the_next_step_within_the_actuator_range():
    """The window the limiter allows after ``elapsed``, clipped to +-tau_max."""
    limiter = RateLimiter(2.0, (1000.0, 300.0, 300.0))
    assert limiter.window(0.01) is None
    limiter.start([990.0, 0.0, -10.0])
    lower, upper = limiter.window(0.01)
    np.testing.assert_allclose(lower, [950.0, -12.0, -22.0])
    np.testing.assert_allclose(upper, [1000.0, 12.0, 2.0])


# --- bumpless take-over --------------------------------------------------------------------------

@pytest.mark.parametrize(('kind', 'channels'), [('nacfb', 3), ('smc', 1)])
def test_a_state_seeded_from_the_applied_wrench_commands_it_first(kind, channels):
    """initial_state(applied=tau_a): the first command is tau_a (the seeded channels)."""
    controller, x, err = setup(kind)
    applied = [480.0, -12.0, 25.0]
    _, fresh, _ = controller.step(controller.initial_state(x, err), x, err)
    _, tau, _ = controller.step(controller.initial_state(x, err, applied), x, err)
    np.testing.assert_allclose(tau[:channels], applied[:channels], rtol=0, atol=1e-6)
    assert np.all(np.abs(fresh[:channels] - np.array(applied[:channels])) > 1.0)


@pytest.mark.parametrize('kind', CONTROLLERS)
def test_initial_state_without_an_applied_wrench_is_the_fresh_start(kind):
    """applied=None is the t = 0 start of the batch run, bit for bit."""
    controller, x, err = setup(kind)
    assert_same_bits(controller.initial_state(x, err), controller.initial_state(x, err, None))


# --- fault detection -----------------------------------------------------------------------------

def test_a_non_finite_state_is_caught_in_the_output():
    """A NaN integral makes tau NaN; first_non_finite names it (the node's fault)."""
    controller, x, err = setup('nacfb')
    z = controller.initial_state(x, err)
    _, tau, telemetry = controller.step(z, x, err)
    assert first_non_finite(z, tau, telemetry) is None
    broken = dataclasses.replace(z, integral=np.array([math.nan, 0.0, 0.0]))
    assert first_non_finite(broken, tau, telemetry) == 'state.integral has a non-finite value'
    z_next, tau, telemetry = controller.step(broken, x, err)
    assert first_non_finite(z_next, tau, telemetry).startswith('tau[0] = nan')
    inf_weights = dataclasses.replace(z, weights=z.weights + math.inf)
    assert 'weights' in first_non_finite(inf_weights, np.zeros(3), np.zeros(2))
