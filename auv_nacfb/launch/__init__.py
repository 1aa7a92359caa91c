"""Run a ROS 2 YAML launch file without the ``launch`` package (``auv-nacfb launch``).

The PyPI wheels of ROS 2 have no ``launch``/``ros2 launch``; this package reads the subset
of the ROS 2 YAML launch format (launch_yaml frontend, launch_ros ``node``) that the
package's launch files use, starts one process per node and supervises them. The same
file runs unchanged with ``ros2 launch auv_nacfb <file>`` on a full ROS 2 install.

One module per job (each docstring has the details):

:mod:`auv_nacfb.launch.description`
    The supported subset (``arg``, ``set_env`` and ``node`` entries, ``$(var NAME)`` and
    ``$(find-pkg-share PKG)``), its parser and the nodes' command lines. Anything else
    is an error naming the file, the entry and the key: exit code 2.
:mod:`auv_nacfb.launch.supervisor`
    Nodes start in file order and stop in reverse file order, one at a time (SIGINT,
    SIGTERM, SIGKILL). Exit code 0 when the ``on_exit: shutdown`` node ended the
    scenario and every node stopped cleanly, 1 on a node's death or an unclean stop,
    2 on a usage or launch file error, 130/143/129 when the launcher got SIGINT/SIGTERM/
    SIGHUP. The kernel sends each node SIGTERM if the launcher dies (``PR_SET_PDEATHSIG``).
:mod:`auv_nacfb.launch.fastdds_shm`
    The Fast DDS shared-memory files a node killed by a signal left in ``/dev/shm``,
    removed once no process holds their lock.
:mod:`auv_nacfb.launch.command`
    The ``auv-nacfb launch`` command (``--show-args``, ``--dry-run``).

Imports go one way: description <- supervisor <- command; fastdds_shm imports none of
them. This package re-exports the public API; patch a name in the module that defines it.
"""

from auv_nacfb.launch.command import add_arguments, main, run
from auv_nacfb.launch.description import (
    ArgSpec,
    LaunchDescription,
    LaunchError,
    NodeSpec,
    format_parameter,
    parse_launch_file,
    parse_launch_text,
    parse_overrides,
    resolve_executable,
)
from auv_nacfb.launch.fastdds_shm import clean_fastdds_segments, fastdds_locks_of
from auv_nacfb.launch.supervisor import (
    EXIT_NODE_FAILED,
    EXIT_OK,
    EXIT_SIGHUP,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    EXIT_USAGE,
    Supervisor,
    describe_exit,
)

__all__ = [
    'EXIT_NODE_FAILED', 'EXIT_OK', 'EXIT_SIGHUP', 'EXIT_SIGINT', 'EXIT_SIGTERM', 'EXIT_USAGE',
    'ArgSpec', 'LaunchDescription', 'LaunchError', 'NodeSpec', 'Supervisor', 'add_arguments',
    'clean_fastdds_segments', 'describe_exit', 'fastdds_locks_of', 'format_parameter',
    'main', 'parse_launch_file', 'parse_launch_text', 'parse_overrides',
    'resolve_executable', 'run',
]
