"""nacfb_controller: the path-following controller (NACFB, SMC or backstepping) as a node.

It pairs ``/auv/odom`` and ``/auv/path_error`` by stamp (the path error carries its time in
``data[0]``; a pair matches within :data:`PAIR_TOLERANCE_NS`, which only matters for
wall-clock stamps, whose seconds are not exact in a double), makes one ``controller.step``
per pair and publishes ``/auv/wrench_cmd`` with the odometry's stamp and
``/auv/controller/state`` (labels ``t`` + ``controller.telemetry_labels`` +
:data:`NODE_TELEMETRY`: the law's unsaturated tau and the mode, an index into
``core.safety.MODES``).

Parameter ``controller_type`` (nacfb | smc | backstepping, default ``""`` = the config's
``controller.type``) chooses the controller. The gains of the active controller,
``controller.<type>.*`` except ``rbf_centres`` (it sizes the networks), may be changed at
runtime: the new controller is built after validation and replaces the old one before the
next step; its state (filters, weights, integrals) carries over.

Safety (docs/safety.md; ``safety.*`` parameters):

* **Boundary.** Each input goes through ``ros.inputs.Input`` (frame ids, finite values, unit
  quaternion, plausibility envelope, stamp order; the future check in realtime only, as
  lockstep stamps count simulated time from 0): a refused message never reaches the
  controller; it is counted by cause and logged (throttled). An odometry with the last
  answered stamp and the same content (the plant re-publishes a step whose inputs went
  missing) is answered with the same two messages again (``repeated``); the same stamp
  with other content is refused (``stamp_duplicate``).
* **Outputs.** ``/auv/wrench_cmd`` is the law clipped to the vehicle's actuator limits
  (``core.safety.bounded_command``) and, after a (re)start, rate-limited; the controllers'
  anti-windup knows both (``Controller.step(..., limits=...)``), so the batch run and the
  node run one law. A non-finite value in the controller's state, tau or telemetry puts
  the node in mode ``fault``: one ERROR line, the safe command (zero wrench) for every
  later step, until the node is restarted.
* **Watchdog** (realtime only; in lockstep the plant owns time and its step timeouts
  handle a lost input): without a valid odometry + path error pair for
  ``safety.input_timeout`` the node enters mode ``safe`` and publishes the safe command,
  stamped with the node clock, every ``sim.dt`` on a steady-clock timer; one WARN on entry,
  one INFO when the inputs return. Before its first pair (mode ``starting``) the node
  publishes nothing: it has not taken control, and a driver applies its own command
  timeout (a restarted controller must not overwrite the applied wrench it takes over).
* **Bumpless (re)start.** The controller integrates over the elapsed time between the stamps it
  answers, rounded to :data:`ELAPSED_GRID_NS` (0.1 ms: the timer jitter of a realtime stamp,
  which would otherwise make every step another length and cost a matrix exponential of the
  command filters each) and capped at ``safety.max_elapsed``; exactly ``sim.dt`` is the
  fixed-period arithmetic. A controller started while ``/auv/wrench_applied`` is being
  published (the plant runs already), or re-entering from ``safe``, starts from the measured
  state and the last applied wrench (``initial_state(..., applied=...)``) and rate-limits its
  command from that wrench (``safety.restart_rate_limit``) until the limit has not bound for
  :data:`REENTRY_SETTLE` (1 s) in a row. Started mid-run in lockstep (a first stamp > 0) it
  waits for a ``wrench_applied`` (the plant's step timeout publishes one) before it answers; in
  realtime it waits up to ``safety.input_timeout`` for one. With no publisher of
  ``/auv/wrench_applied`` in the graph (a driver that does not publish it) it starts at once,
  unlimited, as the batch run does. A fresh lockstep run (t = 0, nothing applied yet) is the
  batch run.
* **Diagnostics** on ``/diagnostics`` (``ros.diagnostics.Reporter``): OK when active, WARN
  when starting or safe, ERROR in fault, at once on a change of mode.

Counters (diagnostics, and the exit log line): ``answered``, ``repeated``, ``stale`` (a
path error older than the last answered stamp), ``unanswered`` (a state superseded before
its partner arrived: in realtime these are deadline misses; in lockstep there are none),
``deferred`` (pairs not answered while waiting for the applied wrench), ``too_old``
(realtime: a pair stamped more than ``safety.command_timeout`` before the node clock, whose
answer no driver would apply: not answered, and not counted as a valid input), ``safe_entries``,
``safe_commands``, ``saturated_steps``, ``rate_limited_steps`` and ``refused_<cause>``.
Stopped by SIGINT before the end of the scenario, the node logs ``stopped early at t =
... s`` (its last answered stamp).
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from auv_nacfb.core.controllers import CONTROLLER_TYPES, Controller
from auv_nacfb.core.controllers.base import first_non_finite
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.safety import CAUSES, MODES, RateLimiter, RefusalLog, bounded_command
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import params
from auv_nacfb.ros.diagnostics import ERROR, OK, WARN, Reporter
from auv_nacfb.ros.inputs import Input

PAIR_TOLERANCE_NS = 1000   # ns: a double holds wall-clock seconds to ~0.24 us
ELAPSED_GRID_NS = 100_000    # ns: the elapsed time of a step, rounded to 0.1 ms
#: s the re-entry rate limit must not bind, in a row, before it leaves the loop.
REENTRY_SETTLE = 1.0
MAX_PENDING = 100          # unpaired messages kept per topic
#: Telemetry the node appends to the controller's: the unsaturated law and the mode index.
NODE_TELEMETRY = ('tau_u_law', 'tau_q_law', 'tau_r_law', 'mode')
SAFE_COMMAND = (0.0, 0.0, 0.0)   # the safe command: zero wrench (docs/safety.md)
_LEVEL = {'starting': WARN, 'active': OK, 'safe': WARN, 'fault': ERROR}


def validate(config: dict) -> tuple[Scenario, str, Controller, params.NodeSettings]:
    """Return the scenario, controller type, controller and node settings of ``config``."""
    scenario = Scenario.from_config(config)
    settings = params.NodeSettings.from_config(config)
    kind = config.get('controller_type') or scenario.controller_type
    if kind not in CONTROLLER_TYPES:
        raise ConfigError('controller_type', kind, 'must be "" (controller.type) or one of '
                          + ', '.join(CONTROLLER_TYPES))
    return scenario, kind, scenario.make_controller(kind), settings


class ControllerNode(Node):
    """Controller node: (odometry, path error) pairs in, commanded wrench out."""

    NODE_NAME = 'nacfb_controller'

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, **params.NODE_OPTIONS)
        self.scenario, self.kind, self.controller, settings = params.configure(
            self, validate, ('controller_type', 'sim.mode'))
        params.guard_runtime_changes(self, validate, allowed=self.runtime_allowed,
                                     on_accept=self.on_new_gains)
        self.safety = settings.safety
        self.realtime = settings.mode == 'realtime'
        sim = self.scenario.sim
        self.dt = sim.dt
        self.step_ns = round(sim.dt * conv.NS_PER_S)
        self.end_ns = (sim.n_steps - 1) * self.step_ns    # lockstep: the last step's stamp
        self.tau_max = tuple(self.scenario.vehicle.tau_max)
        self.labels = self.controller.telemetry_labels + NODE_TELEMETRY
        self.pending_controller: Controller | None = None
        self.z: Any = None
        self.odoms: dict[int, list[float]] = {}
        self.errors: dict[int, Any] = {}
        self.last_ns: int | None = None     # stamp of the last answered pair
        self.first_ns: int | None = None    # stamp of the first answered pair
        self.last_msgs: tuple | None = None
        self.counters = {'answered': 0, 'repeated': 0, 'stale': 0, 'unanswered': 0,
                         'deferred': 0, 'too_old': 0, 'safe_entries': 0, 'safe_commands': 0,
                         'saturated_steps': 0, 'rate_limited_steps': 0}
        self.mode = 'starting'
        self.last_command_at: float | None = None   # time.monotonic() of the last command
        self.fault_reason = ''
        self.created = time.monotonic()
        self.last_pair = self.created         # monotonic time of the last valid pair
        self.safe_since = 0.0
        self.waiting_since: float | None = None   # first pair deferred for wrench_applied
        self.applied: tuple[list[float], float] | None = None   # (tau, monotonic time)
        self.limiter = RateLimiter(self.safety.restart_rate_limit, self.tau_max,
                                   settle=REENTRY_SETTLE)
        self.refusals = RefusalLog(self.safety.log_throttle)
        self.contract = conv.node_contract(self, settings.frame_prefix)
        self.inputs = {key: Input(self, key, self.safety, self.refusals,
                                  check_future=self.realtime, contract=self.contract)
                       for key in ('odom', 'path_error', 'wrench_applied')}
        self.cmd_pub = conv.publisher(self, 'wrench_cmd', lockstep=not self.realtime)
        self.state_pub = conv.publisher(self, 'controller_state', lockstep=not self.realtime)
        conv.subscription(self, 'odom', self.on_odom)
        conv.subscription(self, 'path_error', self.on_path_error)
        self.applied_sub = conv.subscription(self, 'wrench_applied', self.on_wrench_applied)
        self.reporter = Reporter(self, self.status, self.safety.diagnostics_period)
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.watchdog = (self.create_timer(sim.dt, self.on_watchdog, clock=self.steady)
                         if self.realtime else None)
        self.get_logger().info(f'controller {self.kind} ({settings.mode})')

    # --- parameters ---------------------------------------------------------------------------

    def runtime_allowed(self, name: str) -> bool:
        """Gains of the active controller may change at runtime (not the RBF centres)."""
        return (name.startswith(f'controller.{self.kind}.')
                and not name.endswith('.rbf_centres'))

    def on_new_gains(self, result: tuple) -> None:
        """Keep the controller with the new gains for the next step."""
        self.pending_controller = result[2]

    # --- inputs -------------------------------------------------------------------------------

    def on_odom(self, msg) -> None:
        """Store the checked state under its stamp; answer if its path error is there."""
        accepted = self.inputs['odom'].accept(msg)
        if accepted is None:
            return
        if accepted.repeat:
            self.counters['repeated'] += 1
            if accepted.ns == self.last_ns and self.last_msgs is not None:
                for pub, message in zip((self.cmd_pub, self.state_pub), self.last_msgs,
                                        strict=True):
                    if message is not None:
                        pub.publish(message)
            return
        self.odoms[accepted.ns] = accepted.value
        self.try_pair(accepted.ns)

    def on_path_error(self, msg) -> None:
        """Store the checked path error under its stamp (data[0]); answer if its state is in."""
        accepted = self.inputs['path_error'].accept(msg)
        if accepted is None:
            return
        ns = accepted.ns
        if accepted.repeat:   # a repeat of the answered step (the odometry repeat re-answers)
            self.counters['repeated'] += 1
            return
        if self.last_ns is not None and ns <= self.last_ns + PAIR_TOLERANCE_NS:
            self.counters['stale'] += 1
            return
        self.errors[ns] = accepted.value[1]
        self.try_pair(ns)

    def on_wrench_applied(self, msg) -> None:
        """Keep the last applied wrench: where a (re)start takes over from."""
        accepted = self.inputs['wrench_applied'].accept(msg)
        if accepted is not None:
            self.applied = (accepted.value, time.monotonic())

    def try_pair(self, ns: int) -> None:
        """Answer if a state and a path error with stamp ``ns`` are held."""
        odom_ns = ns if ns in self.odoms else self._near(self.odoms, ns)
        err_ns = ns if ns in self.errors else self._near(self.errors, ns)
        if odom_ns is None or err_ns is None:
            for pending in (self.odoms, self.errors):
                while len(pending) > MAX_PENDING:
                    del pending[min(pending)]
                    self.counters['unanswered'] += 1
            return
        state = self.odoms.pop(odom_ns)
        err = self.errors.pop(err_ns)
        self.drop_older(odom_ns)
        self.on_pair(odom_ns, state, err)

    @staticmethod
    def _near(pending: dict[int, Any], ns: int) -> int | None:
        for key in pending:
            if abs(key - ns) <= PAIR_TOLERANCE_NS:
                return key
        return None

    def drop_older(self, ns: int) -> None:
        """Forget unpaired messages older than ``ns`` (their step is over)."""
        for pending, partner in ((self.odoms, True), (self.errors, False)):
            for key in [key for key in pending if key < ns - PAIR_TOLERANCE_NS]:
                del pending[key]
                if partner:
                    self.counters['unanswered'] += 1

    # --- modes --------------------------------------------------------------------------------

    def set_mode(self, mode: str) -> None:
        """Change the mode and publish the diagnostics at once."""
        assert mode in MODES
        self.mode = mode
        self.reporter.publish_now()

    def fresh_applied(self) -> list[float] | None:
        """Return the last applied wrench if it is recent (within safety.input_timeout)."""
        if self.applied is None or time.monotonic() - self.applied[1] > self.safety.input_timeout:
            return None
        return self.applied[0]

    def on_pair(self, ns: int, state: list[float], err: Any) -> None:
        """Answer a valid (odometry, path error) pair as the mode says."""
        if self.realtime and (self.get_clock().now().nanoseconds - ns
                              > self.safety.command_timeout * conv.NS_PER_S):
            # its answer could not be applied (a driver applies nothing older than
            # command_timeout); a backlog after a (re)start would otherwise be stepped through
            # in a burst that the re-entry rate limit, counted in stamp time, cannot bound
            self.counters['too_old'] += 1
            return
        now = time.monotonic()
        self.last_pair = now
        if self.mode == 'fault':
            self.publish_safe(ns)
            self.last_ns = ns
            return
        if self.mode in ('starting', 'safe'):
            applied = self.fresh_applied()
            if applied is None and self.mode == 'starting' and self.must_wait(ns, now):
                self.counters['deferred'] += 1
                return
            self.take_over(ns, state, err, applied, now)
        self.step(ns, state, err)

    def must_wait(self, ns: int, now: float) -> bool:
        """Return True to wait for an applied wrench (started mid-run), False to start now."""
        if not self.realtime and ns == 0:
            return False          # a fresh lockstep run: nothing applied yet, the batch start
        if self.applied_sub.get_publisher_count() == 0:
            return False          # a driver without /auv/wrench_applied: nothing to wait for
        if self.waiting_since is None:
            self.waiting_since = now
            self.get_logger().info(
                f'first pair at t = {conv.seconds_from_ns(ns):.3f} s: waiting for '
                f'{self.applied_sub.topic_name} to take over from it')
        return not self.realtime or now - self.waiting_since < self.safety.input_timeout

    def take_over(self, ns: int, state: list[float], err: Any, applied: list[float] | None,
                  now: float) -> None:
        """(Re)start the controller from the measured state and the applied wrench."""
        start = applied
        applied_published = self.applied_sub.get_publisher_count() > 0
        if applied is None and (self.mode == 'safe' or (self.realtime and applied_published)):
            # unknown: from what the node last asked for, or rest. With no publisher of
            # wrench_applied at all (a fresh run on a driver without it) the law starts as
            # in the batch run, like a fresh lockstep run.
            start = list(SAFE_COMMAND)
        self.z = self.controller.initial_state(state, err, applied)
        if start is not None:
            self.limiter.start(start)
        self.last_ns = None          # the first step integrates over sim.dt
        self.last_command_at = None  # ... and moves the rate limit by one sim.dt
        t = conv.seconds_from_ns(ns)
        source = ('the applied wrench [' + ', '.join(f'{v:.1f}' for v in start) + ']'
                  if start is not None else 'rest (fresh run)')
        if self.mode == 'safe':
            self.get_logger().info(
                f'inputs back after {now - self.safe_since:.2f} s: active again at t = '
                f'{t:.3f} s, from the measured state and {source}, rate-limited')
        else:
            self.get_logger().info(f'active at t = {t:.3f} s, from {source}')
        self.set_mode('active')

    def enter_fault(self, ns: int, reason: str) -> None:
        """Stop the law for good: one ERROR line, the safe command from now on."""
        self.fault_reason = reason
        self.limiter.stop()
        self.get_logger().error(
            f'fault at t = {conv.seconds_from_ns(ns):.3f} s: {reason}; publishing the safe '
            'command (zero wrench) until the node is restarted')
        self.set_mode('fault')
        self.publish_safe(ns)
        self.last_ns = ns

    def publish_safe(self, ns: int) -> None:
        """Publish the safe command stamped ``ns`` (no telemetry: there is no law)."""
        msg = conv.wrench_from_tau(SAFE_COMMAND, ns, contract=self.contract)
        self.cmd_pub.publish(msg)
        self.last_msgs = (msg, None)
        self.counters['safe_commands'] += 1

    def on_watchdog(self) -> None:
        """Realtime: no valid pair for safety.input_timeout -> the safe command every dt."""
        silent = time.monotonic() - self.last_pair
        if self.mode == 'starting' or silent <= self.safety.input_timeout:
            return   # before its first pair the node has not taken control: it stays silent
        if self.mode == 'active':
            self.counters['safe_entries'] += 1
            self.safe_since = self.last_pair
            self.limiter.stop()
            self.waiting_since = None
            self.get_logger().warning(
                f'safe: no valid odometry and path error for {silent:.2f} s '
                f'(safety.input_timeout = {self.safety.input_timeout:g} s); publishing the '
                f'safe command (zero wrench) every {self.dt:g} s until they return')
            self.set_mode('safe')
        self.publish_safe(self.get_clock().now().nanoseconds)

    # --- the step -----------------------------------------------------------------------------

    def step(self, ns: int, state: list[float], err: Any) -> None:
        """One controller step; publish the bounded command and the telemetry stamped ``ns``."""
        if self.pending_controller is not None:
            self.controller = self.pending_controller
            self.pending_controller = None
            self.get_logger().info(f'new {self.kind} gains from t = '
                                   f'{conv.seconds_from_ns(ns):.3f} s')
        elapsed_ns = self.step_ns if self.last_ns is None else ns - self.last_ns
        # realtime stamps jitter by microseconds: the elapsed time counts in ELAPSED_GRID_NS,
        # so most steps are exactly one period and the few others share cached filter steps
        if abs(elapsed_ns - self.step_ns) < ELAPSED_GRID_NS // 2:
            elapsed_ns = self.step_ns
        else:
            elapsed_ns = max(ELAPSED_GRID_NS,
                             round(elapsed_ns / ELAPSED_GRID_NS) * ELAPSED_GRID_NS)
        # exactly one period: the fixed-period arithmetic (lockstep = the batch run, bit for bit)
        dt = None if elapsed_ns == self.step_ns else min(
            conv.seconds_from_ns(elapsed_ns), self.safety.max_elapsed)
        elapsed = self.dt if dt is None else dt
        # the re-entry rate limit counts the wall time between two commands as well in
        # realtime: a backlog answered in a burst must not pass it in a few milliseconds
        limit_elapsed = elapsed
        if self.realtime and self.limiter.active and self.last_command_at is not None:
            limit_elapsed = min(elapsed, time.monotonic() - self.last_command_at)
        limits = self.limiter.window(limit_elapsed)
        try:
            z, tau, telemetry = self.controller.step(self.z, state, err, dt, limits)
            bad = first_non_finite(z, tau, telemetry)
        except (ArithmeticError, ValueError) as error:
            bad = f'{type(error).__name__}: {error}'
        if bad is not None:
            self.enter_fault(ns, f'non-finite controller output ({bad})')
            return
        command, clipped = bounded_command(tau.tolist(), self.tau_max)
        if self.limiter.active:
            self.counters['rate_limited_steps'] += 1
            command = self.limiter.limit(command, limit_elapsed)
        self.counters['saturated_steps'] += int(clipped)
        self.z = z
        self.last_ns = ns
        if self.first_ns is None:
            self.first_ns = ns
        self.last_msgs = (conv.wrench_from_tau(command, ns, contract=self.contract),
                          conv.telemetry_message(self.labels, ns, [
                              *telemetry.tolist(), *tau.tolist(),
                              float(MODES.index(self.mode))]))
        self.cmd_pub.publish(self.last_msgs[0])
        self.state_pub.publish(self.last_msgs[1])
        self.last_command_at = time.monotonic()
        self.counters['answered'] += 1

    # --- diagnostics and exit -----------------------------------------------------------------

    def status(self) -> tuple[int, str, dict[str, Any]]:
        """(level, message, values) of /diagnostics."""
        silent = time.monotonic() - self.last_pair
        if self.mode == 'active':
            message = 'active'
        elif self.mode == 'starting':
            message = ('starting: waiting for /auv/wrench_applied' if self.waiting_since
                       else 'starting: waiting for odometry and path error')
        elif self.mode == 'safe':
            message = f'safe: no valid odometry for {silent:.2f} s'
        else:
            message = f'fault: {self.fault_reason} (restart the node)'
        values: dict[str, Any] = {'mode': self.mode, 'controller': self.kind}
        values.update(self.counters)
        values['refused'] = self.refusals.total
        values.update({f'refused_{cause}': self.refusals.counts[cause] for cause in CAUSES})
        values['last_answered_t'] = ('' if self.last_ns is None
                                     else conv.seconds_from_ns(self.last_ns))
        return _LEVEL[self.mode], message, values

    def destroy_node(self) -> None:
        """Log the counters (and an early stop), then destroy."""
        log = params.exit_logger(self)
        counters = dict(self.counters, refused=self.refusals.total)
        log.info(f'mode {self.mode}; ' + ', '.join(f'{k} {v}' for k, v in counters.items()))
        if self.last_ns is not None:
            end = self.end_ns if not self.realtime else (self.first_ns or 0) + self.end_ns
            if self.last_ns < end:
                log.info(f'stopped early at t = {conv.seconds_from_ns(self.last_ns):.3f} s '
                         f'(last answered stamp; the scenario ends at '
                         f'{conv.seconds_from_ns(end):.3f} s)')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the nacfb_controller node (exit 0, or 2 on bad parameters)."""
    return params.spin_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
