"""disturbance_generator: the Gauss-Markov disturbances of eq (47) as a ROS 2 node.

The noise comes from ``numpy.random.default_rng(sim.seed)``, one ``standard_normal(5)``
draw per step, so the numbers are those of ``GaussMarkov.sequence`` in the batch run. On
``/auv/odom`` stamped ``t_k`` the node publishes ``d_k`` on ``/auv/disturbance`` with that
stamp, then steps to ``d_k+1``. In lockstep the step index is ``t_k / dt`` (a missed
odometry is caught up by stepping); in realtime every newer odometry is one step. An
odometry with the last stamp and the same state (re-published by the plant) is answered with
the same message again. With ``disturbance.enabled: false`` it publishes zeros.

Boundary (``ros/inputs.py``): each odometry is decoded with checks (frame ids, finite
values, unit quaternion, envelope) and a stamp gate (older than the last answered, the last
stamp with another state, in realtime too far ahead of the node clock); a refused one is
counted by cause, logged (throttled) and draws nothing. In lockstep an odometry whose step
index is behind the process (a stamp off the step grid) is counted ``stale``.

``/diagnostics`` (``auv_nacfb/disturbance_generator``) every ``safety.diagnostics_period``:
published, repeated, refused (by cause), caught up, stale. Stopped by SIGINT before the last
step of ``sim.duration`` it logs ``stopped early at t = ... s`` (the last answered stamp; in
realtime counted from the first). Exit codes: 0, or 2 on bad parameters.
"""

from __future__ import annotations

import numpy as np
from rclpy.node import Node

from auv_nacfb.core.disturbance import GaussMarkov
from auv_nacfb.core.safety import CAUSES, RefusalLog, stopped_at
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import diagnostics, inputs, params


def validate(config: dict) -> tuple[Scenario, params.NodeSettings]:
    """Return the scenario and node settings of ``config`` (or raise ConfigError)."""
    return Scenario.from_config(config), params.NodeSettings.from_config(config)


class DisturbanceGenerator(Node):
    """Disturbance node: one d_k per odometry stamp."""

    NODE_NAME = 'disturbance_generator'

    def __init__(self) -> None:
        super().__init__(self.NODE_NAME, **params.NODE_OPTIONS)
        scenario, settings = params.configure(self, validate, ('sim.mode',))
        params.guard_runtime_changes(self, validate)
        self.lockstep = settings.mode == 'lockstep'
        self.step_ns = round(scenario.sim.dt * conv.NS_PER_S)
        self.process = GaussMarkov(scenario.disturbance, scenario.sim.dt)
        self.rng = np.random.default_rng(scenario.sim.seed)
        self.d = np.zeros(len(self.process.a))   # d(0) = 0: the runs start undisturbed
        self.index = 0            # the step d belongs to
        self.n_steps = scenario.sim.n_steps
        self.last_ns = -1
        self.first_ns: int | None = 0 if self.lockstep else None
        self.counters = {'published': 0, 'repeated': 0, 'stale': 0, 'caught_up': 0}
        self.last_msg = None
        self.refusals = RefusalLog(settings.safety.log_throttle)
        self.contract = conv.node_contract(self, settings.frame_prefix)
        self.odom = inputs.Input(self, 'odom', settings.safety, self.refusals,
                                 check_future=not self.lockstep, contract=self.contract)
        self.pub = conv.publisher(self, 'disturbance', lockstep=self.lockstep)
        conv.subscription(self, 'odom', self.on_odom)
        self.reporter = diagnostics.Reporter(self, self.diagnostic_status,
                                             settings.safety.diagnostics_period)

    def step(self) -> None:
        """d_k -> d_k+1 with one draw of 5 standard normals."""
        self.d = self.process.step(self.d, self.rng.standard_normal(len(self.d)))
        self.index += 1

    def on_odom(self, msg) -> None:
        """Publish the disturbance of this stamp's step, then step."""
        accepted = self.odom.accept(msg)
        if accepted is None:
            return
        ns = accepted.ns
        if ns == self.last_ns and self.last_msg is not None:
            self.counters['repeated'] += 1
            self.pub.publish(self.last_msg)
            return
        if ns < self.last_ns:
            self.counters['stale'] += 1
            return
        if self.lockstep:
            k = (ns + self.step_ns // 2) // self.step_ns
            if k < self.index:
                self.counters['stale'] += 1
                return
            while self.index < k:
                self.step()
                self.counters['caught_up'] += 1
        if self.first_ns is None:
            self.first_ns = ns
        self.last_ns = ns
        self.last_msg = conv.wrench_from_disturbance(self.d.tolist(), ns, self.contract)
        self.pub.publish(self.last_msg)
        self.counters['published'] += 1
        self.step()

    def counter_values(self) -> dict[str, int]:
        """Return the counters, refusals by cause included."""
        counts = self.refusals.counts
        return {**self.counters, 'refused': self.refusals.total,
                **{f'refused_{cause}': counts[cause] for cause in CAUSES}}

    def diagnostic_status(self) -> diagnostics.Status:
        """Return (level, message, values) of /diagnostics."""
        values = self.counter_values()
        if self.counters['published'] == 0:
            return diagnostics.OK, 'waiting for odometry', values
        t = (self.last_ns - self.first_ns) * 1e-9
        return diagnostics.OK, f'publishing t = {t:.1f} s', {**values, 't': t}

    def destroy_node(self) -> None:
        """Log the counters (and an early stop), then destroy."""
        logger = params.exit_logger(self)
        if self.counters['published'] == 0:
            logger.info('stopped early: no odometry answered')
        else:
            t = stopped_at(self.first_ns, self.last_ns, self.step_ns, self.n_steps)
            if t is not None:
                logger.info(f'stopped early at t = {t:.3f} s')
        logger.info(', '.join(f'{k} {v}' for k, v in self.counter_values().items()
                              if k in self.counters or k == 'refused' or v))
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """Run the disturbance_generator node (exit 0, or 2 on bad parameters)."""
    return params.spin_node(DisturbanceGenerator, args)


if __name__ == '__main__':
    raise SystemExit(main())
