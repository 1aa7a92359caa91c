"""Helpers for the ROS 2 node tests over real DDS (imported by test_ros_nodes.py; no tests).

Isolation: each :class:`RosHarness` gets its own ``ROS_DOMAIN_ID`` (1..101, from the pid and
a counter, claimed with an flock in /tmp/auv_nacfb_ros_domains so that concurrent runs of
this harness never share one) and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, for the node
processes it starts and for its own probe node. :meth:`RosHarness.close` always stops the
processes (SIGINT, 5 s grace, then SIGKILL, by PID only) and removes the ``/dev/shm`` Fast
DDS files that appeared during the test and that no live process still maps or holds open.
Started processes also get SIGKILL from the kernel if the test process dies first.
"""

from __future__ import annotations

import atexit
import ctypes
import fcntl
import gc
import itertools
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor

from auv_nacfb.ros import conversions as conv

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
CONFIG_FILES = tuple(REPO / 'config' / name
                     for name in ('vehicle.yaml', 'controllers.yaml', 'paper_spiral.yaml'))
GRACE_S = 5.0
PROBE_DEPTH = 100_000    # history of the probe's subscriptions (see collect)
SHM_PATTERNS = ('fastdds_*', 'sem.fastdds_*')
DOMAIN_LOCKS = Path('/tmp/auv_nacfb_ros_domains')
_PR_SET_PDEATHSIG = 1
_domains = itertools.count()
_session_shm: set[Path] | None = None      # Fast DDS files before the first harness


def next_domain_id() -> int:
    """Return a ROS domain id in 1..101 (never 0), new for each call in a process."""
    return (os.getpid() * 7 + next(_domains) * 13) % 101 + 1


def claim_domain() -> tuple[int, Any]:
    """Return a domain id no other harness holds, and its lock (close it to release)."""
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for _ in range(101):
        domain_id = next_domain_id()
        lock = (DOMAIN_LOCKS / f'{domain_id}.lock').open('w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return domain_id, lock
    raise RuntimeError(f'every ROS domain 1..101 is held by another test ({DOMAIN_LOCKS})')


def overrides_of(ros_params: Iterable[str]) -> list[str]:
    """``-p`` arguments ``'a.b:=1.0'`` as ``resolve_config`` overrides ``'a.b=1.0'``."""
    return [p.replace(':=', '=', 1) for p in ros_params]


def _die_with_parent() -> None:   # runs in the child between fork and exec
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


@dataclass
class NodeProcess:
    """One node executable started by the harness; stdout and stderr go to ``log``."""

    executable: str
    popen: subprocess.Popen
    log: Path
    started: float = field(default_factory=time.monotonic)

    def output(self) -> str:
        """Everything the process printed so far."""
        return self.log.read_text(encoding='utf-8', errors='replace')

    def wait(self, timeout: float) -> int:
        """Wait for the exit code (raises subprocess.TimeoutExpired)."""
        return self.popen.wait(timeout)

    def stop(self) -> int:
        """SIGINT, up to GRACE_S, then SIGKILL; by PID only. Returns the exit code."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)
            try:
                return self.popen.wait(GRACE_S)
            except subprocess.TimeoutExpired:
                self.popen.kill()
        return self.popen.wait(GRACE_S)


def shm_files() -> set[Path]:
    """Return the Fast DDS shared-memory files and semaphores in /dev/shm."""
    shm = Path('/dev/shm')
    return {path for pattern in SHM_PATTERNS for path in shm.glob(pattern)}


def shm_in_use(but_self: bool = False) -> set[str]:
    """Paths under /dev/shm mapped or open in any process we can inspect (or any other)."""
    used: set[str] = set()
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit() or (but_self and int(proc.name) == os.getpid()):
            continue
        try:
            for line in (proc / 'maps').read_text().splitlines():
                if '/dev/shm/' in line:
                    used.add(line[line.index('/dev/shm/'):].split(' (deleted)')[0])
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith('/dev/shm/'):
                    used.add(target)
        except OSError:
            continue
    return used


class Received(list):
    """Messages of one probe subscription, in arrival order; ``subscription`` is it."""

    subscription: Any = None


def unique_by_stamp(messages: Sequence[Any], stamp: Callable[[Any], int],
                    same: Callable[[Any, Any], bool]) -> dict[int, Any]:
    """Messages keyed by stamp, sorted; a repeated stamp must repeat the same message.

    The plant re-publishes a step that waits for a lost input, and every node answers a
    repeated stamp with its cached answer: repeats are legal, different contents are not.
    """
    first: dict[int, Any] = {}
    for message in messages:
        ns = stamp(message)
        if ns in first:
            assert same(first[ns], message), f'two different messages stamped {ns} ns'
        else:
            first[ns] = message
    return dict(sorted(first.items()))


class RosHarness:
    """Node processes plus a probe node of the test, in one private ROS domain."""

    def __init__(self, tmp_path: Path, setenv: Callable[[str, str], None]) -> None:
        self.tmp_path = tmp_path
        self.domain_id, self.domain_lock = claim_domain()
        self.shm_before = shm_files()
        _remember_session_shm(self.shm_before)
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id),
                        ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                        RCUTILS_COLORIZED_OUTPUT='0', RCUTILS_LOGGING_BUFFERED_STREAM='0')
        for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):
            setenv(name, self.env[name])
        self.processes: list[NodeProcess] = []
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node('test_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    # --- processes ----------------------------------------------------------------------------

    def start(self, executable: str, ros_params: Sequence[str] = (),
              config: bool = True, params_files: Sequence[str | Path] = ()) -> NodeProcess:
        """Start ``.venv/bin/<executable> --ros-args --params-file ... -p ...``.

        ``params_files`` come after the default files (``config``), before the ``-p``.
        """
        command = [str(BIN / executable), '--ros-args']
        for path in (*(CONFIG_FILES if config else ()), *params_files):
            command += ['--params-file', str(path)]
        for param in ros_params:
            command += ['-p', param]
        log = self.tmp_path / f'{executable}-{len(self.processes)}.log'
        with log.open('wb') as sink:
            popen = subprocess.Popen(command, stdout=sink, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=self.env, cwd=REPO,
                                     preexec_fn=_die_with_parent)
        process = NodeProcess(executable, popen, log)
        self.processes.append(process)
        return process

    def stop_all(self) -> None:
        """Stop every process still running (SIGINT, grace, SIGKILL)."""
        for process in self.processes:
            process.stop()

    # --- probe node ---------------------------------------------------------------------------

    def spin_until(self, condition: Callable[[], bool], timeout: float, what: str) -> float:
        """Spin the probe node until ``condition()``; return the time it took, in s."""
        start = time.monotonic()
        while not condition():
            if time.monotonic() - start > timeout:
                raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
            self.executor.spin_once(timeout_sec=0.01)
        return time.monotonic() - start

    def publish_until(self, sends: Sequence[tuple[Any, Any]], condition: Callable[[], bool],
                      what: str, timeout: float = 10.0, period: float = 1.0) -> None:
        """Publish the (publisher, message) pairs every ``period`` s until ``condition()``.

        A node answers a repeated stamp with its cached answer, so re-sending is safe; it
        covers an answer lost because the node's writer had not yet matched the probe's
        reader (matching is not symmetric in time).
        """
        start = time.monotonic()
        while True:
            for publisher, message in sends:
                publisher.publish(message)
            try:
                self.spin_until(condition, period, what)
                return
            except AssertionError:
                if time.monotonic() - start > timeout:
                    raise AssertionError(
                        f'timed out after {timeout:g} s waiting for {what}') from None

    def spin_for(self, seconds: float) -> None:
        """Spin the probe node for a fixed time (to show that nothing arrives)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def collect(self, key: str, depth: int = PROBE_DEPTH) -> list[Any]:
        """Subscribe to contract topic ``key``; messages are appended to the returned list.

        The contract's QoS with a deep history: the probe is not paced by the lockstep, and
        with the contract's depth 10 a test process starved for 20 ms by a busy machine
        (lockstep runs at ~500 steps/s) would lose messages in its reader history.
        """
        received = Received()
        spec = conv.topic(key)
        qos = conv.qos_profile(dict(spec.qos, depth=max(depth, spec.qos['depth'])))
        received.subscription = self.node.create_subscription(
            conv.message_class(spec.type), spec.name, received.append, qos)
        return received

    def publisher(self, key: str):
        """Create a publisher of contract topic ``key`` on the probe node."""
        return conv.publisher(self.node, key)

    def wait_matched(self, endpoint: Any, count: int = 1, timeout: float = 20.0) -> None:
        """Wait until a publisher (or subscription) of the probe is matched ``count`` times."""
        if isinstance(endpoint, Received):
            endpoint = endpoint.subscription
        counter = getattr(endpoint, 'get_subscription_count', None) or endpoint.get_publisher_count
        self.spin_until(lambda: counter() >= count, timeout,
                        f'{count} match(es) on {endpoint.topic_name}')

    def wait_exit(self, process: NodeProcess, timeout: float) -> int:
        """Spin the probe node until ``process`` exits; return its exit code."""
        self.spin_until(lambda: process.popen.poll() is not None, timeout,
                        f'{process.executable} to exit; its output:\n{process.output()}')
        return process.popen.returncode

    def endpoints(self, node_name: str) -> tuple[dict[str, list[str]], dict[str, list[str]]]:
        """(subscriptions, publications) of a node: topic -> types, ROS infrastructure aside."""
        hidden = ('/parameter_events', '/rosout')
        graph = self.node
        try:
            subs = graph.get_subscriber_names_and_types_by_node(node_name, '/')
            pubs = graph.get_publisher_names_and_types_by_node(node_name, '/')
        except Exception:  # noqa: BLE001 - the node is not discovered yet
            return {}, {}
        return ({name: types for name, types in subs if name not in hidden},
                {name: types for name, types in pubs if name not in hidden})

    # --- teardown -----------------------------------------------------------------------------

    def close(self) -> None:
        """Stop the processes, shut the probe down, remove the orphaned /dev/shm files."""
        try:
            self.stop_all()
        finally:
            self.executor.shutdown()
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)
            self.context.destroy()      # releases the probe's DDS participant and its segments
            gc.collect()
            self.clean_shm()
            self.domain_lock.close()

    def clean_shm(self) -> list[Path]:
        """Remove Fast DDS files created during the test that no live process uses."""
        return remove_orphaned_shm(self.shm_before)


def _remember_session_shm(existing: set[Path]) -> None:
    global _session_shm
    if _session_shm is None:
        _session_shm = set(existing)
        atexit.register(_remove_session_shm)


def _remove_session_shm() -> None:
    """At exit: the files this process itself kept mapped (Fast DDS keeps some per process)."""
    if _session_shm is not None:
        remove_orphaned_shm(_session_shm, but_self=True)


def remove_orphaned_shm(existing_before: set[Path], but_self: bool = False) -> list[Path]:
    """Remove the Fast DDS files not in ``existing_before`` that no live process uses.

    ``but_self``: ignore this process's own mappings (only at exit, when it is done).
    """
    used = shm_in_use(but_self)
    removed = []
    for path in sorted(shm_files() - existing_before):
        if str(path) not in used:
            try:
                path.unlink()
                removed.append(path)
            except OSError:
                pass
    return removed
