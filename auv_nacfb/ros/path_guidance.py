"""path_guidance: virtual-target guidance (eqs 5-11) as a ROS 2 node.

On each ``/auv/odom`` it moves the virtual target P from the previous odometry stamp to this
one (``guidance.advance_parameter``, in whole steps of ``sim.dt`` plus the remainder, so a
lockstep run advances exactly as ``core.closed_loop.run``) and publishes ``/auv/path_error``
with the same stamp (``data[0] = t``). In lockstep the first stamp is measured from t = 0
(P starts at ``closed_loop.initial_path_parameter`` at t = 0, even if odometry joins late);
in realtime from the first odometry received. An odometry with the last answered stamp
(the plant re-publishes a step whose inputs went missing) is answered with the same
message again; an older one is ignored. Both are counted. ``/auv/desired_path`` is
published once (transient local).
"""

from __future__ import annotations

from rclpy.node import Node

from auv_nacfb.core.guidance import advance_parameter, path_errors
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import params


def validate(config: dict) -> tuple[Scenario, params.NodeSettings]:
    """Return the scenario and node settings of ``config`` (or raise ConfigError)."""
    return Scenario.from_config(config), params.NodeSettings.from_config(config)


class PathGuidance(Node):
    """Guidance node: odometry in, path-following errors out."""

    NODE_NAME = 'path_guidance'

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, **params.NODE_OPTIONS)
        self.scenario, settings = params.configure(self, validate, ('sim.mode',))
        params.guard_runtime_changes(self, validate)
        self.lockstep = settings.mode == 'lockstep'
        self.step_ns = round(self.scenario.sim.dt * conv.NS_PER_S)
        self.varpi = self.scenario.initial_path_parameter()
        self.last_ns: int | None = 0 if self.lockstep else None
        self.answered = 0
        self.repeated = 0
        self.stale = 0
        self.last_msg = None
        self.error_pub = conv.publisher(self, 'path_error')
        self.path_pub = conv.publisher(self, 'desired_path')
        conv.subscription(self, 'odom', self.on_odom)
        stamp = 0 if self.lockstep else self.get_clock().now().nanoseconds
        self.path_pub.publish(conv.path_message(self.scenario.desired_path_points(), stamp))

    def advance_to(self, ns: int) -> None:
        """Move P from the last stamp to ``ns``: whole steps of sim.dt, then the remainder."""
        sc = self.scenario
        steps, rest_ns = divmod(ns - self.last_ns, self.step_ns)
        u_r = sc.guidance.reference_speed
        for _ in range(steps):
            self.varpi = advance_parameter(sc.path, self.varpi, u_r, sc.sim.dt)
        if rest_ns:
            self.varpi = advance_parameter(sc.path, self.varpi, u_r,
                                           conv.seconds_from_ns(rest_ns))

    def on_odom(self, msg) -> None:
        """Publish the path errors of this state, stamped like it."""
        ns = conv.ns_from_stamp(msg.header.stamp)
        if self.last_ns is not None:
            if ns == self.last_ns and self.last_msg is not None:
                self.repeated += 1
                self.error_pub.publish(self.last_msg)
                return
            if ns < self.last_ns:
                self.stale += 1
                return
            self.advance_to(ns)
        self.last_ns = ns
        sc = self.scenario
        err = path_errors(sc.path, self.varpi, conv.state_from_odometry(msg),
                          sc.guidance.reference_speed)
        self.last_msg = conv.path_error_message(ns, err)
        self.error_pub.publish(self.last_msg)
        self.answered += 1

    def destroy_node(self) -> None:
        """Log the counters, then destroy."""
        params.exit_logger(self).info(f'answered {self.answered}, repeated {self.repeated}, '
                                      f'stale {self.stale}')
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the path_guidance node (exit 0, or 2 on bad parameters)."""
    return params.spin_node(PathGuidance, args)


if __name__ == '__main__':
    raise SystemExit(main())
