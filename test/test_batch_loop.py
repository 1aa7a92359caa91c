"""The batched closed loop (core/batch/loop.py) against runs done alone (closed_loop.run).

Each run of a batch must equal the same run alone to <= 1e-9 m over its whole trajectory
(issue 12); runs that stop early are masked and stop where and why the run alone does.
"""

from __future__ import annotations

import numpy as np
import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.batch.loop import batch_key, engine_of, run_batch, run_batch_kpis, simulate
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.metrics import KpiSettings, compute_kpis
from auv_nacfb.core.scenario import Scenario

#: The KPIs' steady window within the 60 s runs of the KPI tests (s).
STEADY = KpiSettings(steady_window=(30.0, 60.0))
#: m: the issue's bound on |position(batched) - position(alone)| over the trajectory.
POSITION_TOLERANCE = 1e-9


def scenario(*overrides: str, files: tuple[str, ...] = ()) -> Scenario:
    """Return the paper scenario, 40 s, with ``overrides`` (and ``files``) applied."""
    return Scenario.from_config(resolve_config(list(files), ['sim.duration=40', *overrides]))


def position_gap(a, b) -> float:
    """Return the largest |position(a) - position(b)| over two equally long logs, m."""
    assert a.n == b.n
    return float(np.max(np.linalg.norm(a.state[:, :3] - b.state[:, :3], axis=1)))


def assert_like_alone(batch, scenarios, tolerance=POSITION_TOLERANCE):
    """Assert each batched result equals its scenario run alone; return the worst gap (m)."""
    worst = 0.0
    for result, sc in zip(batch, scenarios, strict=True):
        alone = run(sc)
        assert result.status == alone.status
        assert result.log.n == alone.log.n
        worst = max(worst, position_gap(result.log, alone.log))
        for name in ('path_error', 'tau_cmd', 'tau_applied', 'disturbance'):
            got, want = getattr(result.log, name), getattr(alone.log, name)
            scale = np.maximum(1.0, np.abs(want))
            assert np.nanmax(np.abs(got - want) / scale) <= 1e-8, name
        assert result.log.telemetry_labels == alone.log.telemetry_labels
        scale = np.maximum(1.0, np.abs(alone.log.telemetry))
        assert np.max(np.abs(result.log.telemetry - alone.log.telemetry) / scale) <= 1e-8
    assert worst <= tolerance
    return worst


MIXES = {
    'nacfb': [(), ('sim.seed=3',), ('controller.nacfb.sigma=[0.5, 0.3, 0.2]',
                                    'controller.nacfb.chi_vel=[12.0, 6.0, 9.0]'),
              ('controller.nominal_inertia_scale=0.7', 'sim.seed=5'),
              ('sim.initial_state=[0.0, 4.0, 2.0, 0.0, 1.2, 0.5, 0.0, 0.0, 0.0, 0.0]',),
              ('vehicle.damping_linear=[0.3, 0.6, 0.6, 0.8, 0.8]', 'disturbance.gain=[9.0, '
               '8.0, 8.0, 9.0, 9.0]', 'guidance.reference_speed=1.2')],
    'smc': [('controller.type=smc',), ('controller.type=smc', 'sim.seed=7'),
            ('controller.type=smc', 'controller.smc.reaching_gain=[3.0, 1.5, 1.5]'),
            ('controller.type=smc', 'controller.nominal_damping_scale=1.0')],
    'backstepping': [('controller.type=backstepping',),
                     ('controller.type=backstepping', 'sim.seed=2'),
                     ('controller.type=backstepping', 'controller.backstepping.p2=[8.0, 4.0, '
                      '4.0]'),
                     ('controller.type=backstepping', 'controller.nominal_inertia_scale=1.3')],
}


@pytest.mark.parametrize('kind', sorted(MIXES))
def test_each_run_of_a_batch_equals_the_run_alone(kind):
    """Seeds, gains, nominal scales, initial states, plant and speed differ per run."""
    scenarios = [scenario(*o) for o in MIXES[kind]]
    assert len({batch_key(s) for s in scenarios}) == 1
    assert_like_alone(run_batch(scenarios), scenarios)


def test_a_helix_batch_equals_its_runs_alone():
    """A second path kind (finite helix)."""
    files = ('config/scenarios/helix_port.yaml',)
    scenarios = [scenario(f'sim.seed={s}', files=files) for s in (0, 1)]
    scenarios.append(scenario('controller.nacfb.chi_int=[3.0, 2.0, 2.0]', files=files))
    assert_like_alone(run_batch(scenarios), scenarios)


def test_a_run_does_not_depend_on_the_batch_it_is_in():
    """Alone or third of four: the same floats, bit for bit."""
    runs = [scenario(f'sim.seed={s}') for s in range(5)]
    alone = run_batch(runs[2:3])[0].log
    mixed = run_batch([runs[4], runs[0], runs[2], runs[1]])[2].log
    assert np.array_equal(alone.state, mixed.state)
    assert np.array_equal(alone.tau_cmd, mixed.tau_cmd)


def test_a_run_that_stops_is_masked_and_the_others_go_on():
    """The pitch guard stops one run; it stops where the run alone does."""
    # a pitch guard of 2 deg stops the diving spiral early, where the run alone stops
    scenarios = [scenario('sim.seed=1'), scenario('sim.max_abs_pitch=0.035'),
                 scenario('sim.seed=4')]
    batch = run_batch(scenarios)
    assert batch[1].status.startswith('pitch ')
    assert batch[1].log.n < batch[0].log.n == batch[2].log.n
    assert_like_alone(batch, scenarios)


def test_a_run_that_becomes_non_finite_stops_with_the_scalar_message():
    """A non-finite state stops its run with closed_loop.stop_reason's message."""
    # a surge speed of 1e120 m/s: the cubic drag of eq (48), u^3, overflows in the first step
    scenarios = [scenario(), scenario('sim.initial_state=[10.0, -5.0, 0.0, 0.0, 0.7, 1e120, '
                                      '0.0, 0.0, 0.0, 0.0]')]
    batch = run_batch(scenarios)
    alone = run(scenarios[1])
    assert batch[1].status == alone.status
    assert alone.status.startswith('state became non-finite')
    assert batch[1].log.n == alone.log.n
    assert batch[0].status == 'ok'
    assert position_gap(batch[0].log, run(scenarios[0]).log) <= POSITION_TOLERANCE


def test_the_kpis_of_a_batched_run_equal_the_run_alone():
    """The KPIs of metrics.compute_kpis agree to 1e-9."""
    sc = scenario('sim.duration=60', 'sim.seed=6')
    batched = compute_kpis(run_batch([sc, scenario('sim.duration=60')])[0].log,
                           sc.vehicle.tau_max, STEADY)
    alone = compute_kpis(run(sc).log, sc.vehicle.tau_max, STEADY)
    assert batched['convergence_time_s'] == alone['convergence_time_s']
    for name in ('s', 'e', 'h', 'theta_e', 'psi_e'):
        assert batched['rms'][name] == pytest.approx(alone['rms'][name], rel=1e-9, abs=1e-12)


def test_a_speed_profile_batches():
    """guidance.speed_profile: u_r(t_k) per run."""
    files = ('config/scenarios/speed_profile.yaml',)
    scenarios = [scenario(f'sim.seed={s}', files=files) for s in (0, 3)]
    assert_like_alone(run_batch(scenarios), scenarios)


def test_simulate_plans_batches_and_runs_the_rest_alone(monkeypatch):
    """Simulate keeps the order, batches what it can and says why it does not."""
    from auv_nacfb.core.batch import loop
    monkeypatch.setattr(loop, 'MIN_BATCH_RUNS', 2)
    noisy = scenario('plant.type=remus100', files=('config/vehicles/remus100.yaml',))
    helix = scenario(files=('config/scenarios/helix_port.yaml',))
    plain = [scenario(f'sim.seed={s}') for s in range(3)]
    assert engine_of(noisy).startswith('scalar: plant.type = remus100')
    assert engine_of(plain[0]) == 'batched'
    order = [plain[0], noisy, helix, plain[1], plain[2]]
    results, engines = simulate(order, batch_size=2)
    assert engines == ['batched', engine_of(noisy),
                       'scalar: 1 runs, fewer than MIN_BATCH_RUNS', 'batched', 'batched']
    for result, sc in zip(results, order, strict=True):
        assert position_gap(result.log, run(sc).log) <= POSITION_TOLERANCE


def test_a_batch_of_different_structures_is_refused():
    """run_batch refuses mixed structures and unbatched options, naming them."""
    with pytest.raises(BatchUnsupported, match='differ in structure'):
        run_batch([scenario(), scenario(files=('config/scenarios/helix_port.yaml',))])
    with pytest.raises(BatchUnsupported, match='plant.type'):
        run_batch([scenario('plant.type=remus100', files=('config/vehicles/remus100.yaml',))])
    with pytest.raises(ValueError, match='batch_size'):
        simulate([scenario()], batch_size=0)


@pytest.mark.parametrize('kind', ['nacfb', 'smc', 'backstepping'])
def test_the_crab_compensation_batches(kind):
    """guidance.sideslip_compensation measured, per-run limits, every controller."""
    files = ('config/options/sideslip.yaml',)
    scenarios = [scenario(f'controller.type={kind}', f'sim.seed={s}', files=files)
                 for s in (0, 2)]
    scenarios.append(scenario(f'controller.type={kind}', 'guidance.sideslip_limit=0.1',
                              files=files))
    assert engine_of(scenarios[0]) == 'batched'
    assert_like_alone(run_batch(scenarios), scenarios)


def test_the_integral_crab_law_batches():
    """The adaptive (integral) crab estimate."""
    files = ('config/options/sideslip.yaml',)
    scenarios = [scenario('guidance.sideslip_compensation=integral', f'sim.seed={s}',
                          files=files) for s in (0, 1)]
    assert_like_alone(run_batch(scenarios), scenarios)


def test_the_kpi_batch_gives_the_kpis_of_the_runs_alone():
    """run_batch_kpis: compute_kpis of each run alone, a stopped run's included."""
    scenarios = [scenario('sim.duration=60', 'sim.seed=6'),
                 scenario('sim.duration=60', 'sim.max_abs_pitch=0.035'),
                 scenario('sim.duration=60', 'controller.nominal_inertia_scale=1.3')]
    batch = run_batch_kpis(scenarios, STEADY, positions=[0])
    assert batch[1].positions is None and batch[0].positions.shape == (6001, 3)
    for got, sc in zip(batch, scenarios, strict=True):
        alone = run(sc)
        want = compute_kpis(alone.log, sc.vehicle.tau_max, STEADY)
        assert got.status == alone.status and got.n == alone.log.n
        assert got.kpi['convergence_time_s'] == want['convergence_time_s']
        for group in ('rms', 'max_abs', 'iae', 'control_energy', 'saturated_fraction'):
            for name, value in want[group].items():
                assert got.kpi[group][name] == pytest.approx(value, rel=1e-9, abs=1e-12)
        assert got.kpi['course_error_rms_rad'] == pytest.approx(want['course_error_rms_rad'],
                                                                rel=1e-9)
        for name, value in want['chatter']['rate_rms'].items():
            assert got.kpi['chatter']['rate_rms'][name] == pytest.approx(value, rel=1e-6,
                                                                         abs=1e-9)
    assert np.max(np.abs(batch[0].positions - run(scenarios[0]).log.state[:, :3])) <= 1e-9


@pytest.mark.parametrize('files', [('config/scenarios/line_dive.yaml',),
                                   ('config/scenarios/waypoints.yaml',),
                                   ('config/scenarios/other_vehicle.yaml',)])
def test_the_other_paths_and_vehicles_batch(files):
    """The diving line, the waypoint spline and the second 5-DOF vehicle, two seeds each."""
    scenarios = [scenario(f'sim.seed={s}', files=files) for s in (0, 5)]
    assert engine_of(scenarios[0]) == 'batched'
    assert_like_alone(run_batch(scenarios), scenarios)


@pytest.mark.parametrize('extra', [(), ('measurement.rate=20', 'measurement.latency=0.03'),
                                   ('guidance.sideslip_compensation=measured',)])
def test_a_measured_batch_equals_its_runs_alone(extra):
    """measurement.enabled: per-run noise seeds and sizes, rate and latency, the crab law on y."""
    noisy = ('measurement.enabled=true', *extra)
    scenarios = [scenario(*noisy, 'measurement.seed=1'),
                 scenario(*noisy, 'measurement.seed=4', 'sim.seed=2'),
                 scenario(*noisy, 'measurement.noise_std=[0.1, 0.1, 0.05, 0.001, 0.002, 0.01, '
                          '0.01, 0.01, 0.001, 0.001]', 'controller.type=nacfb')]
    assert engine_of(scenarios[0]) == 'batched'
    batch = run_batch(scenarios)
    assert_like_alone(batch, scenarios)
    for result, sc in zip(batch, scenarios, strict=True):
        alone = run(sc).log
        assert np.max(np.abs(result.log.measured - alone.measured)) <= 1e-9
    kpis = run_batch_kpis(scenarios, STEADY)
    for got, sc in zip(kpis, scenarios, strict=True):
        want = compute_kpis(run(sc).log, sc.vehicle.tau_max, STEADY)
        assert got.kpi['rms']['e'] == pytest.approx(want['rms']['e'], rel=1e-9)


def test_runs_of_another_navigation_rate_are_another_batch():
    """The latency and the rate are structure: a batch key of their own, refused mixed."""
    a = scenario('measurement.enabled=true')
    b = scenario('measurement.enabled=true', 'measurement.rate=20')
    assert batch_key(a) != batch_key(b)
    with pytest.raises(BatchUnsupported):
        run_batch([a, b])


def test_the_batched_navigation_solution_is_the_scalar_one_bit_for_bit():
    """BatchNavigation.measure == Navigation.measure per run: 20 Hz, 30 ms late, 3 seeds."""
    from auv_nacfb.core.batch.measurement import BatchNavigation
    from auv_nacfb.core.measurement import Navigation
    scenarios = [scenario('sim.duration=50', 'measurement.enabled=true', f'measurement.seed={s}',
                          'measurement.rate=20', 'measurement.latency=0.03') for s in (1, 2, 7)]
    n, dt = scenarios[0].sim.n_steps, scenarios[0].sim.dt
    batch = BatchNavigation([s.measurement for s in scenarios], dt, n)
    alone = [Navigation(s.measurement, dt, n) for s in scenarios]
    rng = np.random.default_rng(0)
    for k in range(n):   # blocks of 4096 steps: the second block is crossed too
        x = rng.standard_normal((10, 3))
        y = batch.measure(k, x)
        for i, nav in enumerate(alone):
            assert y[:, i].tolist() == nav.measure(k, x[:, i].tolist()), (k, i)
