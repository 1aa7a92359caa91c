"""The batched command filter and NACFB against the scalar reference (issue 12).

The command filter alone: bit for bit (``==``) against ``CommandFilter.step`` of each run,
the rate-limited mode and the magnitude clips included (its step has no transcendental
function). NACFB: the open-loop replay of docs (batch_interface): ``closed_loop.run`` of
several scenarios, their logged states and path errors fed to the batched controller, whose
tau and telemetry must equal the logged ones at every step within 1e-9 (scaled by
max(1, |value|)): numpy's SIMD exp/sin/cos/tanh/arctan differ from libm's by about 1 ulp.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_nacfb.core.batch.command_filter import BatchCommandFilter
from auv_nacfb.core.command_filter import INF, CommandFilter, FilterSpec

DT = 0.05


def _filters(rng: np.random.Generator, n_runs: int, rate_limited: bool) -> list:
    """n_runs 3-channel filters with per-run bandwidths, damping, limits (and rate limits)."""
    out = []
    for i in range(n_runs):
        rate = (rng.uniform(0.2, 2.0, 3) if rate_limited else np.full(3, INF))
        if rate_limited and i % 3 == 0:
            rate[1] = INF   # a mix of limited and unlimited channels in one batch
        out.append(CommandFilter(FilterSpec(
            omega_n=rng.uniform(5.0, 25.0, 3), zeta=rng.uniform(0.6, 1.0, 3),
            lower=np.array((0.0, -0.5, -INF)) - rng.uniform(0.0, 0.2, 3),
            upper=np.array((2.0, 0.5, INF)) + rng.uniform(0.0, 0.2, 3),
            rate_limit=rate), DT))
    return out


@pytest.mark.parametrize('rate_limited', [False, True])
def test_the_batched_filter_is_the_scalar_filter_bit_for_bit(rate_limited):
    """Per-run filters, steps with clipped and rate-limited commands: == the scalar step."""
    rng = np.random.default_rng(12)
    n_runs, n_steps = 7, 400
    filters = _filters(rng, n_runs, rate_limited)
    batch = BatchCommandFilter(filters)
    start = rng.normal(0.0, 2.0, (3, n_runs))
    scalar = [f.initial_state(start[:, i]) for i, f in enumerate(filters)]
    state = batch.initial_state(list(start))
    limited_steps = clipped_steps = 0
    for k in range(n_steps):
        # steps and ramps large enough to hit the magnitude and rate limits
        command = rng.normal(0.0, 3.0, (3, n_runs)) if k % 50 < 25 else np.full(
            (3, n_runs), math.sin(0.05 * k))
        command[:, k % n_runs] = -0.0 if k % 7 == 0 else command[:, k % n_runs]
        value, rate = state
        for i, f in enumerate(filters):
            assert [value[:, i].tolist(), rate[:, i].tolist()] == [
                list(col) for col in zip(*scalar[i], strict=True)]
            out_s = f.outputs(scalar[i], command[:, i].tolist())
            out_b = batch.outputs(state, command)
            assert [o[:, i].tolist() for o in out_b] == list(out_s)
            desired = np.abs(f._rate_gain * (np.clip(command[:, i], f.spec.lower,
                                                     f.spec.upper) - value[:, i]))
            limited_steps += int(np.any(desired > f.spec.rate_limit))
            clipped_steps += int(np.any((command[:, i] < f.spec.lower)
                                        | (command[:, i] > f.spec.upper)))
            scalar[i] = f.step(scalar[i], command[:, i].tolist())
        state = batch.step(state, list(command))
    assert clipped_steps > 100
    assert (limited_steps > 100) == rate_limited
    for i in range(n_runs):
        assert [state[0][:, i].tolist(), state[1][:, i].tolist()] == [
            list(col) for col in zip(*scalar[i], strict=True)]


# --- NACFB: open-loop replay of scalar runs ------------------------------------------------

#: The replay's tolerance on tau and telemetry, scaled by max(1, |value|): numpy's SIMD
#: transcendental functions against libm's, ~1 ulp per call (core/batch/nacfb.py).
REPLAY_TOLERANCE = 1e-9
DURATION = ['sim.duration=30']
#: Scenarios of one batch (same path): seeds, gains, nominal inertias, initial states.
SPIRAL_RUNS = (
    ['sim.seed=3'],
    ['sim.seed=4', 'controller.nacfb.sigma=[0.5,0.15,0.4]', 'controller.nacfb.chi_vel=[10,6,12]',
     'controller.nominal_inertia_scale=0.7', 'controller.nacfb.filter.omega_n=14.0',
     'controller.nacfb.lyapunov_scale=.inf'],
    ['sim.seed=5', 'controller.nominal_inertia_scale=1.3', 'controller.nacfb.coupling_limit=.inf',
     'controller.nacfb.eta0=[3.0,1.0,4.0]', 'controller.nacfb.mu=[0.3,0.7,0.5]',
     'controller.nacfb.filter.zeta=0.8', 'controller.nacfb.delta=[0.2,0.05,0.1]',
     'sim.initial_state=[12.0,-3.0,1.0,0.1,0.3,0.5,0.0,0.0,0.0,0.02]'],
    ['sim.seed=6', 'controller.nacfb.lambda_w=[8.0,15.0,10.0]', 'controller.nacfb.p2=[10,5,7]',
     'controller.nacfb.rbf_width=12.0', 'controller.nacfb.kappa=[0.5,1.0,0.8]',
     'controller.nacfb.lambda_eta=[6,8,4]', 'controller.nacfb.chi_pos=[10,5,5]',
     'controller.nacfb.chi_theta=5.0', 'controller.nacfb.chi_psi=7.0',
     'controller.nacfb.filter.qr_limits=[0.3,0.4]', 'controller.nacfb.filter.u_limits=[0.2,1.8]',
     'controller.nacfb.filter.theta_limit=0.4', 'controller.nacfb.chi_int=[4,0,2]'],
)
HELIX = ['--', 'path.type=helix', 'path.helix.centre=[0.0,0.0,0.0]', 'path.helix.radius=30.0',
         'path.helix.pitch=15.0', 'path.helix.direction=port', 'path.helix.start_angle=0.0',
         'sim.initial_state=[25.0,-8.0,-4.0,0.0,-1.2,0.0,0.0,0.0,0.0,0.0]',
         'controller.nacfb.anti_windup=false']   # the spiral batch has it on
HELIX_RUNS = (
    ['sim.seed=1'],
    ['sim.seed=2', 'controller.nominal_inertia_scale=0.7',
     'controller.nacfb.sigma=[0.2,0.3,0.3]', 'controller.nacfb.chi_vel=[20,10,6]'],
)


def _scenario(overrides: list[str]):
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.scenario import Scenario

    helix = HELIX[1:] if overrides[:1] == ['--'] else []
    own = overrides[1:] if helix else overrides
    return Scenario.from_config(resolve_config(
        [], DURATION + ['controller.type=nacfb'] + helix + own))


def _replay_batch(runs, poison: tuple[int, int] | None = None) -> tuple[list, list]:
    """Scalar logs of ``runs`` and the batched controller's (tau, telemetry) per step.

    ``poison`` = (run, step): that run's inputs are NaN from that step on.
    """
    from auv_nacfb.core.batch.controllers import make_batch_controller
    from auv_nacfb.core.closed_loop import run
    from auv_nacfb.core.guidance import PathErrors

    scenarios = [_scenario(o) for o in runs]
    logs = [run(sc).log for sc in scenarios]
    assert all(log.n == logs[0].n for log in logs)
    batch = make_batch_controller([sc.make_controller() for sc in scenarios])
    states = np.ascontiguousarray(np.stack([log.state for log in logs], axis=2))  # (n,10,N)
    errors = np.stack([log.path_error for log in logs], axis=2)                     # (n,13,N)
    if poison is not None:
        states[poison[1]:, :, poison[0]] = np.nan
        errors[poison[1]:, :, poison[0]] = np.nan

    def err_at(k: int) -> PathErrors:
        return PathErrors(*(np.ascontiguousarray(row) for row in errors[k]))

    x0 = np.ascontiguousarray(states[0])
    z = batch.initial_state(x0, err_at(0))
    out = []
    for k in range(logs[0].n):
        z, tau, telemetry = batch.step(z, np.ascontiguousarray(states[k]), err_at(k))
        out.append((np.array(tau), np.array([np.broadcast_to(t, (len(runs),))
                                             for t in telemetry])))
    return logs, out


def _scaled_diff(batched: np.ndarray, scalar: np.ndarray) -> float:
    return float(np.max(np.abs(batched - scalar) / np.maximum(1.0, np.abs(scalar))))


@pytest.fixture(scope='module')
def spiral_replay():
    """Replay the spiral batch once for the tests that read it."""
    return _replay_batch(SPIRAL_RUNS)


#: Two spiral runs with the guidance's crab compensation (A5: alpha_comp, beta_comp != 0).
CRAB_RUNS = tuple(o + ['guidance.sideslip_compensation=measured'] for o in SPIRAL_RUNS[:2])


@pytest.mark.parametrize('which', ['spiral', 'helix', 'crab'])
def test_the_batched_nacfb_replays_the_scalar_runs(which, spiral_replay):
    """Tau and telemetry of every run at every step equal the scalar runs' within 1e-9."""
    logs, out = (spiral_replay if which == 'spiral' else
                 _replay_batch(HELIX_RUNS if which == 'helix' else CRAB_RUNS))
    if which == 'crab':
        assert all(np.abs(log.path_error[:, 11:]).max() > 0.05 for log in logs)
    worst_tau = worst_tel = 0.0
    for i, log in enumerate(logs):
        assert np.isfinite(log.tau_cmd).all()
        tau = np.array([t[:, i] for t, _ in out])
        tel = np.array([m[:, i] for _, m in out])
        worst_tau = max(worst_tau, _scaled_diff(tau, log.tau_cmd))
        worst_tel = max(worst_tel, _scaled_diff(tel, log.telemetry))
    print(f'{which}: max scaled |diff| tau {worst_tau:.3g}, telemetry {worst_tel:.3g}')
    assert worst_tau <= REPLAY_TOLERANCE
    assert worst_tel <= REPLAY_TOLERANCE


def test_a_run_with_nan_inputs_does_not_disturb_the_others(spiral_replay):
    """Run 1's states and errors NaN from step 500 on: the other runs' outputs bit for bit."""
    _, clean = spiral_replay
    _, poisoned = _replay_batch(SPIRAL_RUNS, poison=(1, 500))
    others = [0, 2, 3]
    for (tau, tel), (tau_p, tel_p) in zip(clean, poisoned, strict=True):
        assert np.array_equal(tau[:, others], tau_p[:, others])
        assert np.array_equal(tel[:, others], tel_p[:, others])
    assert np.isnan(poisoned[600][0][:, 1]).all()


def test_the_batched_initial_state_is_each_runs_scalar_initial_state():
    """Filters, compensations, integrals, weights and bounds at the start, run for run."""
    from auv_nacfb.core.batch.controllers import make_batch_controller
    from auv_nacfb.core.guidance import PathErrors, path_errors

    scenarios = [_scenario(o) for o in SPIRAL_RUNS]
    controllers = [sc.make_controller() for sc in scenarios]
    xs = [list(map(float, sc.sim.initial_state)) for sc in scenarios]
    errs = [path_errors(sc.path, sc.initial_path_parameter(), x, sc.guidance.reference_speed)
            for sc, x in zip(scenarios, xs, strict=True)]
    batch = make_batch_controller(controllers)
    z = batch.initial_state(np.array(xs).T.copy(),
                            PathErrors(*(np.array(col) for col in zip(*errs, strict=True))))
    for i, (c, x, err) in enumerate(zip(controllers, xs, errs, strict=True)):
        zs = c.initial_state(x, err)
        for name in ('filter1', 'filter2'):
            value, rate = getattr(z, name)
            assert [list(pair) for pair in zip(value[:, i], rate[:, i], strict=True)] == \
                getattr(zs, name)
        assert tuple(a[i] for a in z.alpha) == zs.alpha
        assert tuple(a[i] for a in z.integral) == zs.integral
        assert tuple(a[i] for a in z.eta) == zs.eta
        assert np.array_equal(z.weights[:, :, i], zs.weights)


@pytest.mark.parametrize('overrides, parameter', [
    ([['controller.nacfb.adaptation=projection']] * 2, 'controller.nacfb.adaptation'),
    ([['controller.nacfb.adaptation=composite']] * 2, 'controller.nacfb.adaptation'),
    ([['controller.nacfb.filter.bypass=true']] * 2, 'controller.nacfb.filter.bypass'),
    ([[], ['controller.nacfb.anti_windup=false']], 'controller.nacfb.anti_windup'),
    ([[], ['controller.nacfb.rbf_centres=[-5.0,0.0,5.0]']], 'controller.nacfb.rbf_centres'),
    ([[], ['controller.type=smc']], 'controller.type'),
])
def test_unbatched_or_mixed_options_are_refused_naming_the_parameter(overrides, parameter):
    """BatchUnsupported (a ValueError), one line naming the parameter."""
    from auv_nacfb.core.batch.common import BatchUnsupported
    from auv_nacfb.core.batch.controllers import make_batch_controller

    controllers = [_scenario(o).make_controller() for o in overrides]
    with pytest.raises(BatchUnsupported) as info:
        make_batch_controller(controllers)
    message = str(info.value)
    assert parameter in message and '\n' not in message
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize('k', [1, 3, 7, 8, 9, 10, 16, 17, 31, 128])
def test_pairwise_sum_is_numpys_sum_of_a_row(k):
    """The k-node sum W xi of the batch adds in the order numpy sums the scalar's rows."""
    from auv_nacfb.core.batch.nacfb import pairwise_sum

    rng = np.random.default_rng(k)
    rows = rng.normal(size=(3, k, 200)) * 10.0 ** rng.uniform(-8, 8, (3, k, 200))
    batched = pairwise_sum([rows[:, j] for j in range(k)])
    for n in range(200):
        assert np.array_equal(batched[:, n], np.ascontiguousarray(rows[:, :, n]).sum(axis=1))
