"""Runs as files: configuration in, a run directory out (bag, metrics.json, figures).

This module knows files and the bag format; the mathematics stays in ``core``. The CLI
(``auv-nacfb sim``/``demo``) and, later, sweeps call :func:`simulate_to_directory`.

A run directory holds::

    DIR/bag/            rosbag2 directory (metadata.yaml + .mcap): every contract topic
    DIR/config.yaml     the fully resolved configuration (a ROS 2 parameter file)
    DIR/metrics.json    KPIs computed from the bag
    DIR/figures/*.png   the paper's figures 6-13 drawn from the bag
"""

from __future__ import annotations

import difflib
import json
import math
import shutil
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from auv_nacfb import __version__
from auv_nacfb.config import (
    apply_overrides,
    config_sha256,
    find_share_file,
    flatten,
    load_parameter_files,
)
from auv_nacfb.core.closed_loop import initial_path_parameter, run
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.metrics import KpiSettings, compute_kpis, kpi_settings_from_config
from auv_nacfb.core.scenario import Scenario

#: The configuration every run starts from; user files and overrides go on top.
DEFAULT_CONFIG_FILES = ('config/vehicle.yaml', 'config/controllers.yaml',
                        'config/paper_spiral.yaml')
#: Artefacts of a run directory (what --overwrite replaces, nothing else).
RUN_ARTEFACTS = ('bag', 'config.yaml', 'metrics.json', 'figures')
#: Points of the desired path written to the bag and drawn in the figures.
DESIRED_PATH_POINTS = 2000


def default_config_files() -> list[Path]:
    """Locate the package's default parameter files (source tree or installed share/)."""
    return [find_share_file(name) for name in DEFAULT_CONFIG_FILES]


#: Parameters read outside the default files' tree: by the ROS nodes (docs/ros_graph.md)
#: and the KPI settings (core.metrics), with their defaults when absent.
EXTRA_KNOWN_PARAMETERS = ('controller_type', 'use_sim_time', 'metrics.convergence_radius',
                          'metrics.steady_window')
EXTRA_KNOWN_PREFIXES = ('bag.', 'qos_overrides.')


def known_parameters(defaults: Mapping) -> set[str]:
    """Return every parameter name a configuration may hold.

    The defaults' own names, each path type's sub-keys (``path.helix.radius``, ...) and the
    parameters read outside the core.
    """
    from auv_nacfb.core.paths import DEFAULTS as PATH_DEFAULTS

    names = set(flatten(defaults)) | set(EXTRA_KNOWN_PARAMETERS)
    names |= {f'path.{kind}.{key}' for kind, keys in PATH_DEFAULTS.items() for key in keys}
    return names


def check_unknown_parameters(config: Mapping, defaults: Mapping) -> None:
    """Refuse a parameter no component reads (a typo would otherwise be ignored silently)."""
    known = known_parameters(defaults)
    for name, value in flatten(config).items():
        if name in known or name.startswith(EXTRA_KNOWN_PREFIXES):
            continue
        close = difflib.get_close_matches(name, sorted(known), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ''
        raise ConfigError(name, value, f'unknown parameter{hint}')


def resolve_config(config_files: Sequence[str | Path] = (), overrides: Sequence[str] = (),
                   use_defaults: bool = True) -> dict:
    """Merge the default files, ``config_files`` (in order) and ``key=value`` overrides.

    With the defaults, a parameter that none of them defines (nor a path type's sub-keys,
    nor the ROS-only ones) is refused with a ConfigError naming it and the closest name.
    """
    defaults = load_parameter_files(default_config_files()) if use_defaults else {}
    merged = load_parameter_files([Path(f) for f in config_files])
    config = apply_overrides(_merged(defaults, merged), list(overrides))
    if use_defaults:
        check_unknown_parameters(config, defaults)
    return config


def _merged(base: Mapping, top: Mapping) -> dict:
    """Deep merge of two nested parameter mappings (``top`` wins), as several files merge."""
    out = {k: (dict(v) if isinstance(v, Mapping) else v) for k, v in base.items()}
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def kpi_settings(config: Mapping) -> KpiSettings:
    """Validate the ``metrics`` section (see :func:`core.metrics.kpi_settings_from_config`)."""
    return kpi_settings_from_config(config)


def git_revision() -> str:
    """Return the source tree's git commit (with '-dirty' if modified), or 'unknown'."""
    root = Path(__file__).resolve().parents[1]
    try:
        rev = subprocess.run(['git', '-C', str(root), 'rev-parse', 'HEAD'], check=True,
                             capture_output=True, text=True, timeout=5).stdout.strip()
        dirty = subprocess.run(['git', '-C', str(root), 'status', '--porcelain',
                                '--untracked-files=no'], check=True, capture_output=True,
                               text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return 'unknown'
    return rev + ('-dirty' if dirty else '')


def desired_path_points(scenario: Scenario) -> np.ndarray:
    """Points of the path over the part P travels in the run (plus a margin), (M, 3)."""
    path = scenario.path
    start = initial_path_parameter(scenario)
    # P moves at u_r: sample the arc it covers, measured in path parameter units
    speed = math.sqrt(sum(c * c for c in path.derivatives(start)[1])) or 1.0
    span = 1.1 * scenario.guidance.reference_speed * scenario.sim.duration / speed
    stop = min(start + span, path.s_max)
    return path.sample(np.linspace(start, stop, DESIRED_PATH_POINTS))


def run_metadata(scenario: Scenario, controller: str, status: str) -> dict:
    """Describe a run for its bag (STYLE.md: seed, config and version in every bag)."""
    return {'package': 'auv_nacfb', 'package_version': __version__,
            'git_revision': git_revision(), 'controller': controller,
            'seed': scenario.sim.seed, 'dt_s': scenario.sim.dt,
            'duration_s': scenario.sim.duration, 'status': status,
            'config_sha256': config_sha256(scenario.config), 'config': scenario.config,
            'source': 'auv-nacfb sim (in-process)'}


@dataclass(frozen=True)
class RunSummary:
    """What a finished run directory holds."""

    out: Path
    metrics: dict
    figures: list[Path]
    status: str


def prepare_out_dir(out: Path, overwrite: bool) -> None:
    """Refuse to mix runs: an existing run directory is replaced only with ``overwrite``."""
    present = [name for name in RUN_ARTEFACTS if (out / name).exists()]
    if present and not overwrite:
        raise FileExistsError(f'{out} already holds a run ({", ".join(present)}); '
                              'choose another --out or pass --overwrite')
    for name in present:
        target = out / name
        shutil.rmtree(target) if target.is_dir() else target.unlink()
    out.mkdir(parents=True, exist_ok=True)


def simulate_to_directory(scenario: Scenario, out: str | Path, controller: str | None = None,
                          overwrite: bool = False, figures: bool = True) -> RunSummary:
    """Run in-process, write the bag, then compute KPIs and figures from the bag."""
    from auv_nacfb.bag.reader import read_run_bag
    from auv_nacfb.bag.writer import write_run_bag

    controller = controller or scenario.controller_type
    settings = kpi_settings(scenario.config)
    out = Path(out)
    prepare_out_dir(out, overwrite)
    wall = {}
    t0 = time.perf_counter()
    result = run(scenario, controller)
    wall['simulate'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    metadata = run_metadata(scenario, controller, result.status)
    write_run_bag(out / 'bag', result.log, desired_path_points(scenario), metadata,
                  viewer=True)
    (out / 'config.yaml').write_text(
        '# Resolved configuration of this run (ROS 2 parameter file).\n'
        + yaml.safe_dump({'/**': {'ros__parameters': scenario.config}}, sort_keys=True))
    wall['write_bag'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    bag = read_run_bag(out / 'bag')
    metrics = metrics_document(bag.log, bag.metadata, scenario.vehicle.tau_max, settings)
    wall['read_bag_and_kpis'] = time.perf_counter() - t0
    paths = _finish_run_dir(out, bag, metrics, controller, scenario, wall, figures)
    return RunSummary(out, metrics, paths, result.status)


def _finish_run_dir(out: Path, bag, metrics: dict, controller: str, scenario: Scenario,
                    wall: dict, figures: bool) -> list[Path]:
    """Draw the figures from the bag (optional), then write metrics.json with wall times."""
    paths: list[Path] = []
    if figures:
        from auv_nacfb.plots import make_figures
        t0 = time.perf_counter()
        paths = make_figures([(controller.upper(), bag.log)], bag.desired_path,
                             out / 'figures', vehicle_limits=scenario.vehicle.tau_max)
        wall['figures'] = time.perf_counter() - t0
    metrics['wall_time_s'] = {k: round(v, 3) for k, v in wall.items()}
    (out / 'metrics.json').write_text(json.dumps(metrics, indent=2) + '\n')
    return paths


def metrics_document(log, metadata: Mapping, tau_max: Sequence[float],
                     settings: KpiSettings) -> dict:
    """Build the metrics.json content of a run read from its bag."""
    t = log.t
    return {'controller': metadata.get('controller'), 'seed': metadata.get('seed'),
            'duration_s': float(t[-1] - t[0]) if len(t) else 0.0,
            'dt_s': metadata.get('dt_s'), 'config_sha256': metadata.get('config_sha256'),
            'status': metadata.get('status'),
            'package_version': metadata.get('package_version'),
            'git_revision': metadata.get('git_revision'),
            'kpi': compute_kpis(log, tuple(tau_max), settings)}


#: The launch file `auv-nacfb demo` runs (installed to share/auv_nacfb/config).
DEMO_LAUNCH_FILE = 'config/paper_spiral.launch.yaml'


def max_position_difference(a, b) -> float:
    """Largest |position(a) - position(b)| over the rows both runs have, m."""
    n = min(a.n, b.n)
    diff = a.state[:n, :3] - b.state[:n, :3]
    return float(np.max(np.sqrt(np.sum(diff * diff, axis=1)))) if n else math.nan


def graph_demo(out: str | Path, controller: str = 'nacfb', figures: bool = True,
               stream=None, overwrite: bool = True) -> RunSummary:
    """Run the paper's scenario through the ROS 2 node graph into ``out``.

    ``auv-nacfb launch config/paper_spiral.launch.yaml`` starts plant_sim, path_guidance,
    nacfb_controller, disturbance_generator and bag_recorder, each its own process, in
    lockstep simulated time; the bag lands in ``out/bag``. Then, as for ``sim``, metrics.json
    and the figures are computed from the bag, and the same configuration is run in-process
    to report how far the two trajectories are apart (``equivalence`` in metrics.json).
    """
    import argparse
    import sys

    from auv_nacfb import launch
    from auv_nacfb.bag.reader import read_run_bag

    stream = stream or sys.stdout
    config = resolve_config(overrides=[f'controller.type={controller}'])
    scenario = Scenario.from_config(config)  # validate before anything starts or is removed
    out = Path(out)
    prepare_out_dir(out, overwrite=overwrite)
    parser = argparse.ArgumentParser()
    launch.add_arguments(parser)
    args = parser.parse_args([str(find_share_file(DEMO_LAUNCH_FILE)),
                              f'bag_path:={out / "bag"}', f'controller_type:={controller}'])
    wall = {}
    t0 = time.perf_counter()
    code = launch.run(args, out=stream)
    wall['graph'] = time.perf_counter() - t0
    if code != 0:
        raise RuntimeError(f'the node graph did not finish cleanly (launch exit code {code}); '
                           f'see the log above; a partial bag may be in {out / "bag"}')
    (out / 'config.yaml').write_text(
        '# Resolved configuration of this run (ROS 2 parameter file).\n'
        + yaml.safe_dump({'/**': {'ros__parameters': config}}, sort_keys=True))
    t0 = time.perf_counter()
    bag = read_run_bag(out / 'bag')
    metrics = metrics_document(bag.log, bag.metadata, scenario.vehicle.tau_max,
                               kpi_settings(config))
    metrics['status'] = 'ok' if bag.log.n == scenario.sim.n_steps else (
        f'bag holds {bag.log.n} of {scenario.sim.n_steps} steps')
    wall['read_bag_and_kpis'] = time.perf_counter() - t0
    t0 = time.perf_counter()
    reference = run(scenario, controller)
    metrics['equivalence'] = {
        'reference': 'auv-nacfb sim (in-process) with the same configuration and seed',
        'max_position_difference_m': max_position_difference(bag.log, reference.log),
        'rows_compared': min(bag.log.n, reference.log.n)}
    wall['in_process_reference'] = time.perf_counter() - t0
    paths = _finish_run_dir(out, bag, metrics, controller, scenario, wall, figures)
    return RunSummary(out, metrics, paths, metrics['status'])
