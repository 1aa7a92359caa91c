"""Describe a run bag: ``auv-nacfb info BAG [--json]``.

Topics, types, message counts (read from the ``.mcap`` and checked against
``metadata.yaml``), rates, QoS, the time span, the run metadata (with how the run ended),
the faults and mode changes of ``/diagnostics`` (:mod:`auv_nacfb.bag.diagnostics`) and the
KPI table computed with the bag's own configuration (:func:`~auv_nacfb.bag.common.load_run`).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from auv_nacfb.bag.common import BAD_INPUT, EXIT_OK, bad_input, load_run
from auv_nacfb.bag.diagnostics import FAULT_LINES, format_faults, summarize
from auv_nacfb.bag.reader import bag_metadata_yaml
from auv_nacfb.core.metrics import format_kpi_table

_NS_PER_S = 1_000_000_000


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


def bag_info(path: str | Path) -> dict:
    """Describe a bag: storage, topics (counts, rates, QoS), time span, run metadata, faults, KPIs.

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
                ('controller', 'seed', 'status', 'status_reason', 'package_version',
                 'git_revision',
                 'config_sha256', 'source', 'dt_s', 'duration_s')},
        'config_sha256_matches': sha_ok,
        'recovered': _recovered(meta),
        'faults': summarize(loaded.run.diagnostics) if loaded.run.diagnostics else None,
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


def format_info(info: Mapping, fault_lines: int = FAULT_LINES) -> str:
    """Format :func:`bag_info` for the terminal (at most ``fault_lines`` changes listed)."""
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
              *([f"          status: {run['status_reason']}"] if run.get('status_reason')
                else []),
              f"          auv_nacfb {run['package_version']}, git {run['git_revision']}",
              f'          config sha256 {sha}',
              f"          source: {run['source']}"]
    if info.get('recovered'):
        rec = info['recovered']
        lines.append(f"recovered by `auv-nacfb bag recover` from {rec.get('source')}: "
                     + ('the input was complete' if rec.get('complete') else
                        f"the input was truncated ({rec.get('tail')})"))
    lines += format_faults(info.get('faults'), fault_lines)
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
    except BAD_INPUT as exc:
        return bad_input(exc)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return EXIT_OK
