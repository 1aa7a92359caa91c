"""Fixtures shared by the test modules."""

from pathlib import Path

import pytest

#: Re-runs of a failed DDS test (marker ``ros``). A re-run is a defect to find, not a pass:
#: ``-ra`` lists each as ``RERUN`` in the summary (docs/safety.md, "Fault matrix"). It keeps
#: one DDS delivery hiccup on a loaded 2-core machine from failing the whole suite.
ROS_RERUNS = 1


def pytest_collection_modifyitems(config, items):
    """Mark every ``ros`` test flaky(reruns=ROS_RERUNS) (pytest-rerunfailures)."""
    for item in items:
        if item.get_closest_marker('ros') is not None and \
                item.get_closest_marker('flaky') is None:
            item.add_marker(pytest.mark.flaky(reruns=ROS_RERUNS))


@pytest.fixture
def ros(tmp_path, monkeypatch):
    """Give the test a private ROS domain and a probe node; stop every process after it.

    rclpy is imported only by the tests that ask for this fixture (test/ros_harness.py).
    """
    from ros_harness import RosHarness

    harness = RosHarness(tmp_path, monkeypatch.setenv)
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def demo(tmp_path):
    """Start the demo launch (``ros_harness.DemoLaunch``); kill what is left of it, by PID."""
    from ros_harness import DemoLaunch

    launch = DemoLaunch(tmp_path)
    try:
        yield launch
    finally:
        launch.close()


@pytest.fixture
def no_odom_bag(tmp_path: Path) -> Path:
    """Return a valid rosbag2 directory holding only /auv/run_info."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from auv_nacfb.bag.writer import typestore

    store = typestore()
    path = tmp_path / 'no_odom'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connection = writer.add_connection('/auv/run_info', 'std_msgs/msg/String',
                                           typestore=store)
        message = store.types['std_msgs/msg/String'](data='{}')
        writer.write(connection, 0, store.serialize_cdr(message, 'std_msgs/msg/String'))
    return path


@pytest.fixture
def small_tmpfs(tmp_path: Path):
    """Return ``mount(size, readonly=False) -> Path``: a tmpfs of its own (full disk, EROFS).

    Needs root (as here and in CI); the test is skipped when the mount is refused. Every
    mount is unmounted after the test.
    """
    import os
    import subprocess

    mounted: list[Path] = []

    def mount(size: str, readonly: bool = False) -> Path:
        point = tmp_path / f'mnt{len(mounted)}'
        point.mkdir()
        options = f'size={size}' + (',ro' if readonly else '')
        if os.geteuid() != 0 or subprocess.run(
                ['mount', '-t', 'tmpfs', '-o', options, 'tmpfs', str(point)],
                capture_output=True).returncode != 0:
            pytest.skip('mounting a tmpfs needs root (and CAP_SYS_ADMIN)')
        mounted.append(point)
        return point

    try:
        yield mount
    finally:
        for point in reversed(mounted):
            subprocess.run(['umount', str(point)], capture_output=True)
