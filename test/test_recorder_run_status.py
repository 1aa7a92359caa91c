"""The run status a recorded graph bag ends with: finished, or interrupted (docs/bags.md)."""

from __future__ import annotations

import pytest
from ros_harness import START_GATE

from auv_nacfb.bag.info import bag_info, format_info
from auv_nacfb.bag.reader import read_run_bag

pytestmark = pytest.mark.ros


@pytest.mark.parametrize('stop_early', [False, True])
def test_a_graph_bag_says_whether_the_run_finished(ros, tmp_path, stop_early):
    """Plant done, then the recorder stopped: finished; both stopped mid-run: interrupted.

    ``auv-nacfb info`` shows the status, its reason and the faults section.
    """
    bag = tmp_path / 'bag'
    duration = 200.0 if stop_early else 1.0
    params = [f'sim.duration:={duration}']
    odoms = ros.collect('odom')
    recorder = ros.start('bag_recorder', [*params, f'bag.path:={bag}', 'use_sim_time:=true'])
    for executable in ('path_guidance', 'nacfb_controller', 'disturbance_generator'):
        ros.start(executable, params)
    plant = ros.start('plant_sim', [*params, f'sim.wait_for_odom_subscribers:={5 + START_GATE}'])
    ros.open_gate(odoms, timeout=30.0)
    if stop_early:       # Ctrl-C of `auv-nacfb launch`: the plant first, the recorder last
        ros.spin_until(lambda: len(odoms) >= 100, 60.0, '1 s of simulated time')
        plant.stop()
    else:
        assert ros.wait_exit(plant, 60.0) == 0, plant.output()
    assert recorder.stop() == 0, recorder.output()

    run = read_run_bag(bag)
    status = run.metadata['status']
    text = format_info(bag_info(bag))
    if stop_early:
        assert status == 'interrupted', run.metadata['status_reason']
        # the plant's final /diagnostics says where it stopped (or, had the recorder not
        # seen it, the recorder's own 'the recording stopped at t = ...')
        assert run.metadata['status_reason'].startswith(
            ('plant_sim: stopped early at t = ', 'the recording stopped at t = '))
    else:
        assert run.log.n == 101
        # the plant's run_status if it published one, else the odometry's last step
        assert status == 'finished', run.metadata['status_reason']
    assert f'status {status}, dt 0.01 s, duration {duration} s' in text
    assert f"          status: {run.metadata['status_reason']}" in text
    assert any(line.startswith('faults    ') for line in text.splitlines())
    print(f'\n[{status}] ' + '\n'.join(line for line in text.splitlines()
                                        if line.startswith(('run ', '          status',
                                                            'faults'))))
