"""auv-nacfb sweep without a cluster: expansion, the results table, resume reading, bad input.

Every bad input is one line on stderr, exit 2, and nothing written or overwritten.
"""

from __future__ import annotations

import collections
import csv
import math
import socket

import pytest

from auv_nacfb import cli, sweep
from auv_nacfb.config import resolve_config
from auv_nacfb.sweep import ResultsTable, SweepError, expand_sweep, load_sweep

SWEEP = """
sweep:
  name: store
  set: ['sim.duration=2.0']
  controllers: [nacfb, smc]
  seeds: {first: 4, count: 3}
  grid:
    controller.nominal_inertia_scale: [0.7, 1.3]
  bags: false
  batch_size: 2
"""


@pytest.fixture
def sweep_file(tmp_path):
    """Write the 12-run sweep file."""
    path = tmp_path / 'store.yaml'
    path.write_text(SWEEP)
    return path


def _row(run, **kpis) -> dict:
    """Make a results row of ``run`` with made-up KPIs (the table does not care)."""
    values = {k: kpis.get(k, 0.1 * (i + 1) / 3) for i, k in enumerate(sweep.KPI_COLUMNS)}
    return {'run_id': run.spec.run_id, 'run_hash': run.run_hash,
            'controller': run.spec.controller, 'seed': run.spec.seed, **dict(run.spec.point),
            'status': 'ok', **values}


def test_each_seed_config_equals_resolving_its_own_overrides(sweep_file, monkeypatch):
    """A deep copy with sim.seed set == resolve_config(files, overrides + sim.seed=N)."""
    import auv_nacfb.config
    calls = collections.Counter()

    def counting(files, overrides):
        calls['resolve'] += 1
        return resolve_config(files, overrides)
    monkeypatch.setattr(auv_nacfb.config, 'resolve_config', counting)
    expanded = expand_sweep(sweep_file)
    monkeypatch.undo()
    assert calls['resolve'] == 2 * 2        # once per (grid point, controller), not per seed
    _, specs, _ = load_sweep(sweep_file)
    assert [r.spec for r in expanded.runs] == specs
    for run in expanded.runs:
        assert run.spec.overrides[-1] == f'sim.seed={run.spec.seed}'
        assert run.config == resolve_config(run.spec.config_files, run.spec.overrides)
    assert len({r.run_hash for r in expanded.runs}) == 12


def test_tasks_hold_at_most_batch_size_runs_of_one_key(sweep_file):
    """Tasks group runs of equal batch_key, at most batch_size each, every run once."""
    expanded = expand_sweep(sweep_file)
    tasks = sweep.plan_tasks(expanded.runs, 4, None)
    ids = [m['run_id'] for t in tasks for m in t['runs']]
    assert sorted(ids) == sorted(r.spec.run_id for r in expanded.runs)
    for task in tasks:
        assert 1 <= len(task['runs']) <= 4
        assert len({m['controller'] for m in task['runs']}) == 1


def test_a_duplicate_run_is_ignored_if_identical_and_refused_if_different(sweep_file,
                                                                          tmp_path):
    """The second delivery of a run: same cells logged and ignored, other cells refused."""
    expanded = expand_sweep(sweep_file)
    log = []
    table = ResultsTable(tmp_path, expanded, stream=type('S', (), {
        'write': lambda self, s: log.append(s), 'flush': lambda self: None})())
    table.create()
    first = _row(expanded.runs[0])
    assert len(table.append([first])) == 1
    before = table.path.read_bytes()
    assert table.append([dict(first)]) == []
    assert 'delivered twice with the same result' in ''.join(log)
    with pytest.raises(SweepError, match='delivered twice with different results'):
        table.append([_row(expanded.runs[0], rms_e_m=9.0)])
    assert table.path.read_bytes() == before
    assert table.rows[first['run_id']]['rms_e_m'] == first['rms_e_m']


def test_resume_reading_drops_cut_foreign_and_unparsable_rows(sweep_file, tmp_path):
    """A cut last line, a wrong run_hash and a bad KPI are dropped; floats round-trip."""
    expanded = expand_sweep(sweep_file)
    runs = expanded.runs
    table = ResultsTable(tmp_path, expanded)
    table.create()
    good = _row(runs[0], rms_e_m=math.pi / 7, convergence_time_s=None)
    table.append([good, _row(runs[1]), _row(runs[2]), _row(runs[3])])
    lines = table.path.read_text().split('\n')
    lines[2] = lines[2].replace(runs[1].run_hash, '0' * 64)           # another definition
    lines[3] = lines[3].replace(repr(0.1 * 3 / 3), 'not-a-number')     # rms_s_m unparsable
    text = '\n'.join(lines[:5]) + '\n' + lines[4][:30]                 # a cut fifth row
    table.path.write_text(text)
    again = ResultsTable(tmp_path, expanded)
    kept, dropped = again.load()
    assert (kept, dropped) == (2, 3)
    assert set(again.rows) == {runs[0].spec.run_id, runs[3].spec.run_id}
    assert again.rows[runs[0].spec.run_id]['rms_e_m'] == math.pi / 7  # exact round trip
    assert again.rows[runs[0].spec.run_id]['convergence_time_s'] is None


def test_parquet_holds_the_csv_rows_in_run_order(sweep_file, tmp_path):
    """results.parquet: the same rows as results.csv, in run order, typed."""
    import pyarrow.parquet as pq
    expanded = expand_sweep(sweep_file)
    table = ResultsTable(tmp_path, expanded)
    table.create()
    table.append([_row(r, rms_e_m=1.0 / (i + 3)) for i, r in
                  reversed(list(enumerate(expanded.runs)))])
    table.finish()
    with table.path.open(newline='') as f:
        text_rows = list(csv.DictReader(f))
    parquet = pq.read_table(tmp_path / 'results.parquet').to_pylist()
    assert [r['run_id'] for r in text_rows] == [r.spec.run_id for r in expanded.runs]
    assert [r['run_id'] for r in parquet] == [r.spec.run_id for r in expanded.runs]
    for text, typed in zip(text_rows, parquet, strict=True):
        assert float(text['rms_e_m']) == typed['rms_e_m']
        assert int(text['seed']) == typed['seed']


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def _one_line_exit_2(capsys, argv, match, progress=False):
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    if progress:   # the progress lines of the tasks done before the error
        err = err[err.index('auv-nacfb'):]
    assert err.count('\n') == 1 and match in err, err


@pytest.mark.parametrize(('text', 'match'), [
    (SWEEP.replace('nominal_inertia_scale', 'nominal_inertia_scal'),
     "unknown parameter; did you mean 'controller.nominal_inertia_scale'?"),
    (SWEEP.replace('[0.7, 1.3]', '[]'), 'sweep.grid.controller.nominal_inertia_scale'),
    (SWEEP.replace('{first: 4, count: 3}', '[]'), 'sweep.seeds'),
])
def test_bad_grids_are_one_line_exit_2_and_write_nothing(tmp_path, capsys, text, match):
    """An unknown grid parameter, an empty grid list, zero seeds."""
    path = tmp_path / 'bad.yaml'
    path.write_text(text)
    _one_line_exit_2(capsys, ['sweep', str(path), '--out', str(tmp_path / 'out')], match)
    assert not (tmp_path / 'out').exists()


def test_an_unreachable_scheduler_is_one_line_exit_2(sweep_file, tmp_path, capsys):
    """A closed port on 127.0.0.1, a short timeout: nothing written."""
    _one_line_exit_2(capsys, ['sweep', str(sweep_file), '--out', str(tmp_path / 'out'),
                              '--scheduler', f'tcp://127.0.0.1:{_closed_port()}',
                              '--timeout', '0.5'], 'cannot reach the Dask scheduler')
    assert not (tmp_path / 'out').exists()


def test_a_full_disk_is_refused_before_anything_runs(sweep_file, tmp_path, capsys,
                                                     monkeypatch):
    """Pre-flight: the estimated disk use against the free space of --out."""
    usage = collections.namedtuple('usage', 'total used free')
    monkeypatch.setattr(sweep.shutil, 'disk_usage', lambda p: usage(10 ** 9, 10 ** 9, 100))
    _one_line_exit_2(capsys, ['sweep', str(sweep_file), '--out', str(tmp_path / 'out')],
                     'MB free')
    assert not (tmp_path / 'out').exists()


def test_a_folder_of_another_definition_or_without_resume_is_refused(sweep_file, tmp_path,
                                                                     capsys):
    """Both hashes named; this sweep's folder needs --resume; nothing overwritten."""
    out = tmp_path / 'out'
    out.mkdir()
    expanded = expand_sweep(sweep_file)
    sweep.write_manifest(out, expanded)
    ResultsTable(out, expanded).create()
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    _one_line_exit_2(capsys, ['sweep', str(sweep_file), '--out', str(out)], '--resume')
    other = tmp_path / 'other.yaml'
    other.write_text(SWEEP.replace('count: 3', 'count: 4'))
    theirs = expand_sweep(other).definition_sha256[:12]
    _one_line_exit_2(capsys, ['sweep', str(other), '--out', str(out), '--resume'],
                     f'({expanded.definition_sha256[:12]}, this one {theirs})')
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_dry_run_prints_the_plan_and_writes_nothing(sweep_file, tmp_path, capsys):
    """Run count, tasks, engine, the estimate; no directory."""
    assert cli.main(['sweep', str(sweep_file), '--out', str(tmp_path / 'out'),
                     '--dry-run', '--batch-size', '5']) == 0
    text = capsys.readouterr().out
    assert '12 runs in 4 task(s) of at most 5 runs' in text      # 6 nacfb + 6 smc: 3 + 3
    assert 'engine batched: 12 runs' in text and 'estimated about' in text and 'on disk' in text
    assert '6 runs: smc on the spiral path, 201 steps: engine batched' in text
    assert not (tmp_path / 'out').exists()


def test_a_write_failing_mid_sweep_keeps_the_rows_so_far(sweep_file, tmp_path, capsys,
                                                         monkeypatch):
    """ENOSPC while appending: one line saying how to resume; the rows before stay valid."""
    from distributed import Client, LocalCluster
    cluster = LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                           dashboard_address=None)
    client = Client(cluster)
    try:
        monkeypatch.setattr(sweep, '_connect', lambda *a: (client, lambda: None))
        writes = []
        real = ResultsTable._write

        def failing(self, text):
            writes.append(text)
            if len(writes) == 2:
                self.path.open('a').write(text[:25])    # the OS wrote part of it, then
                raise OSError(28, 'No space left on device')
            real(self, text)
        monkeypatch.setattr(ResultsTable, '_write', failing)
        out = tmp_path / 'out'
        _one_line_exit_2(capsys, ['sweep', str(sweep_file), '--out', str(out)],
                         f'[Errno 28] No space left on device; the 2 rows before are kept; '
                         f'free space and resume with: auv-nacfb sweep {sweep_file} --out '
                         f'{out} --resume', progress=True)
        table = ResultsTable(out, expand_sweep(sweep_file))
        assert table.load() == (2, 1)          # the two rows of the first task; the cut one
    finally:
        client.close()
        cluster.close()


def test_the_automatic_batch_size_gives_each_worker_one_task_and_caps_bag_sweeps():
    """One task per worker, at most DEFAULT_BATCH_SIZE runs, BAG_BATCH_SIZE with bags."""
    assert sweep.auto_batch_size(1000, 2) == 500
    assert sweep.auto_batch_size(1000, 4) == 250
    assert sweep.auto_batch_size(5000, 2) == sweep.DEFAULT_BATCH_SIZE
    assert sweep.auto_batch_size(1000, 2, bags=True) == sweep.BAG_BATCH_SIZE
    assert sweep.auto_batch_size(30, 2, bags=True) == 15
    assert sweep.auto_batch_size(0, 2) == 1
