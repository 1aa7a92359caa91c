"""Swap the simulator: a stand-in vehicle driver written only against msg_defs/contract.yaml.

The driver (test/contract_driver.py) is what a vehicle team would write: it reads topic
names, types, frames, field paths and QoS from the contract file (not from auv_nacfb.ros),
publishes ``/auv/odom`` and applies ``/auv/wrench_cmd``. Its "vehicle" is a physics model of
its own (here the same eq (4) dynamics, so the result can be checked exactly). path_guidance
and nacfb_controller run unchanged, in realtime mode (no /clock), as on a vehicle
(docs/vehicle-driver.md).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from contract_driver import StandInDriver

from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.scenario import Scenario

pytestmark = pytest.mark.ros

STEPS = 300            # 3 s of vehicle time at dt = 0.01 s
DT_NS = 10_000_000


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
    # A real driver stamps with the system clock at its own fixed rate (docs/vehicle-driver.md;
    # the controller answers nothing older than safety.command_timeout): step k is stamped
    # t0 + k dt and published at that wall time, then the driver waits for its answer.
    t0 = ros.node.get_clock().now().nanoseconds + 100_000_000
    for k in range(STEPS):
        ns = t0 + k * DT_NS
        time.sleep(max(0.0, (ns - ros.node.get_clock().now().nanoseconds) / 1e9))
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
