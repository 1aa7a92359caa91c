"""auv-nacfb sweep on a Dask scheduler and two worker processes on loopback.

The same sweep on a LocalCluster, on the two workers, on the two workers with one killed
by PID after the first task landed, and interrupted by SIGINT then resumed: the results
table is the same bytes every time.
"""

from __future__ import annotations

import io
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_nacfb import cli, sweep
from auv_nacfb.sweep import ResultsTable, expand_sweep, run_sweep

ROOT = Path(__file__).resolve().parents[1]
#: 16 runs of 20 s in 8 tasks of 2: a task takes a few tenths of a second.
SWEEP = """
sweep:
  name: dask
  set: ['sim.duration=20.0']
  controllers: [nacfb, smc]
  seeds: {first: 0, count: 8}
  bags: false
  batch_size: 2
"""
START_TIMEOUT_S = 60.0


def _env() -> dict:
    path = os.pathsep.join(filter(None, (str(ROOT), os.environ.get('PYTHONPATH'))))
    return {**os.environ, 'PYTHONPATH': path, 'OMP_NUM_THREADS': '1',
            'OPENBLAS_NUM_THREADS': '1', 'MKL_NUM_THREADS': '1'}


@pytest.fixture(scope='module')
def sweep_file(tmp_path_factory) -> Path:
    """Write the sweep file."""
    path = tmp_path_factory.mktemp('dask') / 'dask.yaml'
    path.write_text(SWEEP)
    return path


@pytest.fixture(scope='module')
def local_table(sweep_file) -> bytes:
    """Run the sweep on a LocalCluster of two processes: the reference table."""
    t0 = time.perf_counter()
    outcome = run_sweep(sweep_file, sweep_file.parent / 'local', jobs=2, stream=io.StringIO())
    print(f'\nLocalCluster (2 processes): {time.perf_counter() - t0:.2f} s wall, 16 runs')
    assert len(outcome.rows) == 16
    return (outcome.out / 'results.csv').read_bytes()


@pytest.fixture(scope='module')
def cluster(sweep_file):
    """Start `dask scheduler` and two `dask worker --no-nanny` processes on 127.0.0.1."""
    from distributed import Client
    dask = Path(sys.executable).with_name('dask')
    scheduler_file = sweep_file.parent / 'scheduler.json'
    log = (sweep_file.parent / 'cluster.log').open('w')
    procs = []
    try:
        procs.append(subprocess.Popen(
            [str(dask), 'scheduler', '--host', '127.0.0.1', '--port', '0', '--scheduler-file',
             str(scheduler_file), '--no-dashboard'], env=_env(), stdout=log, stderr=log))
        deadline = time.monotonic() + START_TIMEOUT_S
        while not scheduler_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.05)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [str(dask), 'worker', '--scheduler-file', str(scheduler_file), '--nthreads',
                 '1', '--no-nanny', '--no-dashboard', '--host', '127.0.0.1'],
                env=_env(), stdout=log, stderr=log))
        with Client(scheduler_file=str(scheduler_file), timeout=START_TIMEOUT_S) as client:
            client.wait_for_workers(2, timeout=START_TIMEOUT_S)
            pids = client.run(os.getpid)
        assert sorted(pids.values()) == sorted(p.pid for p in procs[1:])
        yield str(scheduler_file), pids
    finally:
        for proc in reversed(procs):
            if proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(10)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
        log.close()


def test_two_worker_processes_give_the_local_table(sweep_file, local_table, cluster):
    """Scheduler + two workers as separate processes: the same bytes as the LocalCluster."""
    scheduler_file, pids = cluster
    t0 = time.perf_counter()
    outcome = run_sweep(sweep_file, sweep_file.parent / 'two', scheduler=scheduler_file,
                        stream=io.StringIO())
    print(f'\nscheduler + 2 worker processes: {time.perf_counter() - t0:.2f} s wall, 16 runs')
    assert (outcome.out / 'results.csv').read_bytes() == local_table
    workers = {t['worker'] for t in outcome.tasks}
    assert workers <= set(pids) and len(outcome.tasks) == 8


def test_workers_of_another_version_are_refused(sweep_file, cluster, capsys, monkeypatch):
    """The client checks the workers' auv_nacfb version: one line, exit 2, nothing written."""
    scheduler_file, _ = cluster
    monkeypatch.setattr(sweep, '__version__', '9.9.9')
    out = sweep_file.parent / 'versions'
    assert cli.main(['sweep', str(sweep_file), '--out', str(out),
                     '--scheduler', scheduler_file]) == 2
    err = capsys.readouterr().err
    assert err.count('\n') == 1 and 'this client 9.9.9' in err, err
    assert not out.exists()


def test_a_killed_worker_has_its_tasks_rerun_and_the_table_is_unchanged(sweep_file,
                                                                        local_table,
                                                                        cluster):
    """SIGKILL one worker after the first task landed: its tasks run on the other."""
    scheduler_file, pids = cluster
    killed = []

    def kill_the_other_worker(result):
        if not killed:
            victim = next(a for a in pids if a != result['worker'])
            os.kill(pids[victim], signal.SIGKILL)
            killed.append(victim)

    stream = io.StringIO()
    t0 = time.perf_counter()
    outcome = run_sweep(sweep_file, sweep_file.parent / 'killed', scheduler=scheduler_file,
                        stream=stream, on_task=kill_the_other_worker)
    print(f'\nscheduler + 2 workers, one killed: {time.perf_counter() - t0:.2f} s wall')
    assert (outcome.out / 'results.csv').read_bytes() == local_table
    (victim,) = killed
    lines = [line for line in stream.getvalue().splitlines() if 'left' in line]
    assert lines and lines[0].startswith(f'worker {victim} left'), stream.getvalue()
    print(lines[0])
    rerun = [t for t in outcome.tasks if t['attempt'] > 1]
    assert rerun, outcome.tasks          # the victim had a task in flight
    survivor = next(a for a in pids if a != victim)
    assert all(t['worker'] == survivor for t in rerun)
    print(f"re-run elsewhere: tasks {[t['task'] for t in rerun]} on {survivor}")


def test_sigint_leaves_a_valid_table_and_resume_finishes_it(sweep_file, local_table,
                                                             cluster):
    """Ctrl-C after the first task landed; --resume runs exactly the missing runs."""
    scheduler_file, _ = cluster
    out = sweep_file.parent / 'interrupted'
    proc = subprocess.Popen([sys.executable, '-m', 'auv_nacfb.cli', 'sweep', str(sweep_file),
                             '--out', str(out), '--jobs', '1'], env=_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        results = out / 'results.csv'
        while time.monotonic() < deadline and proc.poll() is None:
            if results.is_file() and results.read_text().count('\n') >= 2:
                break
            time.sleep(0.02)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=START_TIMEOUT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    expanded = expand_sweep(sweep_file)
    partial = ResultsTable(out, expanded)
    kept, dropped = partial.load()
    assert dropped == 0 and 1 <= kept < 16
    assert (f'interrupted: {kept} of 16 runs done; resume with: auv-nacfb sweep {sweep_file}'
            f' --out {out} --resume') in stdout
    import pyarrow.parquet as pq
    assert [r['run_id'] for r in pq.read_table(out / 'results.parquet').to_pylist()] == \
        [r['run_id'] for r in partial.sorted_rows()]
    done = set(partial.rows)
    outcome = run_sweep(sweep_file, out, resume=True, scheduler=scheduler_file,
                        stream=io.StringIO())
    order = [r.spec.run_id for r in expanded.runs]
    assert outcome.ran == [i for i in order if i not in done]
    assert outcome.skipped == [i for i in order if i in done]
    print(f'\nSIGINT after {kept} runs; the resume ran {len(outcome.ran)}: {outcome.ran}')
    assert (out / 'results.csv').read_bytes() == local_table


#: 16 NACFB runs of 20 s in one task: the batched engine on a worker (MIN_BATCH_RUNS = 16).
BATCHED_SWEEP = """
sweep:
  name: batched
  set: ['sim.duration=20.0']
  controllers: [nacfb]
  seeds: {first: 0, count: 16}
  bags: false
  batch_size: 16
"""


def test_a_batched_task_moves_the_progress_bar_and_gives_the_runs_alone(tmp_path,
                                                                        monkeypatch):
    """One task of 16 runs on a worker: the bar moves mid-task, the KPIs are the runs alone's."""
    from auv_nacfb import sweep_report
    from auv_nacfb.core import closed_loop
    from auv_nacfb.core.metrics import compute_kpis, kpi_settings_from_config
    from auv_nacfb.core.scenario import Scenario
    monkeypatch.setattr(sweep_report, 'PROGRESS_PERIOD', 0.0)
    path = tmp_path / 'batched.yaml'
    path.write_text(BATCHED_SWEEP)
    shown = io.StringIO()
    outcome = run_sweep(path, tmp_path / 'out', jobs=1, stream=io.StringIO(),
                        progress_stream=shown)
    lines = shown.getvalue().splitlines()
    # a worker event at step 1000 of 2001: 16 * 1000 / 2001 = 7 runs' worth done
    assert any(line.startswith('sweep: 7/16 runs') for line in lines), lines
    assert lines[-1].startswith('sweep: 16/16 runs')
    runs = {r.spec.run_id: r for r in expand_sweep(path).runs}
    for row in outcome.rows[::5]:
        config = runs[row['run_id']].config
        scenario = Scenario.from_config(config)
        alone = sweep._flat_kpis(compute_kpis(closed_loop.run(scenario).log,
                                              tuple(scenario.vehicle.tau_max),
                                              kpi_settings_from_config(config)))
        for name, value in alone.items():
            if value is None:   # never converged in 20 s
                assert row[name] is None, name
            else:
                assert row[name] == pytest.approx(value, rel=1e-9, abs=1e-12), name


def test_batched_tables_do_not_depend_on_how_the_runs_are_batched(tmp_path):
    """32 runs as 2 tasks of 16 or 1 task of 32 (both batched): the same table, byte for byte.

    What a resumed or re-run task relies on: a run's floats do not depend on its batch.
    """
    path = tmp_path / 'split.yaml'
    path.write_text(BATCHED_SWEEP.replace('count: 16', 'count: 32')
                    .replace('batch_size: 16', 'batch_size: 32')
                    .replace('sim.duration=20.0', 'sim.duration=5.0'))
    whole = run_sweep(path, tmp_path / 'whole', jobs=1, stream=io.StringIO(),
                      progress_stream=io.StringIO())
    split = run_sweep(path, tmp_path / 'split', jobs=1, batch_size=16, stream=io.StringIO(),
                      progress_stream=io.StringIO())
    assert len(whole.tasks) == 1 and len(split.tasks) == 2
    assert ((tmp_path / 'whole' / 'results.csv').read_bytes()
            == (tmp_path / 'split' / 'results.csv').read_bytes())


def test_ctrl_c_in_the_middle_of_an_append_keeps_every_row_written(sweep_file, tmp_path,
                                                                    monkeypatch):
    """SIGINT right after a task's rows hit the disk: the partial table still holds them all.

    Ctrl-C is taken at the top of the sweep's loop only, never inside the table's append
    (between its file write and its rows: the rewrite would then lose or miss rows).
    """
    write = ResultsTable._write
    sent = []

    def write_then_ctrl_c(self, text):
        write(self, text)
        if not sent:
            sent.append(text)
            os.kill(os.getpid(), signal.SIGINT)
    monkeypatch.setattr(ResultsTable, '_write', write_then_ctrl_c)
    outcome = run_sweep(sweep_file, tmp_path / 'out', jobs=1, stream=io.StringIO(),
                        progress_stream=io.StringIO())
    assert outcome.interrupted and sent
    lines = (tmp_path / 'out' / 'results.csv').read_text().splitlines()
    on_disk = [line.split(',')[0] for line in lines[1:]]
    assert on_disk == [r['run_id'] for r in outcome.rows]
    assert len(on_disk) >= 2 and all(line.count(',') == lines[0].count(',') for line in lines)
