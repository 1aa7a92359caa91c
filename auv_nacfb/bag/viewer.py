"""The viewer topics of a run bag: ``/tf``, ``/tf_static``, ``/auv/markers``, ``/auv/trail``.

With ``viewer=True`` :func:`~auv_nacfb.bag.writer.write_run_bag` also writes topics for a
viewer such as Foxglove (derived from the same rows, nothing new is computed but the
virtual target's position, eq (6) solved for P):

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
previous row's, so the rates hold for any ``dt`` and across
:meth:`~auv_nacfb.bag.writer.RunBagWriter.write_rows` calls.

The messages are packed with the layouts of :mod:`auv_nacfb.bag.cdr`.
"""

from __future__ import annotations

import numpy as np

from auv_nacfb.bag.cdr import (
    MARKER_ARROW,
    MARKER_SPHERE,
    MarkerStyle,
    PathLayouts,
    marker_array_layout,
    tf_message_layout,
)
from auv_nacfb.contract import TopicSpec

#: Contract keys of the topics written with ``viewer=True`` (see the module docstring).
VIEWER_TOPICS = ('tf_static', 'tf', 'markers', 'trail')
TF_PERIOD_NS = 20_000_000
MARKER_PERIOD_NS = 100_000_000
TRAIL_POINT_PERIOD_NS = 500_000_000
TRAIL_PERIOD_NS = 1_000_000_000
#: world_enu <- world_ned: rotation by pi about (1, 1, 0)/sqrt(2), i.e. (x, y, z)_enu =
#: (y, x, -z)_ned; quaternion (x, y, z, w).
ENU_FROM_NED_QUATERNION = (0.7071067811865476, 0.7071067811865476, 0.0, 0.0)
_NS_PER_S = 1_000_000_000

#: The arrow points along body x (forward); the vehicle of the paper is about 3 m long.
VEHICLE_MARKER = MarkerStyle('vehicle', 0, MARKER_ARROW, (3.0, 0.4, 0.6), (1.0, 0.55, 0.0, 1.0))
TARGET_MARKER = MarkerStyle('virtual_target', 0, MARKER_SPHERE, (0.8, 0.8, 0.8),
                            (0.9, 0.1, 0.1, 1.0))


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

