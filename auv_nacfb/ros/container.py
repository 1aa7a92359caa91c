r"""``component_container``: several of the package's nodes in one process, on one executor.

    ros2 run auv_nacfb component_container plant_sim path_guidance nacfb_controller \
        disturbance_generator --ros-args -r __ns:=/auv --params-file config/vehicle.yaml \
        ... --params-file config/sim_time_nodes.yaml

The positional arguments name the nodes to compose, by their executable names (the ones
``ros2 run auv_nacfb`` knows); they are built in that order in one rclpy context, spun by
one executor (:func:`auv_nacfb.ros.params.make_executor`), and exchange messages in-process
(:mod:`auv_nacfb.ros.intra`): the composition of ROS 2 C++ components with intra-process
communication, for Python nodes. The ROS arguments apply to every node of the process, as
rcl's global arguments do (``__ns``, ``--params-file``, ``-p``); a rule for one node only
takes rcl's node prefix (``-r plant_sim:__ns:=/sim``, ``-p`` through a params file
section ``/auv/plant_sim:``). Do not remap ``__node``: it would rename every node.

Every node behaves as when it runs alone (same parameters, topics, checks, exit lines);
docs/ros_graph.md, "Composition", gives the launch file entry and what differs (one
process: a node that raises stops the others, and the plant ends the run ``stopped``; a
publisher outside the container of a topic it serves in-process is reported, not heard;
in-process delivery keeps every message, whatever the topic's depth).

Exit codes: those of plant_sim when it is in the container (0 end of the scenario, 3, 4,
5, ...; it ends the process), else 0 on SIGINT/SIGTERM; 2 for a bad argument or parameter
(no node is left running); 1 when a node raised (one ERROR line names the callback).
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable, Sequence

import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.task import Future

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.ros import intra, params

#: Seconds (wall) between two looks at the graph for outside publishers of local topics.
OUTSIDE_CHECK_PERIOD = 1.0
#: Seconds one executor wait may take (signals and the end are seen within this).
SPIN_TIMEOUT = 0.1


def _plant() -> Node:
    from auv_nacfb.ros.plant_sim import PlantSim
    node = PlantSim()
    node.take_signals()
    return node


def _guidance() -> Node:
    from auv_nacfb.ros.path_guidance import PathGuidance
    return PathGuidance()


def _controller() -> Node:
    from auv_nacfb.ros.controller_node import ControllerNode
    return ControllerNode()


def _disturbance() -> Node:
    from auv_nacfb.ros.disturbance_node import DisturbanceGenerator
    return DisturbanceGenerator()


#: The nodes a container can hold, by executable name.
COMPOSABLE: dict[str, Callable[[], Node]] = {
    'plant_sim': _plant,
    'path_guidance': _guidance,
    'nacfb_controller': _controller,
    'disturbance_generator': _disturbance,
}
#: Executables that keep a process of their own, and why.
NOT_COMPOSABLE = {
    'bag_recorder': 'it drains and closes its bag after SIGINT/SIGTERM in a loop of its own, '
                    'and records best from a process of its own (the other core)',
    'foxglove_bridge': 'it serves a WebSocket from a loop of its own',
}


def parse_arguments(argv: Sequence[str]) -> list[str]:
    """Return the node names of the command line (before ``--ros-args``).

    Raises
    ------
    ValueError
        No node, an unknown or repeated one, or one that cannot be composed.
    """
    names = list(argv)
    if '--ros-args' in names:
        names = names[:names.index('--ros-args')]
    options = [name for name in names if name.startswith('-')]
    if options:
        raise ValueError(f'unknown option(s) {", ".join(options)}: the arguments are node '
                         'names, then --ros-args ...')
    if not names:
        raise ValueError('no node to compose: give one or more of '
                         f'{", ".join(COMPOSABLE)}')
    for name in names:
        if name in NOT_COMPOSABLE:
            raise ValueError(f'{name} cannot be composed: {NOT_COMPOSABLE[name]}; run it as '
                             'its own node')
        if name not in COMPOSABLE:
            raise ValueError(f'unknown node {name!r}: composable are {", ".join(COMPOSABLE)}')
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(f'node(s) given twice: {", ".join(repeated)} (one per container; '
                         'several vehicles: one plant_sim with sim.vehicles)')
    return names


def main(argv: Sequence[str] | None = None) -> int:
    """Build the named nodes in one process and spin them; see the module docstring."""
    argv = list(sys.argv[1:] if argv is None else argv)
    logger = rclpy.logging.get_logger('component_container')
    try:
        names = parse_arguments(argv)
    except ValueError as error:
        logger.error(str(error))
        return params.EXIT_BAD_PARAMETERS
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    if not params.start_rclpy(['component_container', *ros_args], 'component_container'):
        return params.EXIT_BAD_PARAMETERS
    bus = intra.Bus()
    intra.install(bus)
    nodes: list[Node] = []
    try:
        try:
            for name in names:
                nodes.append(COMPOSABLE[name]())
        except ConfigError:
            return params.EXIT_BAD_PARAMETERS   # logged by params.configure
        bus.finalize(nodes)
        return _spin(bus, nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        return params.EXIT_OK
    except Exception as error:  # noqa: BLE001 - a callback racing the shutdown (spin_node)
        if type(error).__name__ == 'RCLError' and not rclpy.ok():
            return params.EXIT_OK
        raise
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        intra.install(None)
        rclpy.try_shutdown()


def _spin(bus: intra.Bus, nodes: list[Node]) -> int:
    """Spin until the node that ends the run (plant_sim) finishes, or a signal."""
    params.tune_process()
    executor = params.make_executor()
    for node in nodes:
        executor.add_node(node)
    watcher = nodes[0]
    watcher.create_timer(OUTSIDE_CHECK_PERIOD, lambda: bus.check_outside_publishers(watcher),
                         clock=Clock(clock_type=ClockType.STEADY_TIME))
    ending = [node for node in nodes if isinstance(getattr(node, 'finished', None), Future)]
    finished = ending[0].finished if ending else Future()
    context = executor.context
    try:
        while not finished.done() and context.ok():
            bus.spin_once(executor, SPIN_TIMEOUT)
    except Exception as error:  # noqa: BLE001 - one node failed: the others must not go on
        if not context.ok():
            raise
        return _node_failed(bus, ending[0] if ending else None, error)
    if context.ok():
        bus.drain()
    params.exit_logger(watcher).info(bus.summary())
    return finished.result() if finished.done() else params.EXIT_OK


def _node_failed(bus: intra.Bus, plant: Node | None, error: Exception) -> int:
    """Name the callback that raised, end the run as a crashed node process would; exit 1.

    In separate processes the plant would time out on the dead node and give up; here the
    node is gone with the process, so the plant ends the run at once (``stopped``, its final
    /diagnostics for the recorder) and the container exits 1.
    """
    where = bus.failed_in or 'an executor callback'
    text = f'{where} raised {type(error).__name__}: {error}'
    logger = rclpy.logging.get_logger('component_container')
    logger.error(f'{text}; stopping every node of this container\n'
                 + ''.join(traceback.format_exception(error)).rstrip())
    if plant is not None and not plant.ending:
        plant.finish(params.EXIT_FAILURE, 'stopped', f'stopped: {text}')
    return params.EXIT_FAILURE


if __name__ == '__main__':
    raise SystemExit(main())
