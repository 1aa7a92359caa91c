"""Issue 8 for plant_sim, path_guidance and disturbance_generator: boundary, watchdogs, resume.

The ROS tests inject faults from the probe node of test/ros_harness.py (its own ROS domain):
non-finite, wrongly framed, conflicting and future-stamped inputs; a controller that stops
answering (realtime) or never answers (lockstep); an odometry gap; SIGINT before the end.
What the nodes did is read from what they publish (``/auv/wrench_applied``,
``/auv/path_error``, ``/diagnostics``) and from their log lines. The core rules they call
(``core.safety.Freshness``, ``stopped_at``) are tested without ROS first.
"""

from __future__ import annotations

import math
import re
import signal
import time

import numpy as np
import pytest
from ros_harness import overrides_of

from auv_nacfb.config import resolve_config
from auv_nacfb.core.guidance import advance_parameter, path_errors
from auv_nacfb.core.safety import Freshness, stopped_at
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.core.vehicle import saturate
from auv_nacfb.ros import conversions as conv
from auv_nacfb.ros import diagnostics

DT_NS = 10_000_000            # sim.dt = 0.01 s of config/paper_spiral.yaml
START_TIMEOUT = 20.0          # s: discovery and start-up of a node process
COMMAND_TIMEOUT = 0.2         # s: the default safety.command_timeout
#: Scheduling slack of a loaded 2-core machine on the plant's realtime timer, s.
TIMER_SLACK = 0.05


def scenario_of(ros_params=()) -> Scenario:
    """Return the scenario the nodes see for the default files plus ``-p`` ``ros_params``."""
    return Scenario.from_config(resolve_config(overrides=overrides_of(ros_params)))


def stamp(msg) -> int:
    """Return the header stamp of a stamped message, ns."""
    return conv.ns_from_stamp(msg.header.stamp)


def statuses(messages, node: str) -> list[tuple[int, str, dict[str, str]]]:
    """Return ``(level, message, values)`` of node ``node`` in DiagnosticArray messages."""
    name = diagnostics.status_name(node)
    return [(level, text, values) for msg in messages
            for n, level, text, values in diagnostics.status_of(msg) if n == name]


def bad_wrench(tau, ns: int, key: str = 'wrench_cmd', frame_id: str | None = None):
    """Return a wrench message of ``tau`` stamped ``ns``, with another frame id if given."""
    msg = conv.wrench_from_tau(tau, ns, key)
    if frame_id is not None:
        msg.header.frame_id = frame_id
    return msg


# --- core rules, no ROS --------------------------------------------------------------------------

def test_freshness_goes_stale_once_per_outage_and_resumes():
    """Age > timeout: 'lost' once, counted per call; a fresh stamp: 'resumed' once."""
    watch = Freshness(timeout_ns=200, start_ns=1000)
    assert watch.update(1100, None) is None and not watch.fresh(1100, None)   # nothing yet
    assert watch.update(1201, None) == 'lost'                 # 201 ns since the start
    assert watch.update(1300, None) is None
    assert watch.update(1400, 1390) == 'resumed'
    assert watch.fresh(1590, 1390) and watch.update(1590, 1390) is None   # age 200: fresh
    assert not watch.fresh(1591, 1390) and watch.update(1591, 1390) == 'lost'
    assert (watch.outages, watch.stale_steps, watch.lost_at_ns) == (2, 3, 1591)


@pytest.mark.parametrize(('last_ns', 'expected'), [
    (0, 0.0), (5 * DT_NS, 0.05), (98 * DT_NS, 0.98), (99 * DT_NS, None),
    (99 * DT_NS - DT_NS // 2, None), (99 * DT_NS - DT_NS // 2 - 1, 0.985 - 1e-9)])
def test_stopped_at_tells_an_early_stop_from_the_last_step(last_ns, expected):
    """100 steps: stamps up to the last (99 dt, half a step of slack) are the end."""
    t = stopped_at(0, last_ns, DT_NS, 100)
    if expected is None:
        assert t is None
    else:
        assert t == pytest.approx(expected, abs=1e-12)
    assert stopped_at(7 * DT_NS, 7 * DT_NS + last_ns, DT_NS, 100) == t   # from the first


# --- plant_sim ----------------------------------------------------------------------------------

def _plant_with_probe_peers(ros, ros_params):
    """Start plant_sim with the probe as its controller and disturbance generator."""
    received = {key: ros.collect(key) for key in ('odom', 'wrench_applied', 'diagnostics')}
    ros.collect('path_error')                      # the plant waits for a complete graph
    cmd, dist = ros.publisher('wrench_cmd'), ros.publisher('disturbance')
    ros.publisher('path_error')
    plant = ros.start('plant_sim', [*ros_params, 'sim.wait_for_odom_subscribers:=1'])
    for endpoint in (cmd, dist, received['wrench_applied'], received['diagnostics']):
        ros.wait_matched(endpoint, timeout=START_TIMEOUT)
    ros.spin_until(lambda: received['odom'], START_TIMEOUT, 'odom 0')
    return plant, received, cmd, dist


def _final(received, process, ros) -> tuple[int, str, dict[str, str]]:
    """Return the plant's last /diagnostics status after it exited."""
    ros.spin_until(lambda: any('exit_code' in v for _, _, v in
                               statuses(received['diagnostics'], 'plant_sim')),
                   5.0, f'the final diagnostics; plant output:\n{process.output()}')
    return statuses(received['diagnostics'], 'plant_sim')[-1]


@pytest.mark.ros
def test_plant_refuses_non_finite_misframed_and_conflicting_inputs_in_lockstep(ros):
    """NaN/Inf command and disturbance, wrong frame, a second command for t_0: none applied."""
    ros_params = ['sim.duration:=0.01', 'sim.step_timeout:=5.0']
    vehicle = scenario_of(ros_params).vehicle
    plant, received, cmd, dist = _plant_with_probe_peers(ros, ros_params)
    tau, other, d = [1500.0, -20.0, 30.0], [-1.0, 2.0, -3.0], [1.0, 2.0, 3.0, 4.0, 5.0]
    for msg in (bad_wrench([math.nan, 0.0, 0.0], 0), bad_wrench([0.0, math.inf, 0.0], 0),
                bad_wrench(tau, 0, frame_id='base_link'), conv.wrench_from_tau(tau, 0),
                conv.wrench_from_tau(other, 0)):     # a duplicate stamp, other content
        cmd.publish(msg)
    diag = received['diagnostics']
    ros.spin_until(lambda: any(v.get('refused_stamp_duplicate') == '1'
                               for _, _, v in statuses(diag, 'plant_sim')), 5.0,
                   'the duplicate command refused')
    dist.publish(conv.wrench_from_disturbance([math.nan, 0.0, 0.0, 0.0, 0.0], 0))
    dist.publish(conv.wrench_from_disturbance([0.0, 0.0, 0.0, -math.inf, 0.0], 0))
    dist.publish(conv.wrench_from_disturbance(d, 0))
    ros.spin_until(lambda: any(stamp(m) == DT_NS for m in received['odom']), 10.0, 'odom 1')
    cmd.publish(conv.wrench_from_tau(other, DT_NS))
    dist.publish(conv.wrench_from_disturbance(d, DT_NS))
    assert ros.wait_exit(plant, 20.0) == 0, plant.output()
    level, message, values = _final(received, plant, ros)
    applied = [conv.tau_from_wrench(m) for m in received['wrench_applied']]
    assert applied == [saturate(np.array(tau), vehicle).tolist(), other]   # the first for t_0
    assert all(math.isfinite(v) for tau_k in applied for v in tau_k)
    assert (level, message, values['run_status']) == (diagnostics.OK, 'finished', 'finished')
    assert {k: values[k] for k in ('refused_non_finite', 'refused_frame_id',
                                   'refused_stamp_duplicate', 'timeouts', 'saturated_steps')} \
        == {'refused_non_finite': '4', 'refused_frame_id': '1',
            'refused_stamp_duplicate': '1', 'timeouts': '0', 'saturated_steps': '1'}
    out = plant.output()
    assert re.search(r'/auv/wrench_cmd: refused \(non_finite, 1 so far\): wrench.force.x = nan',
                     out), out
    assert '/auv/disturbance: refused (non_finite, 3 so far): wrench.force.x = nan' in out
    assert "/auv/wrench_cmd: refused (frame_id, 1 so far): header.frame_id = 'base_link'" in out


def _answer_odometry(ros, received, cmd, dist, until: float, sent: dict, extra=None) -> None:
    """Answer every new odometry with a distinct command (and a disturbance) until ``until``.

    ``sent`` maps the command's tau_u to its stamp (the stamp of the odometry it answers).
    """
    answered = {ns for ns in sent.values()}
    while time.monotonic() < until:
        ros.executor.spin_once(timeout_sec=0.002)
        for msg in list(received['odom']):
            ns = stamp(msg)
            if ns in answered:
                continue
            answered.add(ns)
            tau_u = 10.0 + len(sent)          # distinct, below the 1000 N limit
            sent[tau_u] = ns
            cmd.publish(conv.wrench_from_tau([tau_u, 1.0, -1.0], ns))
            dist.publish(conv.wrench_from_disturbance([1.0, 0.5, 0.5, 0.1, 0.1], ns))
            if extra is not None:
                extra(ns)
                extra = None


@pytest.mark.ros
def test_realtime_plant_applies_zero_once_commands_stop_and_never_an_old_command(ros):
    """Commands stop for 0.8 s: zero within command_timeout + one step, none older applied."""
    ros_params = ['sim.mode:=realtime', 'sim.duration:=2.5']
    plant, received, cmd, dist = _plant_with_probe_peers(ros, ros_params)
    sent: dict[float, int] = {}
    now = ros.node.get_clock().now().nanoseconds

    def future_commands(ns):
        cmd.publish(conv.wrench_from_tau([777.0, 7.0, 7.0], now + 10 * conv.NS_PER_S))
        cmd.publish(conv.wrench_from_tau([555.0, 5.0, 5.0], ns + 300_000_000))
    start = time.monotonic()
    _answer_odometry(ros, received, cmd, dist, start + 0.6, sent, future_commands)
    last_command_ns = max(sent.values())
    ros.spin_for(0.8)                                       # the controller is gone
    _answer_odometry(ros, received, cmd, dist, time.monotonic() + 0.6, sent)
    assert ros.wait_exit(plant, 20.0) == 0, plant.output()
    _, _, values = _final(received, plant, ros)
    applied = [(stamp(m), conv.tau_from_wrench(m)) for m in received['wrench_applied']]
    ages = []
    for ns, tau in applied:
        assert tau[0] not in (777.0, 555.0)                   # future stamps: refused
        if tau != [0.0, 0.0, 0.0]:
            ages.append((ns - sent[tau[0]]) * 1e-9)
    assert ages and max(ages) <= COMMAND_TIMEOUT, max(ages)  # never an old command
    zero_after = [ns for ns, tau in applied
                  if ns > last_command_ns and tau == [0.0, 0.0, 0.0]]
    to_zero = (zero_after[0] - last_command_ns) * 1e-9
    print(f'zero command {to_zero:.3f} s after the last command stamp')
    assert to_zero <= COMMAND_TIMEOUT + 0.01 + TIMER_SLACK, to_zero
    resumed = [ns for ns, tau in applied if ns > zero_after[0] and tau != [0.0, 0.0, 0.0]]
    assert resumed, 'commands applied again when they came back'
    assert int(values['command_timeouts']) >= 1 and int(values['disturbance_timeouts']) >= 1
    assert int(values['refused_stamp_future']) == 2
    out = plant.output()
    warned = re.search(r'WARN.*no fresh /auv/wrench_cmd for (\d+\.\d+) s .*applying zero', out)
    assert warned, out
    print(f'the plant applied zero {warned.group(1)} s after the last command stamp (its log)')
    assert re.search(r'INFO.*/auv/wrench_cmd fresh again after \d+\.\d+ s of zero', out), out
    assert '/auv/wrench_cmd: refused (stamp_future, 1 so far)' in out


@pytest.mark.ros
def test_lockstep_plant_gives_up_after_max_step_timeouts_with_exit_5(ros):
    """No controller: 2 timeouts, one answered step (resets), 3 more: ERROR, exit 5."""
    ros_params = ['sim.duration:=1.0', 'sim.step_timeout:=0.2', 'safety.max_step_timeouts:=3']
    plant, received, cmd, dist = _plant_with_probe_peers(ros, ros_params)
    started = time.monotonic()
    ros.spin_until(lambda: any(stamp(m) == 2 * DT_NS for m in received['odom']), 5.0,
                   'odom 2 after two timeouts')
    cmd.publish(conv.wrench_from_tau([1.0, 0.0, 0.0], 2 * DT_NS))
    dist.publish(conv.wrench_from_disturbance([0.0] * 5, 2 * DT_NS))
    answered = time.time()              # the log's clock (ROS time = system time)
    assert ros.wait_exit(plant, 10.0) == 5, plant.output()
    exited = time.monotonic() - started
    error_at = re.search(r'\[ERROR\] \[(\d+\.\d+)\]', plant.output())
    assert error_at, plant.output()
    gave_up = float(error_at.group(1)) - answered
    print(f'gave up {gave_up:.2f} s after the last answered step, exited {exited:.2f} s after '
          'step 2 was published')
    assert 3 * 0.2 <= gave_up < 3 * 0.2 + 0.5     # three timeouts, a watchdog period each
    level, message, values = _final(received, plant, ros)
    assert level == diagnostics.ERROR and values['run_status'] == 'gave_up'
    assert (values['timeouts'], values['consecutive_timeouts'], values['exit_code']) \
        == ('5', '3', '5')
    errors = [line for line in plant.output().splitlines() if '[ERROR]' in line]
    assert len(errors) == 1, plant.output()
    assert re.search(r'step 5 \(t = 0\.050 s\): no wrench_cmd and disturbance within '
                     r'sim\.step_timeout = 0\.2 s: 3 consecutive step timeouts '
                     r'\(safety\.max_step_timeouts = 3\); giving up', errors[0]), errors[0]


# --- path_guidance: the odometry gap -------------------------------------------------------------

@pytest.mark.ros
def test_guidance_reacquires_p_after_a_realtime_odometry_gap(ros):
    """A vehicle at half u_r, 3 s without odometry: P back at the vehicle, not u_r * 3 s on."""
    ros_params = ['sim.mode:=realtime']
    scenario = scenario_of(ros_params)
    path, u_r = scenario.path, scenario.guidance.reference_speed
    errors, diag = ros.collect('path_error'), ros.collect('diagnostics')
    odom = ros.publisher('odom')
    guidance = ros.start('path_guidance', ros_params)
    for endpoint in (odom, errors, diag):
        ros.wait_matched(endpoint, timeout=START_TIMEOUT)
    varpi = scenario.initial_path_parameter()
    t0 = time.monotonic()

    def send(msg_state, ns=None):
        ns = ros.node.get_clock().now().nanoseconds if ns is None else ns
        odom.publish(conv.odometry_from_state(msg_state, ns))
        ros.spin_for(0.02)
        return ns

    def state_at(elapsed):           # on the path, moving along it at u_r / 2
        v = advance_parameter(path, varpi, u_r / 2.0, elapsed)
        (x, y, z), (dx, dy, dz), _ = path.derivatives(v)
        return [x, y, z, -math.atan2(dz, math.hypot(dx, dy)), math.atan2(dy, dx),
                u_r / 2.0, 0.0, 0.0, 0.0, 0.0], v

    while time.monotonic() - t0 < 1.0:
        last_before = send(state_at(time.monotonic() - t0)[0])
    bad = state_at(1.0)[0]
    bad[2] = math.nan
    send(bad)                                                   # refused, not answered
    send(state_at(1.0)[0], ros.node.get_clock().now().nanoseconds + 10 * conv.NS_PER_S)
    ros.spin_for(3.0)                                           # the gap
    state, vehicle_varpi = state_at(time.monotonic() - t0)
    after = send(state)
    ros.spin_until(lambda: any(abs(round(m.data[0] * 1e9) - after) < 1000 for m in errors),
                   5.0, 'the answer after the gap')     # wall-clock seconds: 1 us in a double
    by_stamp = {round(m.data[0] * 1e9): conv.path_error_from_message(m)[1] for m in errors}
    before = by_stamp[min(by_stamp, key=lambda ns: abs(ns - last_before))]
    err = by_stamp[min(by_stamp, key=lambda ns: abs(ns - after))]
    distance_before = math.dist((0, 0, 0), before[:3])
    distance_after = math.dist((0, 0, 0), err[:3])
    wall_time_p = advance_parameter(path, before.path_parameter, u_r, (after - last_before) * 1e-9)
    by_wall_time = path_errors(path, wall_time_p, state, u_r)
    print(f'|(s, e, h)| {distance_before:.3f} m before the gap, {distance_after:.6f} m after '
          f'(advancing P by wall time: {math.dist((0, 0, 0), by_wall_time[:3]):.3f} m, '
          f'h {by_wall_time.h:.3f} m)')
    assert distance_before > 0.3                    # P had run ahead of the slow vehicle
    assert distance_after < 1e-3 and abs(err.h) < 1e-3 and abs(err.s) < 1e-3
    assert err.path_parameter == pytest.approx(vehicle_varpi, abs=1e-4)
    assert math.dist((0, 0, 0), by_wall_time[:3]) > 2.0
    ros.spin_until(lambda: any(v.get('reacquisitions') == '1'
                               for _, _, v in statuses(diag, 'path_guidance')), 5.0,
                   'the re-acquisition in the diagnostics')
    values = statuses(diag, 'path_guidance')[-1][2]
    assert (values['refused_non_finite'], values['refused_stamp_future']) == ('1', '1')
    out = guidance.output()
    assert re.search(r'INFO.*odometry gap of 3\.\d+ s \(more than safety\.input_timeout = '
                     r'0\.5 s\): P re-acquired from the vehicle position, path parameter '
                     r'\d+\.\d+ -> \d+\.\d+ \(re-acquisition 1\)', out), out


# --- SIGINT before the end ----------------------------------------------------------------------

@pytest.mark.ros
def test_sigint_before_the_end_is_reported_by_each_node_and_the_plant_diagnostics(ros):
    """Five answered steps, then SIGINT: 'stopped early at t = 0.050 s', run_status."""
    received = {key: ros.collect(key) for key in ('odom', 'diagnostics', 'path_error')}
    cmd = ros.publisher('wrench_cmd')
    followers = [ros.start(name) for name in ('path_guidance', 'disturbance_generator')]
    plant = ros.start('plant_sim', ['sim.wait_for_odom_subscribers:=3',
                                    'sim.step_timeout:=30.0'])
    ros.wait_matched(cmd, timeout=START_TIMEOUT)
    ros.wait_matched(received['diagnostics'], 3, timeout=START_TIMEOUT)
    for k in range(5):
        ros.spin_until(lambda n=k * DT_NS: any(stamp(m) == n for m in received['odom']),
                       START_TIMEOUT, f'odom {k}')
        cmd.publish(conv.wrench_from_tau([100.0, 0.0, 0.0], k * DT_NS))
    ros.spin_until(lambda: any(stamp(m) == 5 * DT_NS for m in received['odom'])
                   and any(round(m.data[0] * 1e9) == 5 * DT_NS for m in received['path_error']),
                   10.0, 'step 5 and its path error')
    plant.popen.send_signal(signal.SIGINT)
    assert ros.wait_exit(plant, 10.0) == 0, plant.output()
    level, message, values = _final(received, plant, ros)
    assert (level, message) == (diagnostics.WARN,
                                'stopped early at t = 0.050 s of sim.duration = 200 s')
    assert (values['run_status'], values['exit_code'], values['step']) == ('interrupted', '0',
                                                                         '5')
    assert re.search(r'WARN.*stopped early at t = 0\.050 s of sim\.duration = 200 s \(SIGINT\)',
                     plant.output()), plant.output()
    for process in followers:
        assert process.stop() == 0, process.output()
        assert 'stopped early at t = 0.050 s' in process.output(), process.output()
