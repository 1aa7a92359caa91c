"""Inspect, plot, compare and export run bags: ``auv-nacfb info|plot|compare|export``.

Every tool takes a rosbag2 directory (``metadata.yaml`` + ``.mcap``), its ``.mcap`` file or a
run directory holding ``bag/`` (what ``auv-nacfb sim --out DIR`` writes). KPIs are
computed from the bag with the bag's own configuration (``metadata['config']``: the
actuator limits ``vehicle.tau_max`` and the ``metrics`` section), as ``metrics.json`` is.
Outputs go to a directory that must not exist yet (never inside the bag directory, which
holds ``metadata.yaml`` and the ``.mcap`` only); nothing is ever overwritten.

Each tool is a pair for the CLI: ``add_<name>_parser(subparsers)`` and
``cmd_<name>(args) -> int`` (exit code: 0, or 2 with one ``auv-nacfb: ...`` line on stderr
for bad input). The library functions (:func:`bag_info`, :func:`export_bag`, ...) raise
``ValueError`` / ``FileExistsError`` / ``FileNotFoundError`` instead.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError

from auv_nacfb.bag.reader import bag_metadata_yaml, resolve_bag_path
from auv_nacfb.contract import load_contract
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.metrics import (
    KpiSettings,
    compute_kpis,
    format_kpi_table,
    kpi_settings_from_config,
)
from auv_nacfb.core.runlog import TAU_LABELS, RunLog

EXIT_OK = 0
EXIT_BAD_INPUT = 2
_NS_PER_S = 1_000_000_000
#: Units of the telemetry every controller starts with (contract controller_state labels);
#: controller-specific entries get ``[?]`` (see docs/comparison_controllers.md).
COMMON_TELEMETRY_UNITS = {
    'u_c': 'm/s', 'theta_c': 'rad', 'psi_c': 'rad', 'q_c': 'rad/s', 'r_c': 'rad/s',
    'u_cf': 'm/s', 'theta_cf': 'rad', 'psi_cf': 'rad', 'q_cf': 'rad/s', 'r_cf': 'rad/s',
    'u_cf_dot': 'm/s^2', 'q_cf_dot': 'rad/s^2', 'r_cf_dot': 'rad/s^2', 'est_u': 'N',
    'est_q': 'N m', 'est_r': 'N m', 't': 's'}
#: KPI columns of compare.csv: (column, unit, getter on the kpi dict of compute_kpis).
KPI_COLUMNS: tuple[tuple[str, str, Callable[[Mapping], Any]], ...] = (
    ('convergence_time', 's', lambda k: k['convergence_time_s']),
    *((f'rms_{e}', u, (lambda k, e=e: k['rms'][e])) for e, u in
      (('s', 'm'), ('e', 'm'), ('h', 'm'), ('theta_e', 'rad'), ('psi_e', 'rad'))),
    *((f'max_abs_{e}', u, (lambda k, e=e: k['max_abs'][e])) for e, u in
      (('s', 'm'), ('e', 'm'), ('h', 'm'), ('theta_e', 'rad'), ('psi_e', 'rad'))),
    *((f'iae_{e}', u, (lambda k, e=e: k['iae'][e])) for e, u in
      (('s', 'm s'), ('e', 'm s'), ('h', 'm s'), ('theta_e', 'rad s'), ('psi_e', 'rad s'))),
    ('course_error_rms', 'rad', lambda k: k['course_error_rms_rad']),
    ('course_error_max_abs', 'rad', lambda k: k['course_error_max_abs_rad']),
    *((f'control_energy_{n}', u, (lambda k, n=n: k['control_energy'][n])) for n, u in
      zip(TAU_LABELS, ('N^2 s', 'N^2 m^2 s', 'N^2 m^2 s'), strict=True)),
    *((f'saturated_fraction_{n}', '1', (lambda k, n=n: k['saturated_fraction'][n]))
      for n in TAU_LABELS),
    *((f'saturated_fraction_after_30s_{n}', '1',
       (lambda k, n=n: k['saturated_fraction_after_30s'][n])) for n in TAU_LABELS),
)


# --- opening a bag -------------------------------------------------------------------------------

@dataclass(frozen=True)
class KpiInputs:
    """What the KPIs of a bag are computed with.

    Attributes
    ----------
    tau_max : (float, float, float)
        Actuator limits of tau_u (N), tau_q and tau_r (N m).
    settings : KpiSettings
        Convergence radius and steady window.
    source : str
        Where they came from: the bag's config, or the package defaults.
    """

    tau_max: tuple[float, float, float]
    settings: KpiSettings
    source: str


def kpi_inputs(metadata: Mapping) -> KpiInputs:
    """Read tau_max and the metrics settings from the run metadata's config.

    A bag without a config (e.g. recorded by a foreign tool) gets the package defaults.

    Raises
    ------
    ConfigError
        If the config's ``vehicle.tau_max`` or ``metrics`` section is malformed.
    """
    from auv_nacfb.config import resolve_config
    config = metadata.get('config')
    source = "the bag's config"
    if not isinstance(config, Mapping) or 'vehicle' not in config:
        config, source = resolve_config(), 'the package defaults (the bag has no config)'
    tau_max = config.get('vehicle', {}).get('tau_max')
    if (not isinstance(tau_max, (list, tuple)) or len(tau_max) != 3
            or not all(isinstance(v, (int, float)) and v > 0 for v in tau_max)):
        raise ConfigError('vehicle.tau_max', tau_max, 'must be 3 positive numbers (N, N m, N m)')
    return KpiInputs(tuple(float(v) for v in tau_max), kpi_settings_from_config(config), source)


def complete_rows(log: RunLog) -> int:
    """Count the leading rows that hold odom, path errors and both wrenches.

    A bag recovered after a crash may end with a row whose other topics were lost; KPIs
    are computed over the complete rows before it.
    """
    finite = (np.isfinite(log.t) & np.isfinite(log.state).all(axis=1)
              & np.isfinite(log.path_error[:, :5]).all(axis=1)
              & np.isfinite(log.tau_cmd).all(axis=1) & np.isfinite(log.tau_applied).all(axis=1))
    bad = np.flatnonzero(~finite)
    return int(bad[0]) if bad.size else len(finite)


@dataclass
class LoadedRun:
    """A bag read for the tools: the run, its KPIs and what they were computed with."""

    bag: Path
    run: Any  # auv_nacfb.bag.reader.RunBag
    inputs: KpiInputs
    kpi: dict | None
    kpi_rows: int


def load_run(path: str | Path) -> LoadedRun:
    """Read a bag and compute its KPIs with its own configuration.

    Raises
    ------
    ValueError
        Not a bag, or no ``/auv/odom`` messages (from :func:`~auv_nacfb.bag.reader.read_run_bag`).
    """
    from auv_nacfb.bag.reader import read_run_bag
    bag = resolve_bag_path(path)
    run = read_run_bag(bag)
    inputs = kpi_inputs(run.metadata)
    rows = complete_rows(run.log)
    kpi = None
    if rows >= 2:
        log = run.log
        if rows < log.n:
            log = RunLog(log.t[:rows], log.state[:rows], log.path_error[:rows],
                         log.tau_cmd[:rows], log.tau_applied[:rows], log.disturbance[:rows],
                         log.telemetry[:rows], log.telemetry_labels, log.metadata, rows)
        kpi = compute_kpis(log, inputs.tau_max, inputs.settings)
    return LoadedRun(bag, run, inputs, kpi, rows)


def _refuse_existing(out: Path) -> None:
    if out.exists():
        raise FileExistsError(f'{out} exists already; choose another --out '
                              '(outputs are never overwritten)')


def _bad_input(exc: Exception) -> int:
    print(f'auv-nacfb: {exc}', file=sys.stderr)
    return EXIT_BAD_INPUT


#: What the commands report as bad input (exit code 2) rather than as a crash.
_BAD_INPUT = (ValueError, FileExistsError, FileNotFoundError, ConfigError, AnyReaderError)


def _format_bytes(size: int) -> str:
    for unit, scale in (('GB', 1e9), ('MB', 1e6), ('kB', 1e3)):
        if size >= scale:
            return f'{size / scale:.1f} {unit}'
    return f'{size} B'


def _format_time(ns: int) -> str:
    text = f'{ns / _NS_PER_S:.3f} s'
    if ns > 10**9 * 10**8:  # beyond ~3 years from 0: a wall-clock stamp
        text += time.strftime(' (%Y-%m-%d %H:%M:%S UTC)', time.gmtime(ns / _NS_PER_S))
    return text


# --- info ----------------------------------------------------------------------------------------

def bag_info(path: str | Path) -> dict:
    """Describe a bag: storage, topics (counts, rates, QoS), time span, run metadata, KPIs.

    Message counts and stamps come from reading every message of the ``.mcap`` and are
    compared with what ``metadata.yaml`` claims (``counts_agree``).

    Returns
    -------
    dict
        JSON-serialisable; :func:`format_info` prints it.
    """
    from auv_nacfb.bag.writer import typestore
    from auv_nacfb.config import config_sha256

    loaded = load_run(path)
    bag = loaded.bag
    meta = bag_metadata_yaml(bag)
    claimed = {entry['topic_metadata']['name']: int(entry['message_count'])
               for entry in meta.get('topics_with_message_count', [])}
    qos = {entry['topic_metadata']['name']: (entry['topic_metadata'].get('offered_qos_profiles')
                                             or [None])[0]
           for entry in meta.get('topics_with_message_count', [])}
    stats: dict[str, list] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp, _ in reader.messages():
            entry = stats.setdefault(connection.topic, [0, timestamp, timestamp])
            entry[0] += 1
            entry[1] = min(entry[1], timestamp)
            entry[2] = max(entry[2], timestamp)
    topics = []
    for name in sorted(set(types) | set(claimed), key=lambda n: (n not in stats, n)):
        count, first, last = stats.get(name, (0, None, None))
        profile = qos.get(name) or {}
        topics.append({
            'name': name, 'type': types.get(name), 'count': count,
            'metadata_count': claimed.get(name), 'first_ns': first, 'last_ns': last,
            'rate_hz': (count - 1) * _NS_PER_S / (last - first) if count > 1 and last > first
            else None,
            'qos': (f"{profile.get('reliability')}, {profile.get('durability')}, "
                    f"{profile.get('history')} {profile.get('depth')}") if profile else None})
    mismatches = [f"{t['name']}: {t['count']} in the .mcap, {t['metadata_count']} in "
                  'metadata.yaml' for t in topics if t['count'] != t['metadata_count']]
    total = sum(t['count'] for t in topics)
    if int(meta.get('message_count', -1)) != total:
        mismatches.append(f"total: {total} in the .mcap, {meta.get('message_count')} in "
                          'metadata.yaml')
    starts = [t['first_ns'] for t in topics if t['first_ns'] is not None]
    ends = [t['last_ns'] for t in topics if t['last_ns'] is not None]
    metadata = loaded.run.metadata
    stored_sha = metadata.get('config_sha256')
    sha_ok = None
    if stored_sha and isinstance(metadata.get('config'), Mapping):
        sha_ok = config_sha256(metadata['config']) == stored_sha
    files = sorted(p for p in bag.iterdir() if p.is_file())
    log = loaded.run.log
    return {
        'path': str(bag),
        'files': {p.name: p.stat().st_size for p in files},
        'size_bytes': sum(p.stat().st_size for p in files),
        'storage': meta.get('storage_identifier'), 'version': meta.get('version'),
        'compression': meta.get('compression_format') or 'none',
        'start_ns': min(starts) if starts else None, 'end_ns': max(ends) if ends else None,
        'message_count': total, 'counts_agree': not mismatches, 'count_mismatches': mismatches,
        'topics': topics,
        'run': {key: metadata.get(key) for key in
                ('controller', 'seed', 'status', 'package_version', 'git_revision',
                 'config_sha256', 'source', 'dt_s', 'duration_s')},
        'config_sha256_matches': sha_ok,
        'recovered': _recovered(meta),
        'rows': log.n, 'kpi_rows': loaded.kpi_rows,
        'kpi_inputs': {'tau_max': list(loaded.inputs.tau_max),
                       'convergence_radius_m': loaded.inputs.settings.convergence_radius,
                       'steady_window_s': list(loaded.inputs.settings.steady_window),
                       'source': loaded.inputs.source},
        'kpi': loaded.kpi,
    }


def _recovered(meta: Mapping) -> dict | None:
    text = (meta.get('custom_data') or {}).get('auv_nacfb.recovered')
    try:
        return json.loads(text) if text else None
    except json.JSONDecodeError:
        return {'note': text}


def format_info(info: Mapping) -> str:
    """Format :func:`bag_info` for the terminal."""
    files = ', '.join(f'{name} {_format_bytes(size)}' for name, size in info['files'].items())
    lines = [f"bag       {info['path']}",
             f"storage   {info['storage']} (rosbag2 version {info['version']}, compression "
             f"{info['compression']}); {_format_bytes(info['size_bytes'])}: {files}"]
    if info['start_ns'] is not None:
        duration = info['end_ns'] - info['start_ns']
        lines.append(f"time      start {_format_time(info['start_ns'])}, end "
                     f"{_format_time(info['end_ns'])}, duration {duration / _NS_PER_S:.3f} s")
    agree = ('counts agree with metadata.yaml' if info['counts_agree'] else
             'COUNTS DIFFER FROM metadata.yaml: ' + '; '.join(info['count_mismatches']))
    lines.append(f"messages  {info['message_count']} on {len(info['topics'])} topics; {agree}")
    run = info['run']
    sha = run['config_sha256'] or 'n/a'
    if info['config_sha256_matches'] is not None:
        sha += (' (matches the stored config)' if info['config_sha256_matches']
                else ' (DIFFERS from the hash of the stored config)')
    lines += [f"run       controller {run['controller']}, seed {run['seed']}, status "
              f"{run['status']}, dt {run['dt_s']} s, duration {run['duration_s']} s",
              f"          auv_nacfb {run['package_version']}, git {run['git_revision']}",
              f'          config sha256 {sha}',
              f"          source: {run['source']}"]
    if info.get('recovered'):
        rec = info['recovered']
        lines.append(f"recovered by `auv-nacfb bag recover` from {rec.get('source')}: "
                     + ('the input was complete' if rec.get('complete') else
                        f"the input was truncated ({rec.get('tail')})"))
    lines.append('')
    width = max(len(t['name']) for t in info['topics'])
    type_width = max(len(str(t['type'])) for t in info['topics'])
    lines.append(f"{'topic':<{width}}  {'type':<{type_width}}  {'count':>7}  "
                 f"{'rate (Hz)':>9}  offered QoS")
    for t in info['topics']:
        rate = '-' if t['rate_hz'] is None else f"{t['rate_hz']:.2f}"
        lines.append(f"{t['name']:<{width}}  {str(t['type']):<{type_width}}  {t['count']:>7}  "
                     f"{rate:>9}  {t['qos'] or '-'}")
    inputs = info['kpi_inputs']
    window = inputs['steady_window_s']
    lines += ['', f"KPIs (tau_max {inputs['tau_max']} N, N m, N m; convergence radius "
              f"{inputs['convergence_radius_m']} m; steady window {window[0]:g}-{window[1]:g} s;"
              f" from {inputs['source']}):"]
    if info['kpi'] is None:
        lines.append('  n/a: fewer than 2 complete rows')
    else:
        used = info['kpi']['steady_window_s']
        if list(used) != list(window):
            lines.append(f'  the run ends before the steady window: rms and max over '
                         f'{used[0]:g}-{used[1]:g} s')
        if info['kpi_rows'] < info['rows']:
            lines.append(f"  over the first {info['kpi_rows']} of {info['rows']} rows (the "
                         'last rows lack some topics)')
        lines.append(format_kpi_table([(str(run['controller']), info['kpi'])]))
    return '\n'.join(lines)


def add_info_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``info BAG [--json]``."""
    parser = subparsers.add_parser(
        'info', help='topics, counts, rates, run metadata and KPIs of a bag',
        description='Describe a run bag: topics, types, message counts (checked against '
        'metadata.yaml), rates, time span, run metadata and the KPI table computed with the '
        "bag's own configuration.")
    parser.add_argument('bag', type=Path, help='rosbag2 directory, its .mcap, or a run directory')
    parser.add_argument('--json', action='store_true', help='print the description as JSON')
    parser.set_defaults(handler=cmd_info)
    return parser


def cmd_info(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb info``."""
    try:
        info = bag_info(args.bag)
    except _BAD_INPUT as exc:
        return _bad_input(exc)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return EXIT_OK


# --- plot ----------------------------------------------------------------------------------------

def default_figures_dir(bag: Path) -> Path:
    """``RUN/figures`` for a run directory's ``RUN/bag``, else ``<bag>_figures`` beside it."""
    return bag.parent / ('figures' if bag.name == 'bag' else f'{bag.name}_figures')


def _label(metadata: Mapping) -> str:
    return str(metadata.get('controller') or 'run').upper()


def plot_bag(path: str | Path, out: str | Path | None = None) -> list[Path]:
    """Draw the paper's figures 6-13 of one bag into ``out`` (which must not exist).

    Returns
    -------
    list of Path
        The PNG files (:data:`~auv_nacfb.plots.FIGURE_NAMES`).
    """
    from auv_nacfb.plots import make_figures
    bag = resolve_bag_path(path)
    target = Path(out) if out is not None else default_figures_dir(bag)
    _check_out(target, [bag])
    loaded = load_run(bag)
    return make_figures([(_label(loaded.run.metadata), loaded.run.log)],
                        loaded.run.desired_path, target, vehicle_limits=loaded.inputs.tau_max)


def _check_out(out: Path, bags: Sequence[Path]) -> None:
    _refuse_existing(out)
    resolved = out.resolve()
    for bag in bags:
        if resolved.is_relative_to(bag.resolve()):
            raise ValueError(f'{out} is inside the bag {bag}; a rosbag2 directory holds only '
                             'metadata.yaml and the .mcap: choose an --out outside it')


def add_plot_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``plot BAG [--out DIR]``."""
    parser = subparsers.add_parser('plot', help="the paper's figures 6-13 from a bag")
    parser.add_argument('bag', type=Path, help='rosbag2 directory, its .mcap, or a run directory')
    parser.add_argument('--out', type=Path, help='directory to create (default: RUN/figures for '
                        'RUN/bag, else BAG_figures beside the bag)')
    parser.set_defaults(handler=cmd_plot)
    return parser


def cmd_plot(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb plot``."""
    try:
        files = plot_bag(args.bag, args.out)
    except _BAD_INPUT as exc:
        return _bad_input(exc)
    print(f'{len(files)} figures in {files[0].parent}:')
    for path in files:
        print(f'  {path.name}')
    return EXIT_OK


# --- compare -------------------------------------------------------------------------------------

def default_labels(metadata: Sequence[Mapping]) -> list[str]:
    """Label runs by controller (upper case); repeats get their seed, then a counter."""
    names = [_label(m) for m in metadata]
    labels = [f"{name} seed {m.get('seed')}" if names.count(name) > 1 else name
              for name, m in zip(names, metadata, strict=True)]
    counts: dict[str, int] = {}
    out = []
    for label in labels:
        counts[label] = counts.get(label, 0) + 1
        out.append(label if labels.count(label) == 1 else f'{label} #{counts[label]}')
    return out


def kpi_csv_row(label: str, bag: Path, metadata: Mapping, kpi: Mapping | None) -> dict:
    """One row of compare.csv: the run's identity and every KPI with its unit in the header."""
    row = {'label': label, 'bag': str(bag), 'controller': metadata.get('controller'),
           'seed': metadata.get('seed'), 'config_sha256': metadata.get('config_sha256')}
    for name, unit, get in KPI_COLUMNS:
        row[f'{name} [{unit}]'] = None if kpi is None else get(kpi)
    return row


def _energy_table(rows: Sequence[tuple[str, Mapping]]) -> str:
    lines = ['| run | energy tau_u (N^2 s) | energy tau_q (N^2 m^2 s) | '
             'energy tau_r (N^2 m^2 s) | IAE e (m s) | IAE h (m s) |', '|' + '---|' * 6]
    for label, kpi in rows:
        energy, iae = kpi['control_energy'], kpi['iae']
        lines.append(f"| {label} | {energy['tau_u']:.4g} | {energy['tau_q']:.4g} | "
                     f"{energy['tau_r']:.4g} | {iae['e']:.4g} | {iae['h']:.4g} |")
    return '\n'.join(lines)


def compare_bags(paths: Sequence[str | Path], out: str | Path | None = None,
                 labels: Sequence[str] | None = None) -> tuple[Path, str]:
    """Overlay several runs (figures 6-13) and tabulate their KPIs.

    Writes ``out/fig*.png``, ``out/compare.md`` and ``out/compare.csv``.

    Parameters
    ----------
    paths : sequence of path
        Two or more bags.
    out : path, optional
        Directory to create; default ``compare`` in the bags' common parent directory.
    labels : sequence of str, optional
        Legend labels, one per bag; default :func:`default_labels`.

    Returns
    -------
    (Path, str)
        The output directory and the Markdown it wrote.
    """
    from auv_nacfb.plots import make_figures
    if len(paths) < 2:
        raise ValueError(f'compare needs at least two bags, got {len(paths)}')
    bags = [resolve_bag_path(p) for p in paths]
    if labels is not None and (len(labels) != len(bags) or len(set(labels)) != len(labels)
                               or not all(labels)):
        raise ValueError(f'--labels needs {len(bags)} distinct non-empty labels, got '
                         f'{list(labels)}')
    if out is None:
        resolved = [bag.resolve() for bag in bags]
        common = Path(os.path.commonpath(resolved))
        out = (common.parent if common in resolved else common) / 'compare'
    out = Path(out)
    _check_out(out, bags)
    loaded = [load_run(bag) for bag in bags]
    metadata = [r.run.metadata for r in loaded]
    labels = list(labels) if labels is not None else default_labels(metadata)
    notes = []
    reference = loaded[0].run.desired_path
    for label, run in zip(labels[1:], loaded[1:], strict=True):
        if (run.run.desired_path.shape != reference.shape
                or not np.array_equal(run.run.desired_path, reference)):
            notes.append(f"the desired path of {label} differs from {labels[0]}'s; the "
                         f"figures draw {labels[0]}'s")
        if run.inputs.tau_max != loaded[0].inputs.tau_max:
            notes.append(f'tau_max of {label} {list(run.inputs.tau_max)} differs from '
                         f"{labels[0]}'s; figure 13 draws {labels[0]}'s limits")
    make_figures([(label, r.run.log) for label, r in zip(labels, loaded, strict=True)],
                 reference, out, vehicle_limits=loaded[0].inputs.tau_max)
    with_kpi = [(label, r.kpi) for label, r in zip(labels, loaded, strict=True)
                if r.kpi is not None]
    runs_table = ['| run | bag | controller | seed | status | config sha256 |', '|' + '---|' * 6]
    for label, r, m in zip(labels, loaded, metadata, strict=True):
        runs_table.append(f"| {label} | {r.bag} | {m.get('controller')} | {m.get('seed')} | "
                          f"{m.get('status')} | {str(m.get('config_sha256'))[:12]} |")
    markdown = '\n'.join([
        '# Run comparison', '', *runs_table, '',
        f'KPIs computed from each bag with its own configuration (steady window '
        f'{loaded[0].inputs.settings.steady_window[0]:g}-'
        f'{loaded[0].inputs.settings.steady_window[1]:g} s for {labels[0]}).', '',
        format_kpi_table(with_kpi), '', _energy_table(with_kpi), '',
        *(f'Note: {note}.' for note in notes),
        *(f'Note: {label} has fewer than 2 complete rows: no KPIs.'
          for label, r in zip(labels, loaded, strict=True) if r.kpi is None)]).rstrip() + '\n'
    (out / 'compare.md').write_text(markdown, encoding='utf-8')
    rows = [kpi_csv_row(label, r.bag, m, r.kpi)
            for label, r, m in zip(labels, loaded, metadata, strict=True)]
    with (out / 'compare.csv').open('w', newline='', encoding='utf-8') as stream:
        writer = csv.DictWriter(stream, fieldnames=list(rows[0]))
        writer.writeheader()
        for row in rows:
            writer.writerow({k: repr(v) if isinstance(v, float) else v for k, v in row.items()})
    return out, markdown


def add_compare_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``compare BAG BAG ... [--out DIR] [--labels L1,L2,...]``."""
    parser = subparsers.add_parser(
        'compare', help='overlaid figures and a KPI table of several bags',
        description="The paper's comparison: figures 6-13 with the runs overlaid, and the KPIs "
        'as compare.md and compare.csv (also printed).')
    parser.add_argument('bags', type=Path, nargs='+', metavar='BAG', help='two or more bags')
    parser.add_argument('--out', type=Path, help='directory to create (default: compare/ in '
                        "the bags' common parent)")
    parser.add_argument('--labels', help='comma-separated legend labels, one per bag (default: '
                        'the controller names, with the seed where they repeat)')
    parser.set_defaults(handler=cmd_compare)
    return parser


def cmd_compare(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb compare``."""
    labels = None if args.labels is None else [s.strip() for s in args.labels.split(',')]
    try:
        out, markdown = compare_bags(args.bags, args.out, labels)
    except _BAD_INPUT as exc:
        return _bad_input(exc)
    print(markdown, end='')
    print(f'wrote {out}: 8 figures, compare.md, compare.csv')
    return EXIT_OK


# --- export --------------------------------------------------------------------------------------

_WRENCH_FIELDS = {'wrench.force.x': 0, 'wrench.force.y': 1, 'wrench.force.z': 2,
                  'wrench.torque.x': 3, 'wrench.torque.y': 4, 'wrench.torque.z': 5}


def _header(name: str, unit: str) -> str:
    return f'{name} [{unit}]'


def write_csv(path: Path, header: Sequence[str], ints: Sequence[np.ndarray],
              floats: np.ndarray) -> int:
    """Write integer columns, then float columns (``repr``: exact round trip); return rows."""
    int_rows = np.column_stack(ints).tolist() if ints else [[] for _ in range(len(floats))]
    float_rows = np.asarray(floats, dtype=float).tolist()
    with path.open('w', encoding='utf-8', newline='') as stream:
        stream.write(','.join(header) + '\n')
        stream.writelines(','.join([*map(str, i), *map(repr, f)]) + '\n'
                          for i, f in zip(int_rows, float_rows, strict=True))
    return len(float_rows)


def export_bag(path: str | Path, out: str | Path) -> dict[str, int]:
    """Export a bag as one CSV per topic (SI units in the headers) and run_info.json.

    Floats are written with ``repr`` so they read back exactly (``np.loadtxt(...,
    delimiter=',', skiprows=1)``). Every file starts with ``log_time [ns]`` (the bag's log
    time); stamped messages add ``stamp [ns]`` and ``t [s]`` (= stamp / 1e9). ``odom.csv``
    has the position, the quaternion, theta and psi (psi unwrapped, as
    :func:`~auv_nacfb.bag.reader.read_run_bag` gives it) and the body twist. Viewer topics
    (``/tf``, ``/tf_static``, ``/auv/markers``, ``/auv/trail``) and unknown topics are skipped.

    Returns
    -------
    dict[str, int]
        File name -> rows written (``run_info.json``: 1), plus ``'skipped: TOPIC'`` -> count.
    """
    from auv_nacfb.bag.reader import (
        decode_array,
        decode_desired_path,
        decode_odometry,
        decode_wrench,
    )
    from auv_nacfb.bag.writer import typestore
    from auv_nacfb.core.frames import pitch_yaw_from_quaternion

    bag = resolve_bag_path(path)
    out = Path(out)
    _check_out(out, [bag])
    contract = load_contract()
    by_name = {spec.name: spec for spec in contract.topics.values()}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        if not any(c.topic == contract.topic('odom').name and c.msgcount
                   for c in reader.connections):
            raise ValueError(f'{bag} is not a readable auv_nacfb run bag: no '
                             f"{contract.topic('odom').name} messages (topics: {sorted(types)})")
        raws: dict[str, list[bytes]] = {}
        times: dict[str, list[int]] = {}
        for connection, timestamp, raw in reader.messages():
            raws.setdefault(connection.topic, []).append(raw)
            times.setdefault(connection.topic, []).append(timestamp)
        out.mkdir(parents=True)
        written: dict[str, int] = {}
        order = {spec.name: i for i, spec in enumerate(contract.topics.values())}
        for topic in sorted(raws, key=lambda name: (order.get(name, len(order)), name)):
            spec = by_name.get(topic)
            key = spec.key if spec is not None else None
            log_time = np.asarray(times[topic], dtype=np.int64)
            msgtype = types[topic]
            if key == 'odom':
                stamps, pose, twist = decode_odometry(reader, msgtype, raws[topic])
                theta, psi = pitch_yaw_from_quaternion(pose[:, 3:7])
                header = ['log_time [ns]', 'stamp [ns]', 't [s]',
                          *(_header(n, 'm') for n in 'xyz'),
                          *(_header(n, '1') for n in ('qx', 'qy', 'qz', 'qw')),
                          'theta [rad]', 'psi [rad]', *(_header(n, 'm/s') for n in 'uvw'),
                          *(_header(n, 'rad/s') for n in 'pqr')]
                floats = np.column_stack((stamps / _NS_PER_S, pose, theta, np.unwrap(psi),
                                          twist))
                written['odom.csv'] = write_csv(out / 'odom.csv', header, [log_time, stamps],
                                                floats)
            elif key in ('wrench_cmd', 'wrench_applied', 'disturbance'):
                stamps, wrench = decode_wrench(reader, msgtype, raws[topic])
                fields = list(spec.fields.items())
                header = ['log_time [ns]', 'stamp [ns]', 't [s]',
                          *(_header(n, f['unit']) for n, f in fields)]
                floats = np.column_stack([stamps / _NS_PER_S] + [
                    wrench[:, _WRENCH_FIELDS[f['field']]] for _, f in fields])
                written[f'{key}.csv'] = write_csv(out / f'{key}.csv', header,
                                                  [log_time, stamps], floats)
            elif key in ('path_error', 'controller_state'):
                labels, data = decode_array(reader, msgtype, raws[topic], f'{bag} {topic}')
                units = dict(zip(spec.labels, spec.units, strict=True)) if spec.units else {}
                units = {**COMMON_TELEMETRY_UNITS, **units}
                header = ['log_time [ns]', *(_header(n, units.get(n, '?')) for n in labels)]
                written[f'{key}.csv'] = write_csv(out / f'{key}.csv', header, [log_time], data)
            elif key == 'desired_path':
                points = decode_desired_path(reader, raws[topic], msgtype)
                written['desired_path.csv'] = write_csv(
                    out / 'desired_path.csv', [_header(n, 'm') for n in 'xyz'], [], points)
            elif key == 'clock':
                clock = np.array([
                    int(m.clock.sec) * _NS_PER_S + int(m.clock.nanosec) for m in
                    (reader.deserialize(raw, msgtype) for raw in raws[topic])], dtype=np.int64)
                written['clock.csv'] = write_csv(out / 'clock.csv',
                                                 ['log_time [ns]', 'clock [ns]', 't [s]'],
                                                 [log_time, clock],
                                                 (clock / _NS_PER_S)[:, None])
            elif key == 'run_info':
                text = reader.deserialize(raws[topic][-1], msgtype).data
                (out / 'run_info.json').write_text(
                    json.dumps(json.loads(text), indent=2, sort_keys=True) + '\n',
                    encoding='utf-8')
                written['run_info.json'] = 1
            else:
                written[f'skipped: {topic}'] = len(raws[topic])
    return written


def add_export_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``export BAG --out DIR``."""
    parser = subparsers.add_parser(
        'export', help='one CSV per topic (SI units in the headers) and run_info.json',
        description='Export a bag: odom, wrench_cmd, wrench_applied, disturbance, path_error, '
        'controller_state, desired_path as CSV (floats exact, units in the headers), '
        'run_info as JSON.')
    parser.add_argument('bag', type=Path, help='rosbag2 directory, its .mcap, or a run directory')
    parser.add_argument('--out', type=Path, required=True, help='directory to create')
    parser.set_defaults(handler=cmd_export)
    return parser


def cmd_export(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb export``."""
    try:
        written = export_bag(args.bag, args.out)
    except _BAD_INPUT as exc:
        return _bad_input(exc)
    print(f'exported {args.bag} to {args.out}:')
    for name, rows in written.items():
        if not name.startswith('skipped'):
            print(f'  {name}' + ('' if name.endswith('.json') else f': {rows} rows'))
    skipped = [f"{name.split(': ', 1)[1]} ({rows})" for name, rows in written.items()
               if name.startswith('skipped')]
    if skipped:
        print(f"  not exported (viewer or unknown topics): {', '.join(skipped)}")
    return EXIT_OK

