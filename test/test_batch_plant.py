"""The batched plant, disturbance and guidance (core/batch) against the scalar reference.

Every test steps N runs that differ (vehicle, state, inputs, seeds, disturbance parameters,
path parameters) with the batched function and each run alone with the scalar one
(core/vehicle.py, core/disturbance.py, core/guidance.py, core/paths.py), and compares.
The only tolerated differences are numpy's SIMD sin/cos/atan2 against libm (~1 ulp per call).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from auv_nacfb.core import guidance, vehicle
from auv_nacfb.core.batch import guidance as batch_guidance
from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.batch.disturbance import BatchDisturbance
from auv_nacfb.core.batch.plant import plant_step, rates, stack_constants
from auv_nacfb.core.disturbance import DisturbanceParams, GaussMarkov
from auv_nacfb.core.paths import HelixPath, LinePath, SpiralPath, WaypointPath

#: The Pettersen & Egeland vehicle of config/vehicle.yaml (the project's default plant).
BASE_VEHICLE = vehicle.VehicleParams(
    m11=215.0, m22=265.0, m33=265.0, m55=80.0, m66=80.0, restoring_moment=69.4,
    damping_linear=(0.6,) * 5, damping_quadratic=(0.3,) * 5, damping_cubic=(0.2,) * 5,
    tau_max=(1000.0, 300.0, 300.0))
#: Largest per-step difference between a batched and a scalar RK4 step, relative to
#: max(1, |value|): a few ulp of the state from the ~1 ulp of numpy's sin/cos.
PLANT_STEP_TOLERANCE = 1e-12
#: Guidance values: one atan2 / sin / cos ulp each, relative to max(1, |value|).
GUIDANCE_TOLERANCE = 1e-12
DT = 0.05  # s, the paper scenario's control period (config/paper_spiral.yaml sim.dt)


def vehicles(n: int) -> list[vehicle.VehicleParams]:
    """Return n different vehicles: scaled inertia, damping, restoring moment, m22."""
    out = []
    for i in range(n):
        scaled = BASE_VEHICLE.nominal(inertia_scale=0.7 + 0.15 * i,
                                      damping_scale=1.3 - 0.1 * i,
                                      restoring_scale=0.8 + 0.1 * i)
        out.append(dataclasses.replace(scaled, m22=scaled.m22 * (1.0 + 0.05 * i)))
    return out


def random_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Return (10, n) states: positions near the spiral, pitch, yaw, velocities."""
    x = np.empty((10, n))
    x[0:3] = rng.uniform(-60.0, 60.0, (3, n))
    x[3] = rng.uniform(-0.6, 0.6, n)
    x[4] = rng.uniform(-3.0, 3.0, n)
    x[5] = rng.uniform(0.0, 2.5, n)
    x[6:8] = rng.uniform(-0.4, 0.4, (2, n))
    x[8:10] = rng.uniform(-0.3, 0.3, (2, n))
    return x


def scaled_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Return max |a - b| / max(1, |b|) (NaN positions must agree: else inf)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if not np.array_equal(np.isnan(a), np.isnan(b)):
        return math.inf
    keep = ~np.isnan(b)
    if not keep.any():
        return 0.0
    return float(np.max(np.abs(a[keep] - b[keep]) / np.maximum(1.0, np.abs(b[keep]))))


# --- common -------------------------------------------------------------------------------

def test_uniform_returns_a_float_only_when_every_value_is_bit_identical():
    assert uniform([2.5, 2.5, 2.5]) == 2.5 and isinstance(uniform([2.5, 2.5]), float)
    mixed = uniform([1.0, 2.0, 1.0])
    assert isinstance(mixed, np.ndarray) and mixed.dtype == np.float64
    np.testing.assert_array_equal(mixed, [1.0, 2.0, 1.0])
    assert isinstance(uniform([0.0, -0.0]), np.ndarray)   # the sign of zero counts
    with pytest.raises(ValueError, match='values'):
        uniform([])


def test_batch_unsupported_is_a_value_error():
    with pytest.raises(ValueError, match='is not batched'):
        raise BatchUnsupported('controller.nacfb.adaptation = composite is not batched')


# --- plant --------------------------------------------------------------------------------

def test_stack_constants_keeps_the_order_of_rate_constants():
    fleet = vehicles(5)
    constants = stack_constants(fleet)
    scalar = [vehicle.rate_constants(v) for v in fleet]
    assert len(constants) == len(scalar[0]) == 23
    for i, entry in enumerate(constants):
        np.testing.assert_array_equal(np.broadcast_to(entry, (5,)), [c[i] for c in scalar])
    # a constant shared by every run is a plain float (restoring differs, tau_max does not
    # enter; the damping of u differs with the damping scale)
    same = stack_constants([BASE_VEHICLE] * 3)
    assert all(isinstance(entry, float) for entry in same)


def test_rates_match_the_scalar_rates():
    rng = np.random.default_rng(5)
    fleet = vehicles(6)
    x = random_states(rng, 6)
    tau = rng.uniform(-200.0, 200.0, (3, 6))
    d = rng.uniform(-20.0, 20.0, (5, 6))
    batch = np.array(rates(stack_constants(fleet), *x[3:], *tau, *d))
    scalar = np.array([vehicle.rates(vehicle.rate_constants(v), *x[3:, i], *tau[:, i],
                                     *d[:, i]) for i, v in enumerate(fleet)]).T
    assert scaled_difference(batch, scalar) <= PLANT_STEP_TOLERANCE


def plant_comparison(n_runs: int = 6, n_steps: int = 400, seed: int = 11) -> dict:
    """Step n_runs different runs with the batch and alone; return the differences.

    Per step the batch starts from the scalar states (so the per-step error does not
    accumulate); a second batch trajectory runs free, to show the accumulated difference.
    """
    rng = np.random.default_rng(seed)
    fleet = vehicles(n_runs)
    constants = stack_constants(fleet)
    scalar_constants = [vehicle.rate_constants(v) for v in fleet]
    x0 = random_states(rng, n_runs)
    scalar = [x0[:, i].tolist() for i in range(n_runs)]
    free = x0.copy()
    per_step = 0.0
    exact_steps = 0
    for _ in range(n_steps):
        tau = rng.uniform(-250.0, 250.0, (3, n_runs))
        d = rng.uniform(-30.0, 30.0, (5, n_runs))
        stacked = np.array(scalar).T.copy()
        batch = plant_step(stacked, tau, d, constants, DT)
        scalar = [vehicle.plant_step(scalar[i], tau[:, i].tolist(), d[:, i].tolist(),
                                     scalar_constants[i], DT) for i in range(n_runs)]
        reference = np.array(scalar).T
        difference = scaled_difference(batch, reference)
        per_step = max(per_step, difference)
        exact_steps += difference == 0.0
        free = plant_step(free, tau, d, constants, DT)
    return {'per_step': per_step, 'exact_steps': exact_steps, 'n_steps': n_steps,
            'trajectory': float(np.max(np.abs(free - np.array(scalar).T)))}


def test_plant_step_matches_the_scalar_step_at_every_step():
    result = plant_comparison()
    print(f"\nplant_step: max per-step difference {result['per_step']:.3e} (relative to "
          f"max(1, |x|)); {result['exact_steps']} of {result['n_steps']} steps bit-identical; "
          f"free-running trajectory after {result['n_steps']} steps: "
          f"{result['trajectory']:.3e}")
    assert result['per_step'] <= PLANT_STEP_TOLERANCE


def test_plant_step_returns_a_new_contiguous_array():
    x = random_states(np.random.default_rng(2), 5)
    before = x.copy()
    out = plant_step(x, np.zeros((3, 5)), np.zeros((5, 5)), stack_constants(vehicles(5)), DT)
    np.testing.assert_array_equal(x, before)
    assert out.shape == (10, 5) and out.flags.c_contiguous and out is not x


def test_a_nan_lane_does_not_change_the_other_lanes_of_the_plant():
    rng = np.random.default_rng(3)
    n = 7
    constants = stack_constants(vehicles(n))
    x = random_states(rng, n)
    tau = rng.uniform(-100.0, 100.0, (3, n))
    d = rng.uniform(-10.0, 10.0, (5, n))
    clean = x.copy()
    dirty = x.copy()
    dirty[:, 2] = np.nan
    dirty[3, 4] = math.pi / 2   # cos(theta) = 6e-17: psi_dot huge, not an error elsewhere
    tau_dirty = tau.copy()
    tau_dirty[1, 5] = np.inf
    with np.errstate(all='ignore'):
        for _ in range(50):
            clean = plant_step(clean, tau, d, constants, DT)
            dirty = plant_step(dirty, tau_dirty, d, constants, DT)
    others = [0, 1, 3, 6]
    np.testing.assert_array_equal(dirty[:, others], clean[:, others])
    assert np.isnan(dirty[:, 2]).all()


# --- disturbance --------------------------------------------------------------------------

def disturbance_params(n: int) -> list[DisturbanceParams]:
    """Return n different eq (47) parameter sets, one disabled, one with a zero gain."""
    out = []
    for i in range(n):
        gain = tuple(5.0 + 3.0 * i + j for j in range(5))
        if i == 1:
            gain = (0.0, *gain[1:])
        out.append(DisturbanceParams(gain=gain,
                                     time_constant=tuple(2.0 + 0.5 * i + 0.1 * j
                                                         for j in range(5)),
                                     enabled=i != 2))
    return out


@pytest.mark.parametrize('chunks', [(1, 1, 5, 7, 1000), (3, 333, 64), (999,), (2, 2, 2, 2)])
def test_a_generator_drawn_in_chunks_gives_the_numbers_of_one_draw(chunks):
    whole = np.random.default_rng(42).standard_normal((sum(chunks), 5))
    rng = np.random.default_rng(42)
    pieces = np.concatenate([rng.standard_normal((rows, 5)) for rows in chunks])
    assert np.array_equal(pieces, whole)


@pytest.mark.parametrize('blocks', [(1000,), (1, 1, 1, 997), (7, 13, 250, 333, 397),
                                    (333, 333, 333, 1), (600, 600), (1, 999, 50)])
def test_batch_disturbance_equals_each_run_alone_bit_for_bit(blocks):
    n_steps = 1000
    params = disturbance_params(6)
    seeds = [3, 3, 17, 2024, 0, 123456789]   # two runs share a seed, with other params
    batch = BatchDisturbance(params, seeds, DT, n_steps)
    start = 0
    got = []
    for count in blocks:
        block = batch.block(start, count)
        assert block.shape == (min(count, n_steps - start), 5, 6)
        got.append(block)
        start += block.shape[0]
    got = np.concatenate(got)
    assert got.shape == (n_steps, 5, 6)
    for i, (p, seed) in enumerate(zip(params, seeds, strict=True)):
        alone = GaussMarkov(p, DT).sequence(np.random.default_rng(seed), n_steps)
        assert (got[:, :, i] == alone).all(), f'run {i}'
        assert not np.signbit(got[:, :, i][alone == 0.0]).any()   # +0.0 where alone has it
    assert (got[:, :, 2] == 0.0).all() and (got[1:, :, 0] != 0.0).all()


def test_batch_disturbance_restarts_at_zero_and_refuses_a_gap():
    batch = BatchDisturbance(disturbance_params(3), [1, 2, 3], DT, 50)
    first = batch.block(0, 20)
    with pytest.raises(ValueError, match='start must continue'):
        batch.block(25, 5)
    assert np.array_equal(batch.block(0, 20), first)
    assert batch.block(20, 100).shape == (30, 5, 3)
    assert batch.block(50, 10).shape == (0, 5, 3)
    with pytest.raises(ValueError, match='params and seeds'):
        BatchDisturbance(disturbance_params(2), [1], DT, 10)


@pytest.mark.parametrize('n_steps', [0, 1, 2])
def test_batch_disturbance_of_short_runs(n_steps):
    params = disturbance_params(3)
    got = BatchDisturbance(params, [5, 6, 7], DT, n_steps).block(0, 4)
    for i, p in enumerate(params):
        alone = GaussMarkov(p, DT).sequence(np.random.default_rng(5 + i), n_steps)
        assert (got[:, :, i] == alone).all()
