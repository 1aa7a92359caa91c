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
from auv_nacfb.core.paths import HelixPath, LinePath, Path, SpiralPath, WaypointPath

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
#: Row of psi_e in PathErrors.
PSI_E = guidance.PathErrors._fields.index('psi_e')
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


def angle_difference(a: np.ndarray, b: np.ndarray) -> float:
    """Return max |a - b| of angles, wrapped (-pi and pi are the same course)."""
    return float(np.max(np.abs(np.remainder(np.asarray(a) - b + math.pi, 2.0 * math.pi)
                               - math.pi)))


def errors_difference(batch: np.ndarray, scalar: np.ndarray) -> float:
    """Return :func:`scaled_difference` of (13, N) path errors, psi_e as an angle.

    psi_e is wrapped to [-pi, pi): where psi - psi_F is within an ulp of an odd multiple of
    pi, the ulp of numpy's arctan2 in psi_F can put it at -pi in one and just under pi in
    the other, the same course.
    """
    rows = [row for row in range(batch.shape[0]) if row != PSI_E]
    return max(scaled_difference(batch[rows], scalar[rows]),
               angle_difference(batch[PSI_E], scalar[PSI_E]))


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
    """The uniform rule: a float for N equal values (bit for bit), else an (N,) float64 copy."""
    assert uniform([2.5, 2.5, 2.5]) == 2.5 and isinstance(uniform([2.5, 2.5]), float)
    mixed = uniform([1.0, 2.0, 1.0])
    assert isinstance(mixed, np.ndarray) and mixed.dtype == np.float64
    np.testing.assert_array_equal(mixed, [1.0, 2.0, 1.0])
    assert isinstance(uniform([0.0, -0.0]), np.ndarray)   # the sign of zero counts
    with pytest.raises(ValueError, match='values'):
        uniform([])


def test_batch_unsupported_is_a_value_error():
    """BatchUnsupported is a ValueError carrying its one-line reason."""
    with pytest.raises(ValueError, match='is not batched'):
        raise BatchUnsupported('controller.nacfb.adaptation = composite is not batched')


# --- plant --------------------------------------------------------------------------------

def test_stack_constants_keeps_the_order_of_rate_constants():
    """Entry i of stack_constants is rate_constants(vehicle)[i] of every run."""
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
    """Batched rates equal vehicle.rates of each run (different vehicles, states, inputs)."""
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
    """Every RK4 step of 6 different runs equals vehicle.plant_step within a few ulp."""
    result = plant_comparison()
    print(f"\nplant_step: max per-step difference {result['per_step']:.3e} (relative to "
          f"max(1, |x|)); {result['exact_steps']} of {result['n_steps']} steps bit-identical; "
          f"free-running trajectory after {result['n_steps']} steps: "
          f"{result['trajectory']:.3e}")
    assert result['per_step'] <= PLANT_STEP_TOLERANCE


def test_plant_step_returns_a_new_contiguous_array():
    """plant_step leaves x alone and returns a new C-contiguous (10, N) array."""
    x = random_states(np.random.default_rng(2), 5)
    before = x.copy()
    out = plant_step(x, np.zeros((3, 5)), np.zeros((5, 5)), stack_constants(vehicles(5)), DT)
    np.testing.assert_array_equal(x, before)
    assert out.shape == (10, 5) and out.flags.c_contiguous and out is not x


def test_a_nan_lane_does_not_change_the_other_lanes_of_the_plant():
    """NaN, inf, theta = pi/2 in some lanes leave the others bit for bit unchanged."""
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
    """standard_normal drawn in consecutive (rows, 5) chunks equals one big draw."""
    whole = np.random.default_rng(42).standard_normal((sum(chunks), 5))
    rng = np.random.default_rng(42)
    pieces = np.concatenate([rng.standard_normal((rows, 5)) for rows in chunks])
    assert np.array_equal(pieces, whole)


@pytest.mark.parametrize('blocks', [(1000,), (1, 1, 1, 997), (7, 13, 250, 333, 397),
                                    (333, 333, 333, 1), (600, 600), (1, 999, 50)])
def test_batch_disturbance_equals_each_run_alone_bit_for_bit(blocks):
    """Blocks of any size, crossing the end too, equal each run alone (==)."""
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
    """A block at 0 draws again from the seeds; a gap between blocks is an error."""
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
    """Runs of 0, 1 and 2 steps give the scalar sequence (no draws below 2 steps)."""
    params = disturbance_params(3)
    got = BatchDisturbance(params, [5, 6, 7], DT, n_steps).block(0, 4)
    for i, p in enumerate(params):
        alone = GaussMarkov(p, DT).sequence(np.random.default_rng(5 + i), n_steps)
        assert (got[:, :, i] == alone).all()


# --- guidance -----------------------------------------------------------------------------

#: Edge values of wrap_angle: the wrap points, signed zeros, large multiples of pi, their
#: neighbours, non-finite values.
WRAP_EDGES = [0.0, -0.0, math.pi, -math.pi, 2.0 * math.pi, -2.0 * math.pi, 3.0 * math.pi,
              -3.0 * math.pi, math.nextafter(math.pi, 0.0), math.nextafter(-math.pi, 0.0),
              math.nextafter(math.pi, 4.0), math.nextafter(-math.pi, -4.0), 1e-300, -1e-300,
              1e6 * math.pi, -1e6 * math.pi, 1e6 * math.pi + 1e-9, 12345.678, -98765.4321,
              2.0 ** 60, -(2.0 ** 60), 1e300, -1e300, math.inf, -math.inf, math.nan]


def test_wrap_angle_equals_the_scalar_float_modulo_bit_for_bit():
    """wrap_angle equals the scalar one at the edges (+-pi, big multiples, zeros)."""
    angles = np.array(WRAP_EDGES + list(np.random.default_rng(8).uniform(-1e4, 1e4, 200)))
    batch = batch_guidance.wrap_angle(angles)
    for angle, got in zip(angles.tolist(), batch.tolist(), strict=True):
        want = guidance.wrap_angle(angle)
        if math.isnan(want):
            assert math.isnan(got), angle
        else:
            assert got == want and math.copysign(1.0, got) == math.copysign(1.0, want), angle
    # the range [-pi, pi): pi itself wraps to -pi (both), -pi stays
    assert batch[2] == -math.pi and batch[3] == -math.pi


def test_np_remainder_is_python_float_modulo():
    """np.remainder equals Python float % incl. the sign of zero, for both divisor signs."""
    values = np.array(WRAP_EDGES + [-1.0, 1.0, -7.5, 7.5])
    for divisor in (2.0 * math.pi, 1.0, -2.0 * math.pi, 0.1):
        with np.errstate(invalid='ignore'):
            got = np.remainder(values, divisor)
        for value, mod in zip(values.tolist(), got.tolist(), strict=True):
            want = value % divisor
            assert (math.isnan(want) and math.isnan(mod)) or (
                mod == want and math.copysign(1.0, mod) == math.copysign(1.0, want))


#: The default waypoint path of core/paths.py: a descending S-curve, m.
S_CURVE = [0.0, 0.0, 5.0, 50.0, 0.0, 10.0, 100.0, 50.0, 15.0, 150.0, 50.0, 20.0]


def paths() -> dict[str, object]:
    """Return one or two paths of every kind, a vertical line and every spline boundary."""
    return {
        'spiral': SpiralPath(),
        'spiral_port': SpiralPath(radius=20.0, angular_rate=-0.3, depth_rate=0.5,
                                  depth_offset=3.0, centre_x=4.0, centre_y=-7.0),
        'helix': HelixPath(),
        'helix_port': HelixPath(centre=(10.0, -5.0, 2.0), radius=30.0, pitch=12.0,
                                direction='port', start_angle=1.0),
        'line': LinePath(start=(1.0, 2.0, 3.0), direction=(3.0, -4.0, 1.0)),
        'line_vertical': LinePath(start=(0.0, 0.0, 0.0), direction=(0.0, 0.0, 1.0)),
        'waypoints': WaypointPath(S_CURVE),
        'waypoints_clamped': WaypointPath(S_CURVE, boundary='clamped'),
        'waypoints_not_a_knot': WaypointPath([0.0, 0.0, 0.0, 10.0, 5.0, 2.0, 20.0, 0.0, 4.0,
                                              30.0, -5.0, 2.0, 40.0, 0.0, 0.0],
                                             boundary='not-a-knot'),
    }


def parameters(path, n_random: int = 40) -> np.ndarray:
    """Return path parameters: random ones, and for finite ends the clamps around them."""
    rng = np.random.default_rng(21)
    if math.isfinite(path.s_max):
        lo, hi = path.s_min, path.s_max
        knots = list(path.knots)
        extra = [lo - 5.0, lo - 1e-12, -0.0, lo, math.nextafter(lo, 1.0), hi,
                 math.nextafter(hi, 0.0), hi + 1e-12, hi + 3.0, *knots,
                 *(math.nextafter(k, math.inf) for k in knots)]
        return np.array(extra + list(rng.uniform(lo, hi, n_random)))
    if math.isfinite(path.s_min):
        extra = [path.s_min - 2.0, -0.0, path.s_min, math.nextafter(path.s_min, 1.0), 1e4]
        return np.array(extra + list(rng.uniform(0.0, 300.0, n_random)))
    return np.array([-1e4, -0.0, 0.0, 1e4] + list(rng.uniform(-300.0, 300.0, n_random)))


def states_near(path, varpi: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Return (10, N) states a few metres from p(varpi), yaw around the course +- pi."""
    n = varpi.size
    x = random_states(rng, n)
    points = np.array([path.derivatives(float(s))[0] for s in varpi]).T
    x[0:3] = points + rng.uniform(-5.0, 5.0, (3, n))
    course = np.array([math.atan2(path.derivatives(float(s))[1][1],
                                  path.derivatives(float(s))[1][0]) for s in varpi])
    # psi - psi_F at and around the wrap points -pi, pi, and many turns away
    offsets = np.array([math.pi, -math.pi, 3.0 * math.pi, -5.0 * math.pi, 0.0, 1e-9])
    x[4] = course + np.resize(offsets, n) + np.where(np.arange(n) % 7 == 6,
                                                     rng.uniform(-9.0, 9.0, n), 0.0)
    return x


def scalar_errors(path, varpi, x, u_r, compensation=None):
    """Return guidance.path_errors of every run as (13, N), NaN rows where it raises."""
    rows = []
    u_r = np.broadcast_to(u_r, varpi.shape)
    for i in range(varpi.size):
        comp = None if compensation is None else (compensation[0][i], compensation[1][i])
        try:
            rows.append(list(guidance.path_errors(path, float(varpi[i]), x[:, i].tolist(),
                                                  float(u_r[i]), comp)))
        except ZeroDivisionError:   # a zero tangent (clamped spline end), P moving
            rows.append([math.nan] * 13)
    return np.array(rows).T


@pytest.mark.parametrize('name', list(paths()))
def test_path_derivatives_match_the_scalar_path(name):
    """path_derivatives equals path.derivatives of every kind, incl. the waypoint clamps."""
    path = paths()[name]
    varpi = parameters(path)
    batch = batch_guidance.path_derivatives(path, varpi)
    scalar = [path.derivatives(float(s)) for s in varpi]
    for group in range(3):
        for axis in range(3):
            got = batch[group][axis]
            assert got.shape == varpi.shape
            want = np.array([d[group][axis] for d in scalar])
            assert scaled_difference(got, want) <= GUIDANCE_TOLERANCE, (group, axis)


@pytest.mark.parametrize('name', list(paths()))
@pytest.mark.parametrize('speed', ['forward', 'per_run'])
def test_path_errors_match_the_scalar_guidance(name, speed):
    """path_errors equals the scalar one, every path kind, P before, at and past the ends."""
    path = paths()[name]
    rng = np.random.default_rng(len(name))
    varpi = parameters(path)
    x = states_near(path, varpi, rng)
    u_r = 1.5 if speed == 'forward' else rng.choice([-1.0, 0.0, 0.7, 2.0], varpi.size)
    with np.errstate(all='ignore'):
        batch = np.array([np.broadcast_to(v, varpi.shape)
                          for v in batch_guidance.path_errors(path, varpi, x, u_r)])
    scalar = scalar_errors(path, varpi, x, u_r)
    raised = np.isnan(scalar[0])
    assert errors_difference(batch[:, ~raised], scalar[:, ~raised]) <= GUIDANCE_TOLERANCE
    # where the scalar code divides by zero (P moving on a zero tangent) the lane is inf/NaN
    assert not np.isfinite(batch[9, raised]).any()


def test_path_errors_with_compensation_carry_the_angles():
    """The compensation angles pass through per run; without them they are 0.0."""
    path = SpiralPath()
    varpi = np.linspace(-3.0, 3.0, 6)
    x = states_near(path, varpi, np.random.default_rng(4))
    alpha = np.linspace(-0.1, 0.1, 6)
    beta = np.linspace(0.05, -0.05, 6)
    batch = batch_guidance.path_errors(path, varpi, x, 1.5, (alpha, beta))
    scalar = scalar_errors(path, varpi, x, 1.5, (alpha, beta))
    assert errors_difference(np.array(batch), scalar) <= GUIDANCE_TOLERANCE
    assert batch_guidance.path_errors(path, varpi, x, 1.5).alpha_comp == 0.0


@pytest.mark.parametrize('name', list(paths()))
def test_advance_parameter_matches_the_scalar_law(name):
    """advance_parameter equals the scalar RK4 law, incl. the clamp at s_min / s_max."""
    path = paths()[name]
    rng = np.random.default_rng(3)
    varpi = parameters(path)
    if math.isfinite(path.s_max):   # a step from just before the end crosses it: clamp
        varpi = np.append(varpi, [path.s_max - 1e-3, path.s_max - 0.05, path.s_min + 1e-3])
    u_r = rng.choice([-1.5, -0.2, 0.0, 0.9, 1.5, 3.0], varpi.size)
    for dt, speed in ((DT, 1.5), (DT, u_r), (0.5, u_r)):
        speeds = np.broadcast_to(speed, varpi.shape)
        scalar = []
        for s, v in zip(varpi.tolist(), speeds.tolist(), strict=True):
            try:
                scalar.append(guidance.advance_parameter(path, s, v, dt))
            except ZeroDivisionError:
                scalar.append(math.nan)
        scalar = np.array(scalar)
        with np.errstate(all='ignore'):
            batch = batch_guidance.advance_parameter(path, varpi, speed, dt)
        ok = ~np.isnan(scalar)
        assert scaled_difference(batch[ok], scalar[ok]) <= GUIDANCE_TOLERANCE
        assert (batch[ok] >= path.s_min).all() and (batch[ok] <= path.s_max).all()
        if math.isfinite(path.s_max):
            assert (batch[ok] == path.s_max).any()   # the clamp at the end was exercised


def guidance_differences() -> dict[str, tuple[float, bool]]:
    """Return, per path kind, the largest path_errors difference and whether it is 0."""
    out = {}
    for name, path in paths().items():
        varpi = parameters(path)
        x = states_near(path, varpi, np.random.default_rng(1))
        with np.errstate(all='ignore'):
            batch = np.array([np.broadcast_to(v, varpi.shape)
                              for v in batch_guidance.path_errors(path, varpi, x, 1.5)])
            scalar = scalar_errors(path, varpi, x, 1.5)
        ok = ~np.isnan(scalar[0])
        difference = errors_difference(batch[:, ok], scalar[:, ok])
        out[name] = (difference, difference == 0.0)
    return out


def test_report_guidance_differences():
    """Print the largest path_errors difference per path kind (held to the tolerance)."""
    differences = guidance_differences()
    print()
    for name, (difference, exact) in differences.items():
        print(f'path_errors {name}: max difference {difference:.3e}, bit-identical {exact}')
    assert max(d for d, _ in differences.values()) <= GUIDANCE_TOLERANCE


def test_a_nan_lane_does_not_change_the_other_lanes_of_the_guidance():
    """NaN / inf in a lane of x or varpi leave the other lanes bit for bit unchanged."""
    for path in paths().values():
        varpi = np.linspace(0.5, 20.0, 6)
        x = states_near(path, varpi, np.random.default_rng(6))
        dirty_x, dirty_varpi = x.copy(), varpi.copy()
        dirty_x[:, 1] = np.nan
        dirty_varpi[3] = np.nan
        dirty_x[4, 4] = np.inf
        with np.errstate(all='ignore'):
            clean = np.array(batch_guidance.path_errors(path, varpi, x, 1.5)[:11])
            dirty = np.array(batch_guidance.path_errors(path, dirty_varpi, dirty_x, 1.5)[:11])
            moved = batch_guidance.advance_parameter(path, varpi, 1.5, DT)
            dirty_moved = batch_guidance.advance_parameter(path, dirty_varpi, 1.5, DT)
        others = [0, 2, 5]
        np.testing.assert_array_equal(dirty[:, others], clean[:, others])
        np.testing.assert_array_equal(dirty_moved[[0, 1, 2, 4, 5]], moved[[0, 1, 2, 4, 5]])
        assert np.isnan(dirty_moved[3])


class _Parabola(Path):
    """A path kind core/batch does not know: z = s^2 over a line."""

    kind = 'parabola'
    s_min = -math.inf
    s_max = math.inf

    def derivatives(self, s):
        return (s, 0.0, s * s), (1.0, 0.0, 2.0 * s), (0.0, 0.0, 2.0)

    def sample(self, s):
        return np.column_stack([s, 0.0 * s, s * s])

    def to_config(self):
        return {'type': self.kind}


def test_an_unknown_path_kind_is_not_batched():
    """A path class outside core/paths.py's four raises BatchUnsupported naming path.type."""
    with pytest.raises(BatchUnsupported, match='path.type = parabola is not batched'):
        batch_guidance.path_errors(_Parabola(), np.zeros(2), np.zeros((10, 2)), 1.0)
    with pytest.raises(BatchUnsupported, match='parabola'):
        batch_guidance.advance_parameter(_Parabola(), np.zeros(2), 1.0, DT)
    with pytest.raises(BatchUnsupported, match='parabola'):
        batch_guidance.check_path(_Parabola())
    for path in paths().values():
        batch_guidance.check_path(path)   # the four kinds are batched


# --- crab compensation --------------------------------------------------------------------

def sideslip_laws(mode: str, filter_time: float) -> list[guidance.SideslipLaw]:
    """Return 5 laws of one mode with different speeds, limits, gains, sigmas, filters."""
    return [guidance.SideslipLaw(mode, min_speed=0.3 + 0.2 * i, limit=0.05 + 0.05 * i,
                                 gain=(0.002 * (i + 1), 0.003 * (i + 1)),
                                 sigma=(0.1 + 0.1 * i, 0.2 + 0.05 * i),
                                 filter_time=filter_time * (1.0 + i)) for i in range(5)]


@pytest.mark.parametrize('mode, filter_time', [('measured', 0.0), ('measured', 2.0),
                                               ('integral', 0.0)])
def test_batch_sideslip_law_matches_the_scalar_law(mode, filter_time):
    """Measured (filtered or not) and integral laws equal SideslipLaw over 200 steps."""
    laws = sideslip_laws(mode, filter_time)
    batch = batch_guidance.BatchSideslipLaw(laws)
    rng = np.random.default_rng(9)
    x = random_states(rng, 5)
    x[5, 0] = 0.0   # below min_speed: the divisor is min_speed
    estimate = batch.initial_estimate(x)
    scalar = [law.initial_estimate(x[:, i].tolist()) for i, law in enumerate(laws)]
    worst = 0.0
    for _ in range(200):
        x = random_states(rng, 5)
        fields = rng.uniform(-20.0, 20.0, (11, 5))
        fields[9] = rng.uniform(0.0, 2.0, 5)   # u_r
        err = batch_guidance.BatchPathErrors(*fields)
        angles = batch.angles(x, estimate)
        want = [law.angles(x[:, i].tolist(), scalar[i]) for i, law in enumerate(laws)]
        worst = max(worst, scaled_difference(np.array(angles), np.array(want).T))
        estimate = batch.advance(estimate, x, err, DT)
        scalar = [law.advance(scalar[i], x[:, i].tolist(),
                              guidance.PathErrors(*fields[:, i].tolist()), DT)
                  for i, law in enumerate(laws)]
        worst = max(worst, scaled_difference(np.array(estimate), np.array(scalar).T))
    assert worst <= GUIDANCE_TOLERANCE
    limits = np.array([law.limit for law in laws])
    assert (np.abs(np.array(estimate)) <= limits).all()


def test_batch_sideslip_law_refuses_what_it_does_not_batch():
    """Mixed modes, mixed filtered / unfiltered and mode none raise BatchUnsupported."""
    with pytest.raises(BatchUnsupported, match='guidance.sideslip_compensation differs'):
        batch_guidance.BatchSideslipLaw(sideslip_laws('measured', 0.0)
                                        + sideslip_laws('integral', 0.0))
    with pytest.raises(BatchUnsupported, match='sideslip_filter_time'):
        batch_guidance.BatchSideslipLaw(sideslip_laws('measured', 0.0)
                                        + sideslip_laws('measured', 1.0))
    with pytest.raises(BatchUnsupported, match='sideslip_compensation = none'):
        batch_guidance.BatchSideslipLaw(sideslip_laws('none', 0.0))


# --- speed (a measurement, not a test: run it by hand) ------------------------------------

def measure_speed(sizes: tuple[int, ...] = (100, 500, 1000), repeats: int = 5) -> dict:
    r"""Return and print us per run-step of plant_step and path_errors (paper spiral).

    The issue's figure for the plant RK4 on (N, 10): 1.6 us at N = 100, 0.67 at N = 1000.
    Run::

        PYTHONPATH=$PWD python -c 'import sys; sys.path.insert(0, "test"); \\
            import test_batch_plant as t; t.measure_speed()'

    Each figure is the best of ``repeats`` timings of 200 calls (the machine is shared).
    """
    figures = {}
    path = SpiralPath()
    for n in sizes:
        rng = np.random.default_rng(n)
        constants = stack_constants(vehicles(n))
        x = random_states(rng, n)
        tau = list(rng.uniform(-100.0, 100.0, (3, n)))
        d = list(rng.uniform(-10.0, 10.0, (5, n)))
        varpi = rng.uniform(0.0, 5.0, n)
        calls = 200
        for name, function, arguments in (
                ('plant_step', plant_step, (x, tau, d, constants, DT)),
                ('path_errors', batch_guidance.path_errors, (path, varpi, x, 1.5)),
                ('advance_parameter', batch_guidance.advance_parameter, (path, varpi, 1.5, DT))):
            best = math.inf
            for _ in range(repeats):
                start = time.perf_counter()
                for _ in range(calls):
                    function(*arguments)
                best = min(best, time.perf_counter() - start)
            figures[name, n] = best / calls / n * 1e6
            print(f'{name:18s} N = {n:5d}: {figures[name, n]:.3f} us per run-step')
    return figures


# --- against whole closed-loop runs -------------------------------------------------------

def closed_loop_runs():
    """Return 4 short scalar runs (closed_loop.run) differing in seed, start, path, speed."""
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core import closed_loop
    from auv_nacfb.core.scenario import Scenario
    common = ['sim.duration=20', 'controller.type=nacfb']
    variants = [['sim.seed=1'], ['sim.seed=7', 'guidance.reference_speed=1.2'],
                ['sim.seed=3', 'disturbance.time_constant=[3.0, 4.0, 5.0, 6.0, 7.0]'],
                ['sim.seed=11', 'disturbance.gain=[20.0, 15.0, 10.0, 5.0, 2.0]']]
    scenarios = [Scenario.from_config(resolve_config([], common + v)) for v in variants]
    return scenarios, [closed_loop.run(sc).log for sc in scenarios]


def test_batch_plant_disturbance_and_guidance_replay_closed_loop_runs():
    """Driven by the logged applied tau, 4 runs' states, d and errors match closed_loop.run."""
    scenarios, logs = closed_loop_runs()
    n = min(log.n for log in logs)
    sim = scenarios[0].sim
    constants = stack_constants([sc.vehicle for sc in scenarios])
    disturbance = BatchDisturbance([sc.disturbance for sc in scenarios],
                                   [sc.sim.seed for sc in scenarios], sim.dt, sim.n_steps)
    d_all = np.concatenate([disturbance.block(start, 97) for start in range(0, n, 97)])[:n]
    path = scenarios[0].path
    u_r = uniform([sc.guidance.reference_speed for sc in scenarios])
    x = np.ascontiguousarray(np.array([log.state[0] for log in logs]).T)
    varpi = np.array([sc.initial_path_parameter() for sc in scenarios])
    worst_state = worst_errors = 0.0
    for k in range(n):
        for i, log in enumerate(logs):
            assert (d_all[k, :, i] == log.disturbance[k]).all(), (k, i)
        want_x = np.array([log.state[k] for log in logs]).T
        worst_state = max(worst_state, float(np.max(np.abs(x - want_x))))
        err = np.array(batch_guidance.path_errors(path, varpi, x, u_r)[:11])
        want_err = np.array([log.path_error[k][:11] for log in logs]).T
        worst_errors = max(worst_errors, errors_difference(err, want_err))
        applied = np.array([log.tau_applied[k] for log in logs]).T
        x = plant_step(x, applied, d_all[k], constants, sim.dt)
        varpi = batch_guidance.advance_parameter(path, varpi, u_r, sim.dt)
    print(f'\nreplay of {len(logs)} closed-loop runs, {n} steps: max state difference '
          f'{worst_state:.3e} m, path errors {worst_errors:.3e}')
    assert worst_state <= 1e-9 and worst_errors <= 1e-9
