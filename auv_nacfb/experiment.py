"""Runs as files: configuration in, a run directory out (bag, metrics.json, figures).

This module knows files and the bag format; the mathematics stays in ``core``. The CLI
(``auv-nacfb sim``/``demo``) and, later, sweeps call :func:`simulate_to_directory`.

A run directory holds::

    DIR/bag/            rosbag2 directory (metadata.yaml + .mcap): every contract topic
    DIR/config.yaml     the fully resolved configuration (a ROS 2 parameter file)
    DIR/metrics.json    KPIs computed from the bag
    DIR/figures/*.png   the paper's figures 6-13 drawn from the bag

The artefacts of :func:`simulate_to_directory` are written into a staging directory
``DIR/.partial-XXXX/`` and renamed into ``DIR`` only when every one of them is complete,
``metrics.json`` last (:func:`~auv_nacfb.bag.files.staged_entries`): a full disk, a
read-only file system or an unwritable directory raises an
:class:`~auv_nacfb.bag.files.OutputError` (``cannot write DIR/bag: [Errno 28] No space left
on device``) and leaves none of the run's files, and a previous run replaced with
``overwrite`` stays as it was.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from auv_nacfb.bag.files import staged_entries, writing
from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.metrics import KpiSettings, compute_kpis, kpi_settings_from_config
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.locate import find_share_file
from auv_nacfb.provenance import run_metadata

#: Artefacts of a run directory (what --overwrite replaces, nothing else).
RUN_ARTEFACTS = ('bag', 'config.yaml', 'metrics.json', 'figures')


@dataclass(frozen=True)
class RunSummary:
    """What a finished run directory holds."""

    out: Path
    metrics: dict
    figures: list[Path]
    status: str


#: The order in which the staged artefacts are moved into the run directory: metrics.json,
#: which only a complete run has, last.
RUN_ARTEFACTS_ORDER = ('bag', 'config.yaml', 'figures', 'metrics.json')


def check_out_dir(out: Path, overwrite: bool,
                  artefacts: Sequence[str] = RUN_ARTEFACTS) -> list[str]:
    """Refuse to mix runs; return the artefacts of a previous run that ``overwrite`` replaces."""
    present = [name for name in artefacts if (out / name).exists()]
    if present and not overwrite:
        raise FileExistsError(f'{out} already holds a run ({", ".join(present)}); '
                              'choose another --out or pass --overwrite')
    return present


def prepare_out_dir(out: Path, overwrite: bool,
                    artefacts: Sequence[str] = RUN_ARTEFACTS) -> None:
    """Empty a run directory of its artefacts now (the graph's recorder writes ``out/bag``).

    Raises
    ------
    FileExistsError
        ``out`` holds a run and ``overwrite`` is false.
    OutputError
        ``out`` cannot be created or emptied.
    """
    present = check_out_dir(out, overwrite, artefacts)
    with writing(out):
        for name in present:
            target = out / name
            shutil.rmtree(target) if target.is_dir() else target.unlink()
        out.mkdir(parents=True, exist_ok=True)


def simulate_to_directory(scenario: Scenario, out: str | Path, controller: str | None = None,
                          overwrite: bool = False, figures: bool = True) -> RunSummary:
    """Run in-process, write the bag, then compute KPIs and figures from the bag.

    Raises
    ------
    FileExistsError
        ``out`` holds a run and ``overwrite`` is false.
    OutputError
        A file cannot be written (full disk, read-only file system, ...); nothing of this
        run is left in ``out`` (module docstring).
    """
    from auv_nacfb.bag.reader import read_run_bag
    from auv_nacfb.bag.writer import write_run_bag
    from auv_nacfb.plots import FIGURE_TELEMETRY

    controller = controller or scenario.controller_type
    settings = kpi_settings_from_config(scenario.config)
    out = Path(out)
    present = check_out_dir(out, overwrite)
    wall = {}
    t0 = time.perf_counter()
    result = run(scenario, controller)
    wall['simulate'] = time.perf_counter() - t0
    status = result.status
    with staged_entries(out, RUN_ARTEFACTS_ORDER, replace=present) as stage:
        t0 = time.perf_counter()
        metadata = run_metadata(scenario, controller, status)
        with writing(stage / 'bag'):
            write_run_bag(stage / 'bag', result.log, scenario.desired_path_points(), metadata,
                          viewer=True)
        # The bag holds the run now; the KPIs and figures come from it. Dropping the
        # in-process log first keeps one copy of the arrays in memory, not two.
        del result
        _write_config(stage / 'config.yaml', scenario.config)
        wall['write_bag'] = time.perf_counter() - t0
        t0 = time.perf_counter()
        # only the telemetry the figures draw (none for the KPIs): less memory
        bag = read_run_bag(stage / 'bag', telemetry=FIGURE_TELEMETRY if figures else False)
        metrics = metrics_document(bag.log, bag.metadata, scenario.vehicle.tau_max, settings)
        wall['read_bag_and_kpis'] = time.perf_counter() - t0
        paths = _finish_run_dir(stage, bag, metrics, controller, scenario, wall, figures)
    return RunSummary(out, metrics, [out / 'figures' / path.name for path in paths], status)



def _write_config(path: Path, config: dict) -> None:
    """Write the resolved configuration as a ROS 2 parameter file."""
    with writing(path):
        path.write_text('# Resolved configuration of this run (ROS 2 parameter file).\n'
                        + yaml.safe_dump({'/**': {'ros__parameters': config}}, sort_keys=True))


def _finish_run_dir(out: Path, bag, metrics: dict, controller: str, scenario: Scenario,
                    wall: dict, figures: bool) -> list[Path]:
    """Draw the figures from the bag (optional), then write metrics.json with wall times."""
    paths: list[Path] = []
    if figures:
        from auv_nacfb.plots import make_figures
        t0 = time.perf_counter()
        with writing(out / 'figures'):
            paths = make_figures([(controller.upper(), bag.log)], bag.desired_path,
                                 out / 'figures', vehicle_limits=scenario.vehicle.tau_max)
        wall['figures'] = time.perf_counter() - t0
    metrics['wall_time_s'] = {k: round(v, 3) for k, v in wall.items()}
    with writing(out / 'metrics.json'):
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
DEMO_LAUNCH_FILE = 'launch/paper_spiral.launch.yaml'


def max_position_difference(a, b) -> float:
    """Largest |position(a) - position(b)| over the rows both runs have, m."""
    n = min(a.n, b.n)
    diff = a.state[:n, :3] - b.state[:n, :3]
    return float(np.max(np.sqrt(np.sum(diff * diff, axis=1)))) if n else math.nan


#: plant_sim's last line: ``finished: N steps (t = T s) in W s wall (R steps/s); ...``.
_PLANT_RATE = re.compile(r'\[[\w./]*plant_sim\]: finished: (\d+) steps .* in ([\d.]+) s wall '
                         r'\(\d+ steps/s\)')


class _RateTee:
    """Pass the launcher's output on to ``stream``; keep plant_sim's steps per second."""

    def __init__(self, stream) -> None:
        self.stream = stream
        self.steps_per_s: float | None = None
        self.steps = 0
        self.wall_s: float | None = None

    def write(self, text: str) -> int:
        match = _PLANT_RATE.search(text)
        if match:
            self.steps, wall = int(match.group(1)), float(match.group(2))
            self.wall_s = wall
            self.steps_per_s = self.steps / wall if wall > 0 else None
        return self.stream.write(text)

    def flush(self) -> None:
        self.stream.flush()


def _run_launch_file(relative: str, arguments: Sequence[str], out: Path, stream,
                     live: bool, speed: dict | None = None) -> float:
    """Run the package's launch file ``relative`` recording into ``out/bag``; return its wall s.

    ``arguments`` are further ``name:=value`` launch arguments; ``live`` adds the bridge.
    ``speed``, if given, receives plant_sim's figures: ``steps``, ``wall_s`` (first step to
    the last, as the plant measured them) and ``steps_per_s``.

    Raises
    ------
    RuntimeError
        The graph did not finish cleanly (a non-zero launch exit code).
    """
    import argparse

    from auv_nacfb import launch
    parser = argparse.ArgumentParser()
    launch.add_arguments(parser)
    args = parser.parse_args([*(['--live'] if live else []), str(find_share_file(relative)),
                              f'bag_path:={out / "bag"}', *arguments])
    tee = _RateTee(stream)
    t0 = time.perf_counter()
    code = launch.run(args, out=tee)
    wall = time.perf_counter() - t0
    if speed is not None:
        speed.update(steps=tee.steps, wall_s=tee.wall_s, steps_per_s=tee.steps_per_s)
    if code != 0:
        raise RuntimeError(f'the node graph did not finish cleanly (launch exit code {code}); '
                           f'see the log above; a partial bag may be in {out / "bag"}')
    return wall


def _graph_run_metrics(bag_dir: Path, scenario: Scenario, config: dict, controller: str,
                       reference: str, vehicle: str | None = None) -> tuple[Any, dict, dict]:
    """Read a graph run's bag (one vehicle's); return (bag, metrics, wall times).

    metrics.json's content from the bag, its ``status`` (complete or not), and
    ``equivalence``: the largest position difference to the in-process run of the same
    ``scenario`` (``reference`` says which configuration that is).
    """
    from auv_nacfb.bag.reader import read_run_bag
    t0 = time.perf_counter()
    bag = read_run_bag(bag_dir, vehicle=vehicle)
    metrics = metrics_document(bag.log, bag.metadata, scenario.vehicle.tau_max,
                               kpi_settings_from_config(config))
    if vehicle is not None:
        metrics['vehicle'] = vehicle
    metrics['status'] = 'ok' if bag.log.n == scenario.sim.n_steps else (
        f'bag holds {bag.log.n} of {scenario.sim.n_steps} steps')
    wall = {'read_bag_and_kpis': time.perf_counter() - t0}
    t0 = time.perf_counter()
    in_process = run(scenario, controller)
    metrics['equivalence'] = {
        'reference': reference,
        'max_position_difference_m': max_position_difference(bag.log, in_process.log),
        'rows_compared': min(bag.log.n, in_process.log.n)}
    wall['in_process_reference'] = time.perf_counter() - t0
    return bag, metrics, wall


#: How the graph's nodes are spread over processes (``composed:=`` of the launch file).
ARRANGEMENTS = ('composed', 'separate')


def graph_demo(out: str | Path, controller: str = 'nacfb', figures: bool = True,
               stream=None, overwrite: bool = True, live: bool = False,
               arrangement: str = 'composed', duration: float | None = None) -> RunSummary:
    """Run the paper's scenario through the ROS 2 node graph into ``out``.

    ``auv-nacfb launch launch/paper_spiral.launch.yaml`` starts plant_sim, path_guidance,
    nacfb_controller, disturbance_generator and bag_recorder in lockstep simulated time:
    ``arrangement`` 'composed' runs the first four in one ``component_container`` process
    (``composed:=true``), 'separate' each in its own; the recorder has its own process
    either way. metrics.json's ``graph`` holds the arrangement and plant_sim's steps per
    second (first step to last, wall). ``duration``: sim.duration (s) instead of the
    scenario's. The bag lands in ``out/bag``. Then, as for ``sim``,
    metrics.json and the figures are computed from the bag, and the same configuration is
    run in-process to report how far the two trajectories are apart (``equivalence``).
    ``live``: also start ``foxglove_bridge`` (``auv-nacfb launch --live``, docs/foxglove.md).
    """
    import sys

    stream = stream or sys.stdout
    overrides = [f'controller.type={controller}']
    launch_arguments = [f'controller_type:={controller}']
    if duration is not None:
        overrides.append(f'sim.duration={float(duration)!r}')
        launch_arguments.append(f'duration:={float(duration)!r}')
    config = resolve_config(overrides=overrides)
    scenario = Scenario.from_config(config)  # validate before anything starts or is removed
    if arrangement not in ARRANGEMENTS:
        raise ValueError(f'arrangement {arrangement!r}: must be one of {", ".join(ARRANGEMENTS)}')
    out = Path(out)
    prepare_out_dir(out, overwrite=overwrite)
    speed: dict = {}
    wall = {'graph': _run_launch_file(
        DEMO_LAUNCH_FILE,
        [*launch_arguments, f'composed:={str(arrangement == "composed").lower()}'],
        out, stream, live, speed)}
    with staged_entries(out, RUN_ARTEFACTS_ORDER) as stage:
        _write_config(stage / 'config.yaml', config)
        bag, metrics, run_wall = _graph_run_metrics(
            out / 'bag', scenario, config, controller,
            'auv-nacfb sim (in-process) with the same configuration and seed')
        wall.update(run_wall)
        metrics['graph'] = {'arrangement': arrangement, **speed, 'real_time_factor': (
            speed['steps_per_s'] * scenario.sim.dt if speed.get('steps_per_s') else None)}
        paths = _finish_run_dir(stage, bag, metrics, controller, scenario, wall, figures)
    return RunSummary(out, metrics, [out / 'figures' / path.name for path in paths],
                      metrics['status'])


# --- several vehicles in one graph ----------------------------------------------------------

#: The launch file of ``auv-nacfb demo --two-vehicles`` and the file of what differs
#: between its vehicles (installed to share/auv_nacfb/launch and config).
TWO_VEHICLES_LAUNCH_FILE = 'launch/two_vehicles.launch.yaml'
TWO_VEHICLES_CONFIG = 'config/two_vehicles.yaml'


@dataclass(frozen=True)
class FleetSummary:
    """What a finished multi-vehicle run directory holds: one :class:`RunSummary` a vehicle."""

    out: Path
    metrics: dict
    vehicles: dict[str, RunSummary]
    comparison: str
    status: str


def vehicle_names(files: Sequence[str | Path]) -> list[str]:
    """Return ``sim.vehicles`` of the plant_sim the parameter ``files`` configure."""
    from auv_nacfb.config import load_parameter_files
    names = load_parameter_files(list(files), node='/plant_sim').get('sim', {}).get('vehicles')
    if not names:
        raise ValueError(f'{", ".join(map(str, files))}: no sim.vehicles for /plant_sim')
    return list(names)


def vehicle_config(vehicle: str, files: Sequence[str | Path],
                   overrides: Sequence[str] = ()) -> dict:
    """Return the configuration vehicle ``vehicle``'s nodes run with (its file sections).

    The default files, then the sections of ``files`` that apply to
    ``/<vehicle>/nacfb_controller`` (``/**``, ``/<vehicle>/**``, ...), then ``overrides``:
    what the in-process reference of that vehicle runs.
    """
    return resolve_config(list(files), overrides, node=f'/{vehicle}/nacfb_controller')


def two_vehicle_demo(out: str | Path, duration: float | None = None, figures: bool = True,
                     stream=None, overwrite: bool = True, live: bool = False) -> FleetSummary:
    """Run two vehicles through one ROS 2 graph into ``out``; figures and KPIs per vehicle.

    ``auv-nacfb launch launch/two_vehicles.launch.yaml``: one plant_sim simulates the
    vehicles of config/two_vehicles.yaml (sim.vehicles), each answered by its own
    path_guidance, nacfb_controller and disturbance_generator in its namespace; one
    bag_recorder records both into ``out/bag``. Then, per vehicle, ``out/<vehicle>/``
    receives config.yaml, metrics.json (with ``equivalence``: the vehicle's in-process run
    of its own configuration) and the figures; ``out/compare/`` the figures of both
    overlaid, ``out/metrics.json`` the KPI table of the two and the wall times. ``live``:
    also start ``foxglove_bridge`` serving both vehicles (docs/foxglove.md).
    """
    import sys

    from auv_nacfb.core.metrics import format_kpi_table

    stream = stream or sys.stdout
    files = [find_share_file(TWO_VEHICLES_CONFIG)]
    overrides = [] if duration is None else [f'sim.duration={float(duration)!r}']
    names = vehicle_names(files)
    configs = {name: vehicle_config(name, files, overrides) for name in names}
    scenarios = {name: Scenario.from_config(c) for name, c in configs.items()}   # validate
    out = Path(out)
    artefacts = ('bag', 'compare', 'metrics.json', *names)
    prepare_out_dir(out, overwrite=overwrite, artefacts=artefacts)
    arguments = [] if duration is None else [f'duration:={float(duration)!r}']
    wall = {'graph': _run_launch_file(TWO_VEHICLES_LAUNCH_FILE, arguments, out, stream, live)}
    summaries: dict[str, RunSummary] = {}
    runs = []
    with staged_entries(out, ('compare', *names, 'metrics.json')) as stage:
        for name in names:
            scenario, config = scenarios[name], configs[name]
            controller = scenario.controller_type
            bag, metrics, vehicle_wall = _graph_run_metrics(
                out / 'bag', scenario, config, controller,
                'auv-nacfb sim (in-process) with the configuration of '
                f'/{name} in {TWO_VEHICLES_CONFIG}', vehicle=name)
            (stage / name).mkdir()
            _write_config(stage / name / 'config.yaml', config)
            paths = _finish_run_dir(stage / name, bag, metrics, controller, scenario,
                                    vehicle_wall, figures)
            summaries[name] = RunSummary(out / name, metrics,
                                         [out / name / 'figures' / p.name for p in paths],
                                         metrics['status'])
            runs.append((f'{name} ({controller.upper()})', bag))
        rows = [(label, summaries[name].metrics['kpi'])
                for (label, _), name in zip(runs, names, strict=True)]
        comparison = format_kpi_table(rows)
        if figures:
            from auv_nacfb.plots import make_figures
            t0 = time.perf_counter()
            with writing(stage / 'compare'):
                make_figures([(label, bag.log) for label, bag in runs], runs[0][1].desired_path,
                             stage / 'compare',
                             vehicle_limits=scenarios[names[0]].vehicle.tau_max)
            wall['compare_figures'] = time.perf_counter() - t0
        status = 'ok' if all(s.status == 'ok' for s in summaries.values()) else 'incomplete'
        document = {'vehicles': {name: {key: s.metrics[key] for key in
                                        ('controller', 'seed', 'status', 'kpi', 'equivalence')}
                                 for name, s in summaries.items()},
                    'comparison': comparison, 'status': status,
                    'wall_time_s': {k: round(v, 3) for k, v in wall.items()}}
        with writing(stage / 'metrics.json'):
            (stage / 'metrics.json').write_text(json.dumps(document, indent=2) + '\n')
    return FleetSummary(out, document, summaries, comparison, status)
