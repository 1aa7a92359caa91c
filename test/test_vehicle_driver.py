"""Swap the simulator: a stand-in vehicle driver written only against msg_defs/contract.yaml.

The driver below is what a vehicle team would write: it reads topic names, types, frames,
field paths and QoS from the contract file (not from auv_nacfb.ros), publishes
``/auv/odom`` and applies ``/auv/wrench_cmd``. Its "vehicle" is a physics model of its own
(here the same eq (4) dynamics, so the result can be checked exactly). path_guidance and
nacfb_controller run unchanged, in realtime mode (no /clock), as on a vehicle
(docs/vehicle-driver.md).
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.core.vehicle import derivatives

pytestmark = pytest.mark.ros

CONTRACT = yaml.safe_load(
    (Path(__file__).resolve().parents[1] / 'msg_defs' / 'contract.yaml').read_text())
STEPS = 300            # 3 s of vehicle time at dt = 0.01 s
DT_NS = 10_000_000


def _qos(profile: str) -> QoSProfile:
    q = CONTRACT['qos_profiles'][profile]
    return QoSProfile(
        reliability={'reliable': ReliabilityPolicy.RELIABLE,
                     'best_effort': ReliabilityPolicy.BEST_EFFORT}[q['reliability']],
        durability={'volatile': DurabilityPolicy.VOLATILE,
                    'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}[q['durability']],
        history=HistoryPolicy.KEEP_LAST, depth=q['depth'])


def _msg_class(type_name: str):
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _set_field(msg, path: str, value: float) -> None:
    *parents, leaf = path.split('.')
    for part in parents:
        msg = getattr(msg, part)
    setattr(msg, leaf, value)


def _get_field(msg, path: str) -> float:
    for part in path.split('.'):
        msg = getattr(msg, part)
    return msg


class StandInDriver:
    """A vehicle driver: /auv/odom out, /auv/wrench_cmd in, everything from the contract."""

    def __init__(self, node, vehicle, dt: float, x0) -> None:
        odom, cmd = CONTRACT['topics']['odom'], CONTRACT['topics']['wrench_cmd']
        self.odom_spec, self.cmd_spec = odom, cmd
        self.odom_type = _msg_class(odom['type'])
        self.publisher = node.create_publisher(self.odom_type, odom['name'], _qos(odom['qos']))
        self.commands: dict[int, list[float]] = {}
        self.subscription = node.create_subscription(
            _msg_class(cmd['type']), cmd['name'], self._on_command, _qos(cmd['qos']))
        self.vehicle, self.dt = vehicle, dt
        self.x = np.array(x0, dtype=float)
        self.trajectory = [self.x.copy()]

    def _on_command(self, msg) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.commands[stamp] = [_get_field(msg, self.cmd_spec['fields'][k]['field'])
                                for k in ('tau_u', 'tau_q', 'tau_r')]

    def odometry(self, ns: int):
        """Return the state as nav_msgs/Odometry, field by field as the contract maps it."""
        msg = self.odom_type()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
        msg.header.frame_id = self.odom_spec['frame_id']
        msg.child_frame_id = self.odom_spec['child_frame_id']
        x, y, z, theta, psi, u, v, w, q, r = self.x.tolist()
        for name, value in (('x', x), ('y', y), ('z', z), ('u', u), ('v', v), ('w', w),
                            ('q', q), ('r', r)):
            _set_field(msg, self.odom_spec['fields'][name]['field'], value)
        # q = Rz(psi) Ry(theta), roll 0 (contract header / docs/vehicle-driver.md)
        o = msg.pose.pose.orientation
        o.w = math.cos(psi / 2) * math.cos(theta / 2)
        o.x = -math.sin(psi / 2) * math.sin(theta / 2)
        o.y = math.cos(psi / 2) * math.sin(theta / 2)
        o.z = math.sin(psi / 2) * math.cos(theta / 2)
        return msg

    def apply(self, tau) -> None:
        """Move the vehicle for one period under the (saturated) command."""
        limit = np.asarray(self.vehicle.tau_max)
        applied = np.clip(np.asarray(tau), -limit, limit)
        self.x = rk4_step(derivatives, 0.0, self.x, self.dt, applied, np.zeros(5),
                          self.vehicle)
        self.trajectory.append(self.x.copy())


def test_guidance_and_controller_drive_a_stand_in_vehicle(ros):
    """Replace plant_sim by the driver: the loop closes and follows the path.

    With the driver's vehicle equal to the simulator's and no disturbance, the trajectory
    equals the in-process run (a lockstep driver that waits for each answer).
    """
    overrides = ['disturbance.enabled=false', f'sim.duration={STEPS / 100}']
    scenario = Scenario.from_config(resolve_config(overrides=overrides))
    params = ['sim.mode:=realtime', 'disturbance.enabled:=false']
    for executable in ('path_guidance', 'nacfb_controller'):
        ros.start(executable, params)
    driver = StandInDriver(ros.node, scenario.vehicle, scenario.sim.dt,
                           scenario.sim.initial_state)
    ros.wait_matched(driver.publisher, 2)
    ros.wait_matched(driver.subscription, 1)
    for k in range(STEPS):
        ns = k * DT_NS
        ros.publish_until([(driver.publisher, driver.odometry(ns))],
                          lambda ns=ns: ns in driver.commands, f'wrench_cmd for step {k}',
                          timeout=10.0, period=0.5)
        driver.apply(driver.commands[ns])
    trajectory = np.array(driver.trajectory[:STEPS])
    batch = run(scenario).log
    assert np.abs(trajectory[:, :3] - batch.state[:STEPS, :3]).max() <= 1e-6
    # and the vehicle is on its way to the path: the distance to P shrank
    errors = batch.path_error[:STEPS, :3]
    assert np.linalg.norm(errors[-1]) < np.linalg.norm(errors[0]) - 2.0
