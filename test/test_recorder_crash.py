"""A recorder killed with SIGKILL in the middle of a graph run: recover loses <= ~1 s."""

from __future__ import annotations

import signal

import numpy as np
import pytest
from ros_harness import START_GATE

from auv_nacfb.bag.reader import read_run_bag
from auv_nacfb.bag.recover import recover_bag
from auv_nacfb.ros import conversions as conv

pytestmark = pytest.mark.ros

#: The bound of issue 4: a killed recorder loses at most about 1 s of the run.
MAX_LOSS_S = 1.0


def test_recover_after_sigkill_holds_all_but_the_last_second(ros, tmp_path):
    """Run the lockstep graph, SIGKILL the recorder, recover: rows 0..k contiguous, k close."""
    bag = tmp_path / 'bag'
    odoms = ros.collect('odom')
    recorder = ros.start('bag_recorder', [f'bag.path:={bag}', 'use_sim_time:=true'])
    for executable in ('path_guidance', 'nacfb_controller', 'disturbance_generator'):
        ros.start(executable)
    # guidance, controller, disturbance, recorder, probe, and the probe's start gate
    plant = ros.start('plant_sim', [f'sim.wait_for_odom_subscribers:={5 + START_GATE}'])
    ros.open_gate(odoms, timeout=30.0)
    ros.spin_until(lambda: len(odoms) >= 1500, 60.0, '15 s of simulated time')
    recorder.popen.send_signal(signal.SIGKILL)
    recorder.popen.wait(10.0)
    # the newest state the graph had produced when the recorder died (the probe is behind
    # the plant by at most a few messages, the recorder by no more than that)
    killed_at = max(conv.ns_from_stamp(m.header.stamp) for m in odoms) / 1e9
    plant.stop()
    assert not (bag / 'metadata.yaml').exists()       # it really died mid-write

    report = recover_bag(bag)
    run = read_run_bag(report.out)
    t = run.log.t
    assert t[0] == 0.0
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-9)   # no hole in the kept rows
    assert t[-1] >= killed_at - MAX_LOSS_S, (t[-1], killed_at)
    assert np.isfinite(run.log.state).all()
    # a step's other messages (command, errors) may sit in the torn chunk after its odometry:
    # only a tail of rows, shorter than the loss bound, may miss them
    complete = np.isfinite(run.log.tau_cmd).all(axis=1) & np.isfinite(run.log.path_error).all(1)
    missing = np.flatnonzero(~complete)
    if missing.size:
        assert np.array_equal(missing, np.arange(missing[0], len(t))), missing
        assert t[-1] - t[missing[0]] < MAX_LOSS_S / 2
    print(f'\n[recorder SIGKILL] killed at t = {killed_at:.2f} s, recovered up to '
          f't = {t[-1]:.2f} s ({killed_at - t[-1]:.2f} s lost)')
