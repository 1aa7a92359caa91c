"""auv-nacfb sweep: runs, bags, summary, reproducibility from the YAML alone, bad files."""

import csv
import json

import numpy as np
import pytest

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.sweep import SweepError, expand_sweep, load_sweep, run_sweep

SWEEP = """
sweep:
  name: tiny
  set: ['sim.duration=3.0']
  controllers: [nacfb, smc]
  seeds: {first: 0, count: 2}
  grid:
    controller.nominal_inertia_scale: [0.7, 1.3]
  bags: true
"""


@pytest.fixture(scope='module')
def swept(tmp_path_factory):
    """Run the tiny sweep once (8 runs of 3 s)."""
    root = tmp_path_factory.mktemp('sweep')
    path = root / 'tiny.yaml'
    path.write_text(SWEEP)
    outcome = run_sweep(path, root / 'out', jobs=2)
    return path, outcome.out, outcome.rows, outcome.table


def test_every_member_runs_and_writes_its_bag_and_metrics(swept):
    """Controllers x seeds x grid points: one directory each, with its bag and metrics."""
    _, out, rows, _ = swept
    assert len(rows) == 2 * 2 * 2
    for row in rows:
        run_dir = out / 'runs' / row['run_id']
        assert (run_dir / 'bag' / 'metadata.yaml').is_file()
        metrics = json.loads((run_dir / 'metrics.json').read_text())
        assert metrics['seed'] == row['seed'] and metrics['controller'] == row['controller']
        assert metrics['grid_point'] == {'controller.nominal_inertia_scale':
                                         row['controller.nominal_inertia_scale']}


def test_summary_groups_seeds_with_mean_std_and_worst(swept):
    """One summary row per controller and grid point, over the seeds."""
    _, out, rows, table = swept
    assert len(table) == 4                     # 2 controllers x 2 grid points
    for entry in table:
        members = [r for r in rows if r['controller'] == entry['controller']
                   and r['controller.nominal_inertia_scale']
                   == entry['controller.nominal_inertia_scale']]
        values = [m['rms_e_m'] for m in members]
        assert entry['runs'] == 2
        assert entry['rms_e_m_mean'] == pytest.approx(sum(values) / 2)
        assert entry['rms_e_m_worst'] == max(values)
    assert (out / 'summary.md').read_text().count('\n| ') == 1 + 4   # header + rows
    with (out / 'summary.csv').open() as f:
        assert len(list(csv.DictReader(f))) == 4


def test_a_sweep_is_reproducible_from_its_file_alone(swept, tmp_path):
    """The same file gives the same table, byte for byte (on one worker as on two)."""
    path, out, rows, _ = swept
    again = run_sweep(path, tmp_path / 'again', jobs=1, batch_size=3)
    assert [r['rms_e_m'] for r in again.rows] == [r['rms_e_m'] for r in rows]
    assert (again.out / 'results.csv').read_bytes() == (out / 'results.csv').read_bytes()


def test_the_table_equals_runs_done_alone(swept):
    """Each row's KPIs are those of the scalar run of its resolved configuration."""
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.closed_loop import run
    from auv_nacfb.core.metrics import compute_kpis, kpi_settings_from_config
    from auv_nacfb.core.scenario import Scenario
    path, out, rows, _ = swept
    _, specs, _ = load_sweep(path)
    for spec in (specs[0], specs[-1]):
        config = resolve_config(spec.config_files, spec.overrides)
        scenario = Scenario.from_config(config)
        kpi = compute_kpis(run(scenario).log, tuple(scenario.vehicle.tau_max),
                           kpi_settings_from_config(config))
        row = next(r for r in rows if r['run_id'] == spec.run_id)
        assert row['rms_e_m'] == kpi['rms']['e'] and row['max_abs_h_m'] == kpi['max_abs']['h']


def test_an_existing_sweep_directory_is_refused(swept):
    """Nothing is overwritten silently."""
    path, out, _, _ = swept
    with pytest.raises(SweepError, match='already holds a sweep'):
        run_sweep(path, out)


@pytest.mark.parametrize(('text', 'match'), [
    ('sweep: {controllers: [pid]}', r'sweep\.controllers\[0\] = .pid.'),
    ('sweep: {seeds: [0, 1.5]}', r'sweep\.seeds\[1\] = 1\.5'),
    ('sweep: {grid: {sim.seed: 3}}', r'sweep\.grid\.sim\.seed = 3'),
    ('sweep: {grid: {sim.seed: []}}', r'sweep\.grid\.sim\.seed = \[\]: must be a non-empty'),
    ('sweep: {seeds: [1, 1]}', r"two runs the id 'nacfb_seed1'"),
    ('nothing: here', r'sweep = None: required parameter is missing'),
])
def test_bad_sweep_files_name_the_parameter(tmp_path, text, match):
    """A bad sweep file raises a ConfigError naming the entry."""
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_sweep(path)


def test_bags_go_to_bags_dir(tmp_path):
    """--bags-dir: each run's bag and metrics.json there, the table in --out."""
    path = tmp_path / 'two.yaml'
    path.write_text(SWEEP.replace('controllers: [nacfb, smc]', 'controllers: [smc]')
                    .replace('count: 2', 'count: 1').replace('[0.7, 1.3]', '[1.0]'))
    outcome = run_sweep(path, tmp_path / 'out', jobs=1, bags_dir=tmp_path / 'bags')
    (row,) = outcome.rows
    assert (tmp_path / 'bags' / row['run_id'] / 'bag' / 'metadata.yaml').is_file()
    assert (tmp_path / 'bags' / row['run_id'] / 'metrics.json').is_file()
    assert not (tmp_path / 'out' / 'runs').exists()
    assert (tmp_path / 'out' / 'results.csv').is_file()


def test_a_batched_task_with_bags_writes_the_runs_alone_bags(tmp_path):
    """16 runs in one task with bags: the batched logs make bags a reader gives back."""
    from auv_nacfb.bag.reader import read_run_bag
    from auv_nacfb.core import closed_loop
    from auv_nacfb.core.scenario import Scenario
    from auv_nacfb.sweep import execute_task, plan_tasks
    path = tmp_path / 'batched_bags.yaml'
    path.write_text("sweep:\n  name: batched_bags\n  set: ['sim.duration=5.0']\n"
                    "  controllers: [nacfb]\n  seeds: {first: 0, count: 16}\n  bags: true\n")
    runs = expand_sweep(path).runs
    (task,) = plan_tasks(runs, 16, str(tmp_path / 'bags'))
    rows = execute_task(task)
    assert [r['run_id'] for r in rows] == [r.spec.run_id for r in runs]
    run = runs[7]
    log = read_run_bag(tmp_path / 'bags' / run.spec.run_id / 'bag').log
    alone = closed_loop.run(Scenario.from_config(run.config)).log
    assert log.n == alone.n
    assert np.max(np.abs(log.state - alone.state)) <= 1e-9
    assert np.max(np.abs(log.tau_cmd - alone.tau_cmd)) <= 1e-6
    assert log.telemetry_labels == alone.telemetry_labels
    assert np.max(np.abs(log.telemetry - alone.telemetry)) <= 1e-6
