"""The batched closed loop: N runs of one scenario structure stepped together (issue 12).

:func:`run_batch` is ``closed_loop.run`` for N scenarios at once, with a run axis: the state
of every run is one (10, N) array, the path parameter an (N,) array, and each step calls the
batched guidance, controller, saturation, plant and disturbance once for all N runs
(core/batch/guidance.py, controllers.py, plant.py, disturbance.py). The step is the same::

  1. guidance: path errors of x_k with respect to P = p(varpi_k)        (eqs 5-11)
  2. controller: tau_k from (x_k, errors_k); its state advances to k+1  (eqs 14-41)
  3. plant: saturate tau_k; RK4 over [t_k, t_k+1) with tau_k, d_k held   (eqs 3-4, 48)
  4. disturbance d_k+1 (eq 47) and virtual target varpi_k+1

What may differ between the runs of a batch: the seed, every numeric gain, the initial
state and initial path parameter, the plant's vehicle, the controller's nominal model, the
disturbance's gains and time constants, the reference speed, the navigation errors'
seed and size (a measurement model: ``closed_loop.run_measured``'s steps) and
sim.max_abs_pitch. What must be equal (:func:`batch_key`): the path, dt, the number of steps,
the controller type and its structural options (booleans, choices, list lengths), the
navigation latency and rate. A scenario the batched engine does not cover (:func:`engine_of`:
the REMUS plant, the options a batched controller refuses) runs on the scalar engine in
:func:`simulate`.

Each run of a batch equals the same run done alone (``closed_loop.run``) up to numpy's SIMD
transcendental functions, about 1 ulp per call against libm's (docs/sweeps.md, "The batched
engine"): + - * / and sqrt are the scalar code's expressions in its order, so they round the
same. No operation reduces across the run axis, so a run's floats do not depend on the batch
it is in. A run that stops (pitch guard, non-finite state: ``closed_loop.stop_reason``, the
same verdict) is masked: its state stays frozen at its last logged value, its log ends where
the scalar run's does, and the other runs go on untouched.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from auv_nacfb.core.batch import guidance as batch_guidance
from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.batch.controllers import make_batch_controller
from auv_nacfb.core.batch.disturbance import BatchDisturbance
from auv_nacfb.core.batch.guidance import BatchSideslipLaw, check_path
from auv_nacfb.core.batch.measurement import BatchNavigation
from auv_nacfb.core.batch.plant import plant_step, stack_constants
from auv_nacfb.core.closed_loop import RunResult, run, stop_reason
from auv_nacfb.core.metrics import KpiSettings, compute_kpis
from auv_nacfb.core.runlog import PATH_ERROR_LABELS, ROW_GROUPS, STATE_LABELS, RunLog
from auv_nacfb.core.scenario import Scenario

#: ``progress(fraction)``: told the fraction of a batch's steps done (0..1).
Progress = Callable[[float], None]
#: Steps collected in the per-step block before they are copied into the runs' logs.
BATCH_LOG_BLOCK = 256
#: Steps between two calls of a batch's ``progress`` callback (a few seconds of a large batch).
PROGRESS_STEPS = 1000
#: Fewer runs than this run alone in :func:`simulate` (and a sweep's tasks): numpy's per-call
#: overhead makes the batched loop cost ~500 us per step at N = 1 against the scalar loop's
#: ~45-60; they break even near N = 8 (``python -m auv_nacfb.bench_batch``, "scaling").
MIN_BATCH_RUNS = 16
#: Runs per batch when :func:`simulate` is not told otherwise: about 1.4 GB of logs (20 001
#: steps x 35 values x 8 bytes per run) and within 10 % of the speed of 500 (docs/sweeps.md).
DEFAULT_BATCH_SIZE = 250


def _structure(value: Any) -> Hashable:
    """Return the shape of a configuration value: numbers blanked, booleans and text kept."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return '#'   # any number: a per-run value of the batch
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _structure(v)) for k, v in value.items()))
    if isinstance(value, (list, tuple)):
        return ('[]', len(value), tuple(_structure(v) for v in value))
    return repr(value)


def _structure_key(scenario: Scenario, kind: str) -> tuple:
    """Return what the runs of one batch must share (:func:`batch_key` without the engine)."""
    sim, guidance = scenario.sim, scenario.guidance
    return (kind, sim.dt, sim.n_steps, repr(sorted(scenario.path.to_config().items())),
            scenario.plant.type, scenario.measurement.enabled,
            scenario.measurement.latency_steps if scenario.measurement.enabled else 0,
            scenario.measurement.period_steps if scenario.measurement.enabled else 1,
            guidance.sideslip_compensation,
            guidance.sideslip_filter_time == 0.0, bool(guidance.speed_times),
            _structure(scenario.config.get('controller', {}).get(kind, {})))


#: engine_of's verdict per structure (it depends on structure only, not on numbers).
_ENGINES: dict[tuple, str] = {}


def engine_of(scenario: Scenario, controller_name: str | None = None) -> str:
    """Return 'batched', or 'scalar: <why>' for a scenario the batched engine does not cover."""
    kind = controller_name or scenario.controller_type
    key = _structure_key(scenario, kind)
    verdict = _ENGINES.get(key)
    if verdict is None:
        verdict = _ENGINES[key] = _engine(scenario, kind)
    return verdict


def _engine(scenario: Scenario, kind: str) -> str:
    if scenario.plant.type != 'five_dof':
        return f'scalar: plant.type = {scenario.plant.type} is not batched'
    try:
        check_path(scenario.path)
        law = scenario.sideslip_law(kind)
        if law is not None:
            BatchSideslipLaw([law])
        make_batch_controller([scenario.make_controller(kind)])
    except BatchUnsupported as exc:
        return f'scalar: {exc}'
    return 'batched'


def batches(scenario: Scenario, n_runs: int, controller_name: str | None = None) -> bool:
    """Return whether ``n_runs`` runs of ``scenario``'s structure are stepped as one batch.

    The batched engine covers the structure (:func:`engine_of`) and there are at least
    :data:`MIN_BATCH_RUNS` of them (fewer run faster alone): the rule of :func:`simulate`,
    of a sweep's tasks and of the dry run's estimate.
    """
    return n_runs >= MIN_BATCH_RUNS and engine_of(scenario, controller_name) == 'batched'


def batch_key(scenario: Scenario, controller_name: str | None = None) -> Hashable:
    """Return the batch key: runs with equal keys may share a batch.

    The key is the engine (:func:`engine_of`), the controller, dt, the number of steps, the
    path and the structural options. Numbers anywhere in the controller's section are per-run
    values; its booleans, choices and list lengths are structure. A scalar-engine scenario's
    key says so (its runs are run one by one anyway).
    """
    kind = controller_name or scenario.controller_type
    return (engine_of(scenario, kind), *_structure_key(scenario, kind))


def _column(values: Sequence[float]) -> np.ndarray:
    return np.array(values, dtype=float)


def run_batch(scenarios: Sequence[Scenario], controller_name: str | None = None,
              telemetry: bool = True, progress: Progress | None = None) -> list[RunResult]:
    """Simulate N scenarios of one structure together; return each run's result.

    Each ``RunResult`` is the one ``closed_loop.run(scenarios[i], controller_name)`` returns,
    log and status, to about 1 ulp per transcendental call (module docstring).
    ``telemetry`` False leaves the controller telemetry out of the logs (an (n, 0) group);
    True keeps it (bags). The logs are views of one (N, n, W) array. ``progress(fraction)``
    is called every :data:`PROGRESS_STEPS` steps with the fraction of the steps done.

    Raises
    ------
    BatchUnsupported
        The scenarios differ in structure (:func:`batch_key`) or one is not batched.
    """
    if not scenarios:
        return []
    store, length, status, labels, measured = _run(scenarios, controller_name,
                                                   'telemetry' if telemetry else 'log', progress)
    return [RunResult(_log(store[i], int(length[i]), labels, measured), status[i])
            for i in range(len(scenarios))]


class BatchKpis(NamedTuple):
    """One run of :func:`run_batch_kpis`: how it ended, its KPIs, its positions if kept."""

    status: str
    kpi: dict                       # metrics.compute_kpis of the run
    n: int                          # steps logged
    positions: np.ndarray | None    # (n, 3) m, for the runs asked for


def run_batch_kpis(scenarios: Sequence[Scenario], settings: KpiSettings | None = None,
                   controller_name: str | None = None, positions: Sequence[int] = (),
                   progress: Progress | None = None) -> list[BatchKpis]:
    """Simulate N scenarios together and return each run's KPIs (a sweep without bags).

    The same loop as :func:`run_batch`, logging only what ``metrics.compute_kpis`` reads
    (x..w, s, e, h, theta_e, psi_e, psi_F, the commanded and the applied wrench: 20 values
    per step instead of 35): the memory of a batch (and the first-touch cost of its pages,
    about 2.5 s per GB here, docs/sweeps.md) falls by 43 %. Each run's KPIs come from
    ``compute_kpis`` on a log of those columns (the others NaN, never read), so they are
    the run alone's to the trajectory's agreement. ``positions``: indices of the runs whose
    positions to return too (the accuracy checks).
    """
    if not scenarios:
        return []
    settings = settings or KpiSettings()
    store, length, status, _, _ = _run(scenarios, controller_name, 'kpi', progress)
    n = store.shape[1]
    t = np.arange(n) * scenarios[0].sim.dt   # k * dt, the loop's t_k, float for float
    state = np.full((n, len(STATE_LABELS)), np.nan)
    errors = np.full((n, len(PATH_ERROR_LABELS)), np.nan)
    columns = [PATH_ERROR_LABELS.index(name) for name in KPI_ERRORS]
    keep = set(positions)
    out = []
    for i, sc in enumerate(scenarios):
        m = int(length[i])
        rows = store[i, :m]
        state[:m, :KPI_STATES] = rows[:, :KPI_STATES]
        errors[:m, columns] = rows[:, KPI_STATES:KPI_STATES + len(KPI_ERRORS)]
        c_tau = KPI_STATES + len(KPI_ERRORS)
        log = RunLog(t=t[:m], state=state[:m], path_error=errors[:m],
                     tau_cmd=rows[:, c_tau:c_tau + 3], tau_applied=rows[:, c_tau + 3:c_tau + 6],
                     disturbance=np.empty((m, 0)), telemetry=np.empty((m, 0)),
                     telemetry_labels=(), n=m)
        out.append(BatchKpis(status[i], compute_kpis(log, tuple(sc.vehicle.tau_max), settings),
                             m, rows[:, :3].copy() if i in keep else None))
    return out


#: State components (x .. w) and path errors the KPIs read (metrics.compute_kpis).
KPI_STATES = 8
KPI_ERRORS = ('s', 'e', 'h', 'theta_e', 'psi_e', 'psi_f')


def _run(scenarios: Sequence[Scenario], controller_name: str | None, columns: str,
         progress: Progress | None = None
         ) -> tuple[np.ndarray, np.ndarray, list[str], tuple[str, ...], bool]:
    """Step the batch: (store (N, n, W), steps per run, status, telemetry labels, measured).

    ``columns``: 'telemetry' (a row of closed_loop.run's log with the telemetry), 'log'
    (without it) or 'kpi' (:data:`KPI_STATES`, :data:`KPI_ERRORS`, tau, applied).
    """
    keys = {batch_key(s, controller_name) for s in scenarios}
    if len(keys) > 1:
        raise BatchUnsupported('the scenarios of a batch differ in structure (path, dt, '
                               'duration or controller options); plan them with simulate()')
    engine = next(iter(keys))[0]
    if engine != 'batched':
        raise BatchUnsupported(engine.removeprefix('scalar: '))
    first = scenarios[0]
    n_runs = len(scenarios)
    sim = first.sim
    n, dt, path = sim.n_steps, sim.dt, first.path
    controllers = [s.make_controller(controller_name) for s in scenarios]
    ctrl = make_batch_controller(controllers)
    labels = ctrl.telemetry_labels if columns == 'telemetry' else ()
    full = columns != 'kpi'
    disturbance = BatchDisturbance([s.disturbance for s in scenarios],
                                   [s.sim.seed for s in scenarios], dt, n)
    constants = stack_constants([s.vehicle for s in scenarios])
    hi = [uniform([float(s.vehicle.tau_max[i]) for s in scenarios]) for i in range(3)]
    lo = [-v for v in hi]
    max_abs_pitch = uniform([s.sim.max_abs_pitch for s in scenarios])
    pitch_limits = [s.sim.max_abs_pitch for s in scenarios]
    u_r: Any = uniform([s.guidance.reference_speed for s in scenarios])
    profiles = [s.guidance.step_speeds(dt, n) for s in scenarios]
    speeds = None
    if any(p is not None for p in profiles):   # guidance.speed_profile: u_r(t_k) per run
        speeds = np.array([p if p is not None else [s.guidance.reference_speed] * n
                           for p, s in zip(profiles, scenarios, strict=True)]).T.copy()
    x = np.array([s.sim.initial_state for s in scenarios], dtype=float).T.copy()
    varpi = _column([s.initial_path_parameter() for s in scenarios])
    # the crab compensation (A5), off unless guidance.sideslip_compensation says
    laws = [s.sideslip_law(controller_name) for s in scenarios]
    law = None if laws[0] is None else BatchSideslipLaw(laws)
    # the navigation solution (measurement.enabled; closed_loop.run_measured): guidance and
    # controller see y_k, the plant integrates x_k, the log keeps both
    nav = (BatchNavigation([s.measurement for s in scenarios], dt, n)
           if first.measurement.enabled else None)
    y = x if nav is None else nav.measure(0, x)
    estimate = None if law is None else law.initial_estimate(y)
    # closed_loop.prepare starts the controller on the errors at guidance.reference_speed
    z = ctrl.initial_state(y, batch_guidance.path_errors(
        path, varpi, y, u_r, None if law is None else law.angles(y, estimate)))

    # the logs: one (n, W) array per run, W = t, state, path errors, tau, applied, d, telemetry
    # (or the KPI columns); rows past a run's end are never read (np.empty: no NaN fill)
    width = (1 + sum(len(group) for group in ROW_GROUPS) + len(labels)
             + (len(STATE_LABELS) if nav is not None else 0) if full
             else KPI_STATES + len(KPI_ERRORS) + 6)
    store = np.empty((n_runs, n, width))
    k_err = KPI_STATES
    k_tau = k_err + len(KPI_ERRORS)
    block_len = min(n, BATCH_LOG_BLOCK)
    block = np.empty((block_len, width, n_runs))
    n_err = len(PATH_ERROR_LABELS)
    c_state, c_err = 1, 11
    c_tau = c_err + n_err
    c_app, c_d, c_tel = c_tau + 3, c_tau + 6, c_tau + 11
    c_meas = c_tel + len(labels)
    stopped = np.zeros(n_runs, dtype=bool)
    any_stopped = False
    length = np.full(n_runs, n)
    status = ['ok'] * n_runs
    start = 0     # step of the block's row 0
    d_block = disturbance.block(0, block_len)
    k = 0
    with np.errstate(all='ignore'):   # masked (stopped) lanes may overflow: never read
        for k in range(n):
            j = k - start
            t = k * dt
            if speeds is not None:
                u_r = speeds[k]
            if nav is None:
                err = (batch_guidance.path_errors(path, varpi, x, u_r) if law is None
                       else batch_guidance.path_errors(path, varpi, x, u_r,
                                                       law.angles(x, estimate)))
                z, tau, tele = ctrl.step(z, x, err)
            else:   # run_measured: the controller on y_k, the log on the true x_k
                if k:
                    y = nav.measure(k, x)
                angles = None if law is None else law.angles(y, estimate)
                seen = batch_guidance.path_errors(path, varpi, y, u_r, angles)
                z, tau, tele = ctrl.step(z, y, seen)
                err = batch_guidance.path_errors(path, varpi, x, u_r, angles)
            tau_u, tau_q, tau_r = tau
            applied = (np.minimum(np.maximum(tau_u, lo[0]), hi[0]),
                       np.minimum(np.maximum(tau_q, lo[1]), hi[1]),
                       np.minimum(np.maximum(tau_r, lo[2]), hi[2]))
            d = d_block[j]
            row = block[j]
            if full:
                row[0] = t
                row[c_state:c_err] = x
                for i, value in enumerate(err):
                    row[c_err + i] = value
                row[c_tau], row[c_tau + 1], row[c_tau + 2] = tau
                row[c_app], row[c_app + 1], row[c_app + 2] = applied
                row[c_d:c_tel] = d
                if labels:
                    for i, value in enumerate(tele):
                        row[c_tel + i] = value
                if nav is not None:
                    row[c_meas:c_meas + len(STATE_LABELS)] = y
            else:
                row[:k_err] = x[:KPI_STATES]
                (row[k_err], row[k_err + 1], row[k_err + 2], row[k_err + 3], row[k_err + 4],
                 row[k_err + 5]) = err.s, err.e, err.h, err.theta_e, err.psi_e, err.psi_f
                row[k_tau], row[k_tau + 1], row[k_tau + 2] = tau
                row[k_tau + 3], row[k_tau + 4], row[k_tau + 5] = applied
            if j == block_len - 1 or k == n - 1:
                store[:, start:k + 1] = block[:j + 1].transpose(2, 0, 1)
                start = k + 1
                if k < n - 1:
                    d_block = disturbance.block(start, min(block_len, n - start))
            if k == n - 1:
                break
            if progress is not None and (k + 1) % PROGRESS_STEPS == 0:
                progress((k + 1) / n)
            if law is not None:   # with x_k and err_k held over the step (closed_loop.run)
                estimate = (law.advance(estimate, x, err, dt) if nav is None
                            else law.advance(estimate, y, seen, dt))   # on what it saw
            x_next = plant_step(x, applied, d, constants, dt)
            varpi = batch_guidance.advance_parameter(path, varpi, u_r, dt)
            # closed_loop.run's test: finite sum and pitch inside its limit, else ask
            # stop_reason (the same verdict, the same message)
            bad = ~(np.isfinite(x_next.sum(axis=0)) & (np.abs(x_next[3]) < max_abs_pitch))
            if any_stopped:
                bad &= ~stopped
            if bad.any():
                for i in np.flatnonzero(bad).tolist():
                    reason = stop_reason(x_next[:, i].tolist(), t + dt, pitch_limits[i])
                    if reason is not None:
                        status[i] = reason
                        length[i] = k + 1
                        stopped[i] = any_stopped = True
            if any_stopped:   # frozen at the last logged state: finite, never read again
                x_next[:, stopped] = x[:, stopped]
                if stopped.all():   # the rows not yet copied, then stop
                    if start <= k:
                        store[:, start:k + 1] = block[:k + 1 - start].transpose(2, 0, 1)
                    break
            x = x_next
    return store, length, status, labels, nav is not None


def _log(rows: np.ndarray, n: int, labels: tuple[str, ...], measured: bool = False
         ) -> RunLog:
    """Return the RunLog of one run: views of its first ``n`` rows of the batch store."""
    rows = rows[:n]
    end = 35 + len(labels)
    log = RunLog(t=rows[:, 0], state=rows[:, 1:11], path_error=rows[:, 11:24],
                 tau_cmd=rows[:, 24:27], tau_applied=rows[:, 27:30],
                 disturbance=rows[:, 30:35], telemetry=rows[:, 35:end],
                 telemetry_labels=labels, n=n,
                 measured=rows[:, end:end + len(STATE_LABELS)] if measured else None)
    return log


def simulate(scenarios: Sequence[Scenario], controller_name: str | None = None,
             batch_size: int = DEFAULT_BATCH_SIZE, telemetry: bool = True
             ) -> tuple[list[RunResult], list[str]]:
    """Run every scenario, batching those that share a structure; (results, engine per run).

    The results are in the order of ``scenarios``. Scenarios the batched engine does not
    cover, and groups of fewer than :data:`MIN_BATCH_RUNS`, run one by one on
    ``closed_loop.run``; the engine list says which ran how ('batched' or 'scalar: <why>').
    """
    if batch_size < 1:
        raise ValueError(f'batch_size must be >= 1, got {batch_size}')
    groups: dict[Hashable, list[int]] = {}
    for i, scenario in enumerate(scenarios):
        groups.setdefault(batch_key(scenario, controller_name), []).append(i)
    results: list[RunResult | None] = [None] * len(scenarios)
    engines = [''] * len(scenarios)
    for key, members in groups.items():
        engine = key[0]
        for i in members:
            engines[i] = engine
        if not batches(scenarios[members[0]], len(members), controller_name):
            for i in members:
                results[i] = run(scenarios[i], controller_name)
                engines[i] = (engine if engine != 'batched' else
                              f'scalar: {len(members)} runs, fewer than MIN_BATCH_RUNS')
            continue
        for lo in range(0, len(members), batch_size):
            chunk = members[lo:lo + batch_size]
            for i, result in zip(chunk, run_batch([scenarios[i] for i in chunk],
                                                  controller_name, telemetry), strict=True):
                results[i] = result
    return results, engines


__all__ = ['BATCH_LOG_BLOCK', 'DEFAULT_BATCH_SIZE', 'MIN_BATCH_RUNS', 'PROGRESS_STEPS',
           'BatchKpis', 'Progress', 'batch_key', 'batches', 'engine_of', 'run_batch',
           'run_batch_kpis', 'simulate']
