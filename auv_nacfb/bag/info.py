"""Describe a run bag: ``auv-nacfb info BAG [--json] [--vehicle NAME]``.

Topics, types, message counts (read from the ``.mcap`` and checked against
``metadata.yaml``), rates, QoS, the time span, the run metadata (with how the run ended),
the faults and mode changes of ``/diagnostics`` (:mod:`auv_nacfb.bag.diagnostics`) and the
KPI table computed with the bag's own configuration (:func:`~auv_nacfb.bag.common.load_run`).
A bag of several vehicles lists them with their controllers and describes each vehicle's
run in turn (``--vehicle``: only that one).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from rosbags.highlevel import AnyReader

from auv_nacfb.bag.common import (
    BAD_INPUT,
    EXIT_OK,
    LoadedRun,
    bad_input,
    load_run,
    run_diagnostics,
)
from auv_nacfb.bag.diagnostics import FAULT_LINES, format_faults, summarize
from auv_nacfb.bag.reader import (
    bag_metadata_yaml,
    bag_topics,
    resolve_bag_path,
    vehicle_name,
)
from auv_nacfb.contract import load_contract, resolve_name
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


def bag_info(path: str | Path, vehicle: str | None = None) -> dict:
    """Describe a bag: storage, topics (counts, rates, QoS), time span, run metadata, faults, KPIs.

    Message counts and stamps come from reading every message of the ``.mcap`` and are
    compared with what ``metadata.yaml`` claims (``counts_agree``). ``vehicles`` lists the
    bag's vehicles (name, namespace and their run metadata's controller, seed, status).

    Parameters
    ----------
    path : str or Path
        The bag.
    vehicle : str, optional
        Describe the run of this vehicle only (``'vehicle1'``); by default every vehicle's.

    Returns
    -------
    dict
        JSON-serialisable; :func:`format_info` prints it. ``runs`` holds one entry per
        vehicle described (``vehicle``, ``run``, ``faults``, ``kpi``, ...); with one, its
        entries are also at the top level.
    """
    from auv_nacfb.bag.writer import typestore

    bag = resolve_bag_path(path)
    topic_counts = bag_topics(bag)
    namespaces = load_contract().vehicle_namespaces(topic_counts)
    chosen = [vehicle] if vehicle is not None or len(namespaces) <= 1 else namespaces
    loaded_runs = [load_run(bag, v, telemetry=False) for v in chosen]
    meta = bag_metadata_yaml(bag)
    claimed = {entry['topic_metadata']['name']: int(entry['message_count'])
               for entry in meta.get('topics_with_message_count', [])}
    qos = {entry['topic_metadata']['name']: (entry['topic_metadata'].get('offered_qos_profiles')
                                             or [None])[0]
           for entry in meta.get('topics_with_message_count', [])}
    run_info_name = load_contract().topic('run_info').relative
    stats: dict[str, list] = {}
    run_infos: dict[str, dict] = {}
    with AnyReader([bag], default_typestore=typestore()) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            entry = stats.setdefault(connection.topic, [0, timestamp, timestamp])
            entry[0] += 1
            entry[1] = min(entry[1], timestamp)
            entry[2] = max(entry[2], timestamp)
            if connection.topic.endswith('/' + run_info_name):
                run_infos[connection.topic] = _json_object(
                    reader.deserialize(raw, connection.msgtype).data)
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
    files = sorted(p for p in bag.iterdir() if p.is_file())
    runs = [_run_section(loaded, meta) for loaded in loaded_runs]
    vehicles = []
    for namespace in namespaces:
        described = next((r.run.metadata for r in loaded_runs if r.run.vehicle == namespace),
                         None)
        found = described if described is not None else run_infos.get(
            resolve_name(run_info_name, namespace), {})
        vehicles.append({'name': vehicle_name(namespace), 'namespace': namespace,
                         **{key: found.get(key) for key in ('controller', 'seed', 'status')}})
    info = {
        'path': str(bag),
        'files': {p.name: p.stat().st_size for p in files},
        'size_bytes': sum(p.stat().st_size for p in files),
        'storage': meta.get('storage_identifier'), 'version': meta.get('version'),
        'compression': meta.get('compression_format') or 'none',
        'start_ns': min(starts) if starts else None, 'end_ns': max(ends) if ends else None,
        'message_count': total, 'counts_agree': not mismatches, 'count_mismatches': mismatches,
        'topics': topics,
        'vehicles': vehicles,
        'runs': runs,
    }
    if len(runs) == 1:
        info.update(runs[0])
    return info


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        return {}
    return value if isinstance(value, dict) else {}


def _run_section(loaded: LoadedRun, meta: Mapping) -> dict:
    """Describe one vehicle's run: metadata, faults, rows, KPIs."""
    from auv_nacfb.config import config_sha256

    metadata = loaded.run.metadata
    stored_sha = metadata.get('config_sha256')
    sha_ok = None
    if stored_sha and isinstance(metadata.get('config'), Mapping):
        sha_ok = config_sha256(metadata['config']) == stored_sha
    diagnostics = run_diagnostics(loaded.run)
    return {
        'vehicle': loaded.run.vehicle_name,
        'run': {key: metadata.get(key) for key in
                ('controller', 'seed', 'status', 'status_reason', 'package_version',
                 'git_revision',
                 'config_sha256', 'source', 'dt_s', 'duration_s')},
        'config_sha256_matches': sha_ok,
        'recovered': _recovered(meta),
        'faults': summarize(diagnostics) if diagnostics else None,
        'rows': loaded.run.log.n, 'kpi_rows': loaded.kpi_rows,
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
    """Format :func:`bag_info` for the terminal (at most ``fault_lines`` changes listed).

    A bag of one vehicle: header, run, faults, topics, KPIs. Of several: header, the
    vehicles, topics, then run, faults and KPIs of each vehicle described.
    """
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
    vehicles = info.get('vehicles') or []
    runs = info.get('runs') or [info]
    if len(vehicles) > 1:
        lines.append(f'vehicles  {len(vehicles)}: ' + '; '.join(
            f"{v['name']} ({v['namespace']}): controller {v['controller']}, seed {v['seed']}, "
            f"status {v['status']}" for v in vehicles))
        lines += ['', *_topic_lines(info)]
        for section in runs:
            lines += ['', f"vehicle   {section['vehicle']}", *_run_lines(section, fault_lines),
                      '', *_kpi_lines(section)]
        return '\n'.join(lines)
    lines += _run_lines(runs[0], fault_lines)
    lines += ['', *_topic_lines(info), '', *_kpi_lines(runs[0])]
    return '\n'.join(lines)


def _topic_lines(info: Mapping) -> list[str]:
    width = max(len(t['name']) for t in info['topics'])
    type_width = max(len(str(t['type'])) for t in info['topics'])
    lines = [f"{'topic':<{width}}  {'type':<{type_width}}  {'count':>7}  "
             f"{'rate (Hz)':>9}  offered QoS"]
    for t in info['topics']:
        rate = '-' if t['rate_hz'] is None else f"{t['rate_hz']:.2f}"
        lines.append(f"{t['name']:<{width}}  {str(t['type']):<{type_width}}  {t['count']:>7}  "
                     f"{rate:>9}  {t['qos'] or '-'}")
    return lines


def _run_lines(info: Mapping, fault_lines: int) -> list[str]:
    run = info['run']
    sha = run['config_sha256'] or 'n/a'
    if info['config_sha256_matches'] is not None:
        sha += (' (matches the stored config)' if info['config_sha256_matches']
                else ' (DIFFERS from the hash of the stored config)')
    lines = [f"run       controller {run['controller']}, seed {run['seed']}, status "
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
    return lines + format_faults(info.get('faults'), fault_lines)


def _kpi_lines(info: Mapping) -> list[str]:
    run = info['run']
    inputs = info['kpi_inputs']
    window = inputs['steady_window_s']
    lines = [f"KPIs (tau_max {inputs['tau_max']} N, N m, N m; convergence radius "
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
    return lines


def add_info_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``info BAG [--json] [--vehicle NAME]``."""
    parser = subparsers.add_parser(
        'info', help='topics, counts, rates, run metadata and KPIs of a bag',
        description='Describe a run bag: topics, types, message counts (checked against '
        'metadata.yaml), rates, time span, run metadata and the KPI table computed with the '
        "bag's own configuration.")
    parser.add_argument('bag', type=Path, help='rosbag2 directory, its .mcap, or a run directory')
    parser.add_argument('--json', action='store_true', help='print the description as JSON')
    parser.add_argument('--vehicle', metavar='NAME',
                        help='describe the run of this vehicle only (default: every vehicle of '
                        'the bag)')
    parser.set_defaults(handler=cmd_info)
    return parser


def cmd_info(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb info``."""
    try:
        info = bag_info(args.bag, args.vehicle)
    except BAD_INPUT as exc:
        return bad_input(exc)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return EXIT_OK
