"""sweep_report: progress lines, the summary against numpy and hand values, figures, estimate."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.sweep_report import (
    PROGRESS_PERIOD,
    SUMMARY_KPIS,
    SUMMARY_STATS,
    SWEEP_STARTUP_S,
    Estimate,
    Progress,
    estimate,
    log_axis,
    summarise,
    summary_markdown,
    write_figures,
)

KEY = 'controller.nominal_inertia_scale'


def _row(controller: str, value: object, seed: int, status: str = 'ok', **kpis) -> dict:
    """Return a runs.csv row, every KPI 1.0 unless given."""
    row = {'run_id': f'{controller}_{value}_seed{seed}', 'controller': controller,
           'seed': seed, KEY: value, 'status': status}
    row.update({name: 1.0 for name, _ in SUMMARY_KPIS})
    row.update(kpis)
    return row


# --- progress ------------------------------------------------------------------------------

class FakeClock:
    """Monotonic seconds the test sets."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        """Return the time the test set."""
        return self.now


class Tty(io.StringIO):
    """A stream that says it is a terminal."""

    def isatty(self) -> bool:
        """Say yes."""
        return True


def test_plain_progress_lines_give_rate_and_eta_from_the_first_update():
    """120 runs in the 3 s after the first batch: 40 runs/s, 780 runs left -> ETA 0:20."""
    clock, stream = FakeClock(), io.StringIO()
    progress = Progress(1000, stream=stream, clock=clock)
    clock.now = 1.0
    progress.update(100)            # the first batch: no rate yet (start-up does not count)
    clock.now = 4.0
    progress.update(220)            # < PROGRESS_PERIOD after the first line: not printed
    assert progress.line(4.0) == ('sweep: 220/1000 runs (22 %), 40 runs/s, elapsed 0:04, '
                                  'ETA 0:20')
    clock.now = 1.0 + PROGRESS_PERIOD
    progress.update(340)            # 240 runs in 5 s = 48 runs/s, 660 left: 13.75 s
    clock.now = 7.0
    progress.update(1000)           # the last is always printed
    progress.close()
    lines = stream.getvalue().splitlines()
    assert lines == ['sweep: 100/1000 runs (10 %), ? runs/s, elapsed 0:01, ETA ?',
                     'sweep: 340/1000 runs (34 %), 48 runs/s, elapsed 0:06, ETA 0:14',
                     'sweep: 1000/1000 runs (100 %), 150 runs/s, elapsed 0:07, ETA 0:00']


def test_close_prints_the_last_state_once_and_a_long_eta_has_hours():
    """An interrupted sweep (close before the end) still ends on its true count."""
    clock, stream = FakeClock(), io.StringIO()
    with Progress(100000, stream=stream, label='study', clock=clock) as progress:
        progress.update(0)
        clock.now = 2.0
        progress.update(1)          # 1 run in 2 s: 99999 runs left = 55:33:18
        assert progress.line(2.0).endswith('0.5 runs/s, elapsed 0:02, ETA 55:33:18')
    progress.close()
    lines = stream.getvalue().splitlines()
    assert len(lines) == 2 and lines[-1].startswith('study: 1/100000 runs (0 %)')


def test_progress_refuses_a_count_that_goes_back_or_past_the_total():
    """Done is the runs finished so far: never fewer than before, never more than total."""
    progress = Progress(10, stream=io.StringIO(), clock=FakeClock())
    progress.update(5)
    with pytest.raises(ConfigError, match='Progress.update done'):
        progress.update(4)
    with pytest.raises(ConfigError, match='Progress.update done'):
        progress.update(11)
    with pytest.raises(ConfigError, match='Progress.total'):
        Progress(-1, stream=io.StringIO())


def test_by_default_the_lines_go_to_stderr(capsys):
    """Stdout stays the summary table."""
    progress = Progress(2, clock=FakeClock())
    progress.update(2)
    captured = capsys.readouterr()
    assert captured.out == '' and captured.err.startswith('sweep: 2/2 runs (100 %)')


def test_a_terminal_gets_a_tqdm_bar_not_lines():
    """A stream that is a tty gets the bar (redrawn with carriage returns)."""
    stream = Tty()
    progress = Progress(8, stream=stream)
    for done in (2, 8):
        progress.update(done)
    progress.close()
    text = stream.getvalue()
    assert '8/8' in text and '\r' in text        # tqdm redraws in place
    assert 'runs (' not in text                  # no plain line


# --- summary -------------------------------------------------------------------------------

def test_summary_statistics_by_hand_and_by_numpy():
    """RMS e 1..5: mean 3, std sqrt 2, p5 1.2, median 3, p95 4.8 (rank q/100 * 4)."""
    rows = [_row('nacfb', 1.0, seed, rms_e_m=float(seed + 1)) for seed in range(5)]
    entry, = summarise(rows, [KEY])
    values = np.arange(1.0, 6.0)
    expected = {'n': 5, 'mean': 3.0, 'std': math.sqrt(2.0), 'worst': 5.0,
                'p5': 1.2, 'p50': 3.0, 'p95': 4.8}
    for stat, value in expected.items():
        assert entry[f'rms_e_m_{stat}'] == pytest.approx(value, rel=1e-12)
    assert [entry['rms_e_m_p5'], entry['rms_e_m_p50'], entry['rms_e_m_p95']] == \
        pytest.approx(np.percentile(values, [5, 50, 95]), rel=1e-15)
    assert entry['rms_e_m_std'] == pytest.approx(np.std(values), rel=1e-15)
    assert (entry['controller'], entry[KEY], entry['runs'], entry['failed'],
            entry['never_converged']) == ('nacfb', 1.0, 5, 0, 0)


def test_an_even_count_interpolates_and_never_converged_runs_are_counted_not_averaged():
    """Convergence 10, 20, 30, 40 s and two never: median 25, p5 11.5, p95 38.5, mean 25."""
    times = [10.0, None, 20.0, 30.0, '', 40.0]          # '' is None read back from runs.csv
    rows = [_row('smc', 0.7, seed, convergence_time_s=t,
                 status='pitch_guard' if seed == 1 else 'ok') for seed, t in enumerate(times)]
    entry, = summarise(rows, [KEY])
    assert (entry['runs'], entry['failed'], entry['never_converged']) == (6, 1, 2)
    assert entry['convergence_time_s_n'] == 4
    assert entry['convergence_time_s_mean'] == pytest.approx(25.0)
    assert entry['convergence_time_s_p50'] == pytest.approx(25.0)
    assert entry['convergence_time_s_p5'] == pytest.approx(11.5)      # 10 + 0.15 * 10
    assert entry['convergence_time_s_p95'] == pytest.approx(38.5)     # 30 + 0.85 * 10
    assert entry['convergence_time_s_worst'] == 40.0
    assert entry['rms_e_m_n'] == 6


def test_a_kpi_without_any_value_has_no_statistics_and_reads_na():
    """No run converged: the convergence statistics are None, n/a in the table."""
    rows = [_row('nacfb', 1.0, seed, convergence_time_s=None) for seed in range(3)]
    entry, = summarise(rows, [KEY])
    assert entry['never_converged'] == 3 and entry['convergence_time_s_n'] == 0
    assert all(entry[f'convergence_time_s_{s}'] is None for s in SUMMARY_STATS[1:])
    row_line = summary_markdown([entry], [KEY]).splitlines()[2]
    assert row_line.startswith('| nacfb | 1 | 3 | 0 | 3 | n/a | 1 ± 0; 1 [1, 1]; 1 |')


def test_groups_by_controller_and_grid_point_and_csv_rows_give_the_same_table(tmp_path):
    """2 controllers x 3 grid values x 2 seeds; the table from runs.csv strings is equal."""
    from auv_nacfb.sweep import write_csv

    rows = [_row(c, v, s, rms_h_m=0.1 * s + v, convergence_time_s=None if s else 12.5)
            for c in ('nacfb', 'smc') for v in (0.7, 1.0, 1.3) for s in (0, 1)]
    table = summarise(rows, [KEY])
    assert [(e['controller'], e[KEY]) for e in table] == [
        (c, v) for c in ('nacfb', 'smc') for v in (0.7, 1.0, 1.3)]
    assert all(e['runs'] == 2 and e['never_converged'] == 1 for e in table)
    assert table[1]['rms_h_m_mean'] == pytest.approx(1.05)
    write_csv(tmp_path / 'runs.csv', rows)
    with (tmp_path / 'runs.csv').open() as f:
        back = summarise(list(csv.DictReader(f)), [KEY])
    for a, b in zip(table, back, strict=True):
        assert {k: v for k, v in a.items() if k not in ('controller', KEY)} == \
            {k: v for k, v in b.items() if k not in ('controller', KEY)}


def test_summary_markdown_cells_read_mean_std_median_band_worst():
    """The cell of rms e 1..5 and the legend under the table."""
    rows = [_row('nacfb', 1.0, seed, rms_e_m=float(seed + 1)) for seed in range(5)]
    text = summary_markdown(summarise(rows, [KEY]), [KEY])
    lines = text.splitlines()
    assert lines[0].startswith('| controller | controller.nominal_inertia_scale | runs | '
                               'failed | never conv. |')
    assert '| 3 ± 1.41; 3 [1.2, 4.8]; 5 |' in lines[2]
    assert 'Never-converged runs are counted' in text and 'numpy linear' in text


# --- figures -------------------------------------------------------------------------------

def test_figures_of_two_controllers_on_three_grid_values_are_written(tmp_path):
    """distributions.png and one sensitivity figure per grid key, non-empty PNGs."""
    rng = np.random.default_rng(1)
    rows = [_row(c, v, s, convergence_time_s=None if (c, s) == ('smc', 0) else
                 float(30 + 10 * v + rng.normal()),
                 rms_e_m=float(0.05 * v + 0.01 * rng.random()),
                 rms_h_m=float(0.01 + 0.001 * rng.random()), rms_s_m=float(rng.random()))
            for c in ('nacfb', 'smc') for v in (0.1, 1.0, 10.0) for s in range(12)]
    paths = write_figures(rows, [KEY], tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in paths] == [
        'figures/distributions.png', f'figures/sensitivity_{KEY}.png']
    for path in paths:
        data = path.read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 20000


def test_figures_take_rows_read_back_as_strings_and_non_numeric_grid_values(tmp_path):
    """Rows of strings (runs.csv read back) and a grid of names draw; a missing key fails."""
    rows = [dict(_row(c, v, s), **{KEY: str(v), 'path.type': p})
            for c in ('nacfb', 'smc') for v in (0.7, 1.3) for p in ('helix', 'spiral')
            for s in range(2)]
    rows = [{k: str(v) for k, v in r.items()} for r in rows]
    paths = write_figures(rows, [KEY, 'path.type'], tmp_path)
    assert all(p.stat().st_size > 0 for p in paths) and len(paths) == 3
    with pytest.raises(ConfigError, match='grid_keys'):
        write_figures(rows, ['sim.dt'], tmp_path)


def test_the_x_axis_is_logarithmic_beyond_a_tenfold_span():
    """Only positive numbers spanning more than 10x."""
    assert log_axis([0.1, 1.0, 10.0]) and log_axis([1.0, 11.0])
    assert not log_axis([0.7, 1.0, 1.3]) and not log_axis([1.0, 10.0])
    assert not log_axis([-1.0, 100.0]) and not log_axis(['helix', 'spiral'])


# --- estimate ------------------------------------------------------------------------------

def test_the_estimate_grows_with_runs_steps_and_bags_and_shrinks_with_workers():
    """More runs, steps or bags cost more; more workers or the batched engine less."""
    base = estimate(100, 20000, False, 2, 'scalar')
    assert isinstance(base, Estimate)
    assert estimate(200, 20000, False, 2, 'scalar').seconds > base.seconds
    assert estimate(100, 40000, False, 2, 'scalar').seconds > base.seconds
    assert estimate(100, 20000, True, 2, 'scalar').seconds > base.seconds
    assert estimate(100, 20000, False, 4, 'scalar').seconds < base.seconds
    assert estimate(100, 20000, False, 2, 'batched').seconds < base.seconds
    assert estimate(200, 20000, False, 2, 'scalar').disk_bytes == 2 * base.disk_bytes
    assert estimate(100, 20000, True, 2, 'scalar').disk_bytes > 100 * base.disk_bytes
    assert estimate(0, 20000, True, 2, 'scalar').disk_bytes == 0
    assert Estimate(405.9, 2_711_000).describe() == 'about 6:46 (406 s) wall, 2.7 MB on disk'
    assert Estimate(3.0, 999).describe() == 'about 0:03 (3 s) wall, 999 B on disk'


def test_the_estimate_is_sane_against_the_issue_and_a_real_bag(tmp_path):
    """Check 1000 scalar 200 s runs on 2 cores (minutes) and a real 5 s run's bag bytes.

    The issue measured about 13 min for that study with the process pool's overheads.
    """
    from auv_nacfb.bag.writer import write_run_bag
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.closed_loop import run
    from auv_nacfb.core.scenario import Scenario
    from auv_nacfb.provenance import run_metadata

    assert 4 * 60 < estimate(1000, 20000, False, 2, 'scalar').seconds < 20 * 60
    scenario = Scenario.from_config(resolve_config([], ['sim.duration=5.0']))
    result = run(scenario)
    metadata = run_metadata(scenario, 'nacfb', result.status, source='auv-nacfb sweep')
    write_run_bag(tmp_path / 'bag', result.log, scenario.desired_path_points(), metadata)
    written = sum(p.stat().st_size for p in (tmp_path / 'bag').rglob('*') if p.is_file())
    with_bag = estimate(1, result.log.n, True, 1, 'scalar').disk_bytes
    without = estimate(1, result.log.n, False, 1, 'scalar').disk_bytes
    assert with_bag - without == pytest.approx(written, rel=0.05)


@pytest.mark.parametrize(('args', 'name'), [
    ((10, 100, False, 0, 'scalar'), 'workers'),
    ((-1, 100, False, 1, 'scalar'), 'n_runs'),
    ((10, 0, False, 1, 'scalar'), 'n_steps'),
    ((10, 100, 'yes', 1, 'scalar'), 'bags'),
    ((10, 100, False, 1, 'gpu'), 'engine'),
])
def test_the_estimate_refuses_bad_input_naming_the_parameter(args, name):
    """One ConfigError naming the parameter."""
    with pytest.raises(ConfigError, match=f'estimate {name}'):
        estimate(*args)


def test_the_batched_estimate_follows_the_batch_size_and_the_rounds_of_tasks():
    """Small batches cost more per run-step; tasks beyond the workers run in more rounds."""
    from auv_nacfb.sweep_report import BATCHED_US_PER_RUN_STEP, BATCHED_US_PER_STEP
    big = estimate(1000, 20000, False, 2, 'batched', 500).seconds
    small = estimate(1000, 20000, False, 2, 'batched', 50).seconds
    assert small > big
    per_run_step = (BATCHED_US_PER_RUN_STEP + BATCHED_US_PER_STEP / 500) * 1e-6
    assert big == pytest.approx(500 * 20000 * per_run_step + SWEEP_STARTUP_S)
    # three tasks of 30 on two workers: two rounds
    three = estimate(90, 20000, False, 2, 'batched', 30).seconds
    per_run_step = (BATCHED_US_PER_RUN_STEP + BATCHED_US_PER_STEP / 30) * 1e-6
    assert three == pytest.approx(2 * 30 * 20000 * per_run_step + SWEEP_STARTUP_S)
