"""Parametric 3D desired paths p(s) with analytic first and second derivatives.

All positions are in the earth-fixed NED frame (x north, y east, z down), in metres.
A path maps its parameter ``s`` to a point ``p(s)``; the guidance law (eqs 5-11 of the paper)
needs ``p``, ``dp/ds`` and ``d2p/ds2`` at every control step, which :meth:`Path.derivatives`
returns as tuples of Python floats.

Path types (the ``path.type`` parameter) and their sub-sections:

``spiral``
    The paper's desired path, eq (46); ``s`` is NOT arc length::

        x = centre_x + radius cos(angular_rate s)
        y = centre_y + radius sin(angular_rate s)
        z = depth_rate s + depth_offset

    ``radius`` (m, > 0), ``angular_rate`` (rad per unit s, nonzero; > 0 turns to starboard),
    ``depth_rate`` (m per unit s), ``depth_offset`` (m), ``centre_x``, ``centre_y`` (m).
    Range ``(-inf, inf)``.
``helix``
    A helix parameterised by arc length (``|p'| = 1``). ``centre`` ``[x, y, z]`` (m; ``z`` is
    the depth of the start point), ``radius`` (m, > 0), ``pitch`` (m of z change per full turn;
    > 0 descends in NED, 0 is a horizontal circle), ``direction`` (``starboard``: heading
    increases, clockwise seen from above; ``port``: heading decreases), ``start_angle`` (rad,
    angle of the start point around the centre, from north towards east). Range ``[0, inf)``.

    The spiral ``(R, w, a, b, centre_x, centre_y)`` is the same curve as the helix with
    ``radius = R``, ``pitch = 2 pi a / w``, ``direction = starboard`` if ``w > 0`` else
    ``port``, ``start_angle = w s0``, ``centre = [centre_x, centre_y, a s0 + b]``, traversed
    from the spiral's ``s0``; the helix arc length is ``sqrt((R w)^2 + a^2) (s - s0)``.
    For eq (46) with ``s0 = 0``: ``radius = 50``, ``pitch = -2 pi / 0.6 = -10.472 m`` (the
    spiral rises in NED), ``centre = [0, 0, -1]``, ``start_angle = 0``, and helix arc length
    ``sqrt(901) s = 30.017 s``. Those are the helix defaults.
``line``
    ``start`` ``[x, y, z]`` (m) and ``direction`` ``[dx, dy, dz]`` (any finite nonzero vector,
    normalised internally); ``s`` is arc length. Range ``[0, inf)``.
``waypoints``
    A cubic spline per coordinate through the waypoints over cumulative chord length.
    ``points`` is a FLAT list ``[x0, y0, z0, x1, y1, z1, ...]`` (m; ROS 2 parameters cannot
    hold nested lists) of at least 2 waypoints, consecutive waypoints at least
    :data:`MIN_WAYPOINT_SPACING` apart; ``boundary`` is ``natural`` (zero curvature at the
    ends), ``clamped`` (zero first derivative at the ends, so the course is undefined there)
    or ``not-a-knot``. Range ``[0, total chord length]``; :meth:`WaypointPath.derivatives`
    clamps ``s`` to the range (the guidance stops the virtual target at the end).

Missing sub-keys take the values of :data:`DEFAULTS`; unknown sub-keys are errors. Every bad
value raises :class:`~auv_nacfb.core.errors.ConfigError` naming the dotted parameter
(e.g. ``path.helix.radius``), the value and the valid range.
"""

from __future__ import annotations

import abc
import math
import numbers
from bisect import bisect_right
from collections.abc import Iterable, Mapping

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.optimize import minimize_scalar

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.validate import POSITIVE, Param, declare

Vector3 = tuple[float, float, float]
Derivatives = tuple[Vector3, Vector3, Vector3]

PATH_TYPES = ('spiral', 'helix', 'line', 'waypoints')
HELIX_DIRECTIONS = ('starboard', 'port')
SPLINE_BOUNDARIES = ('natural', 'clamped', 'not-a-knot')

FULL_TURN = 2.0 * math.pi  # rad

# Paper eq (46): x = 50 cos(0.6 s), y = 50 sin(0.6 s), z = -s - 1.
PAPER_SPIRAL_RADIUS = 50.0  # m
PAPER_SPIRAL_ANGULAR_RATE = 0.6  # rad per unit s
PAPER_SPIRAL_DEPTH_RATE = -1.0  # m per unit s
PAPER_SPIRAL_DEPTH_OFFSET = -1.0  # m

#: The sub-section of each path type, ``path.<type>.<key>``: kind, unit (the unit the
#: validation messages name), meaning, range and default (see the module docstring).
PATH_PARAMETERS: dict[str, dict[str, Param]] = {
    'spiral': declare(
        Param('radius', 'double', 'm', 'spiral radius R, eq (46)',
              default=PAPER_SPIRAL_RADIUS, **POSITIVE),
        Param('angular_rate', 'double', 'rad per unit s',
              'spiral angle per unit path parameter w, eq (46); nonzero, > 0 to starboard',
              default=PAPER_SPIRAL_ANGULAR_RATE),
        Param('depth_rate', 'double', 'm per unit s', 'z per unit path parameter, eq (46)',
              default=PAPER_SPIRAL_DEPTH_RATE),
        Param('depth_offset', 'double', 'm', 'z at parameter 0, eq (46)',
              default=PAPER_SPIRAL_DEPTH_OFFSET),
        Param('centre_x', 'double', 'm', 'x of the circle centre', default=0.0),
        Param('centre_y', 'double', 'm', 'y of the circle centre', default=0.0),
    ),
    # The paper spiral's geometry from s = 0, parameterised by arc length.
    'helix': declare(
        Param('centre', 'double[]', 'm', '[x, y, z] of the axis; z: depth of the start point',
              length=3, default=[0.0, 0.0, PAPER_SPIRAL_DEPTH_OFFSET]),
        Param('radius', 'double', 'm', 'helix radius', default=PAPER_SPIRAL_RADIUS,
              **POSITIVE),
        Param('pitch', 'double', 'm per turn', 'depth change per turn (> 0 descends)',
              default=FULL_TURN * PAPER_SPIRAL_DEPTH_RATE / PAPER_SPIRAL_ANGULAR_RATE),
        Param('direction', 'string', '', 'sense of turn', choices=HELIX_DIRECTIONS,
              default='starboard'),
        Param('start_angle', 'double', 'rad', 'angle of the start point, north towards east',
              default=0.0),
    ),
    'line': declare(
        Param('start', 'double[]', 'm', '[x, y, z] of the point at s = 0', length=3,
              default=[0.0, 0.0, 0.0]),
        Param('direction', 'double[]', '-', '[dx, dy, dz], not all zero (normalised)',
              length=3, default=[1.0, 0.0, 0.0]),
    ),
    # A gentle descending S-curve, 5 m deeper at every waypoint.
    'waypoints': declare(
        Param('points', 'double[]', 'm', 'flat [x0, y0, z0, x1, y1, z1, ...], >= 2 waypoints',
              min_length=6,
              default=[0.0, 0.0, 5.0, 50.0, 0.0, 10.0, 100.0, 50.0, 15.0, 150.0, 50.0, 20.0]),
        Param('boundary', 'string', '', 'spline end conditions', choices=SPLINE_BOUNDARIES,
              default='natural'),
    ),
}
#: ``path.type``.
PATH_TYPE_PARAMETER = Param('type', 'string', '', 'path shape; its sub-section holds the '
                            'geometry', choices=PATH_TYPES)

#: Default sub-sections, one per path type (from :data:`PATH_PARAMETERS`). Read-only by
#: convention: :func:`make_path` never mutates it.
DEFAULTS: dict[str, dict[str, object]] = {
    kind: {key: param.default for key, param in table.items()}
    for kind, table in PATH_PARAMETERS.items()}


def _unit(kind: str, key: str) -> str:
    return PATH_PARAMETERS[kind][key].unit


#: Consecutive waypoints closer than this are rejected (m).
MIN_WAYPOINT_SPACING = 1e-6

#: Half width of the :meth:`Path.nearest_parameter` search window around s = 0 used for an
#: infinite end of the path's range when the caller gives no bound (units of s).
DEFAULT_SEARCH_HALF_WIDTH = 1000.0
#: Coarse samples per full turn of a spiral or helix in the nearest-point search.
SAMPLES_PER_TURN = 64
#: Coarse samples per spline segment (between consecutive waypoints).
SAMPLES_PER_SEGMENT = 32
#: Coarse samples of a straight line (its squared distance is convex in s).
LINE_SAMPLES = 16
#: Bounds on the number of coarse samples of one nearest-point search.
MIN_COARSE_SAMPLES = 16
MAX_COARSE_SAMPLES = 200_000
#: Absolute parameter tolerance of the bounded scalar refinement (units of s).
NEAREST_XATOL = 1e-10
#: Newton steps on (p - q) . p' = 0 polishing the bounded refinement.
NEWTON_POLISH_STEPS = 2


def _number(parameter: str, value: object, unit: str) -> float:
    """Return ``value`` as a finite float, or raise ConfigError (bools are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(parameter, value, f'must be a finite number ({unit})')
    number = float(value)
    if not math.isfinite(number):
        raise ConfigError(parameter, value, f'must be a finite number ({unit})')
    return number


def _positive(parameter: str, value: object, unit: str) -> float:
    """Return ``value`` as a finite float > 0, or raise ConfigError."""
    number = _number(parameter, value, unit)
    if number <= 0.0:
        raise ConfigError(parameter, value, f'must be > 0 {unit}')
    return number


def _sequence(parameter: str, value: object, valid: str) -> list[object]:
    """Return the items of a list-like ``value`` (not a string or mapping), or raise."""
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
        raise ConfigError(parameter, value, valid)
    return list(value)


def _vector3(parameter: str, value: object, unit: str) -> Vector3:
    """Return ``value`` as three finite floats, or raise ConfigError."""
    valid = f'must be a list of 3 finite numbers [x, y, z] ({unit})'
    items = _sequence(parameter, value, valid)
    if len(items) != 3:
        raise ConfigError(parameter, value, valid)
    try:
        x, y, z = (_number(parameter, item, unit) for item in items)
    except ConfigError:
        raise ConfigError(parameter, value, valid) from None
    return (x, y, z)


def _choice(parameter: str, value: object, choices: tuple[str, ...]) -> str:
    """Return ``value`` if it is one of ``choices``, or raise ConfigError."""
    if not isinstance(value, str) or value not in choices:
        raise ConfigError(parameter, value, f'must be one of {", ".join(choices)}')
    return value


class Path(abc.ABC):
    """A parametric 3D path p(s) in NED (m) with analytic derivatives.

    Attributes
    ----------
    s_min, s_max : float
        Range of the path parameter (either may be infinite).
    kind : str
        The ``path.type`` that builds this path.
    """

    s_min: float
    s_max: float
    kind: str

    @abc.abstractmethod
    def derivatives(self, s: float) -> Derivatives:
        """Return ``(p, dp/ds, d2p/ds2)`` at the scalar parameter ``s``.

        Parameters
        ----------
        s : float
            Path parameter (units of s).

        Returns
        -------
        p : tuple of 3 float
            Point (m).
        dp : tuple of 3 float
            First derivative (m per unit s).
        ddp : tuple of 3 float
            Second derivative (m per unit s squared).
        """

    def tangent(self, s: float) -> Vector3:
        """Return ``dp/ds`` at ``s``: ``derivatives(s)[1]``, the same floats.

        The virtual target law needs only the tangent (four times a step); the analytic
        paths override this with the tangent's own expressions.
        """
        return self.derivatives(s)[1]

    @abc.abstractmethod
    def sample(self, s: np.ndarray) -> np.ndarray:
        """Return the points ``p(s)`` for an array of parameters, shape (N, 3) (m)."""

    @abc.abstractmethod
    def to_config(self) -> dict[str, object]:
        """Return the ``path`` config section that rebuilds this path with :func:`make_path`."""

    def _coarse_grid(self, s_lo: float, s_hi: float) -> np.ndarray:
        """Return the sorted coarse parameters of the nearest-point search in [s_lo, s_hi]."""
        count = math.ceil((s_hi - s_lo) / self._coarse_step()) + 1
        count = min(max(count, MIN_COARSE_SAMPLES), MAX_COARSE_SAMPLES)
        return np.linspace(s_lo, s_hi, count)

    def _coarse_step(self) -> float:
        """Return a parameter step fine enough to bracket the nearest point (units of s)."""
        return math.inf

    def _search_window(self, s_lo: float | None, s_hi: float | None) -> tuple[float, float]:
        """Return the finite search interval: the request, intersected with the path's range.

        An infinite end with no caller bound becomes ``-/+ DEFAULT_SEARCH_HALF_WIDTH``, or one
        half width beyond the other end if that lies outside the default window.
        """
        lo = self.s_min if s_lo is None else max(float(s_lo), self.s_min)
        hi = self.s_max if s_hi is None else min(float(s_hi), self.s_max)
        if math.isinf(lo):
            lo = -DEFAULT_SEARCH_HALF_WIDTH if math.isinf(hi) else min(
                -DEFAULT_SEARCH_HALF_WIDTH, hi - DEFAULT_SEARCH_HALF_WIDTH)
        if math.isinf(hi):
            hi = max(DEFAULT_SEARCH_HALF_WIDTH, lo + DEFAULT_SEARCH_HALF_WIDTH)
        if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
            raise ValueError(
                f'empty search window [{s_lo}, {s_hi}] for a path on [{self.s_min}, {self.s_max}]')
        return lo, hi

    def nearest_parameter(
        self, point: np.ndarray, s_lo: float | None = None, s_hi: float | None = None,
    ) -> float:
        """Return the parameter of the path point closest to ``point``.

        Coarse vectorised sampling of the window (resolution set per path type), bounded
        Brent refinement (``scipy.optimize.minimize_scalar(method='bounded')``) between the
        neighbours of the best sample, then a few Newton steps on ``(p - q) . p' = 0``
        kept only if they reduce the distance.

        Parameters
        ----------
        point : array_like, shape (3,)
            Query point in NED (m).
        s_lo, s_hi : float, optional
            Search window (units of s), intersected with ``[s_min, s_max]``. An infinite end
            without a bound becomes ``-/+ DEFAULT_SEARCH_HALF_WIDTH`` around 0.

        Returns
        -------
        float
            The parameter in the window minimising the distance (units of s). Where several
            are equally close (the turns of a horizontal circle, a point on a helix axis) it
            is any one of them: pass a window around the current parameter.

        Raises
        ------
        ValueError
            If ``point`` is not 3 finite numbers or the window is empty.
        """
        query = np.asarray(point, dtype=float)
        if query.shape != (3,) or not np.all(np.isfinite(query)):
            raise ValueError(f'point must be 3 finite numbers, got {point!r}')
        lo, hi = self._search_window(s_lo, s_hi)
        if lo == hi:
            return lo
        qx, qy, qz = (float(q) for q in query)

        def squared_distance(s: float) -> float:
            (x, y, z), _, _ = self.derivatives(s)
            return (x - qx) ** 2 + (y - qy) ** 2 + (z - qz) ** 2

        grid = self._coarse_grid(lo, hi)
        distances = np.sum((self.sample(grid) - query) ** 2, axis=1)
        best = int(np.argmin(distances))
        bracket_lo = float(grid[max(best - 1, 0)])
        bracket_hi = float(grid[min(best + 1, grid.size - 1)])
        best_s = float(grid[best])
        best_d = squared_distance(best_s)
        result = minimize_scalar(
            squared_distance, bounds=(bracket_lo, bracket_hi), method='bounded',
            options={'xatol': NEAREST_XATOL})
        if float(result.fun) < best_d:
            best_s, best_d = float(result.x), float(result.fun)
        for _ in range(NEWTON_POLISH_STEPS):
            (x, y, z), (dx, dy, dz), (ddx, ddy, ddz) = self.derivatives(best_s)
            ex, ey, ez = x - qx, y - qy, z - qz
            gradient = ex * dx + ey * dy + ez * dz
            hessian = dx * dx + dy * dy + dz * dz + ex * ddx + ey * ddy + ez * ddz
            if hessian <= 0.0:
                break
            candidate = min(max(best_s - gradient / hessian, bracket_lo), bracket_hi)
            candidate_d = squared_distance(candidate)
            if candidate_d >= best_d:
                break
            best_s, best_d = candidate, candidate_d
        return best_s

    def __repr__(self) -> str:
        """Return the class name and the config section."""
        return f'{type(self).__name__}({self.to_config()[self.kind]!r})'


class SpiralPath(Path):
    """The paper's spiral, eq (46); the parameter s is not arc length.

    ``p(s) = (centre_x + R cos(w s), centre_y + R sin(w s), a s + b)``, s in (-inf, inf).

    Parameters
    ----------
    radius : float
        R (m), > 0.
    angular_rate : float
        w (rad per unit s), nonzero; > 0 turns to starboard (heading increasing).
    depth_rate : float
        a (m per unit s); < 0 rises in NED, as in eq (46).
    depth_offset : float
        b (m), the depth at s = 0.
    centre_x, centre_y : float
        Centre of the horizontal circle (m).
    """

    kind = 'spiral'
    s_min = -math.inf
    s_max = math.inf

    def __init__(
        self,
        radius: float = PAPER_SPIRAL_RADIUS,
        angular_rate: float = PAPER_SPIRAL_ANGULAR_RATE,
        depth_rate: float = PAPER_SPIRAL_DEPTH_RATE,
        depth_offset: float = PAPER_SPIRAL_DEPTH_OFFSET,
        centre_x: float = 0.0,
        centre_y: float = 0.0,
    ) -> None:
        prefix = 'path.spiral.'
        self.radius = _positive(prefix + 'radius', radius, _unit('spiral', 'radius'))
        self.angular_rate = _number(prefix + 'angular_rate', angular_rate,
                                    _unit('spiral', 'angular_rate'))
        if self.angular_rate == 0.0:
            raise ConfigError(prefix + 'angular_rate', angular_rate,
                              f"must be nonzero ({_unit('spiral', 'angular_rate')})")
        self.depth_rate = _number(prefix + 'depth_rate', depth_rate,
                                  _unit('spiral', 'depth_rate'))
        self.depth_offset = _number(prefix + 'depth_offset', depth_offset,
                                    _unit('spiral', 'depth_offset'))
        self.centre_x = _number(prefix + 'centre_x', centre_x, _unit('spiral', 'centre_x'))
        self.centre_y = _number(prefix + 'centre_y', centre_y, _unit('spiral', 'centre_y'))
        self._radius_rate = self.radius * self.angular_rate  # m per unit s
        self._radius_rate2 = self._radius_rate * self.angular_rate  # m per unit s^2

    def derivatives(self, s: float) -> Derivatives:
        """Return ``(p, dp/ds, d2p/ds2)`` of eq (46) at ``s`` (see :meth:`Path.derivatives`)."""
        angle = self.angular_rate * s
        cos_a = math.cos(angle)
        sin_a = math.sin(angle)
        radius = self.radius
        rate = self._radius_rate
        rate2 = self._radius_rate2
        return (
            (self.centre_x + radius * cos_a, self.centre_y + radius * sin_a,
             self.depth_rate * s + self.depth_offset),
            (-rate * sin_a, rate * cos_a, self.depth_rate),
            (-rate2 * cos_a, -rate2 * sin_a, 0.0),
        )

    def tangent(self, s: float) -> Vector3:
        """Return ``dp/ds`` of eq (46) at ``s`` (the expressions of :meth:`derivatives`)."""
        angle = self.angular_rate * s
        rate = self._radius_rate
        return (-rate * math.sin(angle), rate * math.cos(angle), self.depth_rate)

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Return the points of eq (46) at the parameters ``s``, shape (N, 3) (m)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        angle = self.angular_rate * s
        return np.column_stack((
            self.centre_x + self.radius * np.cos(angle),
            self.centre_y + self.radius * np.sin(angle),
            self.depth_rate * s + self.depth_offset,
        ))

    def _coarse_step(self) -> float:
        """Return 1/SAMPLES_PER_TURN of the parameter span of one turn (units of s)."""
        return FULL_TURN / abs(self.angular_rate) / SAMPLES_PER_TURN

    def to_config(self) -> dict[str, object]:
        """Return the ``path`` section rebuilding this spiral."""
        return {'type': self.kind, self.kind: {
            'radius': self.radius,
            'angular_rate': self.angular_rate,
            'depth_rate': self.depth_rate,
            'depth_offset': self.depth_offset,
            'centre_x': self.centre_x,
            'centre_y': self.centre_y,
        }}


class HelixPath(Path):
    """A circular helix with a vertical axis, parameterised by arc length (``|p'| = 1``).

    With ``c = pitch / (2 pi)``, ``L = sqrt(R^2 + c^2)``, ``d = +1`` (starboard) or ``-1``
    (port) and ``phi(s) = start_angle + d s / L``::

        p(s) = (centre_x + R cos(phi), centre_y + R sin(phi), centre_z + c s / L)

    Its curvature is ``R / L^2`` and its heading ``atan2(y', x') = phi + d pi / 2``.

    Parameters
    ----------
    centre : sequence of 3 float
        ``[x, y, z]`` of the axis (m); ``z`` is the depth of the start point.
    radius : float
        R (m), > 0.
    pitch : float
        Depth change per full turn (m); > 0 descends in NED, 0 is a horizontal circle.
    direction : {'starboard', 'port'}
        ``starboard``: heading increasing (clockwise seen from above, the sense of eq 46).
    start_angle : float
        Angle of the start point around the centre, from north towards east (rad).
    """

    kind = 'helix'
    s_min = 0.0
    s_max = math.inf

    def __init__(
        self,
        centre: Vector3 = (0.0, 0.0, PAPER_SPIRAL_DEPTH_OFFSET),
        radius: float = PAPER_SPIRAL_RADIUS,
        pitch: float = FULL_TURN * PAPER_SPIRAL_DEPTH_RATE / PAPER_SPIRAL_ANGULAR_RATE,
        direction: str = 'starboard',
        start_angle: float = 0.0,
    ) -> None:
        prefix = 'path.helix.'
        self.centre = _vector3(prefix + 'centre', centre, _unit('helix', 'centre'))
        self.radius = _positive(prefix + 'radius', radius, _unit('helix', 'radius'))
        self.pitch = _number(prefix + 'pitch', pitch, _unit('helix', 'pitch'))
        self.direction = _choice(prefix + 'direction', direction,
                                 PATH_PARAMETERS['helix']['direction'].choices)
        self.start_angle = _number(prefix + 'start_angle', start_angle,
                                   _unit('helix', 'start_angle'))
        sense = 1.0 if self.direction == 'starboard' else -1.0
        rise = self.pitch / FULL_TURN  # c, m per rad
        length_per_rad = math.hypot(self.radius, rise)  # L, m of arc per rad of turn
        self._cx, self._cy, self._cz = self.centre
        self._angle_rate = sense / length_per_rad  # rad per m
        self._radius_rate = self.radius * self._angle_rate  # dimensionless
        self._radius_rate2 = self._radius_rate * self._angle_rate  # 1/m, the curvature
        self._depth_rate = rise / length_per_rad  # dimensionless

    def derivatives(self, s: float) -> Derivatives:
        """Return ``(p, dp/ds, d2p/ds2)`` at arc length ``s`` (see :meth:`Path.derivatives`).

        The formula is evaluated for any ``s``, also before the start (``s < 0``).
        """
        angle = self.start_angle + self._angle_rate * s
        cos_a = math.cos(angle)
        sin_a = math.sin(angle)
        radius = self.radius
        rate = self._radius_rate
        rate2 = self._radius_rate2
        return (
            (self._cx + radius * cos_a, self._cy + radius * sin_a,
             self._cz + self._depth_rate * s),
            (-rate * sin_a, rate * cos_a, self._depth_rate),
            (-rate2 * cos_a, -rate2 * sin_a, 0.0),
        )

    def tangent(self, s: float) -> Vector3:
        """Return ``dp/ds`` at arc length ``s`` (the expressions of :meth:`derivatives`)."""
        angle = self.start_angle + self._angle_rate * s
        rate = self._radius_rate
        return (-rate * math.sin(angle), rate * math.cos(angle), self._depth_rate)

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Return the helix points at the arc lengths ``s``, shape (N, 3) (m)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        angle = self.start_angle + self._angle_rate * s
        return np.column_stack((
            self._cx + self.radius * np.cos(angle),
            self._cy + self.radius * np.sin(angle),
            self._cz + self._depth_rate * s,
        ))

    def _coarse_step(self) -> float:
        """Return 1/SAMPLES_PER_TURN of the arc length of one turn (m)."""
        return FULL_TURN / abs(self._angle_rate) / SAMPLES_PER_TURN

    def to_config(self) -> dict[str, object]:
        """Return the ``path`` section rebuilding this helix."""
        return {'type': self.kind, self.kind: {
            'centre': list(self.centre),
            'radius': self.radius,
            'pitch': self.pitch,
            'direction': self.direction,
            'start_angle': self.start_angle,
        }}


class LinePath(Path):
    """A straight line ``p(s) = start + s u`` with ``u`` the unit direction; s is arc length.

    Parameters
    ----------
    start : sequence of 3 float
        ``[x, y, z]`` of the point at s = 0 (m).
    direction : sequence of 3 float
        ``[dx, dy, dz]``, any finite nonzero vector (normalised internally).
    """

    kind = 'line'
    s_min = 0.0
    s_max = math.inf

    def __init__(
        self, start: Vector3 = (0.0, 0.0, 0.0), direction: Vector3 = (1.0, 0.0, 0.0),
    ) -> None:
        prefix = 'path.line.'
        self.start = _vector3(prefix + 'start', start, _unit('line', 'start'))
        valid = 'must be a list of 3 finite numbers [dx, dy, dz], not all zero'
        try:
            self.direction = _vector3(prefix + 'direction', direction,
                                      _unit('line', 'direction'))
        except ConfigError:
            raise ConfigError(prefix + 'direction', direction, valid) from None
        norm = math.hypot(*self.direction)
        if norm == 0.0 or not math.isfinite(norm):
            raise ConfigError(prefix + 'direction', direction, valid)
        self.unit = (self.direction[0] / norm, self.direction[1] / norm, self.direction[2] / norm)
        self._zero = (0.0, 0.0, 0.0)

    def derivatives(self, s: float) -> Derivatives:
        """Return ``(p, dp/ds, d2p/ds2)`` at arc length ``s`` (see :meth:`Path.derivatives`).

        The formula is evaluated for any ``s``, also before the start (``s < 0``).
        """
        ux, uy, uz = self.unit
        x0, y0, z0 = self.start
        return ((x0 + s * ux, y0 + s * uy, z0 + s * uz), self.unit, self._zero)

    def tangent(self, s: float) -> Vector3:
        """Return ``dp/ds``: the unit direction, for any ``s``."""
        return self.unit

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Return the line points at the arc lengths ``s``, shape (N, 3) (m)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return np.asarray(self.start) + s[:, np.newaxis] * np.asarray(self.unit)

    def _coarse_grid(self, s_lo: float, s_hi: float) -> np.ndarray:
        """Return a few samples: the squared distance to a line is convex in s."""
        return np.linspace(s_lo, s_hi, LINE_SAMPLES)

    def to_config(self) -> dict[str, object]:
        """Return the ``path`` section rebuilding this line (direction as given)."""
        return {'type': self.kind, self.kind: {
            'start': list(self.start), 'direction': list(self.direction)}}


class WaypointPath(Path):
    """A C2 cubic spline through 3D waypoints over cumulative chord length.

    One ``scipy.interpolate.CubicSpline`` per coordinate with knots at the cumulative chord
    lengths, so waypoint ``k`` is reached at ``s_k = sum_{j<k} |w_{j+1} - w_j|``. The
    parameter is close to, but not exactly, arc length.

    Parameters
    ----------
    points : sequence of float
        Flat ``[x0, y0, z0, x1, y1, z1, ...]`` (m), at least 2 waypoints, consecutive
        waypoints at least :data:`MIN_WAYPOINT_SPACING` apart.
    boundary : {'natural', 'clamped', 'not-a-knot'}
        End conditions of the spline (``clamped``: zero first derivative at the ends).
    """

    kind = 'waypoints'

    def __init__(self, points: Iterable[float], boundary: str = 'natural') -> None:
        prefix = 'path.waypoints.'
        valid = ('must be a flat list [x0, y0, z0, x1, y1, z1, ...] of at least 2 waypoints '
                 '(length a multiple of 3, m)')
        items = _sequence(prefix + 'points', points, valid)
        if len(items) % 3 != 0 or len(items) < 6:
            raise ConfigError(prefix + 'points', points, valid)
        unit = _unit('waypoints', 'points')
        flat = [_number(f'{prefix}points[{index}]', item, unit)
                for index, item in enumerate(items)]
        self.boundary = _choice(prefix + 'boundary', boundary,
                                PATH_PARAMETERS['waypoints']['boundary'].choices)
        waypoints = np.asarray(flat).reshape(-1, 3)
        chords = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
        for index, chord in enumerate(chords, start=1):
            if not chord >= MIN_WAYPOINT_SPACING:
                raise ConfigError(
                    prefix + 'points', tuple(flat[3 * index:3 * index + 3]),
                    f'waypoint {index} (elements {3 * index}..{3 * index + 2}) must be at least '
                    f'{MIN_WAYPOINT_SPACING} m from waypoint {index - 1}')
        self.points = flat
        self.waypoints = waypoints
        self.knots = np.concatenate(([0.0], np.cumsum(chords)))
        self.s_min = 0.0
        self.s_max = float(self.knots[-1])
        self._spline = CubicSpline(self.knots, waypoints, axis=0, bc_type=self.boundary)
        # Hot-path tables: breakpoints and, per segment, (s_i, a, b, c, d for x, y, z) with
        # p = ((a t + b) t + c) t + d, t = s - s_i.
        self._breaks = [float(knot) for knot in self.knots]
        coefficients = self._spline.c  # (4, segments, 3), highest power first
        self._segments = [
            (self._breaks[i],) + tuple(float(coefficients[k, i, j])
                                       for j in range(3) for k in range(4))
            for i in range(coefficients.shape[1])
        ]
        self._last_segment = len(self._segments) - 1

    def derivatives(self, s: float) -> Derivatives:
        """Return ``(p, dp/ds, d2p/ds2)`` at ``s`` (see :meth:`Path.derivatives`).

        ``s`` is clamped to ``[s_min, s_max]``: before the start and past the end the values
        of the end point are returned. Evaluated by bisection on the knots and Horner's rule.
        """
        if s < 0.0:
            s = 0.0
        elif s > self.s_max:
            s = self.s_max
        segment = bisect_right(self._breaks, s) - 1
        if segment > self._last_segment:
            segment = self._last_segment
        s_i, ax, bx, cx, dx, ay, by, cy, dy, az, bz, cz, dz = self._segments[segment]
        t = s - s_i
        return (
            (((ax * t + bx) * t + cx) * t + dx, ((ay * t + by) * t + cy) * t + dy,
             ((az * t + bz) * t + cz) * t + dz),
            ((3.0 * ax * t + 2.0 * bx) * t + cx, (3.0 * ay * t + 2.0 * by) * t + cy,
             (3.0 * az * t + 2.0 * bz) * t + cz),
            (6.0 * ax * t + 2.0 * bx, 6.0 * ay * t + 2.0 * by, 6.0 * az * t + 2.0 * bz),
        )

    def sample(self, s: np.ndarray) -> np.ndarray:
        """Return the spline points at ``s`` clamped to the range, shape (N, 3) (m)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        return self._spline(np.clip(s, self.s_min, self.s_max))

    def _coarse_grid(self, s_lo: float, s_hi: float) -> np.ndarray:
        """Return SAMPLES_PER_SEGMENT samples per spline segment, restricted to the window."""
        fractions = np.arange(SAMPLES_PER_SEGMENT) / SAMPLES_PER_SEGMENT
        starts = self.knots[:-1, np.newaxis]
        lengths = np.diff(self.knots)[:, np.newaxis]
        grid = np.append((starts + lengths * fractions).ravel(), self.s_max)
        grid = grid[(grid > s_lo) & (grid < s_hi)]
        return np.concatenate(([s_lo], grid, [s_hi]))

    def to_config(self) -> dict[str, object]:
        """Return the ``path`` section rebuilding this spline."""
        return {'type': self.kind, self.kind: {
            'points': list(self.points), 'boundary': self.boundary}}


#: Points of the desired path written to the bag, published for viewers and drawn in the
#: figures.
DESIRED_PATH_POINTS = 2000


def desired_path_points(path: Path, start: float, reference_speed: float, duration: float,
                        count: int = DESIRED_PATH_POINTS) -> np.ndarray:
    """Points of ``path`` over the part a target P travels in a run, plus 10 %, (count, 3).

    P starts at parameter ``start`` and moves at ``reference_speed`` (m/s) for
    ``duration`` (s); the arc is converted to parameter units with |p'(start)| and clipped
    to the end of a finite path.
    """
    speed = math.sqrt(sum(c * c for c in path.derivatives(start)[1])) or 1.0
    span = 1.1 * reference_speed * duration / speed
    stop = min(start + span, path.s_max)
    return path.sample(np.linspace(start, stop, count))


_PATH_CLASSES: dict[str, type[Path]] = {
    'spiral': SpiralPath,
    'helix': HelixPath,
    'line': LinePath,
    'waypoints': WaypointPath,
}


def make_path(section: Mapping[str, object]) -> Path:
    """Build the path described by the ``path`` config section.

    Parameters
    ----------
    section : Mapping
        ``{'type': <one of PATH_TYPES>, <type>: {<sub-keys>}}``, e.g.
        ``{'type': 'spiral', 'spiral': {'radius': 50.0, 'angular_rate': 0.6}}``. Only the
        sub-section named by ``type`` is read; other sub-sections may be present. Missing
        sub-keys (or the whole sub-section) take the values of :data:`DEFAULTS`.

    Returns
    -------
    Path
        A :class:`SpiralPath`, :class:`HelixPath`, :class:`LinePath` or :class:`WaypointPath`.

    Raises
    ------
    ConfigError
        Unknown type, unknown sub-key, or a value of the wrong type or out of range; the
        message names the dotted parameter, e.g. ``path.helix.radius``.
    """
    if not isinstance(section, Mapping):
        raise ConfigError('path', section, 'must be a mapping with a type key')
    kind = _choice('path.type', section.get('type'), PATH_TYPES)
    sub_section = section.get(kind, {})
    if sub_section is None:
        sub_section = {}
    if not isinstance(sub_section, Mapping):
        raise ConfigError(f'path.{kind}', sub_section, 'must be a mapping')
    defaults = DEFAULTS[kind]
    for key in sub_section:
        if key not in defaults:
            raise ConfigError(f'path.{kind}.{key}', sub_section[key],
                              f'unknown parameter; expected one of {", ".join(defaults)}')
    arguments = {key: sub_section.get(key, default) for key, default in defaults.items()}
    return _PATH_CLASSES[kind](**arguments)
