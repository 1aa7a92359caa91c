"""Tests of auv_nacfb.core.disturbance: the Gauss-Markov process of eq (47), d + T d' = K w.

Statistical tolerances come from the AR(1) form of the exact discretisation,
d[k+1] = a d[k] + b n[k] with a = exp(-dt/T): for N samples of a stationary Gaussian AR(1)
with variance s^2, the mean of d^2 has standard deviation s^2 sqrt(2 (1 + a^2) / (N (1 - a^2)))
and the lag-1 autocorrelation estimate has standard deviation sqrt((1 - a^2) / N).
"""

import math
import subprocess
import sys

import numpy as np
import pytest

from auv_nacfb.core.disturbance import DisturbanceParams, GaussMarkov

PAPER_GAIN = (5.0, 4.0, 4.0, 5.0, 5.0)      # K of config/paper_spiral.yaml
PAPER_TC = (5.0, 5.0, 5.0, 5.0, 5.0)        # T, s
MIXED_TC = (0.5, 1.0, 2.0, 5.0, 10.0)
N_SIGMA = 5.0  # fixed seeds: deterministic, with a wide margin for any seed


def stationary_run(gain, time_constant, dt: float, n: int, seed: int = 0) -> np.ndarray:
    """Return a long run, (n, 5), with the start-up transient (d(0) = 0, 20 T) cut off."""
    process = GaussMarkov(DisturbanceParams(gain, time_constant), dt)
    burn = int(math.ceil(20.0 * max(time_constant) / dt))
    return process.sequence(np.random.default_rng(seed), n + burn)[burn:]


def variance_tolerance(variance: np.ndarray, a: np.ndarray, n: int) -> np.ndarray:
    """N_SIGMA standard deviations of the mean of d^2 for an AR(1) process."""
    return N_SIGMA * variance * np.sqrt(2.0 * (1.0 + a ** 2) / (n * (1.0 - a ** 2)))


@pytest.mark.parametrize('gain, time_constant', [(PAPER_GAIN, PAPER_TC),
                                                 ((1.0, 2.0, 3.0, 4.0, 5.0), MIXED_TC)])
def test_stationary_variance_is_k2_over_2t(gain, time_constant):
    """Sample variance of every channel = K^2 / (2 T) within sampling error."""
    dt, n = 0.1, 1_000_000
    d = stationary_run(gain, time_constant, dt, n)
    k, tc = np.array(gain), np.array(time_constant)
    expected = k ** 2 / (2.0 * tc)
    a = np.exp(-dt / tc)
    tolerance = variance_tolerance(expected, a, n)
    assert np.all(np.abs(np.mean(d ** 2, axis=0) - expected) <= tolerance)
    assert np.all(tolerance < 0.15 * expected)  # the test can tell a wrong variance
    np.testing.assert_allclose(GaussMarkov(DisturbanceParams(gain, time_constant),
                                           dt).stationary_std, np.sqrt(expected), rtol=1e-15)


def test_lag_one_autocorrelation_is_exp_minus_dt_over_t():
    """r(dt) = exp(-dt / T) per channel, within sampling error."""
    dt, n = 0.2, 1_000_000
    d = stationary_run(PAPER_GAIN, MIXED_TC, dt, n, seed=3)
    a = np.exp(-dt / np.array(MIXED_TC))
    r1 = np.sum(d[1:] * d[:-1], axis=0) / np.sum(d ** 2, axis=0)
    assert np.all(np.abs(r1 - a) <= N_SIGMA * np.sqrt((1.0 - a ** 2) / n))


def test_variance_does_not_depend_on_the_step():
    """Exact discretisation: dt = 0.01 and dt = 0.5 give the same K^2 / (2 T)."""
    gain, tc = PAPER_GAIN, (1.0,) * 5
    n = 1_000_000
    expected = np.array(gain) ** 2 / 2.0
    means = []
    for dt in (0.01, 0.5):
        d = stationary_run(gain, tc, dt, n, seed=11)
        a = np.full(5, math.exp(-dt))
        means.append(np.mean(d ** 2, axis=0))
        assert np.all(np.abs(means[-1] - expected) <= variance_tolerance(expected, a, n))
    # Euler (a = 1 - dt/T, b = K sqrt(dt)/T) would give K^2/(2T - dt): 33 % too much at 0.5
    euler = np.array(gain) ** 2 / (2.0 - 0.5)
    assert np.all(np.abs(means[1] - euler) > 0.2 * expected)


@pytest.mark.parametrize('dt', [0.01, 0.3])
def test_sequence_equals_stepping_one_draw_per_step(dt):
    """sequence(rng, n) is exactly d[0] = 0, d[k+1] = step(d[k], rng.standard_normal(5))."""
    process = GaussMarkov(DisturbanceParams(PAPER_GAIN, MIXED_TC), dt)
    n = 500
    batch = process.sequence(np.random.default_rng(42), n)
    rng = np.random.default_rng(42)
    d = np.zeros(5)
    stepped = np.empty((n, 5))
    for k in range(n):
        stepped[k] = d
        d = process.step(d, rng.standard_normal(5))
    np.testing.assert_array_equal(batch, stepped)
    np.testing.assert_array_equal(batch[0], np.zeros(5))


def test_same_seed_same_sequence_different_seed_different():
    """The noise comes only from the seeded generator."""
    process = GaussMarkov(DisturbanceParams(PAPER_GAIN, PAPER_TC), 0.01)
    first = process.sequence(np.random.default_rng(5), 1000)
    again = process.sequence(np.random.default_rng(5), 1000)
    other = process.sequence(np.random.default_rng(6), 1000)
    np.testing.assert_array_equal(first, again)
    assert np.all(np.abs(first[1:] - other[1:]) > 0.0)


def test_disabled_disturbance_is_zero():
    """With enabled = False every sample and every step is zero."""
    process = GaussMarkov(DisturbanceParams(PAPER_GAIN, PAPER_TC, enabled=False), 0.01)
    np.testing.assert_array_equal(process.sequence(np.random.default_rng(0), 300),
                                  np.zeros((300, 5)))
    np.testing.assert_array_equal(process.step(np.ones(5), np.ones(5)), np.zeros(5))


def test_one_step_follows_the_exact_discretisation():
    """d[k+1] = a d[k] + K sqrt((1 - a^2) / (2 T)) n[k], a = exp(-dt / T)."""
    dt = 0.25
    process = GaussMarkov(DisturbanceParams(PAPER_GAIN, MIXED_TC), dt)
    d = np.array([1.0, -2.0, 0.5, 3.0, -1.0])
    noise = np.array([0.3, -1.2, 2.0, 0.0, 0.7])
    tc, k = np.array(MIXED_TC), np.array(PAPER_GAIN)
    a = np.exp(-dt / tc)
    np.testing.assert_allclose(process.step(d, noise),
                               a * d + k * np.sqrt((1 - a ** 2) / (2 * tc)) * noise, rtol=1e-14)


@pytest.mark.parametrize('dt', [0.01, 0.3])
def test_disturbance_sequence_is_the_lfilter_formulation_bit_for_bit(dt):
    """GaussMarkov.sequence (plain floats now) = the scipy.signal.lfilter it replaced."""
    lfilter = pytest.importorskip('scipy.signal').lfilter
    process = GaussMarkov(DisturbanceParams((5.0, 4.0, 4.0, 5.0, 5.0),
                                            (0.5, 1.0, 2.0, 5.0, 10.0)), dt)
    n = 3000
    noise = np.random.default_rng(5).standard_normal((n - 1, 5))
    reference = np.zeros((n, 5))
    for i in range(5):
        reference[1:, i] = lfilter([process.b[i]], [1.0, -process.a[i]], noise[:, i])
    assert process.sequence(np.random.default_rng(5), n).tobytes() == reference.tobytes()


def test_a_run_does_not_import_scipy_signal():
    """The first run of a fresh interpreter imports no filter library (~0.5 s once)."""
    code = ('import sys\n'
            'from auv_nacfb.config import resolve_config\n'
            'from auv_nacfb.core.closed_loop import run\n'
            'from auv_nacfb.core.scenario import Scenario\n'
            "run(Scenario.from_config(resolve_config(overrides=['sim.duration=0.5'])))\n"
            "print('scipy.signal' in sys.modules)\n")
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          check=True)
    assert done.stdout.strip() == 'False'
