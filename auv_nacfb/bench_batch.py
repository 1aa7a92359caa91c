"""The batched engine's benchmark: a Monte Carlo of the paper scenario, and its accuracy.

``python -m auv_nacfb.bench_batch`` (``make bench-batch``) runs the issue-12 measurement:

* ``scaling``: CPU microseconds per run-step of ``core.batch.loop.run_batch_kpis`` at several
  batch sizes N on a short scenario (one process), against the scalar ``closed_loop.run``
  measured in the same process (the floor it must beat);
* ``monte_carlo``: ``--runs`` seeds of the paper's 200 s scenario with ``--controller``
  (NACFB by default), split into batches of ``--batch-size`` over ``--jobs`` worker
  processes, the KPIs of every run computed (``metrics.compute_kpis``, as a sweep does):
  wall time (from submitting the first batch to the last KPI, process start-up included),
  runs/s and us per run-step;
* ``accuracy``: ``--check`` of those runs done alone (``closed_loop.run``) and compared over
  the whole trajectory: the largest |position(batched) - position(alone)| (m), and how many
  are bit-identical.

It writes ``--out`` (default runs/bench/batch.json). No ROS, no Dask: the engine alone (the
sweep's end-to-end figure, Dask included, is ``auv-nacfb sweep
config/sweeps/monte_carlo_1000.yaml``; docs/sweeps.md).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from auv_nacfb.core.batch.loop import run_batch_kpis
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.metrics import kpi_settings_from_config
from auv_nacfb.core.scenario import Scenario

#: Batch sizes of the scaling table.
SCALING_SIZES = (1, 4, 16, 64, 250, 500, 1000)
#: s: the scenario length of the scaling table (the paper's scenario, shortened).
SCALING_DURATION = 10.0


def _configs(base: dict, seeds: Sequence[int], controller: str) -> list[dict]:
    configs = []
    for seed in seeds:
        config = copy.deepcopy(base)
        config['sim']['seed'] = seed
        config['controller']['type'] = controller
        configs.append(config)
    return configs


def _batch_worker(configs: list[dict], keep: Sequence[int]) -> tuple[list, dict, float]:
    """Run one batch and its KPIs (a worker process); the positions of runs ``keep``."""
    start = time.process_time()
    scenarios = [Scenario.from_config(c) for c in configs]
    results = run_batch_kpis(scenarios, kpi_settings_from_config(configs[0]),
                             positions=keep)
    kpis = [(r.status, r.kpi) for r in results]
    kept = {i: results[i].positions for i in keep}
    return kpis, kept, time.process_time() - start


def scaling(base: dict, controller: str, sizes: Sequence[int] = SCALING_SIZES,
            stream=sys.stdout) -> list[dict]:
    """Return CPU us per run-step of the batched loop at each N, and of the scalar loop."""
    short = copy.deepcopy(base)
    short['sim']['duration'] = SCALING_DURATION
    steps = Scenario.from_config(short).sim.n_steps
    table = []
    sc = Scenario.from_config(_configs(short, [0], controller)[0])
    run(sc)   # warm
    start = time.process_time()
    for _ in range(3):
        run(sc)
    scalar = (time.process_time() - start) / 3 / steps * 1e6
    table.append({'engine': 'scalar', 'runs': 1, 'us_per_run_step': scalar})
    print(f'scalar closed_loop.run: {scalar:.2f} us per run-step', file=stream, flush=True)
    for n in sizes:
        scenarios = [Scenario.from_config(c) for c in _configs(short, range(n), controller)]
        start = time.process_time()
        run_batch_kpis(scenarios)
        cost = (time.process_time() - start) / (n * steps) * 1e6
        table.append({'engine': 'batched', 'runs': n, 'us_per_run_step': cost,
                      'speed_up': scalar / cost})
        print(f'batched N = {n:5d}: {cost:6.2f} us per run-step ({scalar / cost:5.1f}x)',
              file=stream, flush=True)
    return table


def monte_carlo(base: dict, controller: str, runs: int, jobs: int, batch_size: int,
                check: int, stream=sys.stdout) -> dict:
    """Run the Monte Carlo in batches over ``jobs`` processes; KPIs, wall time, accuracy."""
    configs = _configs(base, range(runs), controller)
    steps = Scenario.from_config(configs[0]).sim.n_steps
    checked = sorted({int(i) for i in np.linspace(0, runs - 1, min(check, runs))})
    batches = [list(range(lo, min(lo + batch_size, runs))) for lo in range(0, runs, batch_size)]
    start = time.perf_counter()
    kpis: list = [None] * runs
    positions: dict[int, np.ndarray] = {}
    cpu = 0.0
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = [(members, pool.submit(_batch_worker, [configs[i] for i in members],
                                         [members.index(i) for i in checked if i in members]))
                   for members in batches]
        for members, future in futures:
            got, kept, cpu_s = future.result()
            cpu += cpu_s
            for i, value in zip(members, got, strict=True):
                kpis[i] = value
            for j, pos in kept.items():
                positions[members[j]] = pos
    wall = time.perf_counter() - start
    failed = sum(1 for status, _ in kpis if status != 'ok')
    print(f'monte carlo: {runs} runs x {steps} steps ({controller}) in {wall:.1f} s wall on '
          f'{jobs} process(es), {runs / wall:.1f} runs/s, {cpu / (runs * steps) * 1e6:.2f} us '
          f'CPU per run-step; {failed} stopped early', file=stream, flush=True)
    worst, identical = 0.0, 0
    for i in checked:
        alone = run(Scenario.from_config(configs[i])).log.state[:, :3]
        batched = positions[i]
        gap = float(np.max(np.linalg.norm(batched - alone, axis=1)))
        identical += int(np.array_equal(batched, alone))
        worst = max(worst, gap)
    print(f'accuracy: {len(checked)} runs done alone, largest position difference '
          f'{worst:.3g} m over the whole trajectory, {identical} bit-identical',
          file=stream, flush=True)
    conv = [k['convergence_time_s'] for _, k in kpis if k['convergence_time_s'] is not None]
    rms_e = [k['rms']['e'] for _, k in kpis]
    return {'runs': runs, 'steps': steps, 'controller': controller, 'jobs': jobs,
            'batch_size': batch_size, 'wall_s': wall, 'runs_per_s': runs / wall,
            'cpu_us_per_run_step': cpu / (runs * steps) * 1e6, 'stopped_early': failed,
            'checked_runs': checked, 'max_position_difference_m': worst,
            'bit_identical_runs': identical,
            'convergence_time_s': {'mean': float(np.mean(conv)) if conv else None,
                                   'max': float(np.max(conv)) if conv else None,
                                   'never': runs - len(conv)},
            'rms_e_m': {'mean': float(np.mean(rms_e)), 'max': float(np.max(rms_e))}}


def main(argv: Sequence[str] | None = None) -> int:
    """Command line of ``python -m auv_nacfb.bench_batch``."""
    from auv_nacfb.config import resolve_config
    parser = argparse.ArgumentParser(prog='python -m auv_nacfb.bench_batch',
                                     description=__doc__.split('\n\n')[0])
    parser.add_argument('--runs', type=int, default=1000)
    parser.add_argument('--jobs', type=int, default=os.cpu_count() or 1)
    parser.add_argument('--batch-size', type=int, default=500)
    parser.add_argument('--controller', default='nacfb')
    parser.add_argument('--check', type=int, default=10,
                        help='runs re-done alone for the accuracy figure')
    parser.add_argument('--no-scaling', action='store_true', help='skip the scaling table')
    parser.add_argument('--no-monte-carlo', action='store_true', help='the scaling table only')
    parser.add_argument('--out', type=Path, default=Path('runs/bench/batch.json'))
    args = parser.parse_args(argv)
    base = resolve_config()
    report = {'machine': {'cpus': os.cpu_count()}}
    if not args.no_scaling:
        report['scaling'] = scaling(base, args.controller)
    if not args.no_monte_carlo:
        report['monte_carlo'] = monte_carlo(base, args.controller, args.runs, args.jobs,
                                            args.batch_size, args.check)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(report, indent=2) + '\n')
    print(f'wrote {args.out}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
