"""The ``auv-nacfb launch`` command: ``FILE [name:=value ...]``.

``--show-args`` lists the launch arguments of the file, ``--dry-run`` prints the command
line of every node (after the ``NAME=VALUE`` of its ``set_env`` variables, as a shell
line); otherwise the nodes run under the
:class:`~auv_nacfb.launch.supervisor.Supervisor`. A usage or launch file error is one line
``auv-nacfb launch: error: ...`` on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TextIO

from auv_nacfb.launch.description import (
    LAUNCH_FLAGS,
    LaunchError,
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
    parser.add_argument('file', type=Path, help='ROS 2 YAML launch file, e.g. '
                        'config/paper_spiral.launch.yaml')
    parser.add_argument('arguments', nargs=argparse.REMAINDER, metavar='name:=value',
                        help='launch argument values (and the flags above)')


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
        if dry_run:
            for node in description.nodes:
                out.write(node.shell_line(resolve_executable(node, exec_dirs)) + '\n')
            return EXIT_OK
        supervisor = Supervisor(description, exec_dirs, out)
    except LaunchError as exc:
        print(f'auv-nacfb launch: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    return supervisor.run()


def main(argv: Sequence[str] | None = None, exec_dirs: Sequence[str | Path] = (),
         out: TextIO | None = None) -> int:
    """Run ``FILE [name:=value ...]`` as ``auv-nacfb launch`` does; return the exit code."""
    parser = argparse.ArgumentParser(prog='auv-nacfb launch',
                                     description='Run a ROS 2 YAML launch file (subset).')
    add_arguments(parser)
    return run(parser.parse_args(argv), exec_dirs, out)
