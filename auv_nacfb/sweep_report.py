"""What a study tells its user: progress with ETA, the summary table, figures, a cost estimate.

Used by :mod:`auv_nacfb.sweep` (``auv-nacfb sweep``; ``--dry-run`` prints :func:`estimate`):

- :class:`Progress`: a tqdm bar on a terminal, plain lines otherwise (logs, CI);
- :func:`summarise`, :func:`summary_markdown`: per (controller, grid point) and KPI the mean,
  std, worst, 5th / 50th / 95th percentiles, with the runs, failed and never-converged counts;
- :func:`write_figures`: the distribution of the KPIs per controller and, for each grid key,
  the KPIs against the grid value (``out/figures/*.png``);
- :func:`estimate`: the CPU time and disk use of a sweep before it runs.

How to read them: docs/study_report.md. matplotlib and tqdm are imported only where they
are used.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from auv_nacfb.core.errors import ConfigError

#: KPIs summarised per group: (name in runs.csv, how 'worst' is taken). Every one is an
#: error, a time or an effort: the largest is the worst.
SUMMARY_KPIS = (
    ('convergence_time_s', max), ('rms_s_m', max), ('rms_e_m', max), ('rms_h_m', max),
    ('rms_theta_e_deg', max), ('rms_psi_e_deg', max), ('rms_course_error_deg', max),
    ('max_abs_e_m', max), ('max_abs_h_m', max), ('energy_tau_u_N2s', max),
    ('saturated_fraction_after_30s', max),
)
#: The statistics of each KPI in the summary, in column order (``<kpi>_<stat>``); ``n`` is
#: the number of values behind them (runs minus the runs without a finite value).
SUMMARY_STATS = ('n', 'mean', 'std', 'worst', 'p5', 'p50', 'p95')
#: The percentiles of :data:`SUMMARY_STATS` (numpy's default 'linear' method, see summarise).
PERCENTILES = (5.0, 50.0, 95.0)
#: The KPIs shown in the Markdown summary (summary.csv has all of SUMMARY_KPIS).
MARKDOWN_KPIS = ('convergence_time_s', 'rms_s_m', 'rms_e_m', 'rms_h_m', 'rms_theta_e_deg',
                 'rms_psi_e_deg', 'rms_course_error_deg', 'saturated_fraction_after_30s')
#: Axis labels with units of the KPIs the figures draw (core/metrics.py: the rms are over the
#: steady window, metrics.steady_window, default 100-200 s).
FIGURE_KPIS = (
    ('convergence_time_s', 'convergence time (s)'),
    ('rms_e_m', 'steady rms e, cross-track (m)'),
    ('rms_h_m', 'steady rms h, vertical-track (m)'),
    ('rms_s_m', 'steady rms s, along-track (m)'),
)
#: Seconds between two plain progress lines (the last line is always printed).
PROGRESS_PERIOD = 5.0
#: Resolution of the sweep figures, dots per inch (small PNGs; plots.DPI is 120).
FIGURE_DPI = 90
#: Below this many runs per controller the distribution is drawn as points only (no violin).
VIOLIN_MIN_RUNS = 10
#: Grid values spanning more than this ratio get a logarithmic x axis.
LOG_AXIS_RATIO = 10.0


# --- progress ------------------------------------------------------------------------------

def _clock_text(seconds: float) -> str:
    """Format a duration as m:ss, or h:mm:ss from an hour."""
    whole = int(round(seconds))
    hours, rest = divmod(whole, 3600)
    minutes, secs = divmod(rest, 60)
    return f'{hours}:{minutes:02d}:{secs:02d}' if hours else f'{minutes}:{secs:02d}'


class Progress:
    """Report a sweep's progress: a tqdm bar on a terminal, plain lines otherwise.

    Plain lines (a log file, CI) look like
    ``sweep: 120/1000 runs (12 %), 38.5 runs/s, elapsed 0:03, ETA 0:23``; at most one per
    :data:`PROGRESS_PERIOD` seconds, and always the last (at ``done == total`` or
    :meth:`close`). Runs arrive in batches (a batched engine finishes a whole batch at once,
    a worker pool starts up first): the rate and the ETA are taken from the runs finished
    since the FIRST update over the time since it, so the start-up and the first batch's
    wait do not count; until a second update there is no rate and the ETA is '?'.

    Parameters
    ----------
    total : int
        Runs in the sweep (>= 0).
    stream : file-like, optional
        Where to write; None (the default): sys.stderr at the call, so that stdout stays
        the table (and pytest's capture sees it).
    label : str
        The line's prefix.
    clock : callable
        Monotonic seconds (tests inject a fake clock).
    """

    def __init__(self, total: int, stream: Any = None, label: str = 'sweep',
                 clock: Callable[[], float] = time.monotonic) -> None:
        if isinstance(total, bool) or not isinstance(total, int) or total < 0:
            raise ConfigError('Progress.total', total, 'must be an integer >= 0')
        stream = sys.stderr if stream is None else stream
        self.total, self.stream, self.label, self.clock = total, stream, label, clock
        self.start = clock()
        self.done = 0
        self._first: tuple[float, int] | None = None  # (time, done) of the first update
        self._printed_at: float | None = None
        self._printed_done: int | None = None
        self._closed = False
        isatty = getattr(stream, 'isatty', None)
        self._bar = None
        if callable(isatty) and isatty():
            from tqdm import tqdm
            self._bar = tqdm(total=total, file=stream, desc=label, unit='run',
                             dynamic_ncols=True)

    def rate(self, now: float) -> float | None:
        """Return runs per second since the first update (None before a second one)."""
        if self._first is None:
            return None
        t_first, done_first = self._first
        if now <= t_first or self.done <= done_first:
            return None
        return (self.done - done_first) / (now - t_first)

    def line(self, now: float) -> str:
        """Return the plain progress line at time ``now``."""
        share = 100.0 * self.done / self.total if self.total else 100.0
        rate = self.rate(now)
        remaining = self.total - self.done
        if remaining == 0:
            eta = '0:00'
        else:
            eta = '?' if rate is None else _clock_text(remaining / rate)
        rate_text = '? runs/s' if rate is None else f'{rate:.3g} runs/s'
        return (f'{self.label}: {self.done}/{self.total} runs ({share:.0f} %), {rate_text}, '
                f'elapsed {_clock_text(now - self.start)}, ETA {eta}')

    def update(self, done: int) -> None:
        """Record that ``done`` runs have finished so far (monotonic, <= total)."""
        if isinstance(done, bool) or not isinstance(done, int):
            raise ConfigError('Progress.update done', done, 'must be an integer')
        if done < self.done or done > self.total:
            raise ConfigError('Progress.update done', done,
                              f'must be in [{self.done}, {self.total}] (runs finished so far)')
        now = self.clock()
        self.done = done
        if self._first is None:
            self._first = (now, done)
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            return
        due = self._printed_at is None or now - self._printed_at >= PROGRESS_PERIOD
        if due or done == self.total:
            self._print(now)

    def _print(self, now: float) -> None:
        print(self.line(now), file=self.stream, flush=True)
        self._printed_at, self._printed_done = now, self.done

    def close(self) -> None:
        """Print the last state (if not printed yet) and close the bar; idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._bar is not None:
            self._bar.close()
        elif self._printed_done != self.done or self._printed_at is None:
            self._print(self.clock())

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --- summary -------------------------------------------------------------------------------

def _number(value: object) -> float | None:
    """Return a KPI as a float, or None when it is missing or not finite.

    Rows come from sweep.execute (float or None) or are read back from runs.csv (strings,
    '' for None) or Parquet (NaN for None).
    """
    if value is None or value == '':
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def summarise(rows: Sequence[Mapping], grid_keys: Sequence[str]) -> list[dict]:
    """Summarise each KPI per (controller, grid point) over the runs (the seeds).

    Parameters
    ----------
    rows : sequence of mapping
        One row per run (runs.csv): ``controller``, ``status``, the grid keys and the KPIs
        of :data:`SUMMARY_KPIS`.
    grid_keys : sequence of str
        The grid parameters (dotted names), the columns that form a group with the
        controller.

    Returns
    -------
    list of dict
        One entry per group, in the order the groups first appear: ``controller``, the grid
        values, ``runs``, ``failed`` (status other than 'ok'), ``never_converged``
        (convergence_time_s None), then for every KPI ``<kpi>_<stat>`` for the stats of
        :data:`SUMMARY_STATS`. The statistics are over the runs with a finite value only: a
        never-converged run (convergence time None) is counted in ``never_converged`` and
        left out of the convergence time's mean and percentiles, not averaged in as a
        number; ``<kpi>_n`` is how many values remain (all stats None when 0). std is the
        population standard deviation (numpy ``ddof=0``); p5, p50, p95 are
        ``numpy.percentile`` with its default 'linear' method (the value at rank
        ``q / 100 * (n - 1)``, interpolated between the two nearest sorted values).
    """
    groups: dict[tuple, list[Mapping]] = {}
    for row in rows:
        groups.setdefault((row['controller'], *(row[k] for k in grid_keys)), []).append(row)
    table = []
    for key, members in groups.items():
        entry = {'controller': key[0], **dict(zip(grid_keys, key[1:], strict=True)),
                 'runs': len(members),
                 'failed': sum(1 for m in members if m['status'] != 'ok'),
                 'never_converged': sum(1 for m in members
                                        if _number(m.get('convergence_time_s')) is None)}
        for name, worst in SUMMARY_KPIS:
            values = [v for v in (_number(m.get(name)) for m in members) if v is not None]
            entry[f'{name}_n'] = len(values)
            if not values:
                entry.update({f'{name}_{stat}': None for stat in SUMMARY_STATS[1:]})
                continue
            array = np.asarray(values, dtype=float)
            p5, p50, p95 = (float(p) for p in np.percentile(array, PERCENTILES))
            entry.update({f'{name}_mean': float(np.mean(array)),
                          f'{name}_std': float(np.std(array)),
                          f'{name}_worst': float(worst(values)),
                          f'{name}_p5': p5, f'{name}_p50': p50, f'{name}_p95': p95})
        table.append(entry)
    return table


def _fmt(value: object) -> str:
    if value is None:
        return 'n/a'
    if isinstance(value, float):
        return f'{value:.3g}'
    return str(value)


#: The legend printed under the Markdown summary.
SUMMARY_LEGEND = (
    'Cells: mean ± std; median [p5, p95]; worst, over the runs of the row (std: population; '
    'percentiles: numpy linear). Never-converged runs are counted in "never conv." and left '
    'out of the convergence-time statistics (not averaged); "failed" runs stopped early '
    '(pitch guard, non-finite state). docs/study_report.md explains every column.')


def summary_markdown(table: Sequence[Mapping], grid_keys: Sequence[str]) -> str:
    """Format a :func:`summarise` table as Markdown, the legend under it.

    Each KPI cell of :data:`MARKDOWN_KPIS` reads ``mean ± std; median [p5, p95]; worst``.
    """
    head = ['controller', *grid_keys, 'runs', 'failed', 'never conv.', *MARKDOWN_KPIS]
    lines = ['| ' + ' | '.join(head) + ' |', '|' + '---|' * len(head)]
    for e in table:
        cells = [str(e['controller']), *(_fmt(e[k]) for k in grid_keys), str(e['runs']),
                 str(e['failed']), str(e['never_converged'])]
        for n in MARKDOWN_KPIS:
            if e[f'{n}_n'] == 0:
                cells.append('n/a')
                continue
            cells.append(f"{_fmt(e[f'{n}_mean'])} ± {_fmt(e[f'{n}_std'])}; "
                         f"{_fmt(e[f'{n}_p50'])} [{_fmt(e[f'{n}_p5'])}, {_fmt(e[f'{n}_p95'])}]"
                         f"; {_fmt(e[f'{n}_worst'])}")
        lines.append('| ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n\n' + SUMMARY_LEGEND


# --- figures -------------------------------------------------------------------------------

def _grid_value(value: object) -> object:
    """Return a grid value as a float when it is a number (runs.csv holds strings)."""
    if isinstance(value, bool):
        return value
    if isinstance(value, (int, float)):
        return float(value)
    try:
        return float(str(value))
    except ValueError:
        return value


def log_axis(values: Sequence[object]) -> bool:
    """Return whether grid values need a log axis: all positive numbers spanning > 10x."""
    numbers = [v for v in values if isinstance(v, (int, float)) and not isinstance(v, bool)]
    if len(numbers) != len(values) or not numbers or min(numbers) <= 0:
        return False
    return max(numbers) / min(numbers) > LOG_AXIS_RATIO


def _controllers(rows: Sequence[Mapping]) -> list[str]:
    """Return the controllers in the order they first appear."""
    return list(dict.fromkeys(str(r['controller']) for r in rows))


def _save_figure(fig: Any, target: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(target, dpi=FIGURE_DPI)
    plt.close(fig)
    return target


def _pyplot() -> Any:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def _kpi_axes(plt: Any, title: str) -> tuple[Any, list[Any]]:
    """Return a figure of one panel per :data:`FIGURE_KPIS` (2 x 2) and its axes."""
    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.5), layout='constrained')
    fig.suptitle(title)
    return fig, list(axes.flat)


def _unit(label: str) -> str:
    return label[label.rindex('(') + 1:-1]


def figure_distributions(rows: Sequence[Mapping], target: Path) -> Path:
    """Draw each KPI's distribution per controller (points, a violin from VIOLIN_MIN_RUNS)."""
    plt = _pyplot()
    controllers = _controllers(rows)
    fig, axes = _kpi_axes(plt, f'KPI distributions per controller: {len(rows)} runs, every '
                               'grid point and seed pooled (black bar: median)')
    jitter = np.random.default_rng(0)  # only spreads the points sideways
    for ax, (name, label) in zip(axes, FIGURE_KPIS, strict=True):
        ticks, missing = [], 0
        for i, controller in enumerate(controllers):
            members = [r for r in rows if str(r['controller']) == controller]
            values = np.array([v for v in (_number(r.get(name)) for r in members)
                               if v is not None])
            missing += len(members) - len(values)
            ticks.append(f'{controller}\n{len(values)} runs' if name != 'convergence_time_s'
                         else f'{controller}\nnever {len(members) - len(values)}/{len(members)}')
            if values.size == 0:
                continue
            colour = f'C{i % 10}'
            if values.size >= VIOLIN_MIN_RUNS and np.ptp(values) > 0:
                parts = ax.violinplot(values, positions=[i], widths=0.8, showextrema=False)
                for body in parts['bodies']:
                    body.set_facecolor(colour)
                    body.set_alpha(0.25)
            ax.scatter(i + jitter.uniform(-0.12, 0.12, values.size), values, s=10,
                       color=colour, alpha=0.7, linewidths=0)
            ax.hlines(np.median(values), i - 0.3, i + 0.3, color='k', linewidth=1.5)
        ax.set_xticks(range(len(controllers)), ticks)
        ax.set_xlim(-0.6, len(controllers) - 0.4)
        ax.set_ylabel(_unit(label))
        ax.grid(True, axis='y', alpha=0.3)
        if name == 'convergence_time_s':
            ax.set_title(f'{label}: never converged {missing} of {len(rows)}')
        else:
            ax.set_title(label)
    return _save_figure(fig, target)


def figure_sensitivity(rows: Sequence[Mapping], key: str, target: Path) -> Path:
    """Draw each KPI's median and p5-p95 band against the grid value ``key``, per controller.

    Runs at the same value of ``key`` are pooled over the seeds and the other grid keys.
    """
    plt = _pyplot()
    controllers = _controllers(rows)
    values = list(dict.fromkeys(_grid_value(r[key]) for r in rows))
    numeric = all(isinstance(v, float) for v in values)
    if numeric:
        values.sort()
        positions = values
    else:
        positions = list(range(len(values)))
    cells: dict[tuple[str, object], list[Mapping]] = {}  # (controller, value) -> runs
    for r in rows:
        cells.setdefault((str(r['controller']), _grid_value(r[key])), []).append(r)
    fig, axes = _kpi_axes(plt, f'Sensitivity to {key}: median (line) and p5-p95 (band) of '
                               'the runs at each value')
    for ax, (name, label) in zip(axes, FIGURE_KPIS, strict=True):
        for i, controller in enumerate(controllers):
            colour = f'C{i % 10}'
            xs, mid, low, high = [], [], [], []
            for x, value in zip(positions, values, strict=True):
                kpis = [v for v in (_number(r.get(name))
                                    for r in cells.get((controller, value), ()))
                        if v is not None]
                if kpis:
                    p5, p50, p95 = np.percentile(kpis, PERCENTILES)
                    xs.append(x)
                    mid.append(p50)
                    low.append(p5)
                    high.append(p95)
            if xs:
                ax.plot(xs, mid, marker='o', color=colour, label=controller)
                ax.fill_between(xs, low, high, color=colour, alpha=0.2, linewidth=0)
        if log_axis(values):
            ax.set_xscale('log')
        if not numeric:
            ax.set_xticks(positions, [str(v) for v in values])
        ax.set_xlabel(key)
        ax.set_ylabel(_unit(label))
        missing = sum(1 for r in rows if _number(r.get(name)) is None)
        if name == 'convergence_time_s':
            ax.set_title(f'{label}: {missing} never converged, left out')
        else:
            ax.set_title(label)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc='outside right center', title='controller')
    return _save_figure(fig, target)


def write_figures(rows: Sequence[Mapping], grid_keys: Sequence[str], out: Path) -> list[Path]:
    """Draw the study's figures into ``out/figures``.

    Parameters
    ----------
    rows : sequence of mapping
        The runs (runs.csv rows, as written or read back as strings).
    grid_keys : sequence of str
        The grid parameters; one sensitivity figure each.
    out : Path
        The sweep's output directory.

    Returns
    -------
    list of pathlib.Path
        ``figures/distributions.png`` then ``figures/sensitivity_<key>.png`` per grid key.
    """
    if not rows:
        raise ConfigError('write_figures rows', 0, 'must hold at least one run')
    for key in grid_keys:
        if any(key not in r for r in rows):
            raise ConfigError('write_figures grid_keys', key, 'is not a column of every row')
    folder = Path(out) / 'figures'
    folder.mkdir(parents=True, exist_ok=True)
    paths = [figure_distributions(rows, folder / 'distributions.png')]
    paths += [figure_sensitivity(rows, key, folder / f'sensitivity_{key}.png')
              for key in grid_keys]
    return paths


# --- estimate ------------------------------------------------------------------------------

#: CPU s per run-step of one scalar sweep member (sweep.execute without a bag: configuration,
#: closed_loop.run of the paper's 200 s NACFB scenario, KPIs, metrics.json), 40.5e-6 s (0.81 s
#: per 20000 steps; SMC and backstepping are about 35 % cheaper). Measured with
#: ``time.process_time()`` around ``sweep.execute(load_sweep('config/sweeps/
#: paper_comparison.yaml')[1][0], out, False)``, best of 3 after a warm-up.
SCALAR_CPU_S_PER_RUN_STEP = 40.5e-6
#: A batched task of N runs costs (BATCHED_US_PER_RUN_STEP + BATCHED_US_PER_STEP / N) us per
#: run-step, its KPIs included: the fit of ``python -m auv_nacfb.bench_batch --no-monte-carlo``
#: (CPU us per run-step 502, 131, 30.9, 9.8, 4.8, 3.4, 3.3 at N = 1, 4, 16, 64, 250, 500,
#: 1000: 2.5 + 456 / N within 10 %), its constant raised to what a Dask worker measured:
#: the 2 tasks of 500 NACFB runs x 20001 steps of ``auv-nacfb sweep
#: config/sweeps/monte_carlo_1000.yaml`` took 42-45 s each (tasks.csv wall_s), 4.3 us.
BATCHED_US_PER_RUN_STEP = 3.3
#: The per-step cost of a batch whatever its size (numpy's per-call overhead), us.
BATCHED_US_PER_STEP = 460.0
#: CPU s per step of writing a run's bag (bag.writer.write_run_bag, uncompressed as sweep
#: writes it): 0.544 s for the 20001 rows of the 200 s NACFB run, best of 2.
BAG_CPU_S_PER_STEP = 27.2e-6
#: Bag bytes per step, uncompressed (sweep calls write_run_bag without compress): a 20 s run
#: (2001 rows) writes 4 185 205 B, a 0.1 s run (11 rows) 217 517 B: (4185205 - 217517) /
#: 1990 = 1994 B per step on top of BAG_FIXED_BYTES (the desired path, metadata, schemas).
#: Checked: the 200 s bag is 40 073 051 B, this model says 40 099 511 (+0.07 %).
BAG_BYTES_PER_STEP = 1994
#: Bag bytes of a run independent of its length (the 0.1 s run's bag above).
BAG_FIXED_BYTES = 217_517
#: runs.csv bytes per run: 251 B per row of the inertia_error sweep (one grid key, 17
#: columns); ``auv-nacfb sweep config/sweeps/inertia_error.yaml --out /tmp/x`` then the mean
#: line length of /tmp/x/runs.csv.
CSV_BYTES_PER_RUN = 251
#: Parquet bytes per run: the same 90 rows written by pyarrow.parquet.write_table (snappy,
#: the default) are 14 627 B, 163 B per row (a larger table compresses better).
PARQUET_BYTES_PER_RUN = 163
#: metrics.json bytes per run: the mean of the 90 files of the same sweep (2297 B).
METRICS_JSON_BYTES_PER_RUN = 2297
#: Wall s of a sweep besides its runs: the interpreter, the imports, the worker pool, the
#: summary. ``time auv-nacfb sweep one.yaml --jobs 2`` of one 0.1 s NACFB run: 0.90 s.
SWEEP_STARTUP_S = 0.9
#: The engines :func:`estimate` knows.
ENGINES = ('scalar', 'batched')


class Estimate(NamedTuple):
    """A sweep's estimated wall time (s) and disk use (bytes) on this machine."""

    seconds: float
    disk_bytes: int

    def describe(self) -> str:
        """Return the estimate as ``--dry-run`` prints it, e.g. 'about 6:46 (406 s), 2.7 MB'."""
        size, unit = float(self.disk_bytes), 'B'
        for bigger in ('kB', 'MB', 'GB', 'TB'):
            if size < 1000.0:
                break
            size, unit = size / 1000.0, bigger
        amount = f'{size:.0f} {unit}' if unit == 'B' else f'{size:.1f} {unit}'
        return (f'about {_clock_text(self.seconds)} ({self.seconds:.0f} s) wall, '
                f'{amount} on disk')


def _count(value: object, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ConfigError(f'estimate {name}', value, f'must be an integer >= {low}')
    return int(value)


def estimate(n_runs: int, n_steps: int, bags: bool, workers: int, engine: str,
             batch_size: int | None = None) -> Estimate:
    """Estimate a sweep's wall time and disk use before it runs (``--dry-run``).

    ``seconds = n_runs * n_steps * cost / workers + SWEEP_STARTUP_S``, the cost per
    run-step being :data:`SCALAR_CPU_S_PER_RUN_STEP` or, batched in tasks of ``batch_size``
    runs (default: the runs spread evenly over the workers), :data:`BATCHED_US_PER_RUN_STEP`
    + :data:`BATCHED_US_PER_STEP` / ``batch_size``, plus :data:`BAG_CPU_S_PER_STEP` with
    bags; batched, the tasks run in rounds of ``workers`` (a round costs its largest task).
    It assumes ``workers`` free cores (a shared machine is slower) and the NACFB cost (the
    dearest controller). Disk: the results table (CSV and Parquet) and metrics.json per run,
    plus each bag (:data:`BAG_FIXED_BYTES` and :data:`BAG_BYTES_PER_STEP` per step).

    Parameters
    ----------
    n_runs : int
        Runs in the sweep (>= 0).
    n_steps : int
        Steps per run, duration / dt (>= 1).
    bags : bool
        Whether every run writes a bag.
    workers : int
        Worker processes (cores) running at the same time (>= 1).
    engine : str
        'scalar' (one process per run) or 'batched' (core/batch).
    batch_size : int or None
        Runs per batched task (>= 1); None: ``n_runs / workers``, rounded up.

    Returns
    -------
    Estimate
        (seconds, disk_bytes).
    """
    n_runs = _count(n_runs, 'n_runs', 0)
    n_steps = _count(n_steps, 'n_steps', 1)
    workers = _count(workers, 'workers', 1)
    if not isinstance(bags, bool):
        raise ConfigError('estimate bags', bags, 'must be true or false')
    if engine not in ENGINES:
        raise ConfigError('estimate engine', engine, 'must be one of ' + ', '.join(ENGINES))
    if engine == 'scalar':
        cost = SCALAR_CPU_S_PER_RUN_STEP + (BAG_CPU_S_PER_STEP if bags else 0.0)
        seconds = n_runs * n_steps * cost / workers + SWEEP_STARTUP_S
    else:
        size = (max(1, -(-n_runs // workers)) if batch_size is None
                else _count(batch_size, 'batch_size', 1))
        size = min(size, max(n_runs, 1))
        cost = ((BATCHED_US_PER_RUN_STEP + BATCHED_US_PER_STEP / size) * 1e-6
                + (BAG_CPU_S_PER_STEP if bags else 0.0))
        n_tasks = -(-n_runs // size)                     # ceil
        rounds = -(-n_tasks // workers)                  # tasks run `workers` at a time
        seconds = rounds * size * n_steps * cost + SWEEP_STARTUP_S
    per_run = CSV_BYTES_PER_RUN + PARQUET_BYTES_PER_RUN + METRICS_JSON_BYTES_PER_RUN
    if bags:
        per_run += BAG_FIXED_BYTES + BAG_BYTES_PER_STEP * n_steps
    return Estimate(seconds, n_runs * per_run)
