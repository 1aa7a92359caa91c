"""Tests of auv_nacfb.core.rbf: Gaussian basis (1), robust bound and adaptive laws (25)-(27)."""

import math

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.rbf import (
    TANH_BOUND,
    RBFBank,
    RBFNetwork,
    adapt_bound,
    adapt_weights,
    tanh_bound_residual,
)

PAPER_CENTRES = np.array([-10.0, -8.0, -6.0, -4.0, -2.0, 2.0, 4.0, 6.0, 8.0, 10.0])
PAPER_WIDTH = 15.0


@pytest.mark.parametrize('n_inputs', [1, 4, 5, 6])
@pytest.mark.parametrize('seed', range(3))
def test_basis_is_the_gaussian_of_eq1(n_inputs, seed):
    """xi_n(x) = exp(-|x - mu_n (1, ..., 1)|^2 / lambda_n^2), computed directly."""
    rng = np.random.default_rng(seed)
    widths = rng.uniform(2.0, 20.0, PAPER_CENTRES.size)
    net = RBFNetwork(PAPER_CENTRES, widths, n_inputs)
    x = rng.uniform(-6.0, 6.0, n_inputs)
    expected = [math.exp(-np.sum((x - mu) ** 2) / lam ** 2)
                for mu, lam in zip(PAPER_CENTRES, widths, strict=True)]
    np.testing.assert_allclose(net.basis(x), expected, rtol=1e-12)
    np.testing.assert_allclose(net.basis(list(x)), expected, rtol=1e-12)
    assert net.n_nodes == PAPER_CENTRES.size


def test_basis_peaks_at_its_centre():
    """xi_n = 1 at x = mu_n 1 and exp(-1) one width away along one axis."""
    net = RBFNetwork(PAPER_CENTRES, np.full(PAPER_CENTRES.size, PAPER_WIDTH), 3)
    xi = net.basis([4.0, 4.0, 4.0])
    assert xi[list(PAPER_CENTRES).index(4.0)] == pytest.approx(1.0, rel=1e-14)
    xi = net.basis([4.0 + PAPER_WIDTH, 4.0, 4.0])
    assert xi[list(PAPER_CENTRES).index(4.0)] == pytest.approx(math.exp(-1.0), rel=1e-12)


def test_scalar_centres_see_only_the_norm_and_the_sum_of_the_input():
    """With centres mu_n 1, xi(x) depends on x only through |x|^2 and sum(x).

    So a network with the paper's scalar centres cannot tell permuted inputs apart
    (which is why the learning test below uses a one-dimensional input).
    """
    net = RBFNetwork(PAPER_CENTRES, np.full(PAPER_CENTRES.size, PAPER_WIDTH), 3)
    np.testing.assert_allclose(net.basis([1.0, -2.0, 0.5]), net.basis([0.5, 1.0, -2.0]),
                               rtol=1e-13)


def test_tanh_bound_is_the_root_of_nu_equals_exp_minus_nu_plus_one():
    """TANH_BOUND solves nu = exp(-(nu + 1)) to 1e-12, as an independently solved root."""
    assert abs(TANH_BOUND - math.exp(-(TANH_BOUND + 1.0))) < 1e-12
    root = brentq(lambda nu: nu - math.exp(-(nu + 1.0)), 0.0, 1.0, xtol=1e-15, rtol=1e-15)
    assert TANH_BOUND == pytest.approx(root, abs=1e-12)


@pytest.mark.parametrize('mu', [0.01, 0.5, 3.0, 100.0])
def test_robust_residual_lies_between_zero_and_mu(mu):
    """0 <= |a| - a tanh(nu a / mu) <= mu over a wide grid of a, and the max is mu."""
    a = np.concatenate((-np.logspace(-8, 6, 4001), [0.0], np.logspace(-8, 6, 4001)))
    residual = tanh_bound_residual(a, mu)
    assert np.all(residual >= 0.0)
    assert np.all(residual <= mu * (1 + 1e-12))
    best = minimize_scalar(lambda v: -tanh_bound_residual(np.array([v]), mu)[0],
                           bounds=(0.0, 10.0 * mu), method='bounded',
                           options={'xatol': 1e-12 * mu})
    assert -best.fun == pytest.approx(mu, rel=1e-9)
    # and the residual is even in a
    np.testing.assert_allclose(tanh_bound_residual(-a, mu), residual, rtol=1e-15)


def test_adaptive_law_learns_a_smooth_function():
    """dW/dt = -lambda (err xi + delta W), err = f_hat - f: the approximation error drops >20x.

    f(x) = 2 sin(x) + 0.5 x^2 on [-3, 3], visited by x(t) = 3 sin(5 t) (persistent
    excitation), 9 nodes of width 1.
    """
    centres = np.linspace(-4.0, 4.0, 9)
    net = RBFNetwork(centres, np.full(centres.size, 1.0), 1)

    def target(x: float) -> float:
        return 2.0 * math.sin(x) + 0.5 * x * x
    grid = np.linspace(-3.0, 3.0, 121)
    basis_grid = np.array([net.basis([g]) for g in grid])
    f_grid = np.array([target(g) for g in grid])

    def rms_error(weights: np.ndarray) -> float:
        return float(np.sqrt(np.mean((basis_grid @ weights - f_grid) ** 2)))
    gain, leakage, dt = 20.0, 1e-4, 0.01
    weights = np.zeros(centres.size)
    before = rms_error(weights)
    peak = 0.0
    for k in range(int(200.0 / dt)):
        x = 3.0 * math.sin(5.0 * k * dt)
        xi = net.basis([x])
        err = float(weights @ xi) - target(x)
        weights = weights + dt * adapt_weights(weights, xi, err, gain, leakage)
        peak = max(peak, float(np.max(np.abs(weights))))
    after = rms_error(weights)
    assert before == pytest.approx(2.5, rel=0.01)
    assert after < before / 20.0
    assert peak < 10.0


@pytest.mark.parametrize('leakage', [0.1, 1.0])
def test_leakage_bounds_the_weights_against_a_persistent_error(leakage):
    """Constant err, xi: W(t) = -(err xi / delta)(1 - exp(-lambda delta t)), bounded.

    |W(t)| <= |err xi| / delta at all times.
    """
    xi = np.array([0.2, 0.9, 0.5])
    err, gain, dt = 1.5, 4.0, 0.01

    def rate(t, w):
        return adapt_weights(w, xi, err, gain, leakage)
    weights = np.zeros(3)
    bound = np.abs(err * xi) / leakage
    for k in range(int(20.0 / dt)):
        weights = rk4_step(rate, k * dt, weights, dt)
        assert np.all(np.abs(weights) <= bound * (1 + 1e-12))
    t = 20.0
    np.testing.assert_allclose(weights, -err * xi / leakage * (1 - math.exp(-gain * leakage * t)),
                               rtol=1e-9)


def test_without_leakage_a_persistent_error_winds_the_weights_up():
    """With delta = 0, dW/dt = -lambda err xi, W grows linearly (what the leakage prevents)."""
    xi = np.array([0.2, 0.9, 0.5])
    weights = np.zeros(3)
    for _ in range(1000):
        weights = weights + 0.01 * adapt_weights(weights, xi, 1.5, 4.0, 0.0)
    np.testing.assert_allclose(weights, -4.0 * 1.5 * xi * 10.0, rtol=1e-12)


@pytest.mark.parametrize('error', [-3.0, 0.0, 0.4, 7.0])
@pytest.mark.parametrize('kappa, eta0', [(1.0, 5.0), (0.5, 2.0)])
def test_bound_adaptation_settles_at_eta0_plus_error_over_kappa(error, kappa, eta0):
    """D eta/dt = lambda (|err| - kappa (eta - eta0)) = 0 at eta0 + |err| / kappa, and attracts."""
    equilibrium = eta0 + abs(error) / kappa
    gain = 6.0
    assert adapt_bound(equilibrium, error, gain, kappa, eta0) == pytest.approx(0.0, abs=1e-12)
    assert adapt_bound(equilibrium + 1.0, error, gain, kappa, eta0) < 0.0
    assert adapt_bound(equilibrium - 1.0, error, gain, kappa, eta0) > 0.0

    def rate(t, eta):
        return np.array([adapt_bound(eta[0], error, gain, kappa, eta0)])
    eta = np.array([0.0])
    for k in range(2000):
        eta = rk4_step(rate, k * 0.01, eta, 0.01)
    assert eta[0] == pytest.approx(equilibrium, rel=1e-9)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_bank_rows_are_each_networks_basis_bit_for_bit(seed):
    """RBFBank (what NACFB runs) equals RBFNetwork.basis of each network, exactly."""
    rng = np.random.default_rng(seed)
    centres = PAPER_CENTRES
    widths = np.full(len(centres), PAPER_WIDTH)
    nets = tuple(RBFNetwork(centres, widths, p) for p in (6, 5, 4))
    bank = RBFBank(nets)
    for _ in range(20):
        inputs = tuple(tuple(rng.normal(scale=3.0, size=net.n_inputs).tolist()) for net in nets)
        rows = bank.basis(inputs)
        for i, net in enumerate(nets):
            np.testing.assert_array_equal(rows[i], net.basis(inputs[i]))


def test_bank_refuses_networks_with_other_nodes():
    """The bank's shared-node shortcut is only right for networks with the same nodes."""
    a = RBFNetwork(np.array([0.0, 1.0]), np.array([1.0, 1.0]), 3)
    b = RBFNetwork(np.array([0.0, 2.0]), np.array([1.0, 1.0]), 3)
    with pytest.raises(ValueError, match='share centres and widths'):
        RBFBank((a, b))
