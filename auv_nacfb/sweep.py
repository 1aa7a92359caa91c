"""Monte Carlo and grid studies in-process: ``auv-nacfb sweep SWEEP.yaml``.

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

Every run is reproducible from the file alone: its configuration is the defaults, the
sweep's files and overrides, the grid point, the controller and the seed. Runs are spread
over worker processes (``--jobs``, default: every core). Output in ``--out``:
``runs/<id>/{bag/, metrics.json}``, ``runs.csv`` (one row per run) and ``summary.md`` /
``summary.csv`` (mean, std and worst of each KPI per controller and grid point).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import yaml

from auv_nacfb.core import validate as cv
from auv_nacfb.core.controllers import CONTROLLER_TYPES
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.sweep_report import summarise, summary_markdown


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its id, controller, seed, grid point and full override list."""

    run_id: str
    controller: str
    seed: int
    point: tuple[tuple[str, object], ...]
    config_files: tuple[str, ...]
    overrides: tuple[str, ...]


def _seeds(sec: Mapping) -> list[int]:
    seeds = sec.get('seeds', [0])
    if isinstance(seeds, Mapping):
        first = cv.integer(seeds, 'first', 'sweep.seeds')
        count = cv.integer(seeds, 'count', 'sweep.seeds', low=1, high=100000)
        return list(range(first, first + count))
    if not isinstance(seeds, list) or not seeds:
        raise ConfigError('sweep.seeds', seeds, 'must be a list of integers or {first, count}')
    return [cv.integer({f'seeds[{i}]': s}, f'seeds[{i}]', 'sweep') for i, s in enumerate(seeds)]


def load_sweep(path: str | Path) -> tuple[str, list[RunSpec], bool]:
    """Read and validate a sweep file: (name, runs, write_bags)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError('sweep', str(path), 'file not found')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ConfigError('sweep', str(path), f'is not valid YAML ({exc})') from exc
    sec = cv.section(doc or {}, 'sweep')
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
    if not isinstance(grid, Mapping) or not all(isinstance(v, list) and v
                                                for v in grid.values()):
        raise ConfigError('sweep.grid', grid, 'must map parameter names to non-empty lists')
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
    return name, runs, bags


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


def execute(spec: RunSpec, out: str, write_bag: bool) -> dict:
    """Run one sweep member (in a worker process) and write its directory."""
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.closed_loop import run
    from auv_nacfb.core.metrics import kpi_settings_from_config
    from auv_nacfb.experiment import metrics_document
    from auv_nacfb.provenance import run_metadata
    t0 = time.perf_counter()
    config = resolve_config(spec.config_files, spec.overrides)
    scenario = Scenario.from_config(config)
    result = run(scenario)
    run_dir = Path(out) / 'runs' / spec.run_id
    run_dir.mkdir(parents=True, exist_ok=True)
    metadata = run_metadata(scenario, spec.controller, result.status, source='auv-nacfb sweep')
    if write_bag:
        from auv_nacfb.bag.writer import write_run_bag
        write_run_bag(run_dir / 'bag', result.log, scenario.desired_path_points(), metadata)
    metrics = metrics_document(result.log, metadata, scenario.vehicle.tau_max,
                               kpi_settings_from_config(config))
    metrics['grid_point'] = dict(spec.point)
    (run_dir / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    return {'run_id': spec.run_id, 'controller': spec.controller, 'seed': spec.seed,
            **{k: v for k, v in spec.point}, 'status': result.status,
            'wall_s': round(time.perf_counter() - t0, 3), **_flat_kpis(metrics['kpi'])}


def write_csv(path: Path, rows: Sequence[Mapping]) -> None:
    """Write ``rows`` (mappings) as CSV, the columns in the order they first appear."""
    fields: list[str] = []
    for row in rows:
        fields += [k for k in row if k not in fields]
    with path.open('w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def run_sweep(path: str | Path, out: str | Path | None = None, jobs: int | None = None,
              stream=sys.stdout) -> tuple[Path, list[dict], list[dict]]:
    """Run every member of a sweep, print progress, write runs.csv and the summary."""
    name, runs, bags = load_sweep(path)
    for spec in runs[:1] + runs[-1:]:  # validate before anything runs or is written
        from auv_nacfb.config import resolve_config
        Scenario.from_config(resolve_config(spec.config_files, spec.overrides))
    out = Path(out) if out else Path('runs') / 'sweeps' / name
    if (out / 'runs.csv').exists():
        raise FileExistsError(f'{out} already holds a sweep; choose another --out')
    out.mkdir(parents=True, exist_ok=True)
    jobs = jobs or os.cpu_count() or 1
    grid_keys = sorted({k for spec in runs for k, _ in spec.point})
    rows: list[dict] = []
    t0 = time.perf_counter()
    print(f'sweep {name}: {len(runs)} runs on {jobs} worker(s) -> {out}', file=stream)
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(execute, spec, str(out), bags): spec for spec in runs}
        for done, future in enumerate(as_completed(futures), 1):
            row = future.result()
            rows.append(row)
            conv = row['convergence_time_s']
            print(f"[{done:{len(str(len(runs)))}d}/{len(runs)}] {row['run_id']}: "
                  f"{row['status']}, convergence {'never' if conv is None else f'{conv:.1f} s'}"
                  f", rms e {row['rms_e_m']:.3f} m, {time.perf_counter() - t0:.0f} s elapsed",
                  file=stream, flush=True)
    rows.sort(key=lambda r: r['run_id'])
    table = summarise(rows, grid_keys)
    write_csv(out / 'runs.csv', rows)
    write_csv(out / 'summary.csv', table)
    (out / 'summary.md').write_text(
        f'# Sweep {name}\n\n{len(runs)} runs; cells are mean ± std (worst) over seeds.\n\n'
        + summary_markdown(table, grid_keys) + '\n')
    print(summary_markdown(table, grid_keys), file=stream)
    print(f'wrote {out}/summary.md, summary.csv, runs.csv '
          f'({time.perf_counter() - t0:.1f} s)', file=stream)
    return out, rows, table
