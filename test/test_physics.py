"""Closed-loop invariants from physics, not from the code's own output."""

import math

import numpy as np
import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.metrics import course_error
from auv_nacfb.core.scenario import Scenario


@pytest.fixture(scope='module')
def paper_run():
    """Run the paper's spiral with NACFB for 120 s, undisturbed (steady after ~35 s).

    The steady balances below are exact without the disturbance; with it, its slow
    Gauss-Markov mean over a 40 s window (about 1 N) shifts v by a few mm/s.
    """
    scenario = Scenario.from_config(resolve_config(
        overrides=['sim.duration=120.0', 'disturbance.enabled=false']))
    result = run(scenario)
    assert result.status == 'ok'
    return scenario, result.log


def test_steady_heading_error_is_the_crab_angle(paper_run):
    """In the steady turn psi_e equals asin(-v/u_r): the sway the turn forces (e' = 0)."""
    scenario, log = paper_run
    steady = log.t >= 80.0
    psi_e = log.column('psi_e')[steady]
    v = log.column('v')[steady]
    u_r = scenario.guidance.reference_speed
    crab = np.arcsin(-v / u_r)
    assert abs(np.mean(psi_e) - np.mean(crab)) < math.radians(0.1)
    # and it is not small: the 2 deg bar on rms psi_e is below this physics
    assert np.mean(crab) > math.radians(2.0)


def test_steady_sway_matches_eq4_balance(paper_run):
    """Steady turn: 0 = -(m11/m22) u r - f_v(v) (eq 4 with v' = 0), within disturbance noise."""
    scenario, log = paper_run
    steady = log.t >= 80.0
    p = scenario.vehicle
    u, r = log.column('u')[steady].mean(), log.column('r')[steady].mean()
    forcing = -(p.m11 / p.m22) * u * r
    # f_v(v) = 0.6 v + 0.3 |v| v + 0.2 v^3 with v < 0: solve 0.2 v^3 - 0.3 v^2 + 0.6 v = forcing
    roots = np.roots([p.damping_cubic[1], -p.damping_quadratic[1], p.damping_linear[1],
                      -forcing])
    v_expected = float(min(np.real(roots[np.abs(np.imag(roots)) < 1e-9]), key=abs))
    assert v_expected < 0.0
    assert log.column('v')[steady].mean() == pytest.approx(v_expected, abs=2e-4)


def test_course_error_vanishes_in_the_steady_turn(paper_run):
    """The velocity direction follows the path tangent even though the heading cannot."""
    _, log = paper_run
    steady = log.t >= 80.0
    assert np.sqrt(np.mean(course_error(log)[steady] ** 2)) < math.radians(0.5)


def test_steady_surge_force_balances_damping(paper_run):
    """Check u settles at u_r with tau_u = m11 f_u(u_r) - m22 v r (eq 4 with u' = 0)."""
    scenario, log = paper_run
    steady = log.t >= 80.0
    p = scenario.vehicle
    u_r = scenario.guidance.reference_speed
    f_u = (p.damping_linear[0] * u_r + p.damping_quadratic[0] * u_r ** 2
           + p.damping_cubic[0] * u_r ** 3)
    v, r = log.column('v')[steady], log.column('r')[steady]
    expected = p.m11 * f_u - p.m22 * np.mean(v * r)
    assert np.mean(log.column('u')[steady]) == pytest.approx(u_r, abs=0.005)
    assert np.mean(log.tau_applied[steady, 0]) == pytest.approx(expected, rel=0.01)
