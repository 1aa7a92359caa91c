"""Fixed-layout CDR messages: serialise blocks of rows with numpy, read them back.

A :class:`CdrLayout` is one little-endian CDR message of a fixed layout (constant frame
ids and labels): constant bytes and numeric slots at known offsets. The writer's per-row
messages (:mod:`auv_nacfb.bag.writer`) and the viewer topics (:mod:`auv_nacfb.bag.viewer`)
are serialised with these layouts, a block of rows at a time with numpy, instead of
message by message with ``typestore.serialize_cdr``; ``test/test_bag.py`` (and
``test/test_bag_tools.py`` for the viewer topics) checks the bytes are identical.
:meth:`CdrLayout.unpack` reads such messages back in one go (:mod:`auv_nacfb.bag.reader`).

The byte parsing functions (:func:`header_stamp_ns`, :func:`array_t_ns`,
:func:`array_value`, :func:`odometry_pose`) read single serialized messages as a ROS 2
subscription delivers them (plain CDR, either endianness, any frame ids and labels): the
``bag_recorder`` node's log times and the inputs of
:class:`~auv_nacfb.bag.viewer.LiveViewerTopics`. They return None for bytes they cannot
read.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

MARKER_ARROW, MARKER_SPHERE = 0, 2  # visualization_msgs/Marker types
CDR_LE_HEADER = b'\x00\x01\x00\x00'
_NS_PER_S = 1_000_000_000


def _padding(offset: int, size: int) -> int:
    """Return the padding before an item aligned to ``size`` at CDR ``offset``.

    CDR aligns a primitive to its size, counted from the end of the 4-byte encapsulation
    header (CDR offset 0 is buffer index 4). The layouts and the byte parsing both use this.
    """
    return -offset % size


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
        # what was appended, in order, for locate(): (kind, slot name, alignment, size),
        # kind 'bytes' (constant), 'string' (its size is read from a message) or 'slot'
        self._steps: list[tuple[str, str, int, int]] = []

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
        self._buffer.extend(b'\x00' * _padding(len(self._buffer) - self._origin, size))

    @property
    def end_offset(self) -> int:
        """CDR offset just past the last byte of this layout."""
        return len(self._buffer) - self._origin

    def constant(self, dtype: str, values: Any) -> CdrLayout:
        """Append constant values of numpy ``dtype`` ('<i4', '<f4', '<f8', 'u1'), aligned."""
        data = np.asarray(values, dtype=dtype)
        self._align(data.dtype.itemsize)
        self._steps.append(('bytes', '', data.dtype.itemsize, data.nbytes))
        self._buffer.extend(data.tobytes())
        return self

    def uint32(self, value: int) -> CdrLayout:
        """Append a constant uint32 (a string length, a sequence count, a size)."""
        self._align(4)
        self._steps.append(('bytes', '', 4, 4))
        self._buffer.extend(struct.pack('<I', value))
        return self

    def string(self, text: str) -> CdrLayout:
        """Append a constant string."""
        encoded = text.encode('utf-8')
        self._align(4)
        self._steps.append(('string', '', 4, 4 + len(encoded) + 1))
        self._buffer.extend(struct.pack('<I', len(encoded) + 1) + encoded + b'\x00')
        return self

    def zeros_float64(self, count: int) -> CdrLayout:
        """Append a constant block of ``count`` float64 zeros (a covariance)."""
        self._align(8)
        self._steps.append(('bytes', '', 8, 8 * count))
        self._buffer.extend(b'\x00' * (8 * count))
        return self

    def slot(self, name: str, dtype: str, count: int = 1) -> CdrLayout:
        """Append a variable slot of ``count`` values of numpy ``dtype`` ('<i4', '<f8')."""
        size = np.dtype(dtype).itemsize
        self._align(size)
        self._names.append(name)
        self._formats.append(dtype if count == 1 else (dtype, (count,)))
        self._offsets.append(len(self._buffer))
        self._steps.append(('slot', name, size, size * count))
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

    def offset(self, name: str) -> int:
        """Return the index of slot ``name`` in a message's bytes (encapsulation included)."""
        return self._offsets[self._names.index(name)]

    def struct_format(self, *names: str) -> str:
        """Return the :mod:`struct` format, byte order aside, of consecutive slots ``names``.

        E.g. ``'iI'`` for a stamp's ``sec`` and ``nanosec``, ``'7d'`` for a pose.

        Raises
        ------
        ValueError
            If the slots are not back to back in this order (padding between them).
        """
        fields = self._dtype().fields
        parts, end = [], self.offset(names[0])
        for name in names:
            dtype, offset = fields[name]
            code, count = dtype.base.char, dtype.itemsize // dtype.base.itemsize
            if offset != end or struct.calcsize('<' + code) != dtype.base.itemsize:
                raise ValueError(f'CDR layout slots {names}: not consecutive struct values')
            parts.append(code if dtype.shape == () else f'{count}{code}')
            end += dtype.itemsize
        return ''.join(parts)

    def locate(self, raw: bytes | memoryview, name: str, endian: str = '<') -> int:
        """Return the index of slot ``name`` in a message of this layout's type.

        The message may hold other strings (frame ids, labels) than the layout: their
        lengths are read from ``raw``; everything else (order, sizes, alignment) is this
        layout's. For a whole message (not a :meth:`fragment`).

        Parameters
        ----------
        raw : bytes or memoryview
            The message's CDR bytes, encapsulation header included.
        name : str
            A slot of this layout.
        endian : str
            The message's byte order, '<' or '>' (the string lengths are read in it).

        Raises
        ------
        struct.error
            If ``raw`` ends before a string length that has to be read.
        ValueError
            If this layout is a fragment.
        KeyError
            If this layout has no slot ``name``.
        """
        if self._origin != len(CDR_LE_HEADER):
            raise ValueError('CdrLayout.locate: a fragment has no encapsulation header')
        pos = len(CDR_LE_HEADER)
        for kind, slot, alignment, size in self._steps:
            pos += _padding(pos - len(CDR_LE_HEADER), alignment)
            if kind == 'string':
                (length,) = struct.unpack_from(endian + 'I', raw, pos)
                pos += 4 + length
            elif kind == 'slot' and slot == name:
                return pos
            else:
                pos += size
        raise KeyError(f'CDR layout has no slot {name!r}')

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


# --- reading plain CDR bytes (the recorder's log times and viewer inputs) ------------------

#: Where a stamped message (std_msgs/Header first) has its stamp; a Clock's ``clock`` is
#: there too. Only the stamp is read, so the frame id of the layout does not matter.
_HEADER = CdrLayout().stamp('')
_STAMP_OFFSET = _HEADER.offset('sec')
_STAMP_FORMAT = _HEADER.struct_format('sec', 'nanosec')
_STAMP_END = _STAMP_OFFSET + struct.calcsize('<' + _STAMP_FORMAT)
#: nav_msgs/Odometry: the pose is located with the message's own frame id lengths.
_ODOMETRY = odometry_layout('', '')
_POSE_FORMAT = _ODOMETRY.struct_format('pose')


def _endian(raw: bytes) -> str | None:
    """'<' or '>' for plain CDR (XCDR1) encapsulation, None for anything else."""
    if len(raw) < 4 or raw[0] != 0 or raw[1] not in (0, 1):
        return None
    return '<' if raw[1] == 1 else '>'


def header_stamp_ns(raw: bytes) -> int | None:
    """Return the ``header.stamp`` (or Clock ``clock``) of a message that starts with it."""
    endian = _endian(raw)
    if endian is None or len(raw) < _STAMP_END:
        return None
    sec, nanosec = struct.unpack_from(endian + _STAMP_FORMAT, raw, _STAMP_OFFSET)
    stamp = sec * _NS_PER_S + nanosec
    return stamp if stamp >= 0 and nanosec < _NS_PER_S else None


def _align(pos: int, size: int) -> int:
    """Return buffer index ``pos`` advanced to the next item aligned to ``size``."""
    return pos + _padding(pos - len(CDR_LE_HEADER), size)


def _array_parts(raw: bytes) -> tuple[str, bytes, int, int] | None:
    """(endian, dim[0] label, data position, data count) of a Float64MultiArray's bytes.

    Not read with :func:`float64_multi_array_layout`: a layout is one instance of the
    message, with the number of dimensions, their sizes, ``data_offset`` and the number
    of values as constant bytes, and no notion of a sequence. It cannot say where
    ``data`` starts when a message has another number of dimensions, nor how many values
    it holds. The recorder reads the step stamp of any Float64MultiArray topic of the
    contract (the controller state's labels depend on the controller) from any publisher,
    so this walks the message type itself, with the layouts' alignment rule;
    ``test/test_cdr.py`` checks it against the layouts' bytes.
    """
    endian = _endian(raw)
    if endian is None:
        return None
    try:
        (ndim,) = struct.unpack_from(endian + 'I', raw, 4)
        pos, first = 8, None
        for index in range(ndim):
            pos = _align(pos, 4)
            (length,) = struct.unpack_from(endian + 'I', raw, pos)
            label = raw[pos + 4:pos + 4 + max(length - 1, 0)]
            pos = _align(pos + 4 + length, 4) + 8  # size, stride
            if index == 0:
                first = label
        if first is None:
            return None
        pos = _align(pos, 4) + 4  # data_offset
        (count,) = struct.unpack_from(endian + 'I', raw, pos)
    except struct.error:
        return None
    data = _align(pos + 4, 8)
    if len(raw) < data + 8 * count:
        return None
    return endian, first, data, count


def array_t_ns(raw: bytes) -> int | None:
    """``round(data[0] * 1e9)`` of a Float64MultiArray whose dim[0] label starts with 't'."""
    parts = _array_parts(raw)
    if parts is None:
        return None
    endian, label, data, count = parts
    if label.split(b',')[0] != b't' or count < 1:
        return None
    (value,) = struct.unpack_from(endian + 'd', raw, data)
    if not math.isfinite(value) or value < 0.0:
        return None
    return int(round(value * _NS_PER_S))


def array_value(raw: bytes, labels: Sequence[str], name: str) -> float | None:
    """``data[labels.index(name)]`` of a Float64MultiArray labelled exactly ``labels``."""
    parts = _array_parts(raw)
    if parts is None:
        return None
    endian, label, data, count = parts
    if label != ','.join(labels).encode() or count != len(labels):
        return None
    (value,) = struct.unpack_from(endian + 'd', raw, data + 8 * labels.index(name))
    return value if math.isfinite(value) else None


def odometry_pose(raw: bytes) -> tuple[float, ...] | None:
    """``(x, y, z, qx, qy, qz, qw)`` of a nav_msgs/Odometry's bytes (any frame ids).

    The pose is the ``pose`` slot of :func:`odometry_layout`, located with the frame id
    lengths of the message (:meth:`CdrLayout.locate`).
    """
    endian = _endian(raw)
    if endian is None:
        return None
    try:
        pose = struct.unpack_from(endian + _POSE_FORMAT, raw,
                                  _ODOMETRY.locate(raw, 'pose', endian))
    except struct.error:
        return None
    return pose if all(math.isfinite(value) for value in pose) else None


# --- diagnostic_msgs/DiagnosticArray (/diagnostics) --------------------------------------------

@dataclass(frozen=True)
class DiagnosticStatus:
    """One diagnostic_msgs/DiagnosticStatus of a ``/diagnostics`` message, as plain data.

    Attributes
    ----------
    name : str
        The status name, ``auv_nacfb/<node>`` for the package's nodes.
    level : int
        0 OK, 1 WARN, 2 ERROR, 3 STALE.
    message : str
        The one-line message.
    hardware_id : str
        ``auv_nacfb`` for the package's nodes.
    values : dict[str, str]
        The key/value pairs (counters, the controller's ``mode``, the plant's
        ``run_status``), in message order.
    """

    name: str
    level: int
    message: str
    hardware_id: str
    values: dict[str, str]


def _string(raw: bytes, pos: int, endian: str) -> tuple[str, int]:
    """Return the CDR string at buffer index ``pos`` (aligned there) and the index after it."""
    pos = _align(pos, 4)
    (length,) = struct.unpack_from(endian + 'I', raw, pos)
    if length < 1 or pos + 4 + length > len(raw):
        raise struct.error(f'CDR string of length {length} at {pos} runs past the message')
    return raw[pos + 4:pos + 3 + length].decode('utf-8', errors='replace'), pos + 4 + length


def _count(raw: bytes, pos: int, endian: str) -> tuple[int, int]:
    """Return the CDR sequence length at ``pos`` (aligned there) and the index after it."""
    pos = _align(pos, 4)
    (count,) = struct.unpack_from(endian + 'I', raw, pos)
    if count > len(raw):     # every element takes at least one byte
        raise struct.error(f'CDR sequence of {count} elements in {len(raw)} bytes')
    return count, pos + 4


def diagnostic_array(raw: bytes | memoryview) -> tuple[int, list[DiagnosticStatus]] | None:
    """Decode a diagnostic_msgs/DiagnosticArray: its header stamp (ns) and its statuses.

    Plain CDR, either endianness, any frame id and strings: the type is walked field by
    field (Header, then ``sequence<DiagnosticStatus>``: byte ``level``, strings ``name``,
    ``message``, ``hardware_id``, ``sequence<KeyValue>`` of two strings), with the layouts'
    alignment rule. ``test/test_cdr.py`` checks it against rclpy's serialisation.

    Returns
    -------
    (int, list of DiagnosticStatus) or None
        None for bytes that are no complete DiagnosticArray.
    """
    raw = bytes(raw)
    stamp = header_stamp_ns(raw)
    endian = _endian(raw)
    if stamp is None or endian is None:
        return None
    try:
        _, pos = _string(raw, _STAMP_END, endian)               # header.frame_id
        count, pos = _count(raw, pos, endian)
        statuses = []
        for _ in range(count):
            if pos >= len(raw):
                return None
            level = raw[pos]
            name, pos = _string(raw, pos + 1, endian)
            message, pos = _string(raw, pos, endian)
            hardware_id, pos = _string(raw, pos, endian)
            pairs, pos = _count(raw, pos, endian)
            values = {}
            for _ in range(pairs):
                key, pos = _string(raw, pos, endian)
                values[key], pos = _string(raw, pos, endian)
            statuses.append(DiagnosticStatus(name, level, message, hardware_id, values))
    except struct.error:
        return None
    return stamp, statuses
