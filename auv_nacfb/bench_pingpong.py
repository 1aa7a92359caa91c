"""Bare-rclpy ping-pong: the floor of ``python -m auv_nacfb.bench_realtime``.

Run as a script (``python auv_nacfb/bench_pingpong.py ping|echo ...``) so that no auv_nacfb
code is imported: only rclpy, the message packages and numpy. ``echo`` answers every
``nav_msgs/Odometry`` on ``/bench/ping`` with a ``geometry_msgs/WrenchStamped`` of the same
stamp on ``/bench/pong``; ``ping`` publishes one odometry every ``--dt`` seconds on a
steady-clock timer, as plant_sim does in realtime, and records the same samples as
``auv_nacfb.ros.latency`` (publication time per stamp, receipt time per stamp, ticks) into
``--out``. Both use the QoS given on the command line (the bench passes the contract's).
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.task import Future

NS_PER_S = 1_000_000_000


def _qos(reliability: str, depth: int) -> QoSProfile:
    return QoSProfile(reliability=(ReliabilityPolicy.RELIABLE if reliability == 'reliable'
                                   else ReliabilityPolicy.BEST_EFFORT),
                      durability=DurabilityPolicy.VOLATILE,
                      history=HistoryPolicy.KEEP_LAST, depth=depth)


class Echo(Node):
    """Answer each odometry with a wrench of the same stamp."""

    def __init__(self, qos: QoSProfile) -> None:
        super().__init__('bench_echo')
        self.pub = self.create_publisher(WrenchStamped, '/bench/pong', qos)
        self.create_subscription(Odometry, '/bench/ping', self.on_ping, qos)

    def on_ping(self, msg: Odometry) -> None:
        """Publish the answer."""
        answer = WrenchStamped()
        answer.header.stamp = msg.header.stamp
        answer.header.frame_id = 'base_link_frd'
        answer.wrench.force.x = msg.twist.twist.linear.x
        self.pub.publish(answer)


class Ping(Node):
    """Publish an odometry every dt on a steady timer and record the round trips."""

    def __init__(self, qos: QoSProfile, dt: float, steps: int) -> None:
        super().__init__('bench_ping')
        self.dt_ns = round(dt * NS_PER_S)
        self.steps = steps
        self.pub = self.create_publisher(Odometry, '/bench/ping', qos)
        self.sub = self.create_subscription(WrenchStamped, '/bench/pong', self.on_pong, qos)
        self.published = np.zeros((steps + 1, 2), dtype=np.int64)
        self.received = np.zeros((steps + 1, 2), dtype=np.int64)
        self.ticks = np.zeros((steps, 2), dtype=np.int64)
        self.n_pub = self.n_recv = self.n_tick = 0
        self.last_sent = -1
        self.last_answered = -2
        self.finished = Future()
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.timer = None
        self.poll = self.create_timer(0.02, self.on_poll, clock=self.steady)

    def on_poll(self) -> None:
        """Start once both directions are matched."""
        if self.pub.get_subscription_count() < 1 or self.sub.get_publisher_count() < 1:
            return
        self.poll.cancel()
        self.send()
        self.timer = self.create_timer(self.dt_ns / NS_PER_S, self.on_tick, clock=self.steady)

    def send(self) -> None:
        """Publish the next odometry, stamped with the wall clock like plant_sim."""
        msg = Odometry()
        ns = time.time_ns()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, NS_PER_S)
        msg.header.frame_id = 'world_ned'
        msg.child_frame_id = 'base_link_frd'
        self.last_sent = ns
        self.published[self.n_pub] = (ns, time.monotonic_ns())
        self.n_pub += 1
        self.pub.publish(msg)

    def on_pong(self, msg: WrenchStamped) -> None:
        """Record the receipt of an answer."""
        now = time.monotonic_ns()
        ns = msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec
        if self.n_recv < len(self.received):
            self.received[self.n_recv] = (ns, now)
            self.n_recv += 1
        self.last_answered = ns

    def on_tick(self) -> None:
        """One step: note whether the last answer came in time, publish the next ping."""
        self.ticks[self.n_tick] = (int(self.last_answered == self.last_sent),
                                   time.monotonic_ns())
        self.n_tick += 1
        if self.n_tick == self.steps:
            self.timer.cancel()
            self.finished.set_result(0)
            return
        self.send()

    def save(self, path: str) -> None:
        """Write the samples (the format of auv_nacfb.ros.latency)."""
        with open(path, 'wb') as sink:
            np.savez(sink, published=self.published[:self.n_pub],
                     received=self.received[:self.n_recv], ticks=self.ticks[:self.n_tick],
                     step_ns=np.int64(self.dt_ns))


def make_executor(kind: str):
    """Return the executor named ``kind`` (``single`` or ``events``)."""
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def main(argv: list[str] | None = None) -> int:
    """Run the ``ping`` or the ``echo`` side."""
    parser = argparse.ArgumentParser(prog='bench_pingpong.py')
    parser.add_argument('role', choices=('ping', 'echo'))
    parser.add_argument('--dt', type=float, default=0.01)
    parser.add_argument('--steps', type=int, default=1000)
    parser.add_argument('--out', default='pingpong.npz')
    parser.add_argument('--reliability', default='reliable')
    parser.add_argument('--depth', type=int, default=100)
    parser.add_argument('--executor', choices=('single', 'events'), default='single')
    args = parser.parse_args(argv)
    rclpy.init()
    qos = _qos(args.reliability, args.depth)
    node = Ping(qos, args.dt, args.steps) if args.role == 'ping' else Echo(qos)
    executor = make_executor(args.executor)
    executor.add_node(node)
    try:
        # in slices: rclpy 9.1.2's EventsExecutor runs nothing in an untimed spin
        done = node.finished if args.role == 'ping' else Future()
        while not done.done() and rclpy.ok():
            executor.spin_until_future_complete(done, timeout_sec=1.0)
        if args.role == 'ping':
            node.save(args.out)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
