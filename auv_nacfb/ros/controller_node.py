"""nacfb_controller: the path-following controller (NACFB, SMC or backstepping) as a node.

It pairs ``/auv/odom`` and ``/auv/path_error`` by stamp (the path error carries its time in
``data[0]``; a pair matches within :data:`PAIR_TOLERANCE_NS`, which only matters for
wall-clock stamps, whose seconds are not exact in a double), makes one ``controller.step``
per pair and publishes ``/auv/wrench_cmd`` with the odometry's stamp and
``/auv/controller/state`` (labels ``t`` + ``controller.telemetry_labels``).

Parameter ``controller_type`` (nacfb | smc | backstepping, default ``""`` = the config's
``controller.type``) chooses the controller. The gains of the active controller,
``controller.<type>.*`` except ``rbf_centres`` (it sizes the networks), may be changed at
runtime: the new controller is built after validation and replaces the old one before the
next step; its state (filters, weights, integrals) carries over.

An odometry with the last answered stamp (the plant re-publishes a step whose inputs went
missing) is answered with the same two messages again (``repeated``).

Counters: ``stale`` (a message older than the last answered stamp), ``unanswered``
(a state superseded before its partner arrived: in realtime these are deadline misses; in
lockstep there are none) and ``malformed`` (a path error with other labels).
"""

from __future__ import annotations

from typing import Any

from rclpy.node import Node

from auv_nacfb.core.controllers import CONTROLLER_TYPES, Controller
from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import params

PAIR_TOLERANCE_NS = 1000   # ns: a double holds wall-clock seconds to ~0.24 us
MAX_PENDING = 100          # unpaired messages kept per topic


def validate(config: dict) -> tuple[Scenario, str, Controller]:
    """Return the scenario, controller type and controller of ``config`` (or raise ConfigError)."""
    scenario = Scenario.from_config(config)
    params.NodeSettings.from_config(config)
    kind = config.get('controller_type') or scenario.controller_type
    if kind not in CONTROLLER_TYPES:
        raise ConfigError('controller_type', kind, 'must be "" (controller.type) or one of '
                          + ', '.join(CONTROLLER_TYPES))
    return scenario, kind, scenario.make_controller(kind)


class ControllerNode(Node):
    """Controller node: (odometry, path error) pairs in, commanded wrench out."""

    NODE_NAME = 'nacfb_controller'

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, **params.NODE_OPTIONS)
        self.scenario, self.kind, self.controller = params.configure(
            self, validate, ('controller_type', 'sim.mode'))
        params.guard_runtime_changes(self, validate, allowed=self.runtime_allowed,
                                     on_accept=self.on_new_gains)
        self.labels = self.controller.telemetry_labels
        self.pending_controller: Controller | None = None
        self.z: Any = None
        self.odoms: dict[int, list[float]] = {}
        self.errors: dict[int, list[float]] = {}
        self.last_ns = -1
        self.counters = {'answered': 0, 'repeated': 0, 'stale': 0, 'unanswered': 0,
                         'malformed': 0}
        self.last_msgs: tuple | None = None
        self.cmd_pub = conv.publisher(self, 'wrench_cmd')
        self.state_pub = conv.publisher(self, 'controller_state')
        conv.subscription(self, 'odom', self.on_odom)
        conv.subscription(self, 'path_error', self.on_path_error)
        self.get_logger().info(f'controller {self.kind}')

    def runtime_allowed(self, name: str) -> bool:
        """Gains of the active controller may change at runtime (not the RBF centres)."""
        return (name.startswith(f'controller.{self.kind}.')
                and not name.endswith('.rbf_centres'))

    def on_new_gains(self, result: tuple[Scenario, str, Controller]) -> None:
        """Keep the controller with the new gains for the next step."""
        self.pending_controller = result[2]

    def on_odom(self, msg) -> None:
        """Store the state under its stamp; answer if its path error is there."""
        ns = conv.ns_from_stamp(msg.header.stamp)
        if ns == self.last_ns and self.last_msgs is not None:
            self.counters['repeated'] += 1
            self.cmd_pub.publish(self.last_msgs[0])
            self.state_pub.publish(self.last_msgs[1])
            return
        if ns < self.last_ns:
            self.counters['stale'] += 1
            return
        self.odoms[ns] = conv.state_from_odometry(msg)
        self.try_pair(ns)

    def on_path_error(self, msg) -> None:
        """Store the path error under its stamp (data[0]); answer if its state is there."""
        try:
            t, err = conv.path_error_from_message(msg)
        except ValueError as error:
            self.counters['malformed'] += 1
            self.get_logger().warning(f'{conv.topic("path_error").name}: {error}',
                                      throttle_duration_sec=5.0)
            return
        ns = round(t * conv.NS_PER_S)
        if self.last_msgs is not None and ns <= self.last_ns + PAIR_TOLERANCE_NS:
            # a repeat of the answered step (the odometry repeat re-answers) or older
            self.counters['repeated' if abs(ns - self.last_ns) <= PAIR_TOLERANCE_NS
                          else 'stale'] += 1
            return
        self.errors[ns] = err
        self.try_pair(ns)

    def try_pair(self, ns: int) -> None:
        """Step the controller if a state and a path error with stamp ``ns`` are held."""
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
        self.step(odom_ns, state, err)

    @staticmethod
    def _near(pending: dict[int, list[float]], ns: int) -> int | None:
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

    def step(self, ns: int, state: list[float], err: list[float]) -> None:
        """One controller step; publish the command and the telemetry stamped ``ns``."""
        if self.pending_controller is not None:
            self.controller = self.pending_controller
            self.pending_controller = None
            self.get_logger().info(f'new {self.kind} gains from t = '
                                   f'{conv.seconds_from_ns(ns):.3f} s')
        if self.z is None:
            self.z = self.controller.initial_state(state, err)
        self.z, tau, telemetry = self.controller.step(self.z, state, err)
        self.last_ns = ns
        self.last_msgs = (conv.wrench_from_tau(tau, ns),
                          conv.telemetry_message(self.labels, ns, telemetry))
        self.cmd_pub.publish(self.last_msgs[0])
        self.state_pub.publish(self.last_msgs[1])
        self.counters['answered'] += 1

    def destroy_node(self) -> None:
        """Log the counters, then destroy."""
        params.exit_logger(self).info(', '.join(f'{k} {v}' for k, v in self.counters.items()))
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the nacfb_controller node (exit 0, or 2 on bad parameters)."""
    return params.spin_node(ControllerNode, args)


if __name__ == '__main__':
    raise SystemExit(main())
