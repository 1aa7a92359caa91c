"""plant_sim: the 5-DOF AUV (eqs 3, 4, 48) as a ROS 2 node, in lockstep or real time.

Lockstep (``sim.mode: lockstep``, default; docs/ros_graph.md): the plant owns time. Step k
publishes ``/clock = t_k`` and ``/auv/odom`` stamped ``t_k = k * round(dt * 1e9)`` ns, then
waits for ``/auv/wrench_cmd`` and ``/auv/disturbance`` stamped ``t_k`` (the disturbance only
if ``disturbance.enabled``), saturates the command, publishes ``/auv/wrench_applied`` and
integrates RK4 to ``t_k+1``: the steps of ``core.closed_loop.run`` with the same functions.
Steps are driven by the message callbacks. A steady-clock watchdog re-publishes the
step's odometry (same stamp, same state) every :func:`resend_after` seconds while an input
is missing (a message lost, e.g. while two other nodes were still matching; every node
answers a repeated stamp with its cached answer, so nothing is computed twice), and after
``sim.step_timeout`` it steps with the last inputs held (zero before the first).

Realtime (``sim.mode: realtime``): a steady-clock timer steps every dt with the latest
command and disturbance; a deadline miss is counted when the command is not stamped for
the previous state. Stamps are the node clock; no /clock.

Both modes wait before step 0 until the graph is connected (``sim.startup_timeout``) so
that no message of the run is lost, and exit when ``sim.duration`` is reached: 0 at the end,
3 when the pitch guard (``sim.max_abs_pitch``) or a non-finite state stops the run, 4 when
the graph did not connect in time.
"""

from __future__ import annotations

import time

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.task import Future

from auv_nacfb.core.closed_loop import stop_reason
from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.core.vehicle import derivatives, saturate
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import latency, params

#: Progress lines the plant logs over a run (one every tenth of the scenario).
PROGRESS_LINES = 10

#: Node-only parameters the plant reads (defaults in ros/params.py when the files omit them).
NODE_PARAMETERS = ('sim.mode', 'sim.step_timeout', 'sim.startup_timeout',
                   'sim.wait_for_odom_subscribers')
STARTUP_POLL = 0.02     # s (wall), how often the graph is checked before step 0
WATCHDOG_PERIOD = 0.05  # s (wall), upper bound of the timeout check period
RESEND_AFTER = 0.5      # s (wall), upper bound of the odometry re-publication interval
ACK_TIMEOUT = 2.0       # s (wall), how long the last messages may take to be acknowledged


def validate(config: dict) -> tuple[Scenario, params.NodeSettings]:
    """Return the scenario and node settings of ``config`` (or raise ConfigError)."""
    return Scenario.from_config(config), params.NodeSettings.from_config(config)


class PlantSim(Node):
    """Simulator node: integrates the vehicle model step by step from topic inputs."""

    NODE_NAME = 'plant_sim'

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, **params.NODE_OPTIONS)
        self.scenario, self.settings = params.configure(self, validate, NODE_PARAMETERS)
        params.guard_runtime_changes(self, validate)
        sim = self.scenario.sim
        self.finished: Future = Future()
        self.lockstep = self.settings.mode == 'lockstep'
        self.disturbed = self.scenario.disturbance.enabled
        self.step_ns = round(sim.dt * conv.NS_PER_S)
        self.state = np.array(sim.initial_state, dtype=float)
        self.k = 0
        self.state_ns = 0
        self.running = False
        self.tau: list[float] | None = None        # inputs received for step k
        self.d: list[float] | None = None
        self.hold_tau = [0.0, 0.0, 0.0]            # last inputs applied (timeouts, realtime)
        self.hold_d = [0.0] * 5
        self.latest_tau_ns: int | None = None
        self.counters = {'timeouts': 0, 'resends': 0, 'stale_wrench_cmd': 0,
                         'stale_disturbance': 0, 'deadline_misses': 0}
        self.clock_pub = conv.publisher(self, 'clock') if self.lockstep else None
        self.odom_pub = conv.publisher(self, 'odom')
        self.applied_pub = conv.publisher(self, 'wrench_applied')
        self.cmd_sub = conv.subscription(self, 'wrench_cmd', self.on_wrench_cmd)
        self.dist_sub = conv.subscription(self, 'disturbance', self.on_disturbance)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.created = time.monotonic()
        self.run_started = 0.0
        self.step_started = 0.0
        self.last_sent = 0.0
        self.resend_after = min(RESEND_AFTER, self.settings.step_timeout / 2.0)
        self.step_timer = None
        self.latency = latency.recorder_from_environment()   # bench_realtime samples
        self.startup_timer = self.create_timer(STARTUP_POLL, self.on_startup_poll,
                                               clock=self.steady)

    # --- start-up -----------------------------------------------------------------------------

    def missing_peers(self) -> list[str]:
        """List what the graph still lacks before step 0 can be published (empty: ready)."""
        need = self.settings.wait_for_odom_subscribers or 2 + int(self.disturbed)
        missing = []
        have = self.odom_pub.get_subscription_count()
        if have < need:
            missing.append(f'{have}/{need} subscriptions to {conv.topic("odom").name}')
        if self.cmd_sub.get_publisher_count() < 1:
            missing.append(f'a publisher of {conv.topic("wrench_cmd").name}')
        if self.disturbed and self.dist_sub.get_publisher_count() < 1:
            missing.append(f'a publisher of {conv.topic("disturbance").name}')
        path_error = conv.topic('path_error').name
        if self.count_publishers(path_error) < 1 or self.count_subscribers(path_error) < 1:
            missing.append(f'a publisher and a subscriber of {path_error}')
        return missing

    def on_startup_poll(self) -> None:
        """Start the run once the graph is connected, or give up after sim.startup_timeout."""
        missing = self.missing_peers()
        waited = time.monotonic() - self.created
        if missing and waited < self.settings.startup_timeout:
            return
        self.startup_timer.cancel()
        if missing:
            self.get_logger().error(
                f'graph not connected after sim.startup_timeout = '
                f'{self.settings.startup_timeout:g} s: missing {"; ".join(missing)}')
            self.finish(params.EXIT_STARTUP_TIMEOUT, 'not started')
            return
        sim = self.scenario.sim
        self.get_logger().info(
            f'{self.settings.mode}: dt = {sim.dt:g} s, {sim.n_steps} steps '
            f'(sim.duration = {sim.duration:g} s); graph connected after {waited:.2f} s')
        self.running = True
        self.run_started = time.monotonic()
        if self.lockstep:
            period = min(WATCHDOG_PERIOD, self.settings.step_timeout / 4.0)
            self.step_timer = self.create_timer(period, self.on_watchdog, clock=self.steady)
            self.publish_state(0)
        else:
            self.publish_state(self.get_clock().now().nanoseconds)
            self.step_timer = self.create_timer(sim.dt, self.on_realtime_tick,
                                                clock=self.steady)

    # --- inputs -------------------------------------------------------------------------------

    def on_wrench_cmd(self, msg) -> None:
        """Store the command for the current step (lockstep: only if stamped t_k)."""
        ns = conv.ns_from_stamp(msg.header.stamp)
        self.latency.received(ns)
        if not self.running or (self.lockstep and ns != self.state_ns):
            self.counters['stale_wrench_cmd'] += 1
            return
        self.tau = conv.tau_from_wrench(msg)
        self.latest_tau_ns = ns
        if self.lockstep:
            self.try_step()

    def on_disturbance(self, msg) -> None:
        """Store the disturbance for the current step (ignored when disabled)."""
        if not self.disturbed:
            return
        ns = conv.ns_from_stamp(msg.header.stamp)
        if not self.running or (self.lockstep and ns != self.state_ns):
            self.counters['stale_disturbance'] += 1
            return
        self.d = conv.disturbance_from_wrench(msg)
        if self.lockstep:
            self.try_step()

    def try_step(self) -> None:
        """Lockstep: advance once the step's command (and disturbance) have arrived."""
        if self.tau is not None and (self.d is not None or not self.disturbed):
            self.advance(self.tau, self.d if self.disturbed else [0.0] * 5)

    def on_watchdog(self) -> None:
        """Lockstep: re-publish the odometry of a step that waits; after the timeout, hold."""
        if not self.running:
            return
        now = time.monotonic()
        if now - self.step_started < self.settings.step_timeout:
            if now - self.last_sent >= self.resend_after:
                self.counters['resends'] += 1
                self.send_state()
            return
        self.counters['timeouts'] += 1
        missing = [name for name, value in (('wrench_cmd', self.tau), ('disturbance', self.d))
                   if value is None and (name == 'wrench_cmd' or self.disturbed)]
        self.get_logger().warning(
            f'step {self.k} (t = {self.k * self.scenario.sim.dt:.3f} s): no '
            f'{" and ".join(missing)} within sim.step_timeout = '
            f'{self.settings.step_timeout:g} s (timeout {self.counters["timeouts"]}); '
            'holding the last inputs')
        tau = self.tau if self.tau is not None else self.hold_tau
        d = (self.d if self.d is not None else self.hold_d) if self.disturbed else [0.0] * 5
        self.advance(tau, d)

    def on_realtime_tick(self) -> None:
        """Realtime: one step with the latest inputs, whatever their stamps."""
        if not self.running:
            return
        self.latency.tick(self.latest_tau_ns == self.state_ns)
        if self.latest_tau_ns != self.state_ns:
            self.counters['deadline_misses'] += 1
        tau = self.tau if self.tau is not None else self.hold_tau
        d = (self.d if self.d is not None else self.hold_d) if self.disturbed else [0.0] * 5
        self.advance(tau, d)

    # --- the step -----------------------------------------------------------------------------

    def publish_state(self, ns: int) -> None:
        """Publish /clock (lockstep) and the odometry of the current state stamped ``ns``."""
        self.state_ns = ns
        self.tau = None
        self.d = None
        self.step_started = time.monotonic()
        self.send_state()

    def send_state(self) -> None:
        """Publish /clock (lockstep) and /auv/odom of the current step (again on a resend)."""
        if self.clock_pub is not None:
            self.clock_pub.publish(conv.clock_message(self.state_ns))
        msg = conv.odometry_from_state(self.state, self.state_ns)
        self.latency.published(self.state_ns)
        self.odom_pub.publish(msg)
        self.last_sent = time.monotonic()

    def advance(self, tau: list[float], d: list[float]) -> None:
        """Saturate, publish the applied wrench, integrate to t_k+1 (closed_loop.run's step)."""
        sim = self.scenario.sim
        vehicle = self.scenario.vehicle
        applied = saturate(np.array(tau, dtype=float), vehicle)
        self.applied_pub.publish(conv.wrench_from_tau(applied, self.state_ns, 'wrench_applied'))
        self.hold_tau, self.hold_d = list(tau), list(d)
        if self.k == sim.n_steps - 1:
            self.finish(params.EXIT_OK, 'finished')
            return
        t = self.k * sim.dt
        x = rk4_step(derivatives, t, self.state, sim.dt, applied, np.array(d, dtype=float),
                     vehicle)
        xl = x.tolist()
        self.k += 1
        self.state = x
        if self.k % max(1, sim.n_steps // PROGRESS_LINES) == 0:   # a progress line, 10 a run
            wall = time.monotonic() - self.run_started
            self.get_logger().info(f't = {self.k * sim.dt:.1f} of {sim.duration:g} s '
                                   f'({self.k / max(wall, 1e-9):.0f} steps/s)')
        status = stop_reason(xl, t + sim.dt, sim.max_abs_pitch)
        if status is not None:
            self.get_logger().error(status)
            self.finish(params.EXIT_PITCH_GUARD, 'stopped')
            return
        self.publish_state(self.k * self.step_ns if self.lockstep
                           else self.get_clock().now().nanoseconds)

    def finish(self, code: int, how: str) -> None:
        """Stop stepping, log the counters, let the last messages be acknowledged, exit."""
        self.running = False
        for timer in (self.step_timer, self.startup_timer):
            if timer is not None:
                timer.cancel()
        steps = self.k + 1 if how == 'finished' else self.k
        wall = time.monotonic() - self.run_started if self.run_started else 0.0
        rate = f' ({steps / wall:.0f} steps/s)' if wall > 0 else ''
        counters = ', '.join(f'{name} {value}' for name, value in self.counters.items())
        self.get_logger().info(
            f'{how}: {steps} steps (t = {self.k * self.scenario.sim.dt:.3f} s) in '
            f'{wall:.2f} s wall{rate}; {counters}')
        self.latency.write(self.step_ns)
        for pub in (self.odom_pub, self.applied_pub, self.clock_pub):
            if pub is not None:
                pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT))
        if not self.finished.done():
            self.finished.set_result(code)


def main(args: list[str] | None = None) -> int:
    """Run the plant_sim node; see the module docstring for the exit codes."""
    return params.spin_node(PlantSim, args)


if __name__ == '__main__':
    raise SystemExit(main())
