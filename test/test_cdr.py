"""bag/cdr.py: the layouts' offsets, and parsing what a layout packs or rosbags serialises."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from auv_nacfb.bag.cdr import (
    CdrLayout,
    PathLayouts,
    array_t_ns,
    array_value,
    float64_multi_array_layout,
    header_stamp_ns,
    marker_array_layout,
    odometry_layout,
    odometry_pose,
    tf_message_layout,
    wrench_stamped_layout,
)
from auv_nacfb.bag.viewer import TARGET_MARKER, VEHICLE_MARKER
from auv_nacfb.bag.writer import typestore

STORE = typestore()
TYPES = STORE.types
SEC, NANOSEC = 12, 345_678_901
STAMP_NS = SEC * 1_000_000_000 + NANOSEC
POSE = (1.5, -2.25, 30.0, 0.1, -0.2, 0.3, 0.9)
LABELS = ('t', 's', 'e', 'h', 'path_parameter')
DATA = (2.53, 0.5, -1.25, 3.0, 17.75)
FRAME_IDS = [('world_ned', 'base_link_frd'), ('', ''), ('a', 'bc'), ('abc', ''),
             ('x' * 13, 'y' * 6)]


def _header(frame_id: str = 'world_ned', sec: int = SEC, nanosec: int = NANOSEC) -> object:
    return TYPES['std_msgs/msg/Header'](
        stamp=TYPES['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
        frame_id=frame_id)


def _vector(x: float, y: float, z: float) -> object:
    return TYPES['geometry_msgs/msg/Vector3'](x=x, y=y, z=z)


def serialized_odometry(frame_id: str, child_frame_id: str, pose: tuple = POSE, *,
                        little_endian: bool = True, sec: int = SEC,
                        nanosec: int = NANOSEC) -> bytes:
    """Serialise a nav_msgs/Odometry with rosbags (random covariances, a twist)."""
    x, y, z, qx, qy, qz, qw = pose
    covariance = np.random.default_rng(0).normal(size=36)
    message = TYPES['nav_msgs/msg/Odometry'](
        header=_header(frame_id, sec, nanosec), child_frame_id=child_frame_id,
        pose=TYPES['geometry_msgs/msg/PoseWithCovariance'](
            pose=TYPES['geometry_msgs/msg/Pose'](
                position=TYPES['geometry_msgs/msg/Point'](x=x, y=y, z=z),
                orientation=TYPES['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw)),
            covariance=covariance),
        twist=TYPES['geometry_msgs/msg/TwistWithCovariance'](
            twist=TYPES['geometry_msgs/msg/Twist'](linear=_vector(1.0, 0.0, 0.0),
                                                   angular=_vector(0.0, 0.1, 0.2)),
            covariance=covariance))
    return bytes(STORE.serialize_cdr(message, 'nav_msgs/msg/Odometry',
                                     little_endian=little_endian))


def serialized_array(dims: list[tuple[str, int, int]], data: tuple, *,
                     little_endian: bool = True, data_offset: int = 0) -> bytes:
    """Serialise a std_msgs/Float64MultiArray with rosbags."""
    message = TYPES['std_msgs/msg/Float64MultiArray'](
        layout=TYPES['std_msgs/msg/MultiArrayLayout'](
            dim=[TYPES['std_msgs/msg/MultiArrayDimension'](label=label, size=size,
                                                           stride=stride)
                 for label, size, stride in dims],
            data_offset=data_offset),
        data=np.array(data, dtype=np.float64))
    return bytes(STORE.serialize_cdr(message, 'std_msgs/msg/Float64MultiArray',
                                     little_endian=little_endian))


def packed(layout: CdrLayout, **columns: object) -> bytes:
    """One message packed by ``layout`` from scalar or 1-D slot values."""
    return layout.pack(**{name: np.array([value]) for name, value in columns.items()})[0].tobytes()


# --- the layouts' own offsets -----------------------------------------------------------------

def test_header_layout_offsets_and_formats() -> None:
    """A Header's stamp sits right after the encapsulation; a pose is seven float64."""
    header = CdrLayout().stamp('world_ned')
    assert (header.offset('sec'), header.offset('nanosec')) == (4, 8)
    assert header.struct_format('sec', 'nanosec') == 'iI'
    odometry = odometry_layout('world_ned', 'base_link_frd')
    assert odometry.struct_format('pose') == '7d'
    assert odometry.struct_format('twist') == '6d'
    with pytest.raises(ValueError, match='not consecutive'):
        odometry.struct_format('sec', 'pose')


@pytest.mark.parametrize(('frame_id', 'child_frame_id'), FRAME_IDS)
def test_locate_reads_the_string_lengths_of_the_message(frame_id, child_frame_id) -> None:
    """A layout locates its slots in a message with other strings: that layout's offsets."""
    generic = odometry_layout('', '')
    actual = odometry_layout(frame_id, child_frame_id)
    raw = packed(actual, sec=SEC, nanosec=NANOSEC, pose=POSE, twist=np.zeros(6))
    for name in ('sec', 'nanosec', 'pose', 'twist'):
        assert generic.locate(raw, name) == actual.offset(name), name
    big = serialized_odometry(frame_id, child_frame_id, little_endian=False)
    assert generic.locate(big, 'pose', '>') == actual.offset('pose')
    # many strings before the slot: a MarkerArray with another frame id
    styles = (VEHICLE_MARKER, TARGET_MARKER)
    markers = marker_array_layout(frame_id, styles)
    raw = markers.pack(**{name: np.zeros((1, 7)) if name.endswith('pose') else np.zeros(1)
                          for name in markers._names})[0].tobytes()
    assert marker_array_layout('world_ned', styles).locate(raw, 'virtual_target_pose') \
        == markers.offset('virtual_target_pose')
    tf = tf_message_layout(frame_id, child_frame_id)
    raw = packed(tf, sec=SEC, nanosec=NANOSEC, translation=POSE[:3], rotation=POSE[3:])
    assert tf_message_layout('a', 'b').locate(raw, 'rotation') == tf.offset('rotation')


def test_locate_refuses_fragments_and_unknown_slots() -> None:
    """Only whole messages have an encapsulation header to count from; slots must exist."""
    with pytest.raises(ValueError, match='fragment'):
        PathLayouts('world_ned').rest.locate(b'\x00' * 200, 'pose')
    layout = wrench_stamped_layout('base_link_frd')
    with pytest.raises(KeyError, match='torque'):
        layout.locate(packed(layout, sec=SEC, nanosec=NANOSEC, wrench=np.zeros(6)), 'torque')
    with pytest.raises(struct.error):
        layout.locate(b'\x00\x01\x00\x00\x00', 'wrench')


# --- header stamps ----------------------------------------------------------------------------

@pytest.mark.parametrize('little_endian', [True, False])
def test_header_stamp_of_serialised_messages(little_endian) -> None:
    """Odometry, WrenchStamped and Clock as rosbags serialises them, either byte order."""
    odometry = serialized_odometry('world_ned', 'base_link_frd', little_endian=little_endian)
    assert header_stamp_ns(odometry) == STAMP_NS
    wrench = TYPES['geometry_msgs/msg/WrenchStamped'](
        header=_header('base_link_frd'),
        wrench=TYPES['geometry_msgs/msg/Wrench'](force=_vector(1.0, 2.0, 3.0),
                                                 torque=_vector(4.0, 5.0, 6.0)))
    raw = STORE.serialize_cdr(wrench, 'geometry_msgs/msg/WrenchStamped',
                              little_endian=little_endian)
    assert header_stamp_ns(bytes(raw)) == STAMP_NS
    clock = TYPES['rosgraph_msgs/msg/Clock'](
        clock=TYPES['builtin_interfaces/msg/Time'](sec=SEC, nanosec=NANOSEC))
    raw = STORE.serialize_cdr(clock, 'rosgraph_msgs/msg/Clock', little_endian=little_endian)
    assert header_stamp_ns(bytes(raw)) == STAMP_NS


def test_header_stamp_of_packed_messages() -> None:
    """What the writer's layouts pack (the stamp of every stamped per-row topic)."""
    for layout in (odometry_layout('world_ned', 'base_link_frd'),
                   wrench_stamped_layout('base_link_frd')):
        columns = {name: np.zeros(layout._dtype().fields[name][0].shape or ())
                   for name in layout._names}
        raw = packed(layout, **{**columns, 'sec': SEC, 'nanosec': NANOSEC})
        assert header_stamp_ns(raw) == STAMP_NS


@pytest.mark.parametrize('raw', [
    b'', b'\x00\x01\x00\x00' + b'\x00' * 7,                      # shorter than a stamp
    b'\x00\x03\x00\x00' + struct.pack('<iI', SEC, NANOSEC),      # not plain CDR (XCDR2)
    b'\x01\x01\x00\x00' + struct.pack('<iI', SEC, NANOSEC),      # not a CDR header at all
    b'\x00\x01\x00\x00' + struct.pack('<iI', -1, 0),             # before the epoch
    b'\x00\x01\x00\x00' + struct.pack('<iI', SEC, 1_000_000_000),  # nanosec out of range
])
def test_header_stamp_rejects_what_it_cannot_read(raw) -> None:
    """Malformed or foreign bytes give None (the recorder then uses another clock)."""
    assert header_stamp_ns(raw) is None


# --- odometry pose ----------------------------------------------------------------------------

@pytest.mark.parametrize(('frame_id', 'child_frame_id'), FRAME_IDS)
@pytest.mark.parametrize('little_endian', [True, False])
def test_odometry_pose_of_serialised_messages(frame_id, child_frame_id, little_endian) -> None:
    """Any frame ids, either byte order: the pose rosbags serialised, exactly."""
    raw = serialized_odometry(frame_id, child_frame_id, little_endian=little_endian)
    assert odometry_pose(raw) == POSE


@pytest.mark.parametrize(('frame_id', 'child_frame_id'), FRAME_IDS)
def test_odometry_pose_of_packed_messages(frame_id, child_frame_id) -> None:
    """What odometry_layout packs, the bytes of a run bag's /auv/odom."""
    layout = odometry_layout(frame_id, child_frame_id)
    raw = packed(layout, sec=SEC, nanosec=NANOSEC, pose=POSE, twist=np.arange(6.0))
    assert odometry_pose(raw) == POSE


def test_odometry_pose_rejects_what_it_cannot_read() -> None:
    """Truncated, not CDR, or a non-finite pose: None."""
    raw = serialized_odometry('world_ned', 'base_link_frd')
    offset = odometry_layout('world_ned', 'base_link_frd').offset('pose')
    for cut in (0, 3, 12, 15, offset, offset + 55):
        assert odometry_pose(raw[:cut]) is None, cut
    assert odometry_pose(raw[:offset + 56]) == POSE
    assert odometry_pose(b'\x00\x03' + raw[2:]) is None
    broken = bytearray(raw)
    broken[12:16] = struct.pack('<I', 10_000)                     # frame_id past the end
    assert odometry_pose(bytes(broken)) is None
    assert odometry_pose(serialized_odometry('a', 'b', (np.nan, *POSE[1:]))) is None
    assert odometry_pose(serialized_odometry('a', 'b', (*POSE[:6], np.inf))) is None


# --- Float64MultiArray ------------------------------------------------------------------------

def test_arrays_packed_by_the_layout() -> None:
    """The writer's /auv/path_error bytes: t in ns and each labelled value."""
    raw = packed(float64_multi_array_layout(LABELS), data=DATA)
    assert raw == serialized_array([(','.join(LABELS), 5, 5)], DATA)
    assert array_t_ns(raw) == round(DATA[0] * 1e9)
    for label, value in zip(LABELS, DATA, strict=True):
        assert array_value(raw, LABELS, label) == value


@pytest.mark.parametrize('little_endian', [True, False])
def test_arrays_as_any_publisher_sends_them(little_endian) -> None:
    """Either byte order, more dimensions after the first, any data_offset."""
    for dims in ([(','.join(LABELS), 5, 5)],
                 [(','.join(LABELS), 5, 10), ('rows', 2, 1)],
                 [(','.join(LABELS), 0, 0), ('', 0, 0), ('third', 1, 1)]):
        raw = serialized_array(dims, DATA, little_endian=little_endian, data_offset=3)
        assert array_t_ns(raw) == round(DATA[0] * 1e9), dims
        assert array_value(raw, LABELS, 'path_parameter') == DATA[4], dims
    raw = serialized_array([('t,u_c', 2, 2)], (1.0, 2.0, 3.0), little_endian=little_endian)
    assert array_t_ns(raw) == 1_000_000_000                  # any labels that start with t
    assert array_value(raw, LABELS, 't') is None             # not labelled exactly LABELS


@pytest.mark.parametrize(('dims', 'data'), [
    ([], DATA),                                        # no dimension, no label
    ([('s,t', 2, 2)], DATA),                           # first label not t
    ([('t', 0, 0)], ()),                               # no value
    ([('t', 1, 1)], (-0.01,)),                         # before 0
    ([('t', 1, 1)], (np.nan,)),                        # not finite
])
def test_array_t_rejects_what_it_cannot_read(dims, data) -> None:
    """No step stamp in these arrays: None (the recorder then uses the last /clock)."""
    assert array_t_ns(serialized_array(dims, data)) is None


def test_array_value_rejects_what_it_cannot_read() -> None:
    """Other labels or count, a non-finite value, truncated or foreign bytes: None."""
    raw = serialized_array([(','.join(LABELS), 5, 5)], DATA)
    assert array_value(serialized_array([(','.join(LABELS[:4]), 4, 4)], DATA[:4]),
                       LABELS[:4] + ('x',), 't') is None
    assert array_value(serialized_array([(','.join(LABELS), 5, 5)], DATA[:4]), LABELS,
                       't') is None
    assert array_value(serialized_array([(','.join(LABELS), 5, 5)], (*DATA[:4], np.inf)),
                       LABELS, 'path_parameter') is None
    assert array_value(raw, LABELS, 's') == DATA[1]
    for cut in (0, 3, 8, 12, len(raw) - 1):
        assert array_value(raw[:cut], LABELS, 't') is None, cut
        assert array_t_ns(raw[:cut]) is None, cut
    assert array_t_ns(b'\x00\x03' + raw[2:]) is None
