"""Monte Carlo and grid studies on Dask: ``auv-nacfb sweep SWEEP.yaml`` (docs/sweeps.md).

A sweep file (see ``config/sweeps/paper_comparison.yaml``)::

    sweep:
      name: paper_comparison
      config: []            # parameter files applied over the defaults (relative to this file)
      set: []               # KEY=VALUE overrides applied to every run
      controllers: [nacfb, smc, backstepping]
      seeds: [0, 1, 2]      # or {first: 0, count: 10}
      grid:                 # optional cartesian product, parameter -> list of values
        controller.nominal_inertia_scale: [0.7, 1.0, 1.3]
      bags: true            # one bag per run (false: metrics only)
      batch_size: 250       # optional: at most this many runs per task (--batch-size)

Every run is reproducible from the file alone: its configuration is the defaults, the
sweep's files and overrides, the grid point, the controller and the seed. The runs are
grouped into TASKS (up to ``batch_size`` runs of equal :func:`batch_key`), one Dask future
each, on a ``distributed.LocalCluster`` of ``--jobs`` processes or on the cluster of
``--scheduler ADDRESS``. Output in ``--out``:

* ``sweep.json``: the manifest, written first (the definition's hash over the normalised
  sweep file and every run's resolved configuration, the run count, the package version);
* ``results.csv``: one row per run (run_id, run_hash, controller, seed, grid values,
  status, every KPI; floats written with ``repr``), appended (flushed and fsync'ed) as each
  task finishes, rewritten in the sweep's run order at the end; no wall-clock column, so
  two sweeps of one definition give identical tables;
* ``results.parquet``: the same table (pyarrow), written at the end and on an interrupt;
* ``tasks.csv``: where and how long each task ran (worker address, wall s, attempt);
* ``summary.md`` / ``summary.csv`` and figures; with ``bags``: ``runs/<id>/{bag/,
  metrics.json}`` (or under ``--bags-dir``, on each worker's disk).

``--resume`` keeps the rows of an interrupted sweep whose run_id and run_hash match and
that parse, and runs the others.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import os
import shutil
import signal
import sys
import threading
import time
from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from auv_nacfb import __version__, sweep_report
from auv_nacfb.bag.files import describe_os_error
from auv_nacfb.core import closed_loop
from auv_nacfb.core import validate as cv
from auv_nacfb.core.batch import loop as batch_loop
from auv_nacfb.core.controllers import CONTROLLER_TYPES
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.metrics import KpiSettings, compute_kpis, kpi_settings_from_config
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.sweep_report import summarise, summary_markdown

#: The KPI columns of the results table, in order (what :func:`_flat_kpis` returns; the
#: summary's sweep_report.SUMMARY_KPIS).
KPI_COLUMNS = ('convergence_time_s', 'rms_s_m', 'rms_e_m', 'rms_h_m', 'rms_theta_e_deg',
               'rms_psi_e_deg', 'rms_course_error_deg', 'max_abs_e_m', 'max_abs_h_m',
               'energy_tau_u_N2s', 'saturated_fraction_after_30s')
#: The most runs per task when neither ``--batch-size`` nor the sweep's ``batch_size`` says
#: (then tasks are also made small enough to give each worker TASKS_PER_WORKER of them).
#: 500 runs of 20 001 steps: 0.8 GB of KPI logs per worker, and the batched engine at 3.4 us
#: per run-step against 4.8 at 250 (docs/sweeps.md, "The batched engine").
DEFAULT_BATCH_SIZE = 500
#: The most runs per task of a sweep with bags: a batch with bags keeps every run's whole log
#: and telemetry (64 values a step for NACFB: 100 runs of 20 001 steps are 1 GB) until the
#: bags are written, and writing a bag (27 us a step) costs more than the loop anyway.
BAG_BATCH_SIZE = 100
#: Tasks per worker the automatic batch size aims at: one, the largest batch (fastest);
#: the progress bar hears from running tasks (PROGRESS_TOPIC), so it moves meanwhile.
TASKS_PER_WORKER = 1
#: Dask event topic on which a task's worker tells how far the task has got.
PROGRESS_TOPIC = 'auv-nacfb-sweep-progress'
#: Seconds to wait for a scheduler given with ``--scheduler`` before giving up.
DEFAULT_CONNECT_TIMEOUT_S = 10.0
#: Seconds a connection to a scheduler or worker may take once the sweep runs (Dask's
#: default is 30): a killed worker's finished results are looked for that long (connection
#: refused is retried until then) before the scheduler computes them again elsewhere.
PEER_CONNECT_TIMEOUT_S = 5.0
#: Seconds between two looks at the cluster's workers while tasks run (a worker leaving, the
#: progress of running tasks); the client sleeps WAIT_S between checks for finished tasks.
#: Every look is two scheduler round trips, on the cores the workers need.
POLL_S = 1.0
WAIT_S = 0.05
#: The Dask settings of the LocalCluster's workers: Dask's statistical profiler samples the
#: worker thread's stack every 10 ms, which cost the 1000-run Monte Carlo's tasks 50 s
#: instead of 42 (docs/sweeps.md tells remote workers the same).
WORKER_CONFIG = {'distributed.worker.profile.enabled': False}
#: Exit code of an interrupted sweep (128 + SIGINT, what a shell reports for Ctrl-C).
EXIT_INTERRUPTED = 128 + signal.SIGINT
RESULTS_CSV = 'results.csv'
RESULTS_PARQUET = 'results.parquet'
TASKS_CSV = 'tasks.csv'
MANIFEST = 'sweep.json'
TASK_COLUMNS = ('session', 'task', 'runs', 'worker', 'wall_s', 'attempt')


class SweepError(Exception):
    """A sweep cannot start or go on; the message is the one line ``auv-nacfb`` prints."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id, controller, seed, grid point and full override list."""

    run_id: str
    controller: str
    seed: int
    point: tuple[tuple[str, object], ...]
    config_files: tuple[str, ...]
    overrides: tuple[str, ...]


@dataclass(frozen=True)
class Run:
    """A run with its resolved configuration and ``run_hash`` (what a worker needs)."""

    spec: RunSpec
    config: dict
    run_hash: str


@dataclass
class Sweep:
    """An expanded sweep: every run resolved, the definition hashed."""

    path: Path
    name: str
    runs: list[Run]
    bags: bool
    batch_size: int | None     # None: automatic (auto_batch_size)
    grid_keys: list[str]
    definition_sha256: str

    @property
    def columns(self) -> list[str]:
        """The results table's columns."""
        return ['run_id', 'run_hash', 'controller', 'seed', *self.grid_keys, 'status',
                *KPI_COLUMNS]


# --- the engine seam: the lead replaces these bodies by the batched engine -----------------

def simulate_batch(scenarios: list[Scenario]) -> list[closed_loop.RunResult]:
    """Simulate every scenario of one task (scenarios of equal :func:`batch_key`), full logs.

    The batched engine (core/batch/loop.py) steps the task's runs together where it covers
    their structure, ``closed_loop.run`` runs the others one by one.
    """
    return batch_loop.simulate(scenarios, batch_size=max(1, len(scenarios)))[0]


def simulate_kpis(scenarios: list[Scenario], settings: KpiSettings,
                  progress: batch_loop.Progress | None = None) -> list[tuple[str, dict]]:
    """Return (status, KPIs) of every scenario of one task: the sweep without bags.

    Batched: ``run_batch_kpis`` (no full logs kept); otherwise (and for tasks of fewer than
    ``MIN_BATCH_RUNS`` runs, faster alone) each run alone and ``compute_kpis`` of its log.
    ``progress(fraction)``: the fraction of the task done, now and then.
    """
    if batch_loop.batches(scenarios[0], len(scenarios)):
        return [(r.status, r.kpi) for r in batch_loop.run_batch_kpis(scenarios, settings,
                                                                     progress=progress)]
    out = []
    for i, scenario in enumerate(scenarios):
        result = closed_loop.run(scenario)
        out.append((result.status, compute_kpis(result.log, tuple(scenario.vehicle.tau_max),
                                                settings)))
        if progress is not None and i + 1 < len(scenarios):
            progress((i + 1) / len(scenarios))
    return out


def batch_key(scenario: Scenario) -> Hashable:
    """Return what runs must share to be simulated together (one task).

    ``core.batch.loop.batch_key`` (path, dt, steps, the controller's structure, the engine)
    and the KPI settings (the ``metrics`` section), which a task computes once.
    """
    return (batch_loop.batch_key(scenario),
            repr(sorted(scenario.config.get('metrics', {}).items())))


def engine_of(scenario: Scenario) -> str:
    """Name the engine :func:`simulate_batch` uses for ``scenario``: 'batched' or 'scalar'."""
    return 'batched' if batch_loop.engine_of(scenario) == 'batched' else 'scalar'


def group_label(scenario: Scenario) -> str:
    """Describe a task group in a line: controller, path, steps and engine (why scalar)."""
    return (f'{scenario.controller_type} on the {scenario.path.kind} path, '
            f'{scenario.sim.n_steps} steps: engine {batch_loop.engine_of(scenario)}')


# --- the sweep file ----------------------------------------------------------------------------

def _seeds(sec: Mapping) -> list[int]:
    seeds = sec.get('seeds', [0])
    if isinstance(seeds, Mapping):
        first = cv.integer(seeds, 'first', 'sweep.seeds')
        count = cv.integer(seeds, 'count', 'sweep.seeds', low=1, high=100000)
        return list(range(first, first + count))
    if not isinstance(seeds, list) or not seeds:
        raise ConfigError('sweep.seeds', seeds, 'must be a non-empty list of integers or '
                          '{first, count}')
    return [cv.integer({f'seeds[{i}]': s}, f'seeds[{i}]', 'sweep') for i, s in enumerate(seeds)]


def _read_section(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError('sweep', str(path), 'file not found')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError('sweep', str(path), f'is not valid YAML ({exc})') from exc
    return dict(cv.section(doc or {}, 'sweep'))


def load_sweep(path: str | Path) -> tuple[str, list[RunSpec], bool]:
    """Read and validate a sweep file: (name, runs, write_bags)."""
    path = Path(path)
    sec = _read_section(path)
    name = str(sec.get('name', path.stem))
    files = sec.get('config', []) or []
    if not isinstance(files, list):
        raise ConfigError('sweep.config', files, 'must be a list of parameter files')
    files = tuple(str((path.parent / f).resolve()) for f in files)
    base = sec.get('set', []) or []
    if not isinstance(base, list) or not all(isinstance(s, str) for s in base):
        raise ConfigError('sweep.set', base, 'must be a list of "KEY=VALUE" strings')
    controllers = sec.get('controllers', ['nacfb'])
    for i, c in enumerate(controllers if isinstance(controllers, list) else [controllers]):
        if c not in CONTROLLER_TYPES:
            raise ConfigError(f'sweep.controllers[{i}]', c,
                              'must be one of ' + ', '.join(CONTROLLER_TYPES))
    if not isinstance(controllers, list) or not controllers:
        raise ConfigError('sweep.controllers', controllers, 'must be a non-empty list')
    grid = sec.get('grid', {}) or {}
    if not isinstance(grid, Mapping):
        raise ConfigError('sweep.grid', grid, 'must map parameter names to non-empty lists')
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f'sweep.grid.{key}', values,
                              'must be a non-empty list of values (an empty list gives zero '
                              'runs)')
    bags = sec.get('bags', True)
    if not isinstance(bags, bool):
        raise ConfigError('sweep.bags', bags, 'must be true or false')
    keys = sorted(grid)
    runs = []
    for values in itertools.product(*(grid[k] for k in keys)):
        point = tuple(zip(keys, values, strict=True))
        label = '_'.join(f'{k.rsplit(".", 1)[-1]}={v}' for k, v in point)
        for controller in controllers:
            for seed in _seeds(sec):
                run_id = '_'.join(filter(None, (controller, label, f'seed{seed}')))
                overrides = (*base, *(f'{k}={json.dumps(v)}' for k, v in point),
                             f'controller.type={controller}', f'sim.seed={seed}')
                runs.append(RunSpec(run_id, controller, seed, point, files, overrides))
    if not runs:
        raise ConfigError('sweep', str(path), 'has zero runs')
    ids = [r.run_id for r in runs]
    if len(set(ids)) != len(ids):
        twice = next(i for i in ids if ids.count(i) > 1)
        raise ConfigError('sweep', str(path), f'gives two runs the id {twice!r} (repeated '
                          'seeds or grid values?)')
    return name, runs, bags


def run_hash(config: Mapping, controller: str, seed: int) -> str:
    """Return the SHA-256 of a run's resolved configuration, controller and seed."""
    from auv_nacfb.config import config_sha256
    return config_sha256({'config': config, 'controller': controller, 'seed': seed})


def expand_sweep(path: str | Path, batch_size: int | None = None) -> Sweep:
    """Read a sweep file and resolve every run's configuration.

    ``resolve_config`` (about 18 ms) runs once per (grid point, controller); each seed's
    configuration is a deep copy with ``sim.seed`` set, equal to resolving the run's own
    override list (test_sweep_store checks it). Every group's configuration is validated
    into a Scenario here, before anything is written.
    """
    from auv_nacfb.config import config_sha256, resolve_config
    path = Path(path)
    name, specs, bags = load_sweep(path)
    sec = _read_section(path)
    if batch_size is None:
        batch_size = sec.get('batch_size')
    if batch_size is not None and (isinstance(batch_size, bool)
                                   or not isinstance(batch_size, int) or batch_size < 1):
        raise ConfigError('sweep.batch_size', batch_size, 'must be a positive integer')
    resolved: dict[tuple, dict] = {}
    runs = []
    for spec in specs:
        group = (spec.config_files, spec.overrides[:-1])   # all but 'sim.seed=N'
        if group not in resolved:
            config = resolve_config(spec.config_files, spec.overrides[:-1])
            Scenario.from_config(config)
            resolved[group] = config
        config = copy.deepcopy(resolved[group])
        config['sim']['seed'] = spec.seed
        runs.append(Run(spec, config, run_hash(config, spec.controller, spec.seed)))
    sec.pop('batch_size', None)    # how runs are grouped does not change a result
    definition = config_sha256({'sweep': sec,
                                'runs': [[r.spec.run_id, r.run_hash] for r in runs]})
    grid_keys = sorted({k for r in runs for k, _ in r.spec.point})
    return Sweep(path, name, runs, bags, batch_size, grid_keys, definition)


# --- a task: what a worker runs ----------------------------------------------------------------

def auto_batch_size(n_runs: int, workers: int, bags: bool = False) -> int:
    """Return the runs per task for ``n_runs`` on ``workers`` when the sweep does not say.

    At most DEFAULT_BATCH_SIZE (BAG_BATCH_SIZE with bags), and small enough for
    TASKS_PER_WORKER tasks per worker. A run's result does not depend on its batch
    (docs/sweeps.md), so this is speed and memory only.
    """
    most = BAG_BATCH_SIZE if bags else DEFAULT_BATCH_SIZE
    return max(1, min(most, -(-n_runs // (TASKS_PER_WORKER * max(workers, 1)))))


def plan_tasks(runs: Sequence[Run], batch_size: int, bags_dir: str | None) -> list[dict]:
    """Group runs of equal :func:`batch_key` into tasks of at most ``batch_size`` runs.

    A key's runs are split into the fewest tasks of near-equal sizes (10 runs, at most 8:
    two tasks of 5, not 8 and 2), in run order.

    A task is plain data (resolved configurations, no file paths to read): a worker on
    another machine has none of the client's files.
    """
    groups: dict[Hashable, list[Run]] = {}
    for run in runs:
        groups.setdefault(batch_key(Scenario.from_config(run.config)), []).append(run)
    tasks = []
    for members in groups.values():
        count = -(-len(members) // batch_size)         # tasks of this key, near-equal sizes
        bounds = [len(members) * i // count for i in range(count + 1)]
        for start, stop in itertools.pairwise(bounds):
            tasks.append({'task': len(tasks), 'bags_dir': bags_dir, 'version': __version__,
                          'runs': [{'run_id': r.spec.run_id, 'controller': r.spec.controller,
                                    'seed': r.spec.seed, 'point': list(r.spec.point),
                                    'config': r.config, 'run_hash': r.run_hash}
                                   for r in members[start:stop]]})
    return tasks


def _flat_kpis(kpi: Mapping) -> dict[str, float | None]:
    rms, mx = kpi['rms'], kpi['max_abs']
    return {
        'convergence_time_s': kpi['convergence_time_s'],
        'rms_s_m': rms['s'], 'rms_e_m': rms['e'], 'rms_h_m': rms['h'],
        'rms_theta_e_deg': math.degrees(rms['theta_e']),
        'rms_psi_e_deg': math.degrees(rms['psi_e']),
        'rms_course_error_deg': math.degrees(kpi['course_error_rms_rad']),
        'max_abs_e_m': mx['e'], 'max_abs_h_m': mx['h'],
        'energy_tau_u_N2s': kpi['control_energy']['tau_u'],
        'saturated_fraction_after_30s': max(kpi['saturated_fraction_after_30s'].values()),
    }


def execute_task(task: Mapping, progress: batch_loop.Progress | None = None) -> list[dict]:
    """Run one task (on a worker): simulate its runs together, return one row per run.

    ``progress(fraction)`` hears how far a task without bags has got (the client's ETA).

    The metrics are those of ``auv-nacfb sim``: ``metrics_document`` of each run's log.
    With ``task['bags_dir']`` each run writes ``<bags_dir>/<run_id>/{bag/, metrics.json}``
    on the worker's disk.
    """
    from auv_nacfb.config import config_sha256
    from auv_nacfb.experiment import metrics_document
    from auv_nacfb.provenance import git_revision
    from auv_nacfb.provenance import run_metadata as full_metadata
    members = task['runs']
    scenarios = [Scenario.from_config(m['config']) for m in members]
    if not task.get('bags_dir'):   # KPIs only: the batched engine keeps no full logs
        settings = kpi_settings_from_config(members[0]['config'])
        rows = []
        for member, (status, kpi) in zip(members, simulate_kpis(scenarios, settings, progress),
                                         strict=True):
            kpis = {k: None if v is None else float(v) for k, v in _flat_kpis(kpi).items()}
            rows.append({'run_id': member['run_id'], 'run_hash': member['run_hash'],
                         'controller': member['controller'], 'seed': member['seed'],
                         **dict(member['point']), 'status': status, **kpis})
        return rows
    results = simulate_batch(scenarios)
    revision = git_revision()
    rows = []
    for member, scenario, result in zip(members, scenarios, results, strict=True):
        metadata = {'package_version': __version__, 'git_revision': revision,
                    'controller': member['controller'], 'seed': scenario.sim.seed,
                    'dt_s': scenario.sim.dt, 'config_sha256': config_sha256(member['config']),
                    'status': result.status}
        metrics = metrics_document(result.log, metadata, scenario.vehicle.tau_max,
                                   kpi_settings_from_config(member['config']))
        if task.get('bags_dir'):
            from auv_nacfb.bag.writer import write_run_bag
            run_dir = Path(task['bags_dir']) / member['run_id']
            run_dir.mkdir(parents=True, exist_ok=True)
            meta = full_metadata(scenario, member['controller'], result.status,
                                 source='auv-nacfb sweep')
            write_run_bag(run_dir / 'bag', result.log, scenario.desired_path_points(), meta)
            metrics['grid_point'] = dict(member['point'])
            (run_dir / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
        kpis = {k: None if v is None else float(v)
                for k, v in _flat_kpis(metrics['kpi']).items()}
        rows.append({'run_id': member['run_id'], 'run_hash': member['run_hash'],
                     'controller': member['controller'], 'seed': member['seed'],
                     **dict(member['point']), 'status': result.status, **kpis})
    return rows


def execute(spec: RunSpec, out: str, write_bag: bool) -> dict:
    """Run one sweep member here (no cluster): its row, its bag in ``out/runs`` if asked."""
    from auv_nacfb.config import resolve_config
    config = resolve_config(spec.config_files, spec.overrides)
    run = Run(spec, config, run_hash(config, spec.controller, spec.seed))
    task, = plan_tasks([run], 1, str(Path(out) / 'runs') if write_bag else None)
    row, = execute_task(task)
    return row


#: Bytes of freed heap glibc may keep before returning it to the OS (M_TRIM_THRESHOLD) in a
#: worker process. A Dask nanny starts its worker with MALLOC_TRIM_THRESHOLD_=65536
#: (distributed.nanny.pre-spawn-environ), which makes every step's temporaries page-fault
#: again: the 1000-run Monte Carlo's tasks took 44.5 s instead of 38 s with it
#: (``MALLOC_TRIM_THRESHOLD_=65536 python -m auv_nacfb.bench_batch``). 256 MiB.
WORKER_TRIM_THRESHOLD = 256 * 2 ** 20
#: mallopt's parameter number of M_TRIM_THRESHOLD (glibc malloc.h).
_M_TRIM_THRESHOLD = -1
_trim_set = False


def keep_freed_memory() -> bool:
    """Set this process's glibc trim threshold to :data:`WORKER_TRIM_THRESHOLD`, once.

    Returns whether it is set (False where the C library is not glibc: nothing changes).
    """
    global _trim_set
    if not _trim_set:
        import ctypes
        import ctypes.util
        try:
            libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6')
            _trim_set = bool(libc.mallopt(_M_TRIM_THRESHOLD, WORKER_TRIM_THRESHOLD))
        except (OSError, AttributeError):
            _trim_set = False
    return _trim_set


def run_task_on_worker(task: Mapping) -> dict:
    """Run :func:`execute_task` and say where and how long (the Dask future's function)."""
    keep_freed_memory()
    t0 = time.perf_counter()
    try:
        from distributed import get_worker
        here = get_worker()
        worker = here.address
    except (ImportError, ValueError):
        here, worker = None, 'local'

    def progress(fraction: float) -> None:   # the client's ETA (_gather subscribes)
        if here is not None:
            here.log_event(PROGRESS_TOPIC, {'key': task.get('key'), 'fraction': fraction})
    rows = execute_task(task, progress)
    return {'task': task['task'], 'rows': rows, 'worker': worker,
            'wall_s': time.perf_counter() - t0}


def _worker_version() -> str:
    from auv_nacfb import __version__ as version
    return version


# --- the results table -------------------------------------------------------------------------

def format_cell(value: object) -> str:
    """Write one cell: floats with ``repr`` (exact round trip), None empty, str as is."""
    if value is None:
        return ''
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, str):
        return value
    return json.dumps(value)


def _csv_line(cells: Sequence[str]) -> str:
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator='\n').writerow(cells)
    return buffer.getvalue()


def _parse_float(text: str) -> float | None:
    return None if text == '' else float(text)


def _fsync_write(path: Path, text: str, mode: str) -> None:
    with path.open(mode, newline='') as f:
        f.write(text)
        f.flush()
        os.fsync(f.fileno())


class ResultsTable:
    """The results table of one sweep: ``results.csv`` appended per task, Parquet at the end.

    Rows are kept by run_id; the CSV is written in completion order while the sweep runs
    and rewritten in the sweep's run order by :meth:`finish` (and Parquet beside it).
    """

    def __init__(self, out: Path, sweep: Sweep, stream=sys.stdout) -> None:
        self.out = out
        self.path = out / RESULTS_CSV
        self.columns = sweep.columns
        self.order = {r.spec.run_id: i for i, r in enumerate(sweep.runs)}
        self.runs = {r.spec.run_id: r for r in sweep.runs}
        self.rows: dict[str, dict] = {}
        self.cells: dict[str, list[str]] = {}
        self.stream = stream

    def create(self) -> None:
        """Start an empty table (the header line)."""
        _fsync_write(self.path, _csv_line(self.columns), 'w')

    def append(self, rows: Sequence[Mapping]) -> list[dict]:
        """Add the rows of one finished task; return those that were new.

        A run_id delivered twice is refused: the same cells again are logged and ignored,
        different cells raise SweepError and the table keeps the first. The new rows are
        written in one write, flushed and fsync'ed, so a crash leaves at most one cut line
        (dropped by :meth:`load`).
        """
        new, lines = [], []
        for row in rows:
            run_id = row['run_id']
            if run_id not in self.order:
                raise SweepError(f'a result for run {run_id!r}, which is not in this sweep')
            cells = [format_cell(row.get(c)) for c in self.columns]
            if run_id in self.cells or any(run_id == r['run_id'] for r in new):
                first = self.cells.get(run_id) or next(
                    [format_cell(r.get(c)) for c in self.columns] for r in new
                    if r['run_id'] == run_id)
                if first == cells:
                    print(f'run {run_id} delivered twice with the same result: the second '
                          'ignored', file=self.stream)
                    continue
                raise SweepError(f'run {run_id} delivered twice with different results '
                                 f'(run_hash {cells[1][:12]}): the table keeps the first')
            new.append(dict(row))
            lines.append(_csv_line(cells))
        if lines:
            self._write(''.join(lines))
        for row in new:
            self.rows[row['run_id']] = row
            self.cells[row['run_id']] = [format_cell(row.get(c)) for c in self.columns]
        return new

    def _write(self, text: str) -> None:
        _fsync_write(self.path, text, 'a')

    def load(self) -> tuple[int, int]:
        """Read an interrupted sweep's table: keep the rows that match and parse.

        A row is kept when its run_id is a run of this sweep, its run_hash is that run's,
        its identifying cells are the run's and every KPI parses; a last line without its
        newline (cut mid-write) is dropped. Returns (kept, dropped); the file is then
        rewritten with the kept rows only.
        """
        text = self.path.read_text() if self.path.is_file() else ''
        lines = text.split('\n')
        cut = lines.pop() != ''          # the text after the last newline: a cut row
        dropped = int(cut)
        if not lines or next(csv.reader([lines[0]]), None) != self.columns:
            dropped += max(len(lines) - 1, 0)
            lines = []
        for line in lines[1:]:
            row = self._parse(line)
            if row is None or row['run_id'] in self.rows:
                dropped += 1
                continue
            self.rows[row['run_id']] = row
            self.cells[row['run_id']] = [format_cell(row.get(c)) for c in self.columns]
        self._rewrite()
        return len(self.rows), dropped

    def _parse(self, line: str) -> dict | None:
        try:
            cells = next(csv.reader([line]))
        except (csv.Error, StopIteration):
            return None
        if len(cells) != len(self.columns):
            return None
        values = dict(zip(self.columns, cells, strict=True))
        run = self.runs.get(values['run_id'])
        if run is None or values['run_hash'] != run.run_hash or not values['status']:
            return None
        spec = run.spec
        row = {'run_id': spec.run_id, 'run_hash': run.run_hash,
               'controller': spec.controller, 'seed': spec.seed, **dict(spec.point),
               'status': values['status']}
        if any(format_cell(row[c]) != values[c] for c in self.columns[:4 + len(spec.point)]):
            return None
        try:
            row.update({k: _parse_float(values[k]) for k in KPI_COLUMNS})
        except ValueError:
            return None
        return row

    def sorted_rows(self) -> list[dict]:
        """Return the rows in the sweep's run order."""
        return sorted(self.rows.values(), key=lambda r: self.order[r['run_id']])

    def _rewrite(self) -> None:
        """Replace results.csv by the rows in run order (a temporary file renamed)."""
        tmp = self.path.with_name(f'.{self.path.name}.tmp')
        body = ''.join(_csv_line(self.cells[r['run_id']]) for r in self.sorted_rows())
        _fsync_write(tmp, _csv_line(self.columns) + body, 'w')
        os.replace(tmp, self.path)

    def finish(self) -> None:
        """Write results.csv in run order and results.parquet beside it."""
        self._rewrite()
        write_parquet(self.out / RESULTS_PARQUET, self.columns, self.sorted_rows())


def write_parquet(path: Path, columns: Sequence[str], rows: Sequence[Mapping]) -> None:
    """Write ``rows`` as a Parquet table (pyarrow; KPI columns float64, nulls for None)."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    arrays = []
    for name in columns:
        values = [row.get(name) for row in rows]
        if name in KPI_COLUMNS:
            arrays.append(pa.array(values, type=pa.float64()))
        elif name == 'seed':
            arrays.append(pa.array(values, type=pa.int64()))
        else:
            try:
                arrays.append(pa.array(values))
            except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed grid values: as text
                arrays.append(pa.array([format_cell(v) for v in values], type=pa.string()))
    table = pa.Table.from_arrays(arrays, names=list(columns))
    tmp = path.with_name(f'.{path.name}.tmp')
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def read_manifest(out: Path) -> dict | None:
    """Return ``OUT/sweep.json`` as a dict, None if absent; SweepError if unreadable."""
    path = out / MANIFEST
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SweepError(f'{path} is not a sweep manifest ({exc}); choose another --out') \
            from exc


def write_manifest(out: Path, sweep: Sweep) -> None:
    """Write ``OUT/sweep.json``: the definition hash, run count and package version."""
    doc = {'name': sweep.name, 'definition_sha256': sweep.definition_sha256,
           'runs': len(sweep.runs), 'package_version': __version__,
           'sweep_file': str(sweep.path.resolve()), 'grid_keys': sweep.grid_keys,
           'run_hashes': {r.spec.run_id: r.run_hash for r in sweep.runs}}
    tmp = out / f'.{MANIFEST}.tmp'
    _fsync_write(tmp, json.dumps(doc, indent=1) + '\n', 'w')
    os.replace(tmp, out / MANIFEST)


def check_out(out: Path, sweep: Sweep, resume: bool) -> None:
    """Refuse an OUT that holds another sweep, or this one's results without --resume."""
    manifest = read_manifest(out)
    if manifest is not None and manifest.get('definition_sha256') != sweep.definition_sha256:
        raise SweepError(f'{out} holds the results of a different sweep definition '
                         f"({str(manifest.get('definition_sha256'))[:12]}, this one "
                         f'{sweep.definition_sha256[:12]}); choose another --out')
    holds = manifest is not None or (out / RESULTS_CSV).exists() or (out / 'runs.csv').exists()
    if holds and not resume:
        raise SweepError(f'{out} already holds a sweep; resume it with --resume or choose '
                         'another --out')
    if resume and manifest is None and holds:
        raise SweepError(f'{out} holds results without a {MANIFEST}: cannot tell which '
                         'sweep they belong to; choose another --out')


def write_csv(path: Path, rows: Sequence[Mapping]) -> None:
    """Write ``rows`` (mappings) as CSV, the columns in the order they first appear."""
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with path.open('w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


# --- running a sweep ---------------------------------------------------------------------------

@dataclass
class SweepOutcome:
    """What :func:`run_sweep` did: the table's rows in run order, what it ran and skipped."""

    out: Path
    rows: list[dict]
    table: list[dict]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    interrupted: bool = False
    tasks: list[dict] = field(default_factory=list)


def _connect(scheduler: str | None, jobs: int,
             timeout: float) -> tuple[object, Callable[[], None]]:
    """Return a Dask client and the function that closes it (and its LocalCluster)."""
    from distributed import Client, LocalCluster
    if scheduler is None:
        import dask
        with dask.config.set(WORKER_CONFIG):
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   dashboard_address=None)
        client = Client(cluster)

        def close() -> None:
            client.close()
            cluster.close()
        return client, close
    try:
        if Path(scheduler).is_file():
            client = Client(scheduler_file=scheduler, timeout=timeout)
        else:
            client = Client(scheduler, timeout=timeout)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f'cannot reach the Dask scheduler {scheduler} within {timeout:g} s '
                         f'({type(exc).__name__}); start it (docs/sweeps.md) or check the '
                         'address') from None
    return client, client.close


def _count_workers(client, timeout: float) -> int:
    """Return the cluster's worker count, waiting up to ``timeout`` s for a first one."""
    workers = len(client.scheduler_info(n_workers=-1)['workers'])
    if workers == 0:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise SweepError(f'the Dask scheduler has no worker after {timeout:g} s; start '
                             '`dask worker` on the machines (docs/sweeps.md)') from None
        workers = len(client.scheduler_info(n_workers=-1)['workers'])
    return workers


def check_worker_versions(client) -> None:
    """Refuse workers that run another auv_nacfb version than this client."""
    for address, version in sorted(client.run(_worker_version).items()):
        if version != __version__:
            raise SweepError(f'worker {address} runs auv_nacfb {version}, this client '
                             f'{__version__}: install the same version on every machine '
                             '(docs/sweeps.md)')


def _ids(ids: Sequence[str], shown: int = 10) -> str:
    more = f' ... (+{len(ids) - shown})' if len(ids) > shown else ''
    return ', '.join(ids[:shown]) + more


def _existing_parent(path: Path) -> Path:
    path = path.resolve()
    while not path.exists():
        path = path.parent
    return path


def _next_session(out: Path) -> int:
    path = out / TASKS_CSV
    if not path.is_file():
        return 1
    with path.open(newline='') as f:
        sessions = [int(r['session']) for r in csv.DictReader(f)
                    if r.get('session', '').isdigit()]
    return max(sessions, default=0) + 1


def _makespan(tasks: Sequence[Mapping], bags: bool, workers: int) -> float:
    """Estimate the wall seconds of ``tasks`` on ``workers``: each task's cost, largest first.

    A task's cost is ``sweep_report.estimate`` of its runs on its engine (batched only from
    ``MIN_BATCH_RUNS`` runs, as :func:`simulate_kpis` decides), without the start-up; each
    goes to the least loaded worker.
    """
    startup = sweep_report.SWEEP_STARTUP_S
    costs = []
    for task in tasks:
        scenario = Scenario.from_config(task['runs'][0]['config'])
        n = len(task['runs'])
        engine = 'batched' if batch_loop.batches(scenario, n) else 'scalar'
        costs.append(sweep_report.estimate(n, scenario.sim.n_steps, bags, 1, engine,
                                           n).seconds - startup)
    loads = [0.0] * max(1, workers)
    for cost in sorted(costs, reverse=True):
        loads[loads.index(min(loads))] += cost
    return max(loads) + startup


def dry_run(sweep: Sweep, jobs: int, stream=sys.stdout) -> None:
    """Print the run count, tasks, the engine of each group and the estimate; write nothing."""
    size = sweep.batch_size or auto_batch_size(len(sweep.runs), jobs, sweep.bags)
    tasks = plan_tasks(sweep.runs, size, None)
    groups: dict[Hashable, list] = {}
    for run in sweep.runs:
        scenario = Scenario.from_config(run.config)
        groups.setdefault(batch_key(scenario), [engine_of(scenario), 0, group_label(scenario)]
                          )[1] += 1
    engines: dict[str, int] = {}
    for engine, count, _ in groups.values():
        engines[engine] = engines.get(engine, 0) + count
    n_steps = max(Scenario.from_config(r.config).sim.n_steps for r in sweep.runs)
    disk = sweep_report.estimate(len(sweep.runs), n_steps, sweep.bags, jobs,
                                 max(engines, key=engines.get)).disk_bytes
    est = sweep_report.Estimate(_makespan(tasks, sweep.bags, jobs), disk)
    print(f'sweep {sweep.name}: {len(sweep.runs)} runs in {len(tasks)} task(s) of at most '
          f'{size} runs, definition {sweep.definition_sha256[:12]}', file=stream)
    for _, count, label in groups.values():
        print(f'  {count} runs: {label}', file=stream)
    for engine, count in engines.items():
        print(f'  engine {engine}: {count} runs', file=stream)
    print(f'  estimated {est.describe()} on {jobs} worker(s) '
          f'(bags {"on" if sweep.bags else "off"})', file=stream)
    print('dry run: nothing written', file=stream)


def run_sweep(path: str | Path, out: str | Path | None = None, jobs: int | None = None,
              stream=None, *, scheduler: str | None = None,
              batch_size: int | None = None, resume: bool = False, dry: bool = False,
              bags_dir: str | Path | None = None,
              timeout: float = DEFAULT_CONNECT_TIMEOUT_S, client=None,
              on_task: Callable[[dict], None] | None = None,
              progress_stream=None) -> SweepOutcome:
    """Run a sweep on Dask; write the manifest, the results table, tasks.csv and summary.

    Parameters
    ----------
    path : str or Path
        The sweep file.
    out : str or Path, optional
        Output directory (default ``runs/sweeps/<name>``).
    jobs : int, optional
        Worker processes of the LocalCluster (default: every core); ignored with
        ``scheduler`` or ``client``.
    scheduler : str, optional
        ``tcp://host:port`` or a scheduler file of a running Dask scheduler.
    batch_size : int, optional
        Runs per task (default the sweep's ``batch_size``, else :func:`auto_batch_size`).
    resume : bool
        Keep the valid rows of ``out`` (same definition) and run the others.
    dry : bool
        Print the plan and the estimate; write nothing.
    bags_dir : str or Path, optional
        Where the workers write the bags (default ``out/runs``); used when the sweep has
        ``bags: true``.
    timeout : float
        Seconds to wait for ``scheduler``.
    client : distributed.Client, optional
        Use this client (not closed here) instead of starting or reaching a cluster.
    on_task : callable, optional
        Called with each finished task's result (``task``, ``rows``, ``worker``, ``wall_s``).

    Returns
    -------
    SweepOutcome
        ``interrupted`` after a Ctrl-C (the table then holds the rows done).

    Raises
    ------
    ConfigError, SweepError
        Bad sweep file, unknown parameter, zero runs, OUT holding another sweep (or this
        one without ``resume``), not enough disk, unreachable scheduler, workers of another
        version, a write that failed: nothing written or overwritten before the error.

    """
    import dask
    import distributed  # noqa: F401 - loads distributed's configuration defaults
    from dask.utils import parse_timedelta
    key = 'distributed.comm.timeouts.connect'
    peer = min(parse_timedelta(dask.config.get(key)), PEER_CONNECT_TIMEOUT_S)
    with dask.config.set({key: f'{peer}s'}):
        return _run_sweep(path, out, jobs, stream, scheduler=scheduler,
                          batch_size=batch_size, resume=resume, dry=dry, bags_dir=bags_dir,
                          timeout=timeout, client=client, on_task=on_task,
                          progress_stream=progress_stream)


def _run_sweep(path, out, jobs, stream, *, scheduler, batch_size, resume, dry, bags_dir,
               timeout, client, on_task, progress_stream) -> SweepOutcome:
    stream = sys.stdout if stream is None else stream
    progress_stream = sys.stderr if progress_stream is None else progress_stream
    sweep = expand_sweep(path, batch_size)
    out = Path(out) if out else Path('runs') / 'sweeps' / sweep.name
    jobs = jobs or os.cpu_count() or 1
    if dry:
        dry_run(sweep, jobs, stream)
        return SweepOutcome(out, [], [])
    check_out(out, sweep, resume)
    table = ResultsTable(out, sweep, stream)
    if resume and table.path.is_file():
        kept, dropped = table.load()
        print(f'resume: {kept} run(s) already done and valid, skipped: '
              f'{_ids(sorted(table.rows, key=table.order.get))}; {dropped} row(s) dropped',
              file=stream)
    todo = [r for r in sweep.runs if r.spec.run_id not in table.rows]
    skipped = [r.spec.run_id for r in sweep.runs if r.spec.run_id in table.rows]
    if resume:
        print(f'resume: running {len(todo)} run(s): {_ids([r.spec.run_id for r in todo])}',
              file=stream)
    n_steps = max((Scenario.from_config(r.config).sim.n_steps for r in todo), default=1)
    engine = engine_of(Scenario.from_config(todo[0].config)) if todo else 'scalar'
    need = sweep_report.estimate(len(todo), n_steps, sweep.bags, jobs, engine).disk_bytes
    free = shutil.disk_usage(_existing_parent(out)).free
    if need > free:
        raise SweepError(f'--out {out}: the sweep needs about {need / 1e6:.1f} MB, '
                         f'{free / 1e6:.1f} MB free; free space or choose another --out')
    own = client is None
    close: Callable[[], None] = lambda: None   # noqa: E731
    if todo and own:
        client, close = _connect(scheduler, jobs, timeout)
    try:
        n_workers = _count_workers(client, timeout) if todo else 0
        if todo:
            check_worker_versions(client)
        out.mkdir(parents=True, exist_ok=True)
        write_manifest(out, sweep)
        if table.path.is_file():
            table._rewrite()
        else:
            table.create()
        bags = None
        if sweep.bags:
            bags = str(Path(bags_dir).resolve() if bags_dir else (out / 'runs').resolve())
        size = sweep.batch_size or auto_batch_size(len(todo), n_workers, sweep.bags)
        tasks = plan_tasks(todo, size, bags)
        where = scheduler or ('the given client' if not own else 'a LocalCluster')
        print(f'sweep {sweep.name}: {len(todo)} runs in {len(tasks)} task(s) on {n_workers} '
              f'worker(s) of {where} -> {out}', file=stream, flush=True)
        t0 = time.perf_counter()
        interrupted, done_tasks = False, []
        if tasks:
            interrupted, done_tasks = _gather(client, tasks, table, sweep, out, stream,
                                              on_task, progress_stream)
    finally:
        close()
    if interrupted:
        table.finish()
        _restore_sigint()
        print(f'interrupted: {len(table.rows)} of {len(sweep.runs)} runs done; resume with: '
              f'auv-nacfb sweep {sweep.path} --out {out} --resume', file=stream, flush=True)
        return SweepOutcome(out, table.sorted_rows(), [], [r.spec.run_id for r in todo
                                                           if r.spec.run_id in table.rows],
                            skipped, True, done_tasks)
    table.finish()
    rows = table.sorted_rows()
    summary = summarise(rows, sweep.grid_keys)
    write_csv(out / 'summary.csv', summary)
    (out / 'summary.md').write_text(
        f'# Sweep {sweep.name}\n\n{len(rows)} runs; cells are mean ± std (worst) over '
        'seeds.\n\n' + summary_markdown(summary, sweep.grid_keys) + '\n')
    figures = sweep_report.write_figures(rows, sweep.grid_keys, out)
    print(summary_markdown(summary, sweep.grid_keys), file=stream)
    print(f'wrote {out}/{RESULTS_CSV}, {RESULTS_PARQUET}, {TASKS_CSV}, summary.md, '
          f'summary.csv, {len(figures)} figure(s) ({time.perf_counter() - t0:.1f} s)',
          file=stream)
    return SweepOutcome(out, rows, summary, [r.spec.run_id for r in todo], skipped, False,
                        done_tasks)


def _suspicious(keys, dask_scheduler=None) -> dict:
    """Return, on the scheduler, how often each task's worker died while running it."""
    tasks = dask_scheduler.tasks
    return {str(k): tasks[k].suspicious for k in keys if k in tasks}


def _count_attempts(client, keys: list, key_task: dict, attempts: dict) -> None:
    """Set each task's attempt from the scheduler's count of deaths it went through.

    The scheduler counts a worker's death against every task that was running there
    (``TaskState.suspicious``), also one assigned after the sweep's last look at the
    cluster; the snapshot count of :func:`_gather` stays when the scheduler cannot say.
    """
    try:
        counts = client.run_on_scheduler(_suspicious, keys)
    except Exception:   # noqa: BLE001 - an older scheduler: keep the snapshot's count
        return
    for key, count in counts.items():
        task = key_task.get(key)
        if task is not None:
            attempts[task] = max(attempts[task], 1 + int(count))


_SIGINT_HANDLER: list = []


def _ignore_sigint() -> None:
    """Ignore a second Ctrl-C while the cluster closes and the partial table is written."""
    if threading.current_thread() is threading.main_thread():
        _SIGINT_HANDLER.append(signal.signal(signal.SIGINT, signal.SIG_IGN))


def _restore_sigint() -> None:
    if _SIGINT_HANDLER:
        signal.signal(signal.SIGINT, _SIGINT_HANDLER.pop())


def _gather(client, tasks: list[dict], table: ResultsTable, sweep: Sweep, out: Path, stream,
            on_task, progress_stream) -> tuple[bool, list[dict]]:
    """Submit one future per task and take the results as they complete.

    Returns (interrupted, the task records of tasks.csv). Polls the cluster's workers while
    waiting: a worker that leaves is named with the tasks it had in flight (Dask runs them
    again elsewhere, ``distributed.scheduler.allowed-failures`` times).
    """
    import uuid

    from distributed import as_completed
    session = _next_session(out)
    tasks_path = out / TASKS_CSV
    if not tasks_path.is_file():
        _fsync_write(tasks_path, _csv_line(TASK_COLUMNS), 'w')
    token = uuid.uuid4().hex[:8]
    futures, key_task = [], {}
    for task in tasks:
        key = f'auv-nacfb-sweep-{token}-task{task["task"]}'
        futures.append(client.submit(run_task_on_worker, {**task, 'key': key}, key=key,
                                     pure=False))
        key_task[key] = task['task']
    attempts = {t['task']: 1 for t in tasks}
    finished: set[int] = set()
    records: list[dict] = []
    progress = sweep_report.Progress(sum(len(t['runs']) for t in tasks), stream=progress_stream)
    runs_done = 0
    # how far each running task has got (its worker's PROGRESS_TOPIC events): the bar moves
    # between finished tasks; never backwards (a task re-run after a worker died restarts)
    sizes = {t['task']: len(t['runs']) for t in tasks}
    partial: dict[int, float] = {}
    shown = 0

    def heard(event) -> None:
        message = event[1] if isinstance(event, tuple) else event
        task_id = key_task.get(message.get('key')) if isinstance(message, dict) else None
        if task_id is not None:
            partial[task_id] = max(partial.get(task_id, 0.0), float(message['fraction']))

    def show() -> None:
        nonlocal shown
        done = runs_done + int(sum(f * sizes[t] for t, f in list(partial.items())
                                   if t not in finished))
        if done > shown:
            shown = min(done, progress.total)
            progress.update(shown)

    client.subscribe_topic(PROGRESS_TOPIC, heard)
    workers = set(client.scheduler_info(n_workers=-1)['workers'])
    processing = client.processing()
    last_poll = time.monotonic()

    def poll() -> None:
        nonlocal workers, processing, last_poll
        now = set(client.scheduler_info(n_workers=-1)['workers'])
        for address in sorted(workers - now):
            lost = sorted(key_task[str(k)] for k in processing.get(address, ())
                          if str(k) in key_task and key_task[str(k)] not in finished)
            for t in lost:
                attempts[t] += 1
            print(f'worker {address} left; its tasks in flight: '
                  f'{", ".join(map(str, lost)) or "none"} (Dask runs them again elsewhere)',
                  file=stream, flush=True)
        workers, processing, last_poll = now, client.processing(), time.monotonic()

    # Ctrl-C is taken at the top of the loop only: a KeyboardInterrupt raised anywhere else
    # (between the table's file write and its rows, say) would leave the partial table short
    # of rows it has on disk; a second Ctrl-C meanwhile changes nothing
    stop = threading.Event()
    deferred = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set()) if deferred else None
    ac = as_completed(futures)
    try:
        while not ac.is_empty():
            if stop.is_set():
                raise KeyboardInterrupt
            if not ac.has_ready():
                time.sleep(WAIT_S)
                if time.monotonic() - last_poll > POLL_S:
                    poll()
                    show()
                continue
            poll()
            batch = ac.next_batch(block=False)
            _count_attempts(client, [f.key for f in batch], key_task, attempts)
            for future in batch:
                result = future.result()
                try:
                    table.append(result['rows'])
                    record = {'session': session, 'task': result['task'],
                              'runs': ' '.join(r['run_id'] for r in result['rows']),
                              'worker': result['worker'],
                              'wall_s': f"{result['wall_s']:.3f}",
                              'attempt': attempts[result['task']]}
                    _fsync_write(tasks_path, _csv_line([str(record[c])
                                                        for c in TASK_COLUMNS]), 'a')
                except OSError as exc:
                    client.cancel(futures)
                    raise SweepError(
                        f'cannot append to {table.path}: {describe_os_error(exc)}; the '
                        f'{len(table.rows)} rows before are kept; free space and resume with:'
                        f' auv-nacfb sweep {sweep.path} --out {out} --resume') from None
                finished.add(result['task'])
                records.append(record)
                runs_done += len(result['rows'])
                show()
                if on_task is not None:
                    on_task(result)
    except KeyboardInterrupt:
        if deferred:   # the caller's handler back, then ignored while the table is written
            signal.signal(signal.SIGINT, previous)
            deferred = False
        _ignore_sigint()
        client.cancel(futures)
        return True, records
    except SweepError:
        raise
    except Exception:
        client.cancel(futures)
        raise
    finally:
        if deferred:
            signal.signal(signal.SIGINT, previous)
        client.unsubscribe_topic(PROGRESS_TOPIC)
        progress.close()
    return False, records
