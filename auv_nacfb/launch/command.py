"""The ``auv-nacfb launch`` command: ``FILE [name:=value ...]``.

``--show-args`` lists the launch arguments of the file, ``--dry-run`` prints the command
line of every node (after the ``NAME=VALUE`` of its ``set_env`` variables, as a shell
line); ``--live`` adds a ``foxglove_bridge`` node (:func:`with_bridge`, the live view of
docs/foxglove.md); otherwise the nodes run under the
:class:`~auv_nacfb.launch.supervisor.Supervisor`. A usage or launch file error is one line
``auv-nacfb launch: error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from auv_nacfb.launch.description import (
    LAUNCH_FLAGS,
    PACKAGE_NAME,
    LaunchDescription,
    LaunchError,
    NodeSpec,
    format_parameter,
    parse_launch_file,
    parse_overrides,
    resolve_executable,
)
from auv_nacfb.launch.supervisor import EXIT_OK, EXIT_USAGE, Supervisor


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``launch`` subcommand's arguments to ``parser``.

    The flags may also follow the file among the ``name:=value`` items, as with
    ``ros2 launch``.
    """
    parser.add_argument('--show-args', action='store_true',
                        help='list the launch arguments of the file and exit')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the command line of every node and exit')
    parser.add_argument('--live', action='store_true',
                        help=f'also start foxglove_bridge: the live view on {LIVE_URL} '
                        '(Foxglove: Open connection > Foxglove WebSocket; docs/foxglove.md)')
    parser.add_argument('file', type=Path, help='ROS 2 YAML launch file, e.g. '
                        'launch/paper_spiral.launch.yaml')
    parser.add_argument('arguments', nargs=argparse.REMAINDER, metavar='name:=value',
                        help='launch argument values (and the flags above)')


#: Where ``--live`` serves (the bridge's defaults: loopback only).
LIVE_URL = 'ws://127.0.0.1:8765'
BRIDGE_EXECUTABLE = 'foxglove_bridge'
LIVE_HINT = (f'live view: {LIVE_URL} (Foxglove desktop or https://app.foxglove.dev: Open '
             f'connection > Foxglove WebSocket > {LIVE_URL}; layout '
             'docs/foxglove/auv_nacfb.layout.json; docs/foxglove.md)')


def with_bridge(description: LaunchDescription) -> LaunchDescription:
    """Return ``description`` with a ``foxglove_bridge`` node first (so it stops last).

    The bridge needs the run configuration (the markers' path) and the graph's DDS
    settings: it gets the parameter files and values of the file's first ``auv_nacfb``
    node, without the recorder's ``bag.*``, and that node's ``set_env`` variables. Its
    namespace: the one every ``auv_nacfb`` node shares (``/auv`` in the demo); when the
    nodes are in several (one vehicle each, ``launch/two_vehicles.launch.yaml``) it runs
    in the root namespace with ``vehicles`` = those namespaces, as plant_sim's
    ``sim.vehicles``. It has no ``on_exit: shutdown``: a bridge that cannot listen (exit
    7) stops the launch, one that is stopped with the others exits 0.

    Raises
    ------
    LaunchError
        The file has no ``auv_nacfb`` node, or one is named ``foxglove_bridge`` already.
    """
    ours = [node for node in description.nodes if node.package == PACKAGE_NAME]
    if not ours:
        raise LaunchError(f'{description.path}: --live needs an {PACKAGE_NAME} node to take '
                          'the run configuration from')
    if any(node.name == BRIDGE_EXECUTABLE for node in description.nodes):
        raise LaunchError(f'{description.path}: --live: a node is named {BRIDGE_EXECUTABLE} '
                          'already')
    model = ours[0]
    params = tuple(item for item in model.params
                   if item[0] == 'file' or not item[1].startswith('bag.'))
    namespaces = {node.namespace for node in ours}
    namespace = model.namespace if len(namespaces) == 1 else None
    if len(namespaces) > 1:
        vehicles = sorted(ns.strip('/') for ns in namespaces if ns and ns.strip('/'))
        params += (('value', 'vehicles', format_parameter(vehicles)),)
    bridge = NodeSpec(package=PACKAGE_NAME, executable=BRIDGE_EXECUTABLE,
                      name=BRIDGE_EXECUTABLE, namespace=namespace, params=params,
                      env=model.env)
    return dataclasses.replace(description, nodes=(bridge, *map(_counting_bridge,
                                                                description.nodes)))


#: plant_sim's start condition: this many subscriptions to each vehicle's odometry.
ODOM_SUBSCRIBERS = 'sim.wait_for_odom_subscribers'


def _counting_bridge(node: NodeSpec) -> NodeSpec:
    """Count the bridge among the odometry subscriptions the plant waits for (+1).

    The bridge subscribes to every vehicle's odometry; without this it could take the
    place of the recorder, whose odometry subscription comes last (it waits for the other
    writers first), and the run would start before the recorder hears odometry: the bag
    lost the first half second of a composed 10 s run.
    """
    params = tuple(('value', ODOM_SUBSCRIBERS, str(int(item[2]) + 1))
                   if item[0] == 'value' and item[1] == ODOM_SUBSCRIBERS else item
                   for item in node.params)
    return node if params == node.params else dataclasses.replace(node, params=params)


def run(args: argparse.Namespace, exec_dirs: Sequence[str | Path] = (),
        out: TextIO | None = None) -> int:
    """Run the ``launch`` subcommand from parsed arguments; return the exit code."""
    out = out or sys.stdout
    items = [item for item in args.arguments if item not in LAUNCH_FLAGS]
    show_args = args.show_args or '--show-args' in args.arguments
    dry_run = args.dry_run or '--dry-run' in args.arguments
    try:
        if show_args:
            description = parse_launch_file(args.file, listing=True)
            for arg in description.args:
                default = '(required)' if arg.default is None else f'default {arg.default!r}'
                choices = f', one of {list(arg.choices)}' if arg.choices else ''
                out.write(f'{arg.name}: {arg.description} [{default}{choices}]\n')
            return EXIT_OK
        description = parse_launch_file(args.file, parse_overrides(items))
        live = getattr(args, 'live', False) or '--live' in args.arguments
        if live:
            description = with_bridge(description)
        if dry_run:
            for node in description.nodes:
                out.write(node.shell_line(resolve_executable(node, exec_dirs)) + '\n')
            return EXIT_OK
        supervisor = Supervisor(description, exec_dirs, out)
    except LaunchError as exc:
        print(f'auv-nacfb launch: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    if live:
        out.write(LIVE_HINT + '\n')
        out.flush()
    return supervisor.run()


def main(argv: Sequence[str] | None = None, exec_dirs: Sequence[str | Path] = (),
         out: TextIO | None = None) -> int:
    """Run ``FILE [name:=value ...]`` as ``auv-nacfb launch`` does; return the exit code."""
    parser = argparse.ArgumentParser(prog='auv-nacfb launch',
                                     description='Run a ROS 2 YAML launch file (subset).')
    add_arguments(parser)
    return run(parser.parse_args(argv), exec_dirs, out)
