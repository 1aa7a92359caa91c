"""component_container and in-process delivery (auv_nacfb.ros.container, auv_nacfb.ros.intra).

Unit tests of the bus run rclpy nodes in this process (own domain, nothing spun over the
network); the graph tests run the demo launch file with ``composed:=true`` and end every
process they start, by PID, in a ``finally``.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.node import Node
from rclpy.time_source import TimeSource
from ros_harness import DemoLaunch, is_alive, own_domain
from std_msgs.msg import Float64MultiArray

from auv_nacfb.bag.reader import read_run_bag
from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.launch.description import parse_launch_file
from auv_nacfb.ros import container, intra
from auv_nacfb.ros import conversions as conv

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[1]
LAUNCH_FILE = REPO / 'launch' / 'paper_spiral.launch.yaml'
COMPUTE_NODES = ('plant_sim', 'path_guidance', 'nacfb_controller', 'disturbance_generator')


# --- arguments --------------------------------------------------------------------------------

def test_the_container_names_its_nodes_and_refuses_what_it_cannot_hold(caplog):
    """Unknown, repeated, missing or non-composable nodes: a clear error and exit 2."""
    assert container.parse_arguments(['plant_sim', 'path_guidance', '--ros-args', '-r',
                                      '__ns:=/auv']) == ['plant_sim', 'path_guidance']
    for argv, text in ((['bag_recorder'], 'bag_recorder cannot be composed'),
                       (['plantsim'], "unknown node 'plantsim'"),
                       (['plant_sim', 'plant_sim'], 'given twice: plant_sim'),
                       ([], 'no node to compose'),
                       (['plant_sim', '--verbose'], r'unknown option\(s\) --verbose'),
                       (['--ros-args', '-p', 'x:=1'], 'no node to compose')):
        with pytest.raises(ValueError, match=text):
            container.parse_arguments(argv)
    assert container.main(['foxglove_bridge']) == 2    # before rclpy is even started


def test_the_launch_file_composes_the_four_nodes_only_when_asked():
    """composed:=true: one container entry with the four nodes; else five node processes."""
    separate = parse_launch_file(LAUNCH_FILE)
    assert [n.executable for n in separate.nodes] == [
        'bag_recorder', 'disturbance_generator', 'path_guidance', 'nacfb_controller',
        'plant_sim']
    composed = parse_launch_file(LAUNCH_FILE, {'composed': 'true'})
    assert [n.executable for n in composed.nodes] == ['bag_recorder', 'component_container']
    box = composed.nodes[1]
    assert set(box.args) == set(COMPUTE_NODES) and box.on_exit_shutdown
    arguments = box.ros_arguments()
    assert '__node:=component_container' not in ' '.join(arguments)   # would rename all
    assert arguments[:3] == ['--ros-args', '-r', '__ns:=/auv']
    assert any(p[1].endswith('sim_time_nodes.yaml') for p in box.params if p[0] == 'file')


# --- the bus ----------------------------------------------------------------------------------

@pytest.fixture
def bus_nodes():
    """Two nodes in this process on a bus of their own; everything destroyed afterwards."""
    with own_domain() as domain:
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain)
        bus = intra.Bus()
        intra.install(bus)
        nodes = [Node(name, namespace='/auv', context=context) for name in ('a', 'b')]
        try:
            yield bus, nodes
        finally:
            intra.install(None)
            for node in nodes:
                node.destroy_node()
            rclpy.shutdown(context=context)


def _array(value: float) -> Float64MultiArray:
    return Float64MultiArray(data=[value])


def test_a_message_reaches_the_container_subscription_in_order_as_the_same_object(bus_nodes):
    """Local delivery: FIFO, the same object, never inside publish, counted as a match."""
    bus, (a, b) = bus_nodes
    got = []
    sub = conv.subscription(b, 'path_error', got.append)
    pub = conv.publisher(a, 'path_error')
    assert isinstance(pub, intra.LocalPublisher) and isinstance(sub, intra.LocalSubscription)
    bus.finalize([a, b])
    assert sub.local and sub.dds is None and sub.topic_name == '/auv/path_error'
    assert pub.get_subscription_count() == 1          # the local one; no outside reader
    assert conv.count_subscribers(a, '/auv/path_error') == 1
    messages = [_array(float(k)) for k in range(3)]
    for msg in messages:
        pub.publish(msg)
    assert got == []                                  # asynchronous, as over DDS
    bus.drain()
    assert [id(m) for m in got] == [id(m) for m in messages]
    assert pub.published == 3 and pub.published_dds == 0   # nobody outside: no DDS write


def test_a_topic_without_a_publisher_in_the_container_is_a_middleware_subscription(bus_nodes):
    """Odom published elsewhere (a vehicle driver) and latched topics go through DDS."""
    bus, (a, b) = bus_nodes
    odom = conv.subscription(b, 'odom', lambda msg: None)
    path = conv.subscription(b, 'desired_path', lambda msg: None)
    latched = conv.publisher(a, 'desired_path')
    bus.finalize([a, b])
    assert not odom.local and odom.dds is not None
    assert not path.local and path.dds is not None     # transient local: the writer keeps it
    latched.publish(conv.path_message(np.zeros((2, 3)), 0))
    assert latched.published_dds == 1                   # always written, for late joiners


def test_a_round_delivers_only_what_was_queued_and_the_executor_gets_its_turns(bus_nodes,
                                                                               monkeypatch):
    """A chain that never ends (lockstep) still yields to timers and DDS every slice."""
    bus, (a, b) = bus_nodes
    pub_ab = conv.publisher(a, 'path_error')
    pub_ba = conv.publisher(b, 'controller_state')
    conv.subscription(b, 'path_error', lambda msg: pub_ba.publish(msg))
    conv.subscription(a, 'controller_state', lambda msg: pub_ab.publish(msg))
    bus.finalize([a, b])
    pub_ab.publish(_array(1.0))
    bus.deliver_queued()
    assert bus.delivered == 1 and len(bus.queue) == 1   # the answer waits for the next round

    class Executor:
        turns = 0

        def spin_once(self, timeout_sec: float) -> None:
            assert timeout_sec == 0.0                   # never waits while messages queue
            Executor.turns += 1

    executor = Executor()
    now = [100.0]
    monkeypatch.setattr(intra.time, 'monotonic', lambda: now[0])
    for _ in range(1000):                               # 1 s of rounds, 1 ms each
        bus.spin_once(executor, 1.0)
        now[0] += 0.001
    assert bus.queue and bus.delivered == 1001          # still going, one message a round
    assert Executor.turns == pytest.approx(1.0 / intra.EXECUTOR_SLICE, abs=2)


def test_clock_reaches_the_nodes_time_sources_in_process(bus_nodes):
    """/clock from a container node sets the other nodes' simulated time without DDS."""
    bus, (a, b) = bus_nodes
    assert isinstance(b._time_source, TimeSource)       # the rclpy internals the bus uses
    b.set_parameters([rclpy.parameter.Parameter('use_sim_time', value=True)])
    assert b._time_source._clock_sub is not None
    clock = conv.publisher(a, 'clock')
    bus.finalize([a, b])
    assert b._time_source._clock_sub is None            # replaced by local delivery
    clock.publish(conv.clock_message(1_500_000_000))
    bus.drain()
    assert b.get_clock().now().nanoseconds == 1_500_000_000


def test_a_publisher_outside_the_container_of_a_local_topic_is_reported(bus_nodes):
    """Another process publishing a topic the container serves in-process: one ERROR."""
    bus, (a, b) = bus_nodes
    conv.publisher(a, 'path_error')
    conv.subscription(b, 'path_error', lambda msg: None)
    bus.finalize([a, b])
    assert bus.outside_publishers(a) == {}
    intra.install(None)
    outsider = Node('outsider', namespace='/auv', context=a.context)
    try:
        conv.publisher(outsider, 'path_error')          # a plain rclpy publisher
        assert bus.outside_publishers(a) == {'/auv/path_error': 1}
        logged = []
        a.get_logger().error = logged.append            # the line, not the handler
        bus.check_outside_publishers(a)
        bus.check_outside_publishers(a)                 # once per topic
        assert len(logged) == 1 and '/auv/path_error has 1 publisher(s) outside' in logged[0]
    finally:
        outsider.destroy_node()


# --- the composed graph -----------------------------------------------------------------------

def _composed(tmp_path: Path, *arguments: str) -> DemoLaunch:
    """Start the demo launch with composed:=true: the recorder and one component_container."""
    return DemoLaunch(tmp_path, 'composed:=true', *arguments, nodes=2)


def test_the_composed_graph_equals_the_in_process_run_and_records_every_node(tmp_path):
    """10 s in one container: bag complete, <= 1e-6 m from the batch run, timers ran."""
    demo = _composed(tmp_path, 'duration:=10.0')
    try:
        code = demo.process.wait(120.0)
    finally:
        demo.close()
    output = demo.output()
    assert code == 0, output
    assert re.search(r'\[launch\] auv/component_container exited normally', output), output
    for node in COMPUTE_NODES[1:]:     # each node's exit line, from the one process
        assert '[auv/component_container] [INFO]' in output and f'[{node}.exit]' in output
    bag = read_run_bag(demo.bag)
    config = resolve_config(overrides=['sim.duration=10.0'])
    reference = run(Scenario.from_config(config), 'nacfb').log
    assert bag.log.n == reference.n == 1001
    assert np.max(np.abs(bag.log.state[:, :3] - reference.state[:, :3])) <= 1e-6
    assert bag.metadata['status'] == 'finished'
    in_process = re.search(r'in-process: (\d+) deliveries', output)
    assert in_process and int(in_process.group(1)) >= 10 * 1001, output


def test_sigkill_of_the_container_stops_the_graph_and_the_launcher_exits_1(tmp_path):
    """One process for four nodes: its death is the graph's, reported as a node death."""
    demo = _composed(tmp_path)
    try:
        children = demo.wait_connected()   # the recorder and the container
        box = [pid for pid in children
               if b'component_container' in Path(f'/proc/{pid}/cmdline').read_bytes()]
        assert len(box) == 1
        os.kill(box[0], signal.SIGKILL)
        code = demo.process.wait(60.0)
    finally:
        demo.close()
    output = demo.output()
    assert code == 1, output
    assert "node 'auv/component_container' died (killed by SIGKILL)" in output, output
    assert not [pid for pid in children if is_alive(pid)], output


def test_sigint_to_the_composed_graph_stops_early_with_a_readable_bag(tmp_path):
    """Ctrl-C: the plant in the container logs where it stopped; exit 130; bag interrupted."""
    demo = _composed(tmp_path)
    try:
        children = demo.wait_connected()
        time.sleep(2.0)
        demo.process.send_signal(signal.SIGINT)
        code = demo.process.wait(60.0)
    finally:
        demo.close()
    output = demo.output()
    assert code == 130, output
    assert 'stopped early at t = ' in output, output
    assert not [pid for pid in children if is_alive(pid)], output
    bag = read_run_bag(demo.bag)
    assert bag.log.n > 100 and bag.metadata['status'] == 'interrupted'


@pytest.mark.parametrize('arrangement', ['composed', 'separate'])
def test_graph_demo_reports_its_arrangement_and_speed_and_equals_the_batch_run(tmp_path,
                                                                             arrangement):
    """auv-nacfb demo --arrangement A --duration 5: metrics.json says how fast, and agrees."""
    import io
    import json

    from auv_nacfb.experiment import graph_demo
    stream = io.StringIO()
    with own_domain() as domain, pytest.MonkeyPatch.context() as env:
        env.setenv('ROS_DOMAIN_ID', str(domain))       # the launcher's and its nodes'
        env.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        summary = graph_demo(tmp_path / 'run', figures=False, stream=stream,
                             arrangement=arrangement, duration=5.0)
    started = re.findall(r'\[launch\] starting (\S+):', stream.getvalue())
    assert started == (['auv/bag_recorder', 'auv/component_container']
                       if arrangement == 'composed' else
                       ['auv/bag_recorder', 'auv/disturbance_generator', 'auv/path_guidance',
                        'auv/nacfb_controller', 'auv/plant_sim'])
    metrics = json.loads((tmp_path / 'run' / 'metrics.json').read_text())
    graph = metrics['graph']
    assert graph['arrangement'] == arrangement and graph['steps'] == 501
    assert graph['steps_per_s'] == pytest.approx(501 / graph['wall_s'])
    assert graph['real_time_factor'] == pytest.approx(graph['steps_per_s'] * 0.01)
    assert summary.status == 'ok'
    assert metrics['equivalence']['max_position_difference_m'] <= 1e-6
    assert metrics['equivalence']['rows_compared'] == 501


FAILING_NODE = """
import sys
from auv_nacfb.ros import container
from auv_nacfb.ros.controller_node import ControllerNode
original = ControllerNode.step
calls = [0]

def step(self, *args, **kwargs):
    calls[0] += 1
    if calls[0] == 100:
        raise ZeroDivisionError('injected in the controller at its 100th step')
    return original(self, *args, **kwargs)

ControllerNode.step = step
sys.exit(container.main(sys.argv[1:]))
"""


def test_a_node_that_raises_stops_the_container_and_the_plant_ends_the_run(tmp_path):
    """Fault injection: the controller raises at step 100 -> one ERROR naming it, exit 1."""
    config = REPO / 'config'
    files = [a for name in ('vehicle', 'controllers', 'paper_spiral', 'safety',
                            'sim_time_nodes')
             for a in ('--params-file', str(config / f'{name}.yaml'))]
    script = tmp_path / 'failing.py'
    script.write_text(FAILING_NODE)
    with own_domain() as domain:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1')
        process = subprocess.Popen(
            [sys.executable, str(script), *COMPUTE_NODES, '--ros-args', '-r', '__ns:=/auv',
             *files, '-p', 'sim.duration:=5.0', '-p', 'sim.wait_for_odom_subscribers:=3'],
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=REPO)
        try:
            output = process.communicate(timeout=60)[0].decode()
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
    assert process.returncode == 1, output
    assert re.search(r'ERROR.*/auv/nacfb_controller on_\w+ \(\w+\) raised ZeroDivisionError: '
                     'injected in the controller at its 100th step; stopping every node',
                     output), output
    assert 'Traceback' in output                      # where, for the engineer
    assert re.search(r'plant_sim\]: stopped: \d+ steps \(t = 0\.9[0-9]', output), output
