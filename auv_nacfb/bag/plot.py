"""The paper's figures 6-13 of one bag: ``auv-nacfb plot BAG [--out DIR]``."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from auv_nacfb.bag.common import (
    BAD_INPUT,
    EXIT_OK,
    add_vehicle_argument,
    bad_input,
    check_out,
    load_run,
    run_label,
)
from auv_nacfb.bag.files import atomic_output
from auv_nacfb.bag.reader import resolve_bag_path, vehicle_name, vehicle_namespace


def default_figures_dir(bag: Path, vehicle: str | None = None) -> Path:
    """``RUN/figures`` for a run directory's ``RUN/bag``, else ``<bag>_figures`` beside it.

    With a ``vehicle``: ``RUN/figures_vehicle1`` (``<bag>_figures_vehicle1``).
    """
    name = 'figures' if bag.name == 'bag' else f'{bag.name}_figures'
    if vehicle is not None:
        name += '_' + vehicle_name(vehicle_namespace(vehicle)).replace('/', '_')
    return bag.parent / name


def plot_bag(path: str | Path, out: str | Path | None = None,
             vehicle: str | None = None) -> list[Path]:
    """Draw the paper's figures 6-13 of one bag (one ``vehicle`` of several) into ``out``.

    ``out`` must not exist. The directory is drawn under a temporary name and renamed into
    place once all eight figures are written (:func:`~auv_nacfb.bag.files.atomic_output`).

    Returns
    -------
    list of Path
        The PNG files (:data:`~auv_nacfb.plots.FIGURE_NAMES`).

    Raises
    ------
    OutputError
        A figure cannot be written (full disk, read-only file system, ...); ``out`` is not
        left behind.
    """
    from auv_nacfb.plots import FIGURE_TELEMETRY, make_figures
    bag = resolve_bag_path(path)
    target = Path(out) if out is not None else default_figures_dir(bag, vehicle)
    check_out(target, [bag])
    loaded = load_run(bag, vehicle, telemetry=FIGURE_TELEMETRY)
    with atomic_output(target) as dest:
        files = make_figures([(run_label(loaded.run.metadata), loaded.run.log)],
                             loaded.run.desired_path, dest, vehicle_limits=loaded.inputs.tau_max)
    return [target / path.name for path in files]


def add_plot_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add ``plot BAG [--out DIR] [--vehicle NAME]``."""
    parser = subparsers.add_parser('plot', help="the paper's figures 6-13 from a bag")
    parser.add_argument('bag', type=Path, help='rosbag2 directory, its .mcap, or a run directory')
    parser.add_argument('--out', type=Path, help='directory to create (default: RUN/figures for '
                        'RUN/bag, else BAG_figures beside the bag; _NAME added with --vehicle)')
    add_vehicle_argument(parser)
    parser.set_defaults(handler=cmd_plot)
    return parser


def cmd_plot(args: argparse.Namespace) -> int:
    """Run ``auv-nacfb plot``."""
    try:
        files = plot_bag(args.bag, args.out, args.vehicle)
    except BAD_INPUT as exc:
        return bad_input(exc)
    print(f'{len(files)} figures in {files[0].parent}:')
    for path in files:
        print(f'  {path.name}')
    return EXIT_OK
