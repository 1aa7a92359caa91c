"""What the bag tools ``auv-nacfb info|plot|compare|export`` share.

Every tool takes a rosbag2 directory (``metadata.yaml`` + ``.mcap``), its ``.mcap`` file or a
run directory holding ``bag/`` (what ``auv-nacfb sim --out DIR`` writes; see
:func:`~auv_nacfb.bag.reader.resolve_bag_path`). KPIs are computed from the bag with the
bag's own configuration (``metadata['config']``: the actuator limits ``vehicle.tau_max`` and
the ``metrics`` section), as ``metrics.json`` is (:func:`load_run`). Outputs go to a
directory that must not exist yet (never inside the bag directory, which holds
``metadata.yaml`` and the ``.mcap`` only; :func:`check_out`); nothing is ever overwritten.

Each tool is a module of this package (:mod:`~auv_nacfb.bag.info`,
:mod:`~auv_nacfb.bag.plot`, :mod:`~auv_nacfb.bag.compare`, :mod:`~auv_nacfb.bag.export`;
:mod:`~auv_nacfb.bag.recover` too) with a pair for the CLI: ``add_<name>_parser(subparsers)``
and ``cmd_<name>(args) -> int`` (exit code: 0, or 2 with one ``auv-nacfb: ...`` line on
stderr for bad input). The library functions (:func:`~auv_nacfb.bag.info.bag_info`,
:func:`~auv_nacfb.bag.export.export_bag`, ...) raise ``ValueError`` / ``FileExistsError`` /
``FileNotFoundError`` instead.

A bag of several vehicles (docs/bags.md, "Several vehicles") is read one vehicle at a time:
every reading tool takes ``--vehicle NAME`` (:func:`add_vehicle_argument`), needed only
when the bag holds more than one; ``compare`` takes ``BAG:VEHICLE``
(:func:`split_vehicle`).
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReaderError

from auv_nacfb.bag.diagnostics import vehicle_statuses
from auv_nacfb.bag.reader import RunBag, read_run_bag, resolve_bag_path
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.metrics import KpiSettings, compute_kpis, kpi_settings_from_config
from auv_nacfb.core.runlog import RunLog

EXIT_OK = 0
EXIT_BAD_INPUT = 2


# --- a bag and its KPIs --------------------------------------------------------------------------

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
    run: RunBag
    inputs: KpiInputs
    kpi: dict | None
    kpi_rows: int


def load_run(path: str | Path, vehicle: str | None = None,
             telemetry: bool | Sequence[str] = True) -> LoadedRun:
    """Read a bag (one ``vehicle`` of several) and compute its KPIs with its own configuration.

    ``telemetry``: as :func:`~auv_nacfb.bag.reader.read_run_bag` takes it; the KPIs do not
    need any (``info`` reads none, ``plot`` the columns of its figures: less memory).

    Raises
    ------
    ValueError
        Not a bag, or no ``/auv/odom`` messages, or several vehicles and ``vehicle`` None
        (from :func:`~auv_nacfb.bag.reader.read_run_bag`).
    """
    bag = resolve_bag_path(path)
    run = read_run_bag(bag, vehicle=vehicle, telemetry=telemetry)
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


def run_label(metadata: Mapping) -> str:
    """Label a run by its controller, upper case (``'RUN'`` without one)."""
    return str(metadata.get('controller') or 'run').upper()


def run_diagnostics(run: RunBag) -> list:
    """Return the ``/diagnostics`` records of the vehicle read.

    All of them for a bag of one vehicle; for one of several, the vehicle's and those of the
    nodes in ``/`` (:func:`~auv_nacfb.bag.diagnostics.vehicle_statuses`).
    """
    if len(run.vehicles) <= 1:
        return run.diagnostics
    return vehicle_statuses(run.diagnostics, run.vehicle_name)


# --- vehicles ------------------------------------------------------------------------------------

#: ``compare``'s separator between a bag and a vehicle: ``runs/two/bag:vehicle1``.
VEHICLE_SEPARATOR = ':'


def add_vehicle_argument(parser: Any) -> None:
    """Add ``--vehicle NAME`` to a bag tool's parser."""
    parser.add_argument('--vehicle', metavar='NAME',
                        help='the vehicle to read, e.g. vehicle1 or /vehicle1 (needed only '
                        'when the bag holds several; `auv-nacfb info BAG` lists them)')


def split_vehicle(text: str | Path) -> tuple[Path, str | None]:
    """Split ``compare``'s ``BAG:VEHICLE`` into the bag and the vehicle (None without one).

    The part after the last ``:`` is the vehicle when it is a ROS name (``vehicle1``,
    ``/vehicle1``, ``fleet/vehicle1``) and the whole text is no existing path; so a path
    holding a ':' still works as it is.
    """
    text = str(text)
    bag, separator, vehicle = text.rpartition(VEHICLE_SEPARATOR)
    if (not separator or not bag or Path(text).exists()
            or not re.fullmatch(r'/?[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*', vehicle)):
        return Path(text), None
    return Path(bag), vehicle


# --- outputs and errors --------------------------------------------------------------------------

def _refuse_existing(out: Path) -> None:
    if out.exists():
        raise FileExistsError(f'{out} exists already; choose another --out '
                              '(outputs are never overwritten)')


def check_out(out: Path, bags: Sequence[Path]) -> None:
    """Refuse an output directory that exists already or lies inside one of ``bags``.

    Raises
    ------
    FileExistsError
        If ``out`` exists.
    ValueError
        If ``out`` is inside a bag directory.
    """
    _refuse_existing(out)
    resolved = out.resolve()
    for bag in bags:
        if resolved.is_relative_to(bag.resolve()):
            raise ValueError(f'{out} is inside the bag {bag}; a rosbag2 directory holds only '
                             'metadata.yaml and the .mcap: choose an --out outside it')


def bad_input(exc: Exception) -> int:
    """Print ``auv-nacfb: <exc>`` on stderr and return :data:`EXIT_BAD_INPUT`."""
    print(f'auv-nacfb: {exc}', file=sys.stderr)
    return EXIT_BAD_INPUT


#: What the commands report as bad input (exit code 2) rather than as a crash.
BAD_INPUT = (ValueError, FileExistsError, FileNotFoundError, ConfigError, AnyReaderError)
