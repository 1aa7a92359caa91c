"""The batched SMC and backstepping controllers against the scalar reference (issue 12).

The open-loop replay of the batched-engine contract: ``closed_loop.run`` of several
scenarios (differing in seed, gains, nominal model scales, initial state; a second batch on
a helix with the measured crab compensation), their logged states and path errors fed to
the batched controller, whose tau and telemetry must equal the logged ``tau_cmd`` and
``telemetry`` at every step within 1e-9 (scaled by max(1, |value|)): numpy's SIMD
sin/cos/tanh/arctan differ from libm's by about 1 ulp. A run's floats must not depend on
the batch it is in (compared with ``==``), nor on a run whose inputs went NaN.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.batch.backstepping import BatchBacksteppingController
from auv_nacfb.core.batch.common import BatchUnsupported
from auv_nacfb.core.batch.controllers import REGISTRY, make_batch_controller
from auv_nacfb.core.batch.smc import BatchSmcController
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.guidance import PathErrors
from auv_nacfb.core.scenario import Scenario

DURATION = 40.0   # s of each scalar reference run (4000 steps at the default 10 ms)
TOLERANCE = 1e-9  # max |batched - scalar| / max(1, |scalar|), tau and telemetry
HELIX = ['path.type=helix',
         'path.helix={centre: [0.0, 0.0, 0.0], radius: 30.0, pitch: 15.0, direction: port, '
         'start_angle: 0.0}',
         'sim.initial_state=[25.0, -8.0, -4.0, 0.0, -1.2, 0.0, 0.0, 0.0, 0.0, 0.0]',
         'guidance.sideslip_compensation=measured']

#: Per controller: spiral runs that differ in seed, gains, nominal scales, initial state.
SPIRAL = {
    'backstepping': [
        [],
        ['sim.seed=3', 'controller.backstepping.sigma=[0.4, 0.2, 0.3]',
         'controller.backstepping.chi_vel=[12.0, 6.0, 10.0]'],
        ['sim.seed=5', 'controller.nominal_inertia_scale=0.7',
         'controller.nominal_damping_scale=1.0', 'controller.backstepping.chi_theta=4.0',
         'sim.initial_state=[0.0, 8.0, -3.0, 0.1, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0]'],
        ['sim.seed=7', 'controller.nominal_inertia_scale=1.3',
         'controller.nominal_restoring_scale=1.2', 'controller.backstepping.p2=[10.0, 5.0, 7.0]',
         'controller.backstepping.min_loop_factor=0.3', 'controller.backstepping.chi_psi=5.0',
         'controller.backstepping.limits.theta_limit=0.4',
         'controller.backstepping.limits.qr_limits=[0.4, 0.6]',
         'controller.backstepping.limits.u_limits=[0.2, 1.8]'],
    ],
    'smc': [
        [],
        ['sim.seed=3', 'controller.smc.sigma=[0.4, 0.2, 0.3]', 'controller.smc.lambda_u=0.8',
         'controller.smc.reaching_gain=[1.0, 3.0, 2.5]', 'controller.smc.c_theta=1.5'],
        ['sim.seed=5', 'controller.nominal_inertia_scale=0.7',
         'controller.nominal_damping_scale=1.0', 'controller.smc.c_psi=3.0',
         'controller.smc.boundary_layer=[0.2, 0.1, 0.03]',
         'controller.smc.filter.omega_n=15.0', 'controller.smc.filter.zeta=0.8',
         'sim.initial_state=[0.0, 8.0, -3.0, 0.1, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0]'],
        ['sim.seed=7', 'controller.nominal_inertia_scale=1.3',
         'controller.nominal_restoring_scale=1.2', 'controller.smc.rho_damping=0.5',
         'controller.smc.rho_inertia=0.2', 'controller.smc.rho_restoring=0.8',
         'controller.smc.switching_margin=[5.0, 8.0, 2.0]',
         'controller.smc.disturbance_bound=[20.0, 5.0, 15.0]',
         'controller.smc.filter.theta_limit=0.4', 'controller.smc.filter.qr_limits=[0.4, 0.6]',
         'controller.smc.filter.u_limits=[0.2, 1.8]', 'vehicle.tau_max=[60.0, 40.0, 40.0]'],
        ['sim.seed=9', 'controller.smc.anti_windup=false', 'controller.smc.lambda_u=0.0'],
    ],
}
#: Per controller: the second batch, on a helix with the measured crab compensation.
HELIX_RUNS = {
    'backstepping': [[], ['sim.seed=2', 'controller.backstepping.sigma=[0.2, 0.3, 0.2]']],
    'smc': [[], ['sim.seed=2', 'controller.smc.sigma=[0.2, 0.3, 0.2]',
                 'controller.smc.anti_windup=false']],   # anti-windup on and off in one batch
}


def _scenario(kind: str, overrides: list[str]) -> Scenario:
    return Scenario.from_config(resolve_config(
        [], [f'sim.duration={DURATION}', f'controller.type={kind}', *overrides]))


@functools.cache
def _reference(kind: str, batch: str) -> tuple[list[Scenario], list]:
    """Return the scenarios of one batch and their scalar logs (computed once per session)."""
    runs = SPIRAL[kind] if batch == 'spiral' else [HELIX + o for o in HELIX_RUNS[kind]]
    scenarios = [_scenario(kind, o) for o in runs]
    logs = []
    for sc in scenarios:
        result = run(sc)
        assert result.status == 'ok'
        logs.append(result.log)
    return scenarios, logs


def _inputs(logs: list, k: int) -> tuple[np.ndarray, PathErrors]:
    """Step k of every log: the state (10, N) and the path errors as (N,) arrays."""
    x = np.ascontiguousarray(np.array([log.state[k] for log in logs]).T)
    err = np.array([log.path_error[k] for log in logs]).T
    return x, PathErrors(*(np.ascontiguousarray(row) for row in err))


def _replay(bc, logs: list, n_steps: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Drive ``bc`` with the logs' inputs: tau (n, 3, N) and telemetry (n, M, N)."""
    n = n_steps or min(log.n for log in logs)
    n_runs = len(logs)
    taus = np.empty((n, 3, n_runs))
    tel = np.empty((n, len(bc.telemetry_labels), n_runs))
    x, err = _inputs(logs, 0)
    z = bc.initial_state(x, err)
    for k in range(n):
        x, err = _inputs(logs, k)
        z, tau, telemetry = bc.step(z, x, err)
        taus[k] = tau
        tel[k] = [np.broadcast_to(t, (n_runs,)) for t in telemetry]
    return taus, tel


def _scaled_difference(batched: np.ndarray, scalar: np.ndarray) -> float:
    return float(np.max(np.abs(batched - scalar) / np.maximum(1.0, np.abs(scalar))))


@pytest.mark.parametrize('kind', ['backstepping', 'smc'])
@pytest.mark.parametrize('batch', ['spiral', 'helix'])
def test_each_run_of_a_batch_replays_its_scalar_run(kind, batch):
    """Every step's tau and telemetry channels: the logged scalar values, <= 1e-9."""
    scenarios, logs = _reference(kind, batch)
    controllers = [sc.make_controller() for sc in scenarios]
    bc = make_batch_controller(controllers)
    assert type(bc) is REGISTRY[kind]
    assert bc.telemetry_labels == controllers[0].telemetry_labels
    taus, tel = _replay(bc, logs)
    n = taus.shape[0]
    assert n == int(round(DURATION / scenarios[0].sim.dt)) + 1 or n > 3000
    for i, log in enumerate(logs):
        assert _scaled_difference(taus[:, :, i], log.tau_cmd[:n]) <= TOLERANCE
        assert _scaled_difference(tel[:, :, i], log.telemetry[:n]) <= TOLERANCE
    # the runs really differ (else the comparison proves little)
    assert np.max(np.abs(logs[0].tau_cmd[:n] - logs[1].tau_cmd[:n])) > 1.0
    if batch == 'helix':   # the crab compensation was on and non-zero
        assert np.max(np.abs(logs[0].path_error[:n, 11:13])) > 1e-3
    if (kind, batch) == ('smc', 'spiral'):   # the conditional integration acted
        tau_u, hi = logs[0].tau_cmd[:n, 0], scenarios[0].vehicle.tau_max[0]
        u_t = logs[0].state[:n, 5] - logs[0].telemetry[:n, bc.telemetry_labels.index('u_cf')]
        assert np.sum(((tau_u > hi) & (u_t < 0.0)) | ((tau_u < -hi) & (u_t > 0.0))) > 0


@pytest.mark.parametrize('kind', ['backstepping', 'smc'])
def test_initial_state_is_the_scalar_initial_state(kind):
    """The batched start of every run equals its scalar ``initial_state`` (fresh start)."""
    scenarios, logs = _reference(kind, 'spiral')
    controllers = [sc.make_controller() for sc in scenarios]
    x, err = _inputs(logs, 0)
    z = make_batch_controller(controllers).initial_state(x, err)
    for i, (c, log) in enumerate(zip(controllers, logs, strict=True)):
        scalar = c.initial_state(log.state[0].tolist(), PathErrors(*log.path_error[0]))
        if kind == 'smc':
            assert z.integral_u[i] == scalar.integral_u == 0.0
            value, rate = z.filter1
            assert np.abs(value[:, i] - [v for v, _ in scalar.filter1]).max() <= 1e-12
            assert rate[:, i].tolist() == [r for _, r in scalar.filter1]
        else:
            assert z == scalar


@pytest.mark.parametrize('kind', ['backstepping', 'smc'])
def test_a_run_does_not_depend_on_its_batch_nor_on_a_nan_run(kind):
    """A run alone, in a batch, and beside a run gone NaN: the same floats (==)."""
    scenarios, logs = _reference(kind, 'spiral')
    controllers = [sc.make_controller() for sc in scenarios]
    n_steps, broken, bad_from = 300, 1, 100
    full_tau, full_tel = _replay(make_batch_controller(controllers), logs, n_steps)
    alone_tau, alone_tel = _replay(make_batch_controller(controllers[2:3]), logs[2:3], n_steps)
    assert np.array_equal(full_tau[:, :, 2], alone_tau[:, :, 0])
    assert np.array_equal(full_tel[:, :, 2], alone_tel[:, :, 0])

    bc = make_batch_controller(controllers)
    x, err = _inputs(logs, 0)
    z = bc.initial_state(x, err)
    for k in range(n_steps):
        x, err = _inputs(logs, k)
        if k >= bad_from:
            x[:, broken] = np.nan
            err = PathErrors(*(np.where(np.arange(len(logs)) == broken, np.nan, f)
                               for f in err))
        z, tau, telemetry = bc.step(z, x, err)
        keep = np.arange(len(logs)) != broken
        assert np.array_equal(np.array(tau)[:, keep], full_tau[k][:, keep])
        tel = np.array([np.broadcast_to(t, (len(logs),)) for t in telemetry])
        assert np.array_equal(tel[:, keep], full_tel[k][:, keep])
        if k >= bad_from:
            assert np.isnan(np.array(tau)[:, broken]).all()


def test_unbatched_or_mixed_options_are_refused():
    """Mixed controller types, a wrong type, a differing sim.dt: BatchUnsupported."""
    bs = _scenario('backstepping', []).make_controller()
    smc = _scenario('smc', []).make_controller()
    with pytest.raises(BatchUnsupported, match='controller.type'):
        make_batch_controller([bs, smc])
    with pytest.raises(BatchUnsupported, match='controller.type = smc'):
        BatchBacksteppingController([bs, smc])
    with pytest.raises(BatchUnsupported, match='controller.type = backstepping'):
        BatchSmcController([smc, bs])
    other_dt = _scenario('smc', ['sim.dt=0.02']).make_controller()
    with pytest.raises(BatchUnsupported, match='sim.dt'):
        BatchSmcController([smc, other_dt])
