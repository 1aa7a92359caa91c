"""The viewer topics of a run bag: ``/tf``, ``/tf_static``, ``/auv/markers``, ``/auv/trail``.

With ``viewer=True`` :func:`~auv_nacfb.bag.writer.write_run_bag` also writes topics for a
viewer such as Foxglove (derived from the same rows, nothing new is computed but the
virtual target's position, eq (6) solved for P):

* ``/tf`` (tf2_msgs/TFMessage): world_ned -> base_link_frd at :data:`TF_PERIOD_NS` (50 Hz);
* ``/tf_static``, once: the REP 105 / REP 103 frames of other tools (:func:`static_transforms`):
  ``map`` (ENU, z up) -> ``world_ned`` (x and y swapped, z flipped), an identity ``map`` ->
  ``odom``, and ``base_link_frd`` -> ``base_link`` (FLU, a half turn about x), so that a
  z-up tool shows depth downwards in ``map`` and the vehicle the right way up in
  ``base_link``;
* ``/auv/markers`` (visualization_msgs/MarkerArray) at :data:`MARKER_PERIOD_NS` (10 Hz):
  an arrow at the vehicle pose (ns ``vehicle``) and a sphere at the virtual target P (ns
  ``virtual_target``), both in world_ned;
* ``/auv/trail`` (nav_msgs/Path), published every :data:`TRAIL_PERIOD_NS` (1 s) and once
  more at the last row: the path travelled so far, ending at the current pose, in at most
  :data:`TRAIL_MAX_POSES` poses (:class:`Trail`): the last :data:`TRAIL_RECENT_POSES` points
  (one per :data:`TRAIL_POINT_PERIOD_NS`, 0.5 s: the last minute) and before them the older
  points, decimated (the period doubles whenever they exceed the remaining budget). Each
  message is the whole trail, so a viewer showing the latest message (Foxglove after a seek
  too) draws it, and its size is bounded (at most about 20 kB), so the bag grows linearly
  with the run (the trail used to carry every point so far in each message: 47 % of a 2000 s
  bag).

A topic is decimated by stamp: a row is published when ``stamp // period`` differs from the
previous row's, so the rates hold for any ``dt`` and across
:meth:`~auv_nacfb.bag.writer.RunBagWriter.write_rows` calls.

The messages are packed with the layouts of :mod:`auv_nacfb.bag.cdr`. The ``bag_recorder``
node (:mod:`auv_nacfb.ros.bag_recorder`) writes the same topics from the messages it
records: :class:`LiveViewerTopics` is :class:`_ViewerTopics` fed one serialized odometry
(and path error) at a time, plain bytes in and out, no ROS.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np

from auv_nacfb.bag.cdr import (
    MARKER_ARROW,
    MARKER_SPHERE,
    CdrLayout,
    MarkerStyle,
    PathLayouts,
    array_value,
    marker_array_layout,
    odometry_pose,
    tf_message_layout,
)
from auv_nacfb.contract import TopicSpec

#: Contract keys of the topics written with ``viewer=True`` (see the module docstring).
VIEWER_TOPICS = ('tf_static', 'tf', 'markers', 'trail')
TF_PERIOD_NS = 20_000_000
MARKER_PERIOD_NS = 100_000_000
TRAIL_POINT_PERIOD_NS = 500_000_000
TRAIL_PERIOD_NS = 1_000_000_000
#: The poses of a ``/auv/trail`` message at most, and of them the recent ones at full rate.
TRAIL_MAX_POSES = 256
TRAIL_RECENT_POSES = 120
#: map (ENU) <- world_ned: rotation by pi about (1, 1, 0)/sqrt(2), i.e. (x, y, z)_enu =
#: (y, x, -z)_ned; quaternion (x, y, z, w).
ENU_FROM_NED_QUATERNION = (0.7071067811865476, 0.7071067811865476, 0.0, 0.0)
#: base_link_frd <- base_link (FLU): rotation by pi about x, (x, y, z)_frd = (x, -y, -z)_flu
#: (its own inverse); quaternion (x, y, z, w).
FRD_FROM_FLU_QUATERNION = (1.0, 0.0, 0.0, 0.0)
IDENTITY_QUATERNION = (0.0, 0.0, 0.0, 1.0)
#: The ros-maritime suffix of a body frame with z down; REP 105's ``base_link`` is FLU.
FRD_SUFFIX = '_frd'
#: REP 105's odometry frame, with the body frame's per-vehicle prefix (``vehicle1/odom``).
ODOM_FRAME = 'odom'
_NS_PER_S = 1_000_000_000

#: The arrow points along body x (forward); the vehicle of the paper is about 3 m long.
VEHICLE_MARKER = MarkerStyle('vehicle', 0, MARKER_ARROW, (3.0, 0.4, 0.6), (1.0, 0.55, 0.0, 1.0))
TARGET_MARKER = MarkerStyle('virtual_target', 0, MARKER_SPHERE, (0.8, 0.8, 0.8),
                            (0.9, 0.1, 0.1, 1.0))


def flu_frame(frd_frame: str) -> str:
    """Return the FLU body frame of an FRD one (``v1/base_link_frd`` -> ``v1/base_link``).

    Raises
    ------
    ValueError
        The name does not end with :data:`FRD_SUFFIX`.
    """
    if not frd_frame.endswith(FRD_SUFFIX) or frd_frame == FRD_SUFFIX:
        raise ValueError(f'body frame {frd_frame!r} does not end with {FRD_SUFFIX!r}')
    return frd_frame[:-len(FRD_SUFFIX)]


def static_transforms(specs: dict[str, TopicSpec]) -> tuple[tuple[str, str, tuple], ...]:
    """Return the ``(parent, child, quaternion x y z w)`` of ``/tf_static`` (zero translations).

    * ``map`` -> ``world_ned`` (:data:`ENU_FROM_NED_QUATERNION`): ``map`` is REP 105's
      world frame, ENU with z up (REP 103); ``world_ned`` the contract's NED world frame.
    * ``map`` -> ``odom`` (identity, the body frame's prefix): the simulated pose has no
      drift, so REP 105's odometry frame coincides with ``map``; tools that look up
      ``odom`` -> ``base_link`` find it.
    * ``base_link_frd`` -> ``base_link`` (:data:`FRD_FROM_FLU_QUATERNION`): REP 103's
      body frame, x forward, y left, z up, next to the ros-maritime ``_frd`` one.

    The frames are the contract's (``tf_static`` frame_id and child_frame_id, ``tf``
    child_frame_id): a per-vehicle prefix of the body frame carries over.
    """
    static, body = specs['tf_static'], specs['tf'].child_frame_id
    flu = flu_frame(body)
    prefix = flu[:flu.rindex('/') + 1] if '/' in flu else ''   # 'vehicle1/' or ''
    return ((static.frame_id, static.child_frame_id, ENU_FROM_NED_QUATERNION),
            (static.frame_id, prefix + ODOM_FRAME, IDENTITY_QUATERNION),
            (body, flu, FRD_FROM_FLU_QUATERNION))


def static_tf_message(specs: dict[str, TopicSpec], ns: int) -> bytes:
    """Return the CDR bytes of the ``/tf_static`` TFMessage stamped ``ns`` (bags and live)."""
    transforms = static_transforms(specs)
    layout = CdrLayout().uint32(len(transforms))
    columns: dict[str, np.ndarray] = {}
    sec, nanosec = divmod(ns, _NS_PER_S)
    for i, (parent, child, rotation) in enumerate(transforms):
        layout.stamp(parent, f't{i}_').string(child).slot(f't{i}_translation', '<f8', 3) \
            .slot(f't{i}_rotation', '<f8', 4)
        columns.update({f't{i}_sec': np.array([sec]), f't{i}_nanosec': np.array([nanosec]),
                        f't{i}_translation': np.zeros((1, 3)),
                        f't{i}_rotation': np.array([rotation])})
    return layout.pack(**columns)[0].tobytes()


class Trail:
    """The poses of ``/auv/trail``: the recent ones at full rate, the older ones decimated.

    :meth:`add` takes the points in stamp order (the caller decimates them to one per
    :data:`TRAIL_POINT_PERIOD_NS`). The last ``recent`` points are kept as they are; a
    point older than them is kept if it is the first of its ``stamp // period`` (period
    :data:`TRAIL_POINT_PERIOD_NS` at first), and whenever the older points exceed
    ``max_poses - recent`` the period doubles and only the first point of each new period
    stays (the first point of the run always does). A message therefore holds at most
    ``max_poses`` poses (one more with the current pose added), whatever the length of the
    run: O(1) bytes per message.

    Parameters
    ----------
    frame_id : str
        The frame of the path and of its poses.
    max_poses : int
        Poses of a message at most (the current pose of :meth:`message` aside).
    recent : int
        Of them, the last points kept at full rate.
    """

    def __init__(self, frame_id: str, max_poses: int = TRAIL_MAX_POSES,
                 recent: int = TRAIL_RECENT_POSES) -> None:
        if not 0 < recent <= max_poses - 2:
            raise ValueError(f'trail of {max_poses} poses with {recent} recent ones: expected '
                             '0 < recent <= max_poses - 2')
        self._layouts = PathLayouts(frame_id)
        self._recent: deque[tuple[int, tuple[float, ...]]] = deque()
        self._recent_max = recent
        self._older: list[tuple[int, tuple[float, ...]]] = []
        self._older_max = max_poses - recent
        self.older_period_ns = TRAIL_POINT_PERIOD_NS
        self.last_stamp: int | None = None

    def __len__(self) -> int:
        return len(self._older) + len(self._recent)

    def add(self, ns: int, pose: Any) -> None:
        """Add the point stamped ``ns`` (after every point added), pose x y z qx qy qz qw."""
        self._recent.append((ns, tuple(float(v) for v in pose)))
        self.last_stamp = ns
        if len(self._recent) > self._recent_max:
            self._age(*self._recent.popleft())

    def _age(self, ns: int, pose: tuple[float, ...]) -> None:
        period = self.older_period_ns
        if self._older and ns // period == self._older[-1][0] // period:
            return
        self._older.append((ns, pose))
        while len(self._older) > self._older_max:
            period = self.older_period_ns = 2 * self.older_period_ns
            kept = self._older[:1]
            for point in self._older[1:]:
                if point[0] // period != kept[-1][0] // period:
                    kept.append(point)
            self._older = kept

    def message(self, stamp_ns: int, current: tuple[int, Any] | None = None) -> bytes:
        """Return the CDR bytes of the Path stamped ``stamp_ns``: the points kept, in order.

        ``current`` (stamp, pose) is appended unless it is the last point already.
        """
        points = [*self._older, *self._recent]
        if current is not None and (not points or points[-1][0] != current[0]):
            points.append((current[0], tuple(float(v) for v in current[1])))
        ns = np.array([stamp for stamp, _ in points], dtype=np.int64)
        sec, nanosec = np.divmod(ns, _NS_PER_S)
        pose = np.array([pose for _, pose in points], dtype=float).reshape(len(points), 7)
        return self._layouts.message(stamp_ns, len(points),
                                     self._layouts.elements(0, sec, nanosec, pose))


class _ViewerTopics:
    """The decimated viewer messages of consecutive blocks of rows (module docstring)."""

    def __init__(self, specs: dict[str, TopicSpec]) -> None:
        tf, frame = specs['tf'], specs['markers'].frame_id
        self._tf = tf_message_layout(tf.frame_id, tf.child_frame_id)
        self._markers = marker_array_layout(frame, (VEHICLE_MARKER, TARGET_MARKER))
        self._trail = Trail(specs['trail'].frame_id)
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

        points = self._rows('trail_point', ns, TRAIL_POINT_PERIOD_NS).tolist()
        added = 0
        for k in self._rows('trail', ns, TRAIL_PERIOD_NS).tolist():
            while added < len(points) and points[added] <= k:   # the points up to row k
                self._trail.add(int(ns[points[added]]), pose[points[added]])
                added += 1
            out.append(('trail', k, self._trail.message(int(ns[k]))))
            self._trail_published_at = int(ns[k])
        for row in points[added:]:
            self._trail.add(int(ns[row]), pose[row])
        self._last_row = (int(ns[-1]), pose[-1].copy())
        return out

    def final_trail(self, stamp: int) -> bytes | None:
        """Return the whole trail (last row added) at ``stamp``; None if just published."""
        if self._last_row is None or self._trail_published_at == stamp:
            return None
        self._trail_published_at = stamp
        return self._trail.message(stamp, self._last_row)

class LiveViewerTopics(_ViewerTopics):
    """The viewer topics of :func:`~auv_nacfb.bag.writer.write_run_bag`, built live.

    The writer's layouts (``/tf``, ``/auv/markers``, ``/auv/trail``; ``/tf_static``
    from :func:`static_tf_message`), periods and decimation rule
    (a message at the first stamp of each ``stamp // period``), fed one odometry at a
    time instead of a block of rows. Each method returns ``(contract key, log time,
    CDR bytes)`` to write now. Odometries not newer than the last one (a plant's repeat)
    add nothing. The sphere of ``/auv/markers`` is P = ``path.sample(path_parameter)``:
    a marker stamp waits for its path error (at most :data:`MARKER_BACKLOG` of them; path
    errors come in stamp order, so one older than the newest seen is dropped).

    Parameters
    ----------
    specs : dict
        Contract key -> TopicSpec of the viewer topics and ``path_error``.
    path : auv_nacfb.core.paths.Path
        The scenario's path (P of the markers).
    """

    MARKER_BACKLOG = 64

    def __init__(self, specs: dict[str, TopicSpec], path: Any) -> None:
        super().__init__(specs)
        self._specs = specs
        self._labels = specs['path_error'].labels
        self._path = path
        self._last_ns = -1
        self._waiting: dict[int, tuple[float, ...]] = {}   # marker stamp -> vehicle pose
        self._early: dict[int, float] = {}                  # stamp -> path parameter

    def _due(self, stream: str, ns: int, period: int) -> bool:
        bucket = ns // period
        if bucket == self._bucket[stream]:
            return False
        self._bucket[stream] = bucket
        return True

    @staticmethod
    def _stamp(ns: int) -> tuple[np.ndarray, np.ndarray]:
        sec, nanosec = divmod(ns, _NS_PER_S)
        return np.array([sec]), np.array([nanosec])

    def _markers_message(self, ns: int, pose: tuple[float, ...], varpi: float) -> bytes:
        sec, nanosec = self._stamp(ns)
        target = np.zeros((1, 7))
        target[0, :3] = self._path.sample(np.array([varpi]))[0]
        target[0, 6] = 1.0
        return self._markers.pack(
            vehicle_sec=sec, vehicle_nanosec=nanosec, vehicle_pose=np.array([pose]),
            virtual_target_sec=sec, virtual_target_nanosec=nanosec,
            virtual_target_pose=target)[0].tobytes()

    def odometry(self, ns: int, raw: bytes) -> list[tuple[str, int, bytes]]:
        """Return the viewer messages due at the odometry ``raw`` stamped ``ns``."""
        if ns <= self._last_ns:
            return []
        pose = odometry_pose(raw)
        if pose is None:
            return []
        out: list[tuple[str, int, bytes]] = []
        sec, nanosec = self._stamp(ns)
        row = np.array([pose])
        if self._last_ns < 0:
            out.append(('tf_static', ns, static_tf_message(self._specs, ns)))
        self._last_ns = ns
        if self._due('tf', ns, TF_PERIOD_NS):
            out.append(('tf', ns, self._tf.pack(sec=sec, nanosec=nanosec,
                                                translation=row[:, :3],
                                                rotation=row[:, 3:])[0].tobytes()))
        if self._early:
            self._early = {stamp: varpi for stamp, varpi in self._early.items() if stamp >= ns}
        if self._due('markers', ns, MARKER_PERIOD_NS):
            if ns in self._early:
                out.append(('markers', ns,
                            self._markers_message(ns, pose, self._early.pop(ns))))
            else:
                self._waiting[ns] = pose
                while len(self._waiting) > self.MARKER_BACKLOG:
                    del self._waiting[min(self._waiting)]
        if self._due('trail_point', ns, TRAIL_POINT_PERIOD_NS):
            self._trail.add(ns, pose)
        if self._due('trail', ns, TRAIL_PERIOD_NS):
            out.append(('trail', ns, self._trail.message(ns)))
            self._trail_published_at = ns
        self._last_row = (ns, row[0])
        return out

    def wants_path_error(self, ns: int) -> bool:
        """Return True if the path error stamped ``ns`` completes (or may complete) a marker."""
        return ns in self._waiting or ns > self._last_ns

    def path_error(self, ns: int, raw: bytes) -> list[tuple[str, int, bytes]]:
        """Return the markers message completed by the path error ``raw`` stamped ``ns``."""
        for stamp in [stamp for stamp in self._waiting if stamp < ns]:
            del self._waiting[stamp]      # its path error was lost
        if not self.wants_path_error(ns):
            return []
        varpi = array_value(raw, self._labels, 'path_parameter')
        if varpi is None:
            return []
        pose = self._waiting.pop(ns, None)
        if pose is not None:
            return [('markers', ns, self._markers_message(ns, pose, varpi))]
        if ns > self._last_ns:            # before its odometry (another subscription)
            self._early[ns] = varpi
            while len(self._early) > self.MARKER_BACKLOG:
                del self._early[min(self._early)]
        return []

    def finish(self) -> list[tuple[str, int, bytes]]:
        """Return the last trail (with the last odometry's position), unless just published."""
        if self._last_row is None:
            return []
        stamp = self._last_row[0]
        final = self.final_trail(stamp)
        return [] if final is None else [('trail', stamp, final)]
