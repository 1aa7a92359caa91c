"""DDS exposure: with the shipped Fast DDS profile no node holds a non-loopback socket.

A node's sockets are read from /proc: each ``/proc/<pid>/fd`` entry ``socket:[inode]``
matched against ``/proc/<pid>/net/{udp,udp6,tcp,tcp6}`` (:func:`ros_harness.ip_sockets`).
0.0.0.0, ::, the external interface and a multicast group all count as non-loopback.
"""

from __future__ import annotations

import signal
import time

import pytest
from ros_harness import (
    ip_sockets,
    is_loopback,
    loopback_only_env,
)

from auv_nacfb.launch.fastdds_shm import fastdds_locks_of
from auv_nacfb.launch.supervisor import EXIT_SIGINT

pytestmark = pytest.mark.ros

SETTLE_S = 1.0   # after the participant is up, for the transports to open their sockets


def _exposed(pid: int) -> list[tuple[str, str, int]]:
    return [entry for entry in ip_sockets(pid) if not is_loopback(entry[1])]


def _wait_participant(ros, process, timeout: float = 20.0) -> None:
    """Wait until the node's Fast DDS participant holds its shared-memory locks."""
    ros.spin_until(lambda: process.popen.poll() is not None
                   or bool(fastdds_locks_of(process.popen.pid)), timeout,
                   f'{process.executable} to create its DDS participant')
    assert process.popen.poll() is None, process.output()
    time.sleep(SETTLE_S)


def test_a_node_started_with_the_profile_binds_no_ip_socket_and_without_it_binds_any(ros):
    """path_guidance by hand: the defaults bind 0.0.0.0; the profile binds nothing on IP."""
    default = ros.start('path_guidance')
    profiled = ros.start('path_guidance', env=loopback_only_env())
    _wait_participant(ros, default)
    _wait_participant(ros, profiled)
    without, with_profile = ip_sockets(default.popen.pid), ip_sockets(profiled.popen.pid)
    print(f'sockets without the profile: {without}; with it: {with_profile}')
    # the control: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST alone still listens on 0.0.0.0
    assert any(address == '0.0.0.0' for _, address, _ in without), without
    assert _exposed(profiled.popen.pid) == []
    assert with_profile == []     # no IP socket at all, loopback included


def test_the_demo_launch_connects_its_graph_with_no_node_exposed(demo):
    """The five nodes of the demo launch file find each other over shared memory only."""
    nodes = demo.wait_connected()    # discovery and the first steps worked
    time.sleep(SETTLE_S)
    sockets = {pid: ip_sockets(pid) for pid in sorted(nodes)}
    print(f'IP sockets of the five nodes: {sockets}')
    assert {pid: [s for s in found if not is_loopback(s[1])]
            for pid, found in sockets.items()} == {pid: [] for pid in nodes}
    demo.process.send_signal(signal.SIGINT)
    assert demo.process.wait(60.0) == EXIT_SIGINT, demo.output()
