"""Bags that grow linearly with the run, and bag tools whose memory does not grow with the bag.

The trail is bounded (``bag.viewer.Trail``), so a bag's bytes per simulated second hold
whatever the run's length; the reader, ``info`` and ``export`` stream the bag
(tracemalloc peaks of two bag lengths). No wall-time assertions.
"""

from __future__ import annotations

import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer
from test_bag import desired_path, synthetic_log
from test_bag_tools import METADATA, messages

from auv_nacfb.bag import export as export_module
from auv_nacfb.bag import reader as reader_module
from auv_nacfb.bag.bench import bag_figures
from auv_nacfb.bag.cdr import PathLayouts
from auv_nacfb.bag.export import Unwrap, export_bag
from auv_nacfb.bag.info import bag_info
from auv_nacfb.bag.reader import read_run_bag
from auv_nacfb.bag.viewer import (
    TRAIL_MAX_POSES,
    TRAIL_POINT_PERIOD_NS,
    TRAIL_RECENT_POSES,
    Trail,
)
from auv_nacfb.bag.writer import typestore, write_run_bag
from auv_nacfb.contract import load_contract
from auv_nacfb.core.runlog import RunLog

ARRAYS = ('t', 'state', 'path_error', 'tau_cmd', 'tau_applied', 'disturbance', 'telemetry')


def _log(rows: int, dt: float) -> RunLog:
    """Return the synthetic run of test_bag, ``rows`` rows ``dt`` apart."""
    log = synthetic_log(rows=rows, unused=0)
    log.t[:] = np.arange(rows) * dt
    return log


def _bag(path: Path, rows: int, dt: float = 0.01, viewer: bool = True) -> Path:
    return write_run_bag(path, _log(rows, dt), desired_path(), METADATA, viewer=viewer)


def _bag_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.iterdir())


def assert_logs_equal(ours: RunLog, theirs: RunLog) -> None:
    """Every array and label of two logs equal (NaN where NaN)."""
    assert ours.n == theirs.n
    assert ours.telemetry_labels == theirs.telemetry_labels
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)


# --- the trail -----------------------------------------------------------------------------------

def _poses(raw: bytes) -> list:
    return typestore().deserialize_cdr(raw, 'nav_msgs/msg/Path').poses


def _stamp(pose) -> int:
    return pose.header.stamp.sec * 10**9 + pose.header.stamp.nanosec


def test_trail_keeps_the_last_minute_and_a_decimated_past() -> None:
    """At most TRAIL_MAX_POSES poses, from t = 0, the recent ones every 0.5 s, in order."""
    trail = Trail('world_ned')
    sizes = []
    for k in range(2 * 3000):    # 3000 s of points, one per 0.5 s
        ns = k * TRAIL_POINT_PERIOD_NS
        trail.add(ns, (float(k), 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
        assert len(trail) <= TRAIL_MAX_POSES
        if k % 200 == 0:
            sizes.append(len(trail.message(ns)))
    current = (6000 * TRAIL_POINT_PERIOD_NS - 1, (6000.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0))
    poses = _poses(trail.message(current[0], current))
    stamps = [_stamp(p) for p in poses]
    assert stamps[0] == 0 and stamps[-1] == current[0]
    assert all(a < b for a, b in zip(stamps, stamps[1:], strict=False))
    recent = stamps[-1 - TRAIL_RECENT_POSES:-1]
    assert np.all(np.diff(recent) == TRAIL_POINT_PERIOD_NS)
    assert [p.pose.position.x for p in poses[-1 - TRAIL_RECENT_POSES:]] == [
        float(k) for k in range(6000 - TRAIL_RECENT_POSES, 6001)]
    # the message never grows past TRAIL_MAX_POSES poses: the old full trail of 3000 s
    # would be 6000 poses
    bound = len(PathLayouts('world_ned').message(0, TRAIL_MAX_POSES, bytes(
        PathLayouts('world_ned').elements_size(TRAIL_MAX_POSES))))
    assert max(sizes) <= bound
    assert trail.older_period_ns > TRAIL_POINT_PERIOD_NS
    with pytest.raises(ValueError, match='recent'):
        Trail('world_ned', max_poses=10, recent=9)


def test_trail_message_size_does_not_grow_with_the_run(tmp_path: Path) -> None:
    """The trail messages of a 2000 s bag are no larger than those of a 400 s one.

    The rows are 0.1 s apart (the viewer topics decimate by stamp, so the trail is that of
    any dt), which keeps the bags small.
    """
    largest = {}
    for seconds in (400, 2000):
        bag = _bag(tmp_path / f'run{seconds}', rows=10 * seconds, dt=0.1)
        trail = messages(bag, '/auv/trail')
        assert len(trail) == seconds + 1      # every second and the last row
        largest[seconds] = max(len(raw) for _, raw, _ in trail)
        last = trail[-1][2].poses
        assert len(last) <= TRAIL_MAX_POSES + 1
        assert _stamp(last[0]) == 0 and _stamp(last[-1]) == trail[-1][0]
    assert largest[2000] == largest[400]


def test_bag_bytes_per_simulated_second_hold_from_400_to_2000_s(tmp_path: Path) -> None:
    """Bytes per simulated second of a 400 s and a 2000 s viewer bag within 10 %.

    With the old trail (every point so far in each message) the 2000 s bag was 3.2 times
    the bytes per second of the 400 s one at these 10 Hz rows.
    """
    rates = [_bag_bytes(_bag(tmp_path / f'run{s}', rows=10 * s, dt=0.1)) / s
             for s in (400, 2000)]
    assert max(rates) / min(rates) - 1.0 < 0.10, rates


# --- streaming readers ---------------------------------------------------------------------------

def _rewrite(source: Path, target: Path, edit) -> Path:
    """Copy a bag message by message; ``edit(topic, messages)`` changes a topic's list."""
    store = typestore()
    with AnyReader([source], default_typestore=store) as reader:
        topics: dict[str, list[tuple[int, bytes]]] = {}
        for connection, timestamp, raw in reader.messages():
            topics.setdefault(connection.topic, []).append((timestamp, bytes(raw)))
        types = {c.topic: c.msgtype for c in reader.connections}
    with Writer(target, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, types[topic], typestore=store)
                       for topic in topics}
        records = [(t, topic, raw) for topic, items in topics.items()
                   for t, raw in edit(topic, items)]
        for t, topic, raw in sorted(records, key=lambda record: record[0]):
            writer.write(connections[topic], t, raw)
    return target


@pytest.fixture(scope='module')
def plain_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Write a viewer bag of 1200 rows (several READ_BLOCKs of 64, as below)."""
    return _bag(tmp_path_factory.mktemp('memory') / 'run', rows=1200)


def test_streamed_read_equals_the_whole_read(plain_bag: Path,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocks of 64 messages (and the default) give the log of the read that holds them all."""
    whole = []
    monkeypatch.setattr(reader_module, '_read_streamed',
                        lambda *args: (_ for _ in ()).throw(reader_module._OdometryUnordered))
    whole.append(read_run_bag(plain_bag).log)
    monkeypatch.undo()
    streamed = read_run_bag(plain_bag).log
    monkeypatch.setattr(reader_module, 'READ_BLOCK', 64)
    small = read_run_bag(plain_bag).log
    assert_logs_equal(streamed, whole[0])
    assert_logs_equal(small, whole[0])


def test_repeated_and_reordered_odometry_read_as_before(tmp_path: Path, plain_bag: Path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """A repeated odometry stamp keeps one row; odometry going backwards is read whole."""
    monkeypatch.setattr(reader_module, 'READ_BLOCK', 64)
    expected = read_run_bag(plain_bag).log

    def repeat(topic: str, items: list) -> list:
        if topic != '/auv/odom':
            return items
        return [item for k, item in enumerate(items) for _ in range(2 if k % 97 == 5 else 1)]

    def swap(topic: str, items: list) -> list:
        if topic != '/auv/odom':
            return items
        items = list(items)
        for k in (100, 700):     # stamps k + 1, k at log times k, k + 1
            (ta, a), (tb, b) = items[k], items[k + 1]
            items[k], items[k + 1] = (ta, b), (tb, a)
        return items

    assert_logs_equal(read_run_bag(_rewrite(plain_bag, tmp_path / 'repeat', repeat)).log,
                      expected)
    whole = []
    original = reader_module._read_whole
    monkeypatch.setattr(reader_module, '_read_whole',
                        lambda *args: whole.append(1) or original(*args))
    assert_logs_equal(read_run_bag(_rewrite(plain_bag, tmp_path / 'swap', swap)).log, expected)
    assert whole == [1]


def test_unwrap_in_blocks_equals_numpy() -> None:
    """Unwrap over blocks of any size gives np.unwrap's floats of the whole series."""
    rng = np.random.default_rng(5)
    series = np.angle(np.exp(1j * np.cumsum(rng.normal(scale=1.2, size=1000))))
    for size in (1, 7, 999, 1000):
        unwrap = Unwrap()
        blocks = [unwrap(series[k:k + size]) for k in range(0, len(series), size)]
        np.testing.assert_array_equal(np.concatenate(blocks), np.unwrap(series))


def test_export_in_blocks_equals_one_block(tmp_path: Path, plain_bag: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """Exporting 64 messages at a time writes the same files; psi is the reader's."""
    one = export_bag(plain_bag, tmp_path / 'one')
    monkeypatch.setattr(export_module, 'READ_BLOCK', 64)
    blocks = export_bag(plain_bag, tmp_path / 'blocks')
    assert one == blocks
    for name in sorted(p.name for p in (tmp_path / 'one').iterdir()):
        assert (tmp_path / 'one' / name).read_bytes() == (tmp_path / 'blocks' / name).read_bytes()
    psi = np.loadtxt(tmp_path / 'blocks' / 'odom.csv', delimiter=',', skiprows=1)[:, 11]
    np.testing.assert_array_equal(psi, read_run_bag(plain_bag).log.state[:, 4])


def test_a_bag_with_the_old_full_trail_still_reads(tmp_path: Path, plain_bag: Path) -> None:
    """A bag of an earlier version (every trail point in each message): info and export."""
    layouts = PathLayouts(load_contract().topic('trail').frame_id)

    def full_trail(topic: str, items: list) -> list:
        if topic != '/auv/trail':
            return items
        sec, nanosec = np.divmod(np.arange(0, 1200, 50) * 10_000_000, 10**9)
        poses = np.tile([1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0], (len(sec), 1))
        elements = layouts.elements(0, sec, nanosec, poses)
        return [(t, layouts.message(t, 1 + int(t // 500_000_000), elements)) for t, _ in items]

    old = _rewrite(plain_bag, tmp_path / 'old', full_trail)
    assert len(messages(old, '/auv/trail')[-1][2].poses) == 24
    info = bag_info(old)
    assert info['counts_agree'] and info['rows'] == 1200
    assert info['kpi'] == bag_info(plain_bag)['kpi']
    written = export_bag(old, tmp_path / 'export')
    assert written['odom.csv'] == 1200 and written['skipped: /auv/trail'] == 13


def _peak(func) -> int:
    """Return the tracemalloc peak of ``func()``, bytes."""
    tracemalloc.start()
    try:
        func()
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_reader_info_and_export_stream(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Peak memory of a 10x longer bag: export the same, info and read by the arrays only.

    The bags hold about 1.7 kB per row; the log is 8 bytes per value (33 + 16 values per
    row, 33 without the telemetry info leaves out). Blocks of 256 messages, so that both
    bags fill them (the buffer is the same for both). Loose bounds: reading everything into
    memory, as before, costs about twice the bag.
    """
    monkeypatch.setattr(reader_module, 'READ_BLOCK', 256)
    monkeypatch.setattr(export_module, 'READ_BLOCK', 256)
    rows = {'short': 2000, 'long': 20000}
    bags = {key: _bag(tmp_path / key, rows=n, viewer=False) for key, n in rows.items()}
    grown = rows['long'] - rows['short']
    bag_growth = _bag_bytes(bags['long']) - _bag_bytes(bags['short'])
    assert bag_growth > grown * 1500
    peaks = {key: {'export': _peak(lambda b=bag, k=key: export_bag(b, tmp_path / f'x{k}')),
                   'info': _peak(lambda b=bag: bag_info(b)),
                   'read': _peak(lambda b=bag: read_run_bag(b))}
             for key, bag in bags.items()}
    growth = {tool: peaks['long'][tool] - peaks['short'][tool] for tool in peaks['long']}
    assert growth['export'] < 0.05 * bag_growth, (growth, peaks)
    assert growth['info'] < 1.5 * 8 * 33 * grown, (growth, peaks)
    assert growth['read'] < 1.5 * 8 * 49 * grown, (growth, peaks)


def test_bag_figures_report_bytes_per_second_and_peak_memory() -> None:
    """The benchmark's figures: two short sims in child processes."""
    figures = bag_figures(durations=(1.0, 2.0))
    assert figures['durations_s'] == [1.0, 2.0] and not figures['figures']
    assert set(figures['bag_bytes']) == {'1', '2'}
    for key in ('1', '2'):
        assert figures['bag_bytes_per_sim_s'][key] == figures['bag_bytes'][key] / float(key)
        assert figures['peak_rss_bytes'][key] > 10 * 2**20
    assert figures['peak_rss_longest_bytes'] == figures['peak_rss_bytes']['2']
    assert figures['bytes_per_sim_s_spread'] >= 0.0


@pytest.mark.parametrize('streamed', [True, False])
def test_telemetry_can_be_left_out_or_chosen(plain_bag: Path, monkeypatch: pytest.MonkeyPatch,
                                             streamed: bool) -> None:
    """telemetry=False: no columns; a label list: those the bag has, in its order."""
    if not streamed:     # the whole read (odometry going backwards) selects the same
        monkeypatch.setattr(reader_module, '_read_streamed', lambda *args: (
            _ for _ in ()).throw(reader_module._OdometryUnordered))
    full = read_run_bag(plain_bag).log
    none = read_run_bag(plain_bag, telemetry=False).log
    assert none.telemetry_labels == () and none.telemetry.shape == (full.n, 0)
    chosen = read_run_bag(plain_bag, telemetry=('est_q', 'no_such_label', 'u_c')).log
    assert chosen.telemetry_labels == ('est_q', 'u_c')
    columns = [full.telemetry_labels.index(name) for name in ('est_q', 'u_c')]
    np.testing.assert_array_equal(chosen.telemetry, full.telemetry[:, columns])
    for log in (none, chosen):
        for name in ARRAYS[:-1]:
            np.testing.assert_array_equal(getattr(log, name), getattr(full, name))
