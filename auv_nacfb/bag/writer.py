"""Write a :class:`~auv_nacfb.core.runlog.RunLog` to a rosbag2 directory (MCAP storage).

The bag is what ``ros2 bag record`` of the contract topics would hold: ``metadata.yaml``
(version 9) and one ``.mcap`` file with the ``ros2`` profile, ``ros2msg`` schemas of the
ROS 2 Kilted types, ``cdr`` encoding and the contract's offered QoS profiles. Writing uses
rosbags, not ROS.

Per row k of the log, stamped (header stamp and bag log time) ``t[k]`` in integer
nanoseconds: ``/auv/odom``, ``/auv/wrench_cmd``, ``/auv/wrench_applied``,
``/auv/disturbance``, ``/auv/path_error``, ``/auv/controller/state``. Once, at the first
stamp: ``/auv/desired_path`` and ``/auv/run_info`` (the metadata as JSON, also stored in
``metadata.yaml`` custom_data under :data:`RUN_INFO_KEY`).

With ``viewer=True`` the bag also holds topics for a viewer such as Foxglove (derived from
the same rows, nothing new is computed but the virtual target's position, eq (6) solved
for P):

* ``/tf`` (tf2_msgs/TFMessage): world_ned -> base_link_frd at :data:`TF_PERIOD_NS` (50 Hz);
* ``/tf_static``: world_enu -> world_ned, once (x and y swapped, z flipped), so that an
  ENU, z-up tool shows depth downwards when its display frame is world_enu;
* ``/auv/markers`` (visualization_msgs/MarkerArray) at :data:`MARKER_PERIOD_NS` (10 Hz):
  an arrow at the vehicle pose (ns ``vehicle``) and a sphere at the virtual target P (ns
  ``virtual_target``), both in world_ned;
* ``/auv/trail`` (nav_msgs/Path): the positions recorded so far, one pose every
  :data:`TRAIL_POINT_PERIOD_NS` (0.5 s), published every :data:`TRAIL_PERIOD_NS` (1 s)
  and once more at the last row; a viewer showing the latest message draws the path
  travelled up to the current time (about 3 MB for a 200 s run).

A topic is decimated by stamp: a row is published when ``stamp // period`` differs from the
previous row's, so the rates hold for any ``dt`` and across :meth:`RunBagWriter.write_rows`
calls.

The per-row messages have a fixed layout (constant frame ids and labels), so they are
serialised here, a block of rows at a time with numpy, instead of message by message with
``typestore.serialize_cdr``; ``test/test_bag.py`` (and ``test/test_bag_tools.py`` for the
viewer topics) checks the bytes are identical.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from rosbags.rosbag2.storage_mcap import McapWriter
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from auv_nacfb.contract import Contract, TopicSpec, load_contract
from auv_nacfb.core.frames import quaternion_from_pitch_yaw, virtual_target_position
from auv_nacfb.core.runlog import (
    DISTURBANCE_LABELS,
    PATH_ERROR_LABELS,
    STATE_LABELS,
    TAU_LABELS,
    RunLog,
)

RUN_INFO_KEY = 'auv_nacfb.run_info'
# A killed writer loses at most the open chunk (plus the OS buffers): 64 KiB is ~37 rows of
# the six per-step topics. rosbags' own McapWriter closes chunks at 1 MiB.
DEFAULT_CHUNK_SIZE = 64 * 1024
ROWS_PER_BLOCK = 2048
PER_ROW_TOPICS = ('odom', 'wrench_cmd', 'wrench_applied', 'disturbance', 'path_error',
                  'controller_state')
ONCE_TOPICS = ('desired_path', 'run_info')
#: Contract keys of the topics written with ``viewer=True`` (see the module docstring).
VIEWER_TOPICS = ('tf_static', 'tf', 'markers', 'trail')
TF_PERIOD_NS = 20_000_000
MARKER_PERIOD_NS = 100_000_000
TRAIL_POINT_PERIOD_NS = 500_000_000
TRAIL_PERIOD_NS = 1_000_000_000
#: world_enu <- world_ned: rotation by pi about (1, 1, 0)/sqrt(2), i.e. (x, y, z)_enu =
#: (y, x, -z)_ned; quaternion (x, y, z, w).
ENU_FROM_NED_QUATERNION = (0.7071067811865476, 0.7071067811865476, 0.0, 0.0)
MARKER_ARROW, MARKER_SPHERE = 0, 2  # visualization_msgs/Marker types
CDR_LE_HEADER = b'\x00\x01\x00\x00'
_NS_PER_S = 1_000_000_000


def typestore() -> Typestore:
    """Return the ROS 2 Kilted typestore the bags are written and read with."""
    return get_typestore(Stores.ROS2_KILTED)


class _ChunkedMcapWriter(McapWriter):
    """rosbags' MCAP storage with a configurable chunk size, flushed after every chunk.

    rosbags 0.11 hard-codes 1 MiB chunks and has no storage options; this subclass closes
    the chunk once it exceeds ``chunk_size`` (so the base class's 1 MiB test never fires)
    and flushes the file so a completed chunk survives a killed process.
    """

    chunk_size = DEFAULT_CHUNK_SIZE

    def write(self, connection: Any, timestamp: int, data: bytes | memoryview) -> None:
        super().write(connection, timestamp, data)
        if self.chunk.bio.tell() > self.chunk_size:
            self.close_chunk()
            self.bio.flush()


class _Rosbag2Writer(Writer):
    """rosbags' rosbag2 writer, version 9, MCAP storage with :class:`_ChunkedMcapWriter`."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _ChunkedMcapWriter}

    def __init__(self, path: Path, chunk_size: int, compress: bool) -> None:
        super().__init__(path, version=9, storage_plugin=StoragePlugin.MCAP)
        self.chunk_size = chunk_size
        if compress:
            self.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)

    def open(self) -> None:
        super().open()
        assert isinstance(self.storage, _ChunkedMcapWriter)
        self.storage.chunk_size = self.chunk_size


def offered_qos(spec: TopicSpec) -> list[Qos]:
    """Return the rosbags QoS profile list offered for a contract topic.

    Durations are 0 s 0 ns, the RMW 'default' (infinite) value; liveliness is automatic.
    """
    qos = spec.qos
    zero = QosTime(0, 0)
    return [Qos(history=QosHistory[qos['history'].upper()], depth=int(qos['depth']),
                reliability=QosReliability[qos['reliability'].upper()],
                durability=QosDurability[qos['durability'].upper()], deadline=zero,
                lifespan=zero, liveliness=QosLiveliness.AUTOMATIC,
                liveliness_lease_duration=zero, avoid_ros_namespace_conventions=False)]


class CdrLayout:
    """A fixed little-endian CDR message layout: constant bytes and numeric slots.

    Offsets follow the CDR rules, alignment counted from the end of the 4-byte
    encapsulation header: strings are a uint32 length (including the NUL), the bytes and
    a NUL; sequences a uint32 count; primitives aligned to their size.
    """

    def __init__(self) -> None:
        self._buffer = bytearray(CDR_LE_HEADER)
        # CDR offset of buffer index i: i - origin (alignment is counted from the end of
        # the encapsulation header; a fragment starts at a given offset instead)
        self._origin = len(CDR_LE_HEADER)
        self._names: list[str] = []
        self._formats: list[Any] = []
        self._offsets: list[int] = []

    @classmethod
    def fragment(cls, offset: int) -> CdrLayout:
        """Start a layout of bytes that sit at CDR ``offset`` inside a message.

        No encapsulation header; alignment is counted as in the enclosing message. Used
        for the elements of a sequence whose messages are assembled from pieces.
        """
        layout = cls()
        layout._buffer = bytearray()
        layout._origin = -offset
        return layout

    def _align(self, size: int) -> None:
        self._buffer.extend(b'\x00' * (-(len(self._buffer) - self._origin) % size))

    @property
    def end_offset(self) -> int:
        """CDR offset just past the last byte of this layout."""
        return len(self._buffer) - self._origin

    def constant(self, dtype: str, values: Any) -> CdrLayout:
        """Append constant values of numpy ``dtype`` ('<i4', '<f4', '<f8', 'u1'), aligned."""
        data = np.asarray(values, dtype=dtype)
        self._align(data.dtype.itemsize)
        self._buffer.extend(data.tobytes())
        return self

    def uint32(self, value: int) -> CdrLayout:
        """Append a constant uint32 (a string length, a sequence count, a size)."""
        self._align(4)
        self._buffer.extend(struct.pack('<I', value))
        return self

    def string(self, text: str) -> CdrLayout:
        """Append a constant string."""
        encoded = text.encode('utf-8')
        self.uint32(len(encoded) + 1)
        self._buffer.extend(encoded + b'\x00')
        return self

    def zeros_float64(self, count: int) -> CdrLayout:
        """Append a constant block of ``count`` float64 zeros (a covariance)."""
        self._align(8)
        self._buffer.extend(b'\x00' * (8 * count))
        return self

    def slot(self, name: str, dtype: str, count: int = 1) -> CdrLayout:
        """Append a variable slot of ``count`` values of numpy ``dtype`` ('<i4', '<f8')."""
        size = np.dtype(dtype).itemsize
        self._align(size)
        self._names.append(name)
        self._formats.append(dtype if count == 1 else (dtype, (count,)))
        self._offsets.append(len(self._buffer))
        self._buffer.extend(b'\x00' * (size * count))
        return self

    def stamp(self, frame_id: str, prefix: str = '') -> CdrLayout:
        """Append a std_msgs/Header: stamp slots ``{prefix}sec``, ``{prefix}nanosec``, frame_id."""
        return (self.slot(f'{prefix}sec', '<i4').slot(f'{prefix}nanosec', '<u4')
                .string(frame_id))

    @property
    def size(self) -> int:
        """Bytes per message, the encapsulation header included."""
        return len(self._buffer)

    def _dtype(self) -> np.dtype:
        return np.dtype({'names': self._names, 'formats': self._formats,
                         'offsets': self._offsets, 'itemsize': self.size})

    def unpack(self, messages: np.ndarray) -> dict[str, np.ndarray] | None:
        """Read the slots back from (K, size) uint8 message bytes.

        Returns
        -------
        dict or None
            Slot name -> (K,) or (K, count) array (copies); None if any message's constant
            bytes (encapsulation, frame ids, labels, lengths, zero covariances) differ
            from this layout's, i.e. the messages do not have this layout.
        """
        if messages.ndim != 2 or messages.shape[1] != self.size:
            return None
        dtype = self._dtype()
        constant = np.ones(self.size, dtype=bool)
        for offset, name in zip(self._offsets, self._names, strict=True):
            constant[offset:offset + dtype.fields[name][0].itemsize] = False
        template = np.frombuffer(bytes(self._buffer), dtype=np.uint8)
        if not np.array_equal(messages[:, constant], np.broadcast_to(
                template[constant], (len(messages), int(constant.sum())))):
            return None
        records = np.ascontiguousarray(messages).view(dtype).reshape(len(messages))
        return {name: np.array(records[name]) for name in self._names}

    def pack(self, **columns: np.ndarray) -> np.ndarray:
        """Serialise one message per row.

        Parameters
        ----------
        **columns
            One array per slot, first axis the rows: shape (K,) for a scalar slot,
            (K, count) for a block.

        Returns
        -------
        np.ndarray
            (K, size) uint8, row k the CDR bytes of message k.
        """
        if set(columns) != set(self._names):
            raise ValueError(f'CDR layout needs the slots {self._names}, got {sorted(columns)}')
        rows = len(next(iter(columns.values())))
        out = np.empty((rows, self.size), dtype=np.uint8)
        out[:] = np.frombuffer(bytes(self._buffer), dtype=np.uint8)
        records = out.view(self._dtype()).reshape(rows)
        for name, values in columns.items():
            records[name] = values
        return out


@dataclass(frozen=True)
class MarkerStyle:
    """The constant part of a marker of ``/auv/markers``.

    Attributes
    ----------
    ns : str
        Marker namespace (the viewer lists markers by it).
    marker_id : int
        Id within the namespace; a new message with the same (ns, id) replaces the marker.
    marker_type : int
        visualization_msgs/Marker type: :data:`MARKER_ARROW` or :data:`MARKER_SPHERE`.
    scale : (float, float, float)
        Arrow: length, shaft and head diameter, m; sphere: diameters, m.
    color : (float, float, float, float)
        RGBA in [0, 1].
    """

    ns: str
    marker_id: int
    marker_type: int
    scale: tuple[float, float, float]
    color: tuple[float, float, float, float]


#: The arrow points along body x (forward); the vehicle of the paper is about 3 m long.
VEHICLE_MARKER = MarkerStyle('vehicle', 0, MARKER_ARROW, (3.0, 0.4, 0.6), (1.0, 0.55, 0.0, 1.0))
TARGET_MARKER = MarkerStyle('virtual_target', 0, MARKER_SPHERE, (0.8, 0.8, 0.8),
                            (0.9, 0.1, 0.1, 1.0))


def tf_message_layout(frame_id: str, child_frame_id: str) -> CdrLayout:
    """Build a one-transform TFMessage layout; slots translation (3), rotation (4: x y z w)."""
    return (CdrLayout().uint32(1).stamp(frame_id).string(child_frame_id)
            .slot('translation', '<f8', 3).slot('rotation', '<f8', 4))


def _marker(layout: CdrLayout, frame_id: str, style: MarkerStyle) -> CdrLayout:
    """Append one Marker (action ADD, lifetime 0 = forever); slots ``{ns}_sec``, ``{ns}_pose``."""
    prefix = f'{style.ns}_'
    (layout.stamp(frame_id, prefix).string(style.ns)
     .constant('<i4', (style.marker_id, style.marker_type, 0))
     .slot(f'{prefix}pose', '<f8', 7).constant('<f8', style.scale).constant('<f4', style.color)
     .constant('<i4', 0).constant('<u4', 0)      # lifetime
     .constant('u1', 0)                          # frame_locked
     .uint32(0).uint32(0)                        # points, colors
     .string('')                                 # texture_resource
     .constant('<i4', (0, 0)).string('').string('').uint32(0)  # texture: header, format, data
     .uint32(0)                                  # uv_coordinates
     .string('').string('')                      # text, mesh_resource
     .string('').uint32(0)                       # mesh_file: filename, data
     .constant('u1', 0))                         # mesh_use_embedded_materials
    return layout


def marker_array_layout(frame_id: str, styles: Sequence[MarkerStyle]) -> CdrLayout:
    """Build a MarkerArray layout; slots ``{ns}_sec``, ``{ns}_nanosec``, ``{ns}_pose`` each."""
    layout = CdrLayout().uint32(len(styles))
    for style in styles:
        _marker(layout, frame_id, style)
    return layout


class PathLayouts:
    """nav_msgs/Path assembled from pieces: a header and pose elements packed once each.

    The element bytes depend only on their offset in the message, and every element after
    the first starts 8-aligned (it ends with float64s), so a growing path is the header,
    the first element and the others, concatenated.
    """

    def __init__(self, frame_id: str) -> None:
        self.head = CdrLayout().stamp(frame_id).slot('count', '<u4')
        self.first = CdrLayout.fragment(self.head.end_offset).stamp(frame_id).slot(
            'pose', '<f8', 7)
        self.rest = CdrLayout.fragment(self.first.end_offset).stamp(frame_id).slot(
            'pose', '<f8', 7)
        assert self.rest.size % 8 == 0

    def elements(self, index: int, sec: np.ndarray, nanosec: np.ndarray,
                 pose: np.ndarray) -> bytes:
        """Bytes of elements ``index``, ``index + 1``, ... (stamps and (K, 7) poses)."""
        if len(pose) == 0:
            return b''
        if index > 0:
            return self.rest.pack(sec=sec, nanosec=nanosec, pose=pose).tobytes()
        return (self.first.pack(sec=sec[:1], nanosec=nanosec[:1], pose=pose[:1]).tobytes()
                + self.elements(1, sec[1:], nanosec[1:], pose[1:]))

    def elements_size(self, count: int) -> int:
        """Bytes of the first ``count`` elements."""
        return 0 if count == 0 else self.first.size + (count - 1) * self.rest.size

    def message(self, stamp_ns: int, count: int, elements: bytes | bytearray) -> bytes:
        """Assemble the Path of header stamp ``stamp_ns`` and the first ``count`` elements."""
        sec, nanosec = divmod(stamp_ns, _NS_PER_S)
        head = self.head.pack(sec=np.array([sec]), nanosec=np.array([nanosec]),
                              count=np.array([count]))
        return head.tobytes() + bytes(elements[:self.elements_size(count)])


def odometry_layout(frame_id: str, child_frame_id: str) -> CdrLayout:
    """Build the Odometry layout, zero covariances; slots pose (x y z qx qy qz qw), twist (6)."""
    return (CdrLayout().stamp(frame_id).string(child_frame_id).slot('pose', '<f8', 7)
            .zeros_float64(36).slot('twist', '<f8', 6).zeros_float64(36))


def wrench_stamped_layout(frame_id: str) -> CdrLayout:
    """Build the WrenchStamped layout; slot wrench (6: force xyz, torque xyz)."""
    return CdrLayout().stamp(frame_id).slot('wrench', '<f8', 6)


def float64_multi_array_layout(labels: Sequence[str]) -> CdrLayout:
    """Build the Float64MultiArray layout, one dimension labelled ','.join(labels); slot data."""
    n = len(labels)
    return (CdrLayout().uint32(1).string(','.join(labels)).uint32(n).uint32(n).uint32(0)
            .uint32(n).slot('data', '<f8', n))


def stamps_ns(t: np.ndarray) -> np.ndarray:
    """Convert times in s to integer nanoseconds (rounded to nearest), int64."""
    return np.rint(np.asarray(t, dtype=float) * _NS_PER_S).astype(np.int64)


def metadata_json(metadata: dict) -> str:
    """Dump the run metadata as sorted JSON (numpy scalars and arrays, paths converted).

    Raises
    ------
    TypeError
        If a value has no JSON form; the message names its type.
    """
    def convert(value: Any) -> Any:
        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray):
            return value.tolist()
        if isinstance(value, (Path, tuple, set)):
            return str(value) if isinstance(value, Path) else list(value)
        raise TypeError(f'run metadata value of type {type(value).__name__} ({value!r}) '
                        'has no JSON form')
    return json.dumps(metadata, sort_keys=True, default=convert)


def _check_log(log: RunLog) -> None:
    rows = len(log.t)
    shapes = {'state': (len(STATE_LABELS),), 'path_error': (len(PATH_ERROR_LABELS),),
              'tau_cmd': (len(TAU_LABELS),), 'tau_applied': (len(TAU_LABELS),),
              'disturbance': (len(DISTURBANCE_LABELS),),
              'telemetry': (len(log.telemetry_labels),)}
    for name, tail in shapes.items():
        shape = np.shape(getattr(log, name))
        if shape != (rows, *tail):
            raise ValueError(f'RunLog.{name} has shape {shape}, expected {(rows, *tail)}')
    if not 0 < log.n <= rows:
        raise ValueError(f'RunLog.n = {log.n}: nothing to write or more than the {rows} '
                         'allocated rows (n counts the rows the run filled)')
    t = np.asarray(log.t[:log.n], dtype=float)
    if not np.all(np.isfinite(t)) or t[0] < 0.0:
        raise ValueError('RunLog.t must be finite and >= 0 over the first n rows')
    if np.any(np.diff(stamps_ns(t)) <= 0):
        raise ValueError('RunLog.t must be strictly increasing at nanosecond resolution')
    labels = log.telemetry_labels
    if any(',' in label or not label for label in labels) or len(set(labels)) != len(labels):
        raise ValueError(f'telemetry labels must be unique, non-empty, without commas: {labels}')


class RunBagWriter:
    """Stream the rows of a run into a rosbag2 MCAP directory.

    Use as a context manager; :meth:`write_rows` may be called repeatedly with
    consecutive row ranges while the run goes on. Without an exception on exit the bag is
    closed (MCAP summary and ``metadata.yaml`` written); with one it is aborted (the
    completed chunks stay readable with ``mcap.stream_reader``).

    Parameters
    ----------
    path : str or Path
        The bag directory to create; must not exist.
    telemetry_labels : sequence of str
        The controller's telemetry labels (``RunLog.telemetry_labels``).
    desired_path : np.ndarray
        (M, 3) points of the desired path in world_ned, m.
    metadata : dict
        Run metadata (config, seed, controller, version), JSON serialisable.
    chunk_size : int
        MCAP chunk size in bytes (a chunk closes once it exceeds this).
    compress : bool
        zstd-compress the MCAP chunks (about 4x smaller, slower to write).
    contract : Contract, optional
        The topic contract; by default :func:`~auv_nacfb.contract.load_contract`.
    viewer : bool
        Also write the viewer topics :data:`VIEWER_TOPICS` (module docstring).
    """

    def __init__(self, path: str | Path, telemetry_labels: Sequence[str],
                 desired_path: np.ndarray, metadata: dict, *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compress: bool = False,
                 contract: Contract | None = None, viewer: bool = False) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f'bag directory {self.path} exists already; '
                                  'choose a new path (bags are never overwritten)')
        if chunk_size < 1024:
            raise ValueError(f'chunk_size = {chunk_size} B; expected >= 1024 B')
        points = np.asarray(desired_path, dtype=float)
        if points.ndim != 2 or points.shape[1] != 3:
            raise ValueError(f'desired_path must have shape (M, 3), got {points.shape}')
        self._contract = contract or load_contract()
        self._keys = PER_ROW_TOPICS + ONCE_TOPICS + (VIEWER_TOPICS if viewer else ())
        self._specs = {key: self._contract.topic(key) for key in self._keys}
        expected = ('t', *PATH_ERROR_LABELS)
        if self._specs['path_error'].labels != expected:
            raise ValueError(f'contract path_error labels {self._specs["path_error"].labels} '
                             f"differ from RunLog's {expected}")
        self._desired_path = points
        self._run_info = metadata_json(metadata)
        self._telemetry_labels = ('t', *telemetry_labels)
        self._store = typestore()
        odom, cmd = self._specs['odom'], self._specs['wrench_cmd']
        self._layouts = {
            'odom': odometry_layout(odom.frame_id, odom.child_frame_id),
            'wrench_cmd': wrench_stamped_layout(cmd.frame_id),
            'wrench_applied': wrench_stamped_layout(self._specs['wrench_applied'].frame_id),
            'disturbance': wrench_stamped_layout(self._specs['disturbance'].frame_id),
            'path_error': float64_multi_array_layout(self._specs['path_error'].labels),
            'controller_state': float64_multi_array_layout(self._telemetry_labels),
        }
        self._viewer = _ViewerTopics(self._specs) if viewer else None
        self._writer = _Rosbag2Writer(self.path, chunk_size, compress)
        self._connections: dict[str, Any] = {}
        self._last_stamp: int | None = None

    def __enter__(self) -> RunBagWriter:
        self._writer.set_custom_data(RUN_INFO_KEY, self._run_info)
        self._writer.open()
        for key in self._keys:
            spec = self._specs[key]
            self._connections[key] = self._writer.add_connection(
                spec.name, spec.type, typestore=self._store,
                offered_qos_profiles=offered_qos(spec))
        return self

    def __exit__(self, *exc_info: object) -> None:
        if exc_info[0] is None and self._viewer is not None and self._last_stamp is not None:
            final = self._viewer.final_trail(self._last_stamp)
            if final is not None:
                self._writer.write(self._connections['trail'], self._last_stamp, final)
        self._writer.__exit__(*exc_info)

    def _write_once(self, stamp: int) -> None:
        types = self._store.types
        sec, nanosec = divmod(stamp, _NS_PER_S)
        frame = self._specs['desired_path'].frame_id
        header = types['std_msgs/msg/Header'](
            stamp=types['builtin_interfaces/msg/Time'](sec=sec, nanosec=nanosec),
            frame_id=frame)
        point, quat = types['geometry_msgs/msg/Point'], types['geometry_msgs/msg/Quaternion']
        pose = types['geometry_msgs/msg/Pose']
        pose_stamped = types['geometry_msgs/msg/PoseStamped']
        identity = quat(x=0.0, y=0.0, z=0.0, w=1.0)
        poses = [pose_stamped(header=header,
                              pose=pose(position=point(x=x, y=y, z=z), orientation=identity))
                 for x, y, z in self._desired_path.tolist()]
        messages = {'desired_path': types['nav_msgs/msg/Path'](header=header, poses=poses),
                    'run_info': types['std_msgs/msg/String'](data=self._run_info)}
        if self._viewer is not None:
            spec = self._specs['tf_static']
            transform = types['geometry_msgs/msg/TransformStamped'](
                header=types['std_msgs/msg/Header'](stamp=header.stamp,
                                                    frame_id=spec.frame_id),
                child_frame_id=spec.child_frame_id,
                transform=types['geometry_msgs/msg/Transform'](
                    translation=types['geometry_msgs/msg/Vector3'](x=0.0, y=0.0, z=0.0),
                    rotation=quat(*ENU_FROM_NED_QUATERNION)))
            messages['tf_static'] = types['tf2_msgs/msg/TFMessage'](transforms=[transform])
        for key, message in messages.items():
            raw = self._store.serialize_cdr(message, self._specs[key].type)
            self._writer.write(self._connections[key], stamp, raw)

    def write_rows(self, log: RunLog, start: int = 0, stop: int | None = None) -> None:
        """Write rows ``start`` to ``stop - 1`` of ``log`` (default: up to ``log.n``).

        Raises
        ------
        ValueError
            If the log is malformed, its telemetry labels differ from the writer's, or
            the rows do not come after the rows already written.
        """
        if not self._connections:
            raise RuntimeError('RunBagWriter.write_rows called outside its `with` block')
        _check_log(log)
        if ('t', *log.telemetry_labels) != self._telemetry_labels:
            raise ValueError(f'telemetry labels {log.telemetry_labels} differ from the '
                             f"writer's {self._telemetry_labels[1:]}")
        stop = log.n if stop is None else stop
        if not 0 <= start <= stop <= log.n:
            raise ValueError(f'rows [{start}, {stop}) outside the {log.n} rows of the log')
        for begin in range(start, stop, ROWS_PER_BLOCK):
            self._write_block(log, begin, min(stop, begin + ROWS_PER_BLOCK))

    def _write_block(self, log: RunLog, begin: int, end: int) -> None:
        rows = slice(begin, end)
        t = np.asarray(log.t[rows], dtype=float)
        ns = stamps_ns(t)
        if self._last_stamp is None:
            self._write_once(int(ns[0]))
        elif ns[0] <= self._last_stamp:
            raise ValueError(f'row {begin} at t = {t[0]} s is not after the rows written')
        self._last_stamp = int(ns[-1])
        sec, nanosec = np.divmod(ns, _NS_PER_S)
        stamp = {'sec': sec, 'nanosec': nanosec}
        state = np.asarray(log.state[rows], dtype=float)
        ix = {label: i for i, label in enumerate(STATE_LABELS)}
        pose = np.concatenate(
            (state[:, [ix['x'], ix['y'], ix['z']]],
             quaternion_from_pitch_yaw(state[:, ix['theta']], state[:, ix['psi']])), axis=1)
        twist = np.zeros((len(t), 6))
        twist[:, 0:3] = state[:, [ix['u'], ix['v'], ix['w']]]
        twist[:, 4:6] = state[:, [ix['q'], ix['r']]]
        disturbance = np.zeros((len(t), 6))
        disturbance[:, [0, 1, 2, 4, 5]] = log.disturbance[rows]
        packed = {
            'odom': self._layouts['odom'].pack(**stamp, pose=pose, twist=twist),
            'wrench_cmd': self._layouts['wrench_cmd'].pack(
                **stamp, wrench=_tau_wrench(log.tau_cmd[rows])),
            'wrench_applied': self._layouts['wrench_applied'].pack(
                **stamp, wrench=_tau_wrench(log.tau_applied[rows])),
            'disturbance': self._layouts['disturbance'].pack(**stamp, wrench=disturbance),
            'path_error': self._layouts['path_error'].pack(
                data=np.column_stack((t, log.path_error[rows]))),
            'controller_state': self._layouts['controller_state'].pack(
                data=np.column_stack((t, log.telemetry[rows]))),
        }
        extra: dict[int, list[tuple[Any, bytes]]] = {}
        if self._viewer is not None:
            errors = np.asarray(log.path_error[rows], dtype=float)
            s_e_h = (errors[:, PATH_ERROR_LABELS.index(name)] for name in ('s', 'e', 'h'))
            target = virtual_target_position(state[:, [ix['x'], ix['y'], ix['z']]],
                                             state[:, ix['theta']], state[:, ix['psi']],
                                             *s_e_h)
            for key, row, raw in self._viewer.messages(ns, pose, target):
                extra.setdefault(row, []).append((self._connections[key], raw))
        write = self._writer.write
        channels = [(self._connections[key], packed[key]) for key in PER_ROW_TOPICS]
        for k, stamp_ns in enumerate(ns.tolist()):
            for connection, messages in channels:
                write(connection, stamp_ns, messages[k].tobytes())
            for connection, raw in extra.get(k, ()):
                write(connection, stamp_ns, raw)


class _ViewerTopics:
    """The decimated viewer messages of consecutive blocks of rows (module docstring)."""

    def __init__(self, specs: dict[str, TopicSpec]) -> None:
        tf, frame = specs['tf'], specs['markers'].frame_id
        self._tf = tf_message_layout(tf.frame_id, tf.child_frame_id)
        self._markers = marker_array_layout(frame, (VEHICLE_MARKER, TARGET_MARKER))
        self._trail = PathLayouts(specs['trail'].frame_id)
        self._trail_elements = bytearray()
        self._trail_count = 0
        self._trail_last_row_stamp: int | None = None
        self._last_row: tuple[int, np.ndarray] | None = None
        self._trail_published_at: int | None = None
        # last stamp // period per decimated stream; stamps are >= 0, so -1 is 'none yet'
        self._bucket = {'tf': -1, 'markers': -1, 'trail_point': -1, 'trail': -1}

    def _rows(self, stream: str, ns: np.ndarray, period: int) -> np.ndarray:
        bucket = ns // period
        previous = np.concatenate(([self._bucket[stream]], bucket[:-1]))
        self._bucket[stream] = int(bucket[-1])
        return np.flatnonzero(bucket != previous)

    def messages(self, ns: np.ndarray, pose: np.ndarray, target: np.ndarray
                 ) -> list[tuple[str, int, bytes]]:
        """(contract key, row in the block, CDR bytes) of the viewer messages of a block.

        ``ns`` (K,) stamps, ``pose`` (K, 7) x y z qx qy qz qw, ``target`` (K, 3) P.
        """
        sec, nanosec = np.divmod(ns, _NS_PER_S)
        out: list[tuple[str, int, bytes]] = []
        rows = self._rows('tf', ns, TF_PERIOD_NS)
        packed = self._tf.pack(sec=sec[rows], nanosec=nanosec[rows],
                               translation=pose[rows, :3], rotation=pose[rows, 3:])
        out += [('tf', int(k), packed[i].tobytes()) for i, k in enumerate(rows)]

        rows = self._rows('markers', ns, MARKER_PERIOD_NS)
        target_pose = np.zeros((len(rows), 7))
        target_pose[:, :3] = target[rows]
        target_pose[:, 6] = 1.0
        packed = self._markers.pack(
            vehicle_sec=sec[rows], vehicle_nanosec=nanosec[rows], vehicle_pose=pose[rows],
            virtual_target_sec=sec[rows], virtual_target_nanosec=nanosec[rows],
            virtual_target_pose=target_pose)
        out += [('markers', int(k), packed[i].tobytes()) for i, k in enumerate(rows)]

        points = self._rows('trail_point', ns, TRAIL_POINT_PERIOD_NS)
        first_count = self._trail_count
        self._trail_elements += self._trail.elements(self._trail_count, sec[points],
                                                     nanosec[points], pose[points])
        self._trail_count += len(points)
        if len(points):
            self._trail_last_row_stamp = int(ns[points[-1]])
        for k in self._rows('trail', ns, TRAIL_PERIOD_NS):
            count = first_count + int(np.searchsorted(points, k, side='right'))
            out.append(('trail', int(k), self._trail.message(int(ns[k]), count,
                                                             self._trail_elements)))
            self._trail_published_at = int(ns[k])
        self._last_row = (int(ns[-1]), pose[-1].copy())
        return out

    def final_trail(self, stamp: int) -> bytes | None:
        """Return the whole trail (last row added) at ``stamp``; None if just published."""
        if self._last_row is None or self._trail_published_at == stamp:
            return None
        last_stamp, last_pose = self._last_row
        if self._trail_last_row_stamp != last_stamp:
            sec, nanosec = divmod(last_stamp, _NS_PER_S)
            self._trail_elements += self._trail.elements(
                self._trail_count, np.array([sec]), np.array([nanosec]), last_pose[None, :])
            self._trail_count += 1
            self._trail_last_row_stamp = last_stamp
        self._trail_published_at = stamp
        return self._trail.message(stamp, self._trail_count, self._trail_elements)


def _tau_wrench(tau: np.ndarray) -> np.ndarray:
    """(K, 3) tau_u, tau_q, tau_r -> (K, 6) force xyz, torque xyz."""
    wrench = np.zeros((len(tau), 6))
    wrench[:, 0] = tau[:, 0]
    wrench[:, 4:6] = tau[:, 1:3]
    return wrench


def write_run_bag(path: str | Path, log: RunLog, desired_path: np.ndarray, metadata: dict, *,
                  chunk_size: int = DEFAULT_CHUNK_SIZE, compress: bool = False,
                  viewer: bool = False) -> Path:
    """Write the ``log.n`` filled rows of a run to a new rosbag2 MCAP directory.

    Parameters
    ----------
    path : str or Path
        The bag directory to create; must not exist.
    log : RunLog
        The run; rows past ``log.n`` (a run stopped early) are not written.
    desired_path : np.ndarray
        (M, 3) points of the desired path in world_ned, m.
    metadata : dict
        Run metadata, JSON serialisable; stored in ``/auv/run_info`` and in
        ``metadata.yaml`` custom_data[``'auv_nacfb.run_info'``].
    chunk_size : int
        MCAP chunk size in bytes.
    compress : bool
        zstd-compress the MCAP chunks.
    viewer : bool
        Also write ``/tf``, ``/tf_static``, ``/auv/markers`` and ``/auv/trail`` for a viewer
        (Foxglove; see docs/bags.md).

    Returns
    -------
    pathlib.Path
        The bag directory.
    """
    _check_log(log)
    with RunBagWriter(path, log.telemetry_labels, desired_path, metadata,
                      chunk_size=chunk_size, compress=compress, viewer=viewer) as writer:
        writer.write_rows(log)
    return Path(path)

