"""Realtime benchmark: ``python -m auv_nacfb.bench_realtime [--duration 30] [--busy N]``.

Starts the realtime graph (the node executables ``plant_sim``, ``path_guidance``,
``nacfb_controller``, ``disturbance_generator`` with the package's default parameter files
plus ``-p sim.mode:=realtime -p sim.duration:=<duration>``, disturbance on) in a private
ROS domain (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) and reads the plant's samples
(``auv_nacfb.ros.latency``) at its end. It prints, per run:

* odometry-to-command latency: from the plant's publication of ``/auv/odom`` stamped t_k to
  its receipt of ``/auv/wrench_cmd`` stamped t_k, on the plant's steady clock (p50/p99/max);
* the stale fraction: the steps whose applied command was not the one stamped for the
  previous state (older than one step), i.e. ``deadline_misses / steps``;
* the timer jitter of the plant's step: the error of each tick period against dt (p99, max);

then the floor, measured in the same invocation after the graph, on the same machine and
load, with the contract's QoS: a bare-rclpy ping-pong (``auv_nacfb/bench_pingpong.py``, two
processes, Odometry -> WrenchStamped, no auv_nacfb code) at the same dt.

``--busy N`` starts N busy-loop processes (``python -c 'while True: pass'``) for the whole
benchmark and stops them at its end; ``--env NAME=VALUE`` passes a variable to the node
processes (for A/B runs: ``AUV_NACFB_EXECUTOR``, ``AUV_NACFB_RT_PRIORITY``, ...). Every
process the benchmark starts is stopped by its PID (SIGINT, grace, SIGKILL), also on a
failure. Timing figures belong here, not in unit tests: machines are noisy.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from auv_nacfb.config import default_config_files
from auv_nacfb.contract import load_contract
from auv_nacfb.launch.fastdds_shm import clean_fastdds_segments, fastdds_locks_of
from auv_nacfb.locate import find_executable
from auv_nacfb.ros.latency import ENV_FILE

#: Issue 8 item 7 targets at 100 Hz on 2 idle cores.
TARGET_STALE_FRACTION = 0.01
TARGET_P99_MS = 5.0
NODES = ('disturbance_generator', 'path_guidance', 'nacfb_controller', 'plant_sim')
PINGPONG = Path(__file__).with_name('bench_pingpong.py')
#: Domain ids of the benchmark (the test harness takes 1..101), claimed by flock.
DOMAIN_IDS = range(150, 200)
DOMAIN_LOCKS = Path('/tmp/auv_nacfb_ros_domains')
GRACE_S = 5.0
STARTUP_S = 30.0     # wall time allowed on top of the duration (imports, discovery)


def lock_free_domain(candidates: Iterable[int]) -> tuple[int, Any] | None:
    """Return the first of ``candidates`` no other process holds, and its lock; or None.

    A domain is held by an exclusive flock on ``DOMAIN_LOCKS/<id>.lock`` (closing the
    returned file releases it): the benchmarks and the test harness share the files, so
    two of them never run in one ROS domain.
    """
    DOMAIN_LOCKS.mkdir(exist_ok=True)
    for domain_id in candidates:
        lock = (DOMAIN_LOCKS / f'{domain_id}.lock').open('w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            continue
        return domain_id, lock
    return None


@contextlib.contextmanager
def claimed_domain() -> Iterator[int]:
    """Yield a ROS domain id in :data:`DOMAIN_IDS` that no other benchmark holds."""
    claimed = lock_free_domain(DOMAIN_IDS)
    if claimed is None:
        raise RuntimeError(f'every ROS domain in {DOMAIN_IDS} is held ({DOMAIN_LOCKS})')
    domain_id, lock = claimed
    try:
        yield domain_id
    finally:
        lock.close()


class Processes:
    """The processes the benchmark started; :meth:`stop_all` stops them by PID."""

    def __init__(self, env: Mapping[str, str], log_dir: Path) -> None:
        self.env = dict(env)
        self.log_dir = log_dir
        self.started: list[tuple[str, subprocess.Popen]] = []
        self.shm_locks: set[str] = set()

    def start(self, name: str, command: Sequence[str],
              env: Mapping[str, str] | None = None) -> subprocess.Popen:
        """Start ``command``; its output goes to ``<log_dir>/<name>.log``."""
        log = self.log_dir / f'{name}-{len(self.started)}.log'
        with log.open('wb') as sink:
            popen = subprocess.Popen(list(command), stdout=sink, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=dict(self.env, **(env or {})))
        self.started.append((name, popen))
        return popen

    def stop(self, popen: subprocess.Popen) -> int:
        """SIGINT, :data:`GRACE_S`, then SIGKILL; returns the exit code."""
        if popen.poll() is None:
            self.shm_locks |= fastdds_locks_of(popen.pid)
            popen.send_signal(signal.SIGINT)
            try:
                return popen.wait(GRACE_S)
            except subprocess.TimeoutExpired:
                popen.kill()
        return popen.wait(GRACE_S)

    def stop_all(self) -> None:
        """Stop every process still running, newest first; remove their orphaned segments."""
        for _, popen in reversed(self.started):
            self.stop(popen)
        clean_fastdds_segments(self.shm_locks)


@contextlib.contextmanager
def isolated_processes(work: Path) -> Iterator[Processes]:
    """Yield :class:`Processes` in a claimed ROS domain; stop every one of them at the end.

    The processes get ``ROS_DOMAIN_ID`` of :func:`claimed_domain`,
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and unbuffered output, and their logs go to
    ``work`` (created). On leaving, also on an exception, every process still running is
    stopped by its PID (:meth:`Processes.stop_all`), then the domain is released.
    """
    work.mkdir(parents=True, exist_ok=True)
    with claimed_domain() as domain_id:
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id),
                   ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', PYTHONUNBUFFERED='1',
                   RCUTILS_COLORIZED_OUTPUT='0')
        env.pop(ENV_FILE, None)
        procs = Processes(env, work)
        try:
            yield procs
        finally:
            procs.stop_all()


def _ms(values: np.ndarray, q: float) -> float:
    return float(np.percentile(values, q)) / 1e6 if len(values) else float('nan')


def analyse(path: Path) -> dict[str, Any]:
    """Figures of one samples file (``auv_nacfb.ros.latency`` / bench_pingpong format)."""
    with np.load(path) as data:
        published, received, ticks = data['published'], data['received'], data['ticks']
        step_ns = int(data['step_ns'])
    first_receipt: dict[int, int] = {}
    for stamp, ns in received.tolist():
        first_receipt.setdefault(stamp, ns)
    latency = np.array([first_receipt[stamp] - ns for stamp, ns in published.tolist()
                        if stamp in first_receipt], dtype=np.int64)
    periods_error = np.abs(np.diff(ticks[:, 1]) - step_ns)
    steps = len(ticks)
    stale = int(steps - ticks[:, 0].sum())
    answered = [i for i, (stamp, _) in enumerate(published.tolist()) if stamp in first_receipt]
    # the steps before the first answer: the graph still matching (counted as stale too)
    first = answered[0] if answered else steps
    return {'steps': steps, 'published': len(published), 'answered': len(latency),
            'first_answered_step': first,
            'latency_ms': {'p50': _ms(latency, 50), 'p99': _ms(latency, 99),
                           'max': _ms(latency, 100)},
            'stale_steps': stale, 'stale_fraction': stale / steps if steps else float('nan'),
            'tick_error_ms': {'p99': _ms(periods_error, 99), 'max': _ms(periods_error, 100)}}


def _loadavg() -> str:
    try:
        return Path('/proc/loadavg').read_text().strip()
    except OSError:
        return 'unknown'


def run_graph(procs: Processes, duration: float, work: Path, index: int,
              node_env: Mapping[str, str]) -> dict[str, Any]:
    """Run the realtime graph for ``duration`` s of wall time; return the plant's figures."""
    samples = work / f'graph-{index}.npz'
    common = ['--ros-args', '-r', f'__ns:={load_contract().default_namespace}']
    for path in default_config_files():
        common += ['--params-file', str(path)]
    common += ['-p', 'sim.mode:=realtime', '-p', f'sim.duration:={float(duration)!r}',
               '-p', 'disturbance.enabled:=true']
    popens = {}
    for name in NODES:
        env = dict(node_env, **({ENV_FILE: str(samples)} if name == 'plant_sim' else {}))
        popens[name] = procs.start(name, [str(find_executable(name)), *common], env)
    try:
        code = popens['plant_sim'].wait(duration + STARTUP_S)
    except subprocess.TimeoutExpired:
        code = None
    for name in reversed(NODES):
        procs.stop(popens[name])
    if code != 0 or not samples.exists():
        raise RuntimeError(f'plant_sim ended with {code} without samples; logs in {work}')
    return analyse(samples)


def run_floor(procs: Processes, duration: float, dt: float, work: Path, index: int,
              executor: str) -> dict[str, Any]:
    """Run the bare-rclpy ping-pong for ``duration`` s at ``dt``; return its figures."""
    out = work / f'pingpong-{index}.npz'
    qos = load_contract().topic('odom').qos
    args = ['--reliability', str(qos['reliability']), '--depth', str(qos['depth']),
            '--executor', executor]
    echo = procs.start('echo', [sys.executable, str(PINGPONG), 'echo', *args])
    ping = procs.start('ping', [sys.executable, str(PINGPONG), 'ping', *args, '--dt', str(dt),
                                '--steps', str(round(duration / dt)), '--out', str(out)])
    try:
        code = ping.wait(duration + STARTUP_S)
    except subprocess.TimeoutExpired:
        code = None
    procs.stop(ping)
    procs.stop(echo)
    if code != 0 or not out.exists():
        raise RuntimeError(f'ping-pong ended with {code} without samples; logs in {work}')
    return analyse(out)


def _line(label: str, figures: Mapping[str, Any]) -> str:
    lat, tick = figures['latency_ms'], figures['tick_error_ms']
    return (f'  {label:10s} latency p50 {lat["p50"]:6.2f}  p99 {lat["p99"]:6.2f}  '
            f'max {lat["max"]:7.2f} ms | stale {100 * figures["stale_fraction"]:6.2f} % '
            f'({figures["stale_steps"]}/{figures["steps"]}, first answer at step '
            f'{figures["first_answered_step"]}) | tick error p99 '
            f'{tick["p99"]:5.2f} max {tick["max"]:6.2f} ms')


def _spread(runs: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
    keys = {'latency_p50_ms': lambda f: f['latency_ms']['p50'],
            'latency_p99_ms': lambda f: f['latency_ms']['p99'],
            'latency_max_ms': lambda f: f['latency_ms']['max'],
            'stale_fraction': lambda f: f['stale_fraction'],
            'tick_error_p99_ms': lambda f: f['tick_error_ms']['p99']}
    return {key: [float(np.min([get(f) for f in runs])), float(np.median([get(f) for f in runs])),
                  float(np.max([get(f) for f in runs]))] for key, get in keys.items()}


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; print the figures (and write them to ``--json``)."""
    parser = argparse.ArgumentParser(prog='python -m auv_nacfb.bench_realtime',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=30.0,
                        help='wall seconds of each realtime graph run (default 30)')
    parser.add_argument('--repeat', type=int, default=1, help='graph runs (default 1)')
    parser.add_argument('--busy', type=int, default=0,
                        help='busy-loop processes to run meanwhile (default 0)')
    parser.add_argument('--floor-duration', type=float, default=None,
                        help='wall seconds of the ping-pong floor (default: --duration; 0: skip)')
    parser.add_argument('--env', action='append', default=[], metavar='NAME=VALUE',
                        help='environment variable for the node processes (repeatable)')
    parser.add_argument('--json', type=Path, default=None, help='write the figures here')
    parser.add_argument('--keep', type=Path, default=None,
                        help='keep the logs and samples in this directory')
    args = parser.parse_args(argv)
    node_env = dict(item.split('=', 1) for item in args.env)
    floor_s = args.duration if args.floor_duration is None else args.floor_duration
    dt = 0.01   # paper_spiral.yaml's sim.dt; the graph runs with the default files
    report: dict[str, Any] = {
        'python': platform.python_version(), 'cpus': os.cpu_count(), 'busy': args.busy,
        'duration_s': args.duration, 'env': node_env, 'loadavg_before': _loadavg()}
    print(f'realtime graph at {1 / dt:g} Hz, {args.repeat} x {args.duration:g} s, '
          f'{os.cpu_count()} CPUs, {args.busy} busy loop(s), env {node_env or "-"}; '
          f'loadavg {report["loadavg_before"]}')
    with contextlib.ExitStack() as stack:
        work = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        procs = stack.enter_context(isolated_processes(work))
        for _ in range(args.busy):
            procs.start('busy', [sys.executable, '-c', 'while True: pass'])
        if args.busy:
            time.sleep(1.0)
        runs = []
        for index in range(args.repeat):
            figures = run_graph(procs, args.duration, work, index, node_env)
            runs.append(figures)
            print(_line(f'graph {index + 1}', figures), flush=True)
        report['graph'] = runs
        if args.repeat > 1:
            report['graph_spread_min_median_max'] = _spread(runs)
        if floor_s > 0:
            executor = node_env.get('AUV_NACFB_EXECUTOR', 'events')
            floor = run_floor(procs, floor_s, dt, work, 0, executor)
            report['floor'] = dict(floor, executor=executor)
            print(_line('floor', floor) + f' ({executor} executor)')
        report['loadavg_after'] = _loadavg()
    if args.repeat > 1:
        spread = report['graph_spread_min_median_max']
        print('  spread (min / median / max): ' + '; '.join(
            f'{key} {lo:.3g} / {mid:.3g} / {hi:.3g}' for key, (lo, mid, hi) in spread.items()))
    worst = max(runs, key=lambda f: f['latency_ms']['p99'])
    ok = (all(f['stale_fraction'] <= TARGET_STALE_FRACTION for f in runs)
          and worst['latency_ms']['p99'] <= TARGET_P99_MS)
    print(f'  loadavg after {report["loadavg_after"]}; target (stale <= '
          f'{100 * TARGET_STALE_FRACTION:g} %, p99 <= {TARGET_P99_MS:g} ms, idle): '
          f'{"met" if ok else "NOT met"}')
    report['target_met'] = ok
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + '\n', encoding='utf-8')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
