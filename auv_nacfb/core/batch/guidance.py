"""Virtual guidance for N runs: eqs (5)-(11), the virtual target law and the paths, batched.

Transcriptions of :func:`auv_nacfb.core.guidance.path_errors`, ``advance_parameter``,
``parameter_rate``, ``wrap_angle`` and of ``derivatives`` / ``tangent`` of every path of
core/paths.py (spiral, helix, line, waypoints), on (N,) arrays of the path parameter varpi:
the same expressions in the same order. Branches become ``np.where`` with the scalar
condition; Python's ``min(max(v, lo), hi)`` becomes the two ``np.where`` that return
exactly what ``max`` and ``min`` return (NaN passes through, as it does there). The waypoint
spline is evaluated from the scalar path's own segment table (bisection ->
``np.searchsorted(side='right')``, Horner's rule term by term), not through scipy, so it
gives the scalar floats. The only differences from the scalar guidance are numpy's SIMD
sin, cos and arctan2 against libm's (about 1 ulp per call).

Where the scalar code divides by zero (a zero tangent: a ``clamped`` waypoint spline at its
ends raises ZeroDivisionError there) the batch gives inf or NaN in that lane only.

The crab compensation (:class:`BatchSideslipLaw`) is ``guidance.SideslipLaw`` for N runs.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.frames import world_to_body
from auv_nacfb.core.guidance import TWO_PI, SideslipLaw
from auv_nacfb.core.paths import HelixPath, LinePath, Path, SpiralPath, WaypointPath

Triple = tuple[np.ndarray, np.ndarray, np.ndarray]
#: A per-run value: a float shared by all runs or an (N,) array.
PerRun = float | np.ndarray


class BatchPathErrors(NamedTuple):
    """The fields of :class:`auv_nacfb.core.guidance.PathErrors`, each an (N,) array.

    ``alpha_comp`` and ``beta_comp`` are the float 0.0 without compensation. m, rad, rad/s,
    m/s as there.
    """

    s: np.ndarray
    e: np.ndarray
    h: np.ndarray
    theta_e: np.ndarray
    psi_e: np.ndarray
    theta_f: np.ndarray
    psi_f: np.ndarray
    theta_f_dot: np.ndarray
    psi_f_dot: np.ndarray
    u_r: np.ndarray
    path_parameter: np.ndarray
    alpha_comp: PerRun = 0.0
    beta_comp: PerRun = 0.0


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Wrap angle differences to [-pi, pi): :func:`guidance.wrap_angle` for arrays.

    ``np.remainder`` is Python's float ``%`` (fmod, then one addition of the divisor when
    the signs differ; a zero result takes the divisor's sign), so the floats are the same.
    """
    with np.errstate(invalid='ignore'):   # inf -> NaN, as float % gives, without warning
        return np.remainder(angle + math.pi, TWO_PI) - math.pi


# --- paths ---------------------------------------------------------------------------------

#: Per waypoint path: its breakpoints and the (13, segments) columns of its segment table.
_SEGMENT_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _segment_table(path: WaypointPath) -> tuple[np.ndarray, np.ndarray]:
    """Return the breakpoints (knots) and the scalar path's ``_segments`` as 13 columns."""
    table = _SEGMENT_TABLES.get(path)
    if table is None:
        breaks = np.array(path._breaks, dtype=float)
        columns = np.ascontiguousarray(np.array(path._segments, dtype=float).T)
        table = (breaks, columns)
        _SEGMENT_TABLES[path] = table
    return table


def _waypoint_segment(path: WaypointPath, s: np.ndarray) -> tuple[np.ndarray, ...]:
    """Clamp ``s`` and return ``t = s - s_i`` and the segment's 12 coefficients per run."""
    breaks, columns = _segment_table(path)
    # derivatives' clamp: s < 0 -> 0, s > s_max -> s_max (NaN stays NaN)
    s = np.where(s < 0.0, 0.0, np.where(s > path.s_max, path.s_max, s))
    segment = np.searchsorted(breaks, s, side='right') - 1   # bisect_right - 1
    segment = np.where(segment > path._last_segment, path._last_segment, segment)
    coefficients = columns[:, segment]
    return (s - coefficients[0], *coefficients[1:])


def _derivatives(path: Path, s: np.ndarray) -> tuple[tuple, tuple, tuple]:
    """``path.derivatives`` on the (N,) array ``s``; constant entries stay floats."""
    if isinstance(path, SpiralPath):
        angle = path.angular_rate * s
        cos_a = np.cos(angle)
        sin_a = np.sin(angle)
        radius = path.radius
        rate = path._radius_rate
        rate2 = path._radius_rate2
        return (
            (path.centre_x + radius * cos_a, path.centre_y + radius * sin_a,
             path.depth_rate * s + path.depth_offset),
            (-rate * sin_a, rate * cos_a, path.depth_rate),
            (-rate2 * cos_a, -rate2 * sin_a, 0.0),
        )
    if isinstance(path, HelixPath):
        angle = path.start_angle + path._angle_rate * s
        cos_a = np.cos(angle)
        sin_a = np.sin(angle)
        radius = path.radius
        rate = path._radius_rate
        rate2 = path._radius_rate2
        return (
            (path._cx + radius * cos_a, path._cy + radius * sin_a,
             path._cz + path._depth_rate * s),
            (-rate * sin_a, rate * cos_a, path._depth_rate),
            (-rate2 * cos_a, -rate2 * sin_a, 0.0),
        )
    if isinstance(path, LinePath):
        ux, uy, uz = path.unit
        x0, y0, z0 = path.start
        return ((x0 + s * ux, y0 + s * uy, z0 + s * uz), path.unit, (0.0, 0.0, 0.0))
    if isinstance(path, WaypointPath):
        t, ax, bx, cx, dx, ay, by, cy, dy, az, bz, cz, dz = _waypoint_segment(path, s)
        return (
            (((ax * t + bx) * t + cx) * t + dx, ((ay * t + by) * t + cy) * t + dy,
             ((az * t + bz) * t + cz) * t + dz),
            ((3.0 * ax * t + 2.0 * bx) * t + cx, (3.0 * ay * t + 2.0 * by) * t + cy,
             (3.0 * az * t + 2.0 * bz) * t + cz),
            (6.0 * ax * t + 2.0 * bx, 6.0 * ay * t + 2.0 * by, 6.0 * az * t + 2.0 * bz),
        )
    raise BatchUnsupported(f'path.type = {getattr(path, "kind", type(path).__name__)} is not '
                           'batched')


def _tangent(path: Path, s: np.ndarray) -> tuple:
    """``path.tangent`` on the (N,) array ``s`` (each kind's own expressions)."""
    if isinstance(path, SpiralPath):
        angle = path.angular_rate * s
        rate = path._radius_rate
        return (-rate * np.sin(angle), rate * np.cos(angle), path.depth_rate)
    if isinstance(path, HelixPath):
        angle = path.start_angle + path._angle_rate * s
        rate = path._radius_rate
        return (-rate * np.sin(angle), rate * np.cos(angle), path._depth_rate)
    if isinstance(path, LinePath):
        return path.unit
    return _derivatives(path, s)[1]


def check_path(path: Path) -> None:
    """Raise :class:`BatchUnsupported` if ``path`` is not one of the batched path kinds."""
    if not isinstance(path, (SpiralPath, HelixPath, LinePath, WaypointPath)):
        _derivatives(path, np.zeros(1))


def path_derivatives(path: Path, s: np.ndarray) -> tuple[Triple, Triple, Triple]:
    """Return ``(p, dp/ds, d2p/ds2)`` of ``path`` at the parameters ``s`` of N runs.

    Parameters
    ----------
    path : Path
        A spiral, helix, line or waypoint path (core/paths.py); else BatchUnsupported.
    s : (N,) array
        Path parameters (units of s). A waypoint path clamps them to [s_min, s_max].

    Returns
    -------
    p, dp, ddp : 3-tuples of (N,) arrays
        m, m per unit s, m per unit s^2: ``path.derivatives`` of each element.
    """
    s = np.asarray(s, dtype=float)
    return tuple(tuple(_as_runs(value, s.shape) for value in triple)
                 for triple in _derivatives(path, s))


def _as_runs(value: PerRun, shape: tuple[int, ...]) -> np.ndarray:
    """Return ``value`` as an array of ``shape`` (a constant of the path: filled)."""
    return np.full(shape, value) if np.ndim(value) == 0 else value


# --- the virtual target law ----------------------------------------------------------------

def _stopped(path: Path, varpi: np.ndarray, u_r: PerRun) -> np.ndarray:
    """P stands still: past the end moving on, or before the start moving back."""
    return ((varpi >= path.s_max) & (u_r > 0.0)) | ((varpi <= path.s_min) & (u_r < 0.0))


def parameter_rate(path: Path, varpi: np.ndarray, u_r: PerRun) -> np.ndarray:
    """D varpi/dt moving P at u_r along the path (0 past its ends): the scalar law."""
    dx, dy, dz = _tangent(path, varpi)
    with np.errstate(divide='ignore', invalid='ignore'):
        moving = u_r / np.sqrt(dx * dx + dy * dy + dz * dz)
    return np.where(_stopped(path, varpi, u_r), 0.0, moving)


def _clamp(value: np.ndarray, low: PerRun, high: PerRun) -> np.ndarray:
    """Python's ``min(max(value, low), high)`` elementwise (the same choice at ties, NaN)."""
    value = np.where(low > value, low, value)
    return np.where(high < value, high, value)


def advance_parameter(path: Path, varpi: np.ndarray, u_r: PerRun, dt: float) -> np.ndarray:
    """Move P for ``dt`` s: RK4 on d varpi/dt = u_r/|p'(varpi)|, clamped to the path.

    :func:`guidance.advance_parameter` for the (N,) parameters ``varpi``; ``u_r`` (m/s) a
    float or (N,). Returns a new (N,) array.
    """
    varpi = np.asarray(varpi, dtype=float)
    k1 = parameter_rate(path, varpi, u_r)
    k2 = parameter_rate(path, varpi + 0.5 * dt * k1, u_r)
    k3 = parameter_rate(path, varpi + 0.5 * dt * k2, u_r)
    k4 = parameter_rate(path, varpi + dt * k3, u_r)
    nxt = varpi + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    return _clamp(nxt, path.s_min, path.s_max)


def path_errors(path: Path, varpi: np.ndarray, x: np.ndarray, u_r: PerRun,
                compensation: tuple[PerRun, PerRun] | None = None) -> BatchPathErrors:
    """Path-following errors of N runs: :func:`guidance.path_errors` transcribed.

    Parameters
    ----------
    path : Path
    varpi : (N,) array
        Path parameter of each run's virtual target P.
    x : (10, N) array
        States, component-major (rows x, y, z, theta, psi are read).
    u_r : float or (N,) array
        Commanded speed of P, m/s.
    compensation : (alpha_comp, beta_comp) or None
        Floats or (N,) arrays, rad (:meth:`BatchSideslipLaw.angles`); None: 0.0 each.

    Returns
    -------
    BatchPathErrors
        (N,) arrays; ``u_r`` is P's actual speed (0 once it reached the end of the path),
        ``path_parameter`` is ``varpi``. A vertical tangent (rho = 0) gives
        theta_F_dot = psi_F_dot = 0, as in the scalar code.
    """
    varpi = np.asarray(varpi, dtype=float)
    px, py, pz, theta, psi = x[0], x[1], x[2], x[3], x[4]
    (xd, yd, zd), tangent, second = _derivatives(path, varpi)
    # a path constant stays a float, as numpy's (a vertical line divides 0 by 0 -> NaN, unused)
    dx, dy, dz, ddx, ddy, ddz = (np.float64(v) if isinstance(v, float) else v
                                 for v in (*tangent, *second))
    with np.errstate(divide='ignore', invalid='ignore'):
        rho2 = dx * dx + dy * dy
        rho = np.sqrt(rho2)
        speed2 = rho2 + dz * dz
        # parameter_rate from the tangent already at hand (the same floats)
        rate = np.where(_stopped(path, varpi, u_r), 0.0, u_r / np.sqrt(speed2))
        u_r_eff = rate * np.sqrt(speed2)
        # eq (5) and its time derivative through d varpi/dt
        theta_f = -np.arctan2(dz, rho)
        psi_f = np.arctan2(dy, dx)
        curved = rho2 > 0.0   # else a vertical tangent: psi_F undefined, keep it still
        drho = (dx * ddx + dy * ddy) / rho
        theta_f_dot = np.where(curved, -(rho * ddz - dz * drho) / speed2 * rate, 0.0)
        psi_f_dot = np.where(curved, (dx * ddy - dy * ddx) / rho2 * rate, 0.0)
    # eq (6): body-axis components of eta - eta_d, R_b^n = Rz(psi) Ry(theta)
    s, e, h = world_to_body(np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi),
                            px - xd, py - yd, pz - zd)
    shape = varpi.shape
    theta_f = _as_runs(theta_f, shape)
    psi_f = _as_runs(psi_f, shape)
    if compensation is None:
        compensation = (0.0, 0.0)
    return BatchPathErrors(s, e, h, theta - theta_f, wrap_angle(psi - psi_f), theta_f, psi_f,
                           _as_runs(theta_f_dot, shape), _as_runs(psi_f_dot, shape),
                           _as_runs(u_r_eff, shape), varpi, *compensation)


# --- crab compensation (docs/derivation.md A5) --------------------------------------------

def _same(laws: Sequence[SideslipLaw], name: str, parameter: str) -> object:
    """Return the structural option ``name`` shared by all laws, else BatchUnsupported."""
    values = {getattr(law, name) for law in laws}
    if len(values) != 1:
        raise BatchUnsupported(f'{parameter} differs between the runs of a batch '
                               f'({", ".join(sorted(map(str, values)))})')
    return values.pop()


class BatchSideslipLaw:
    """:class:`guidance.SideslipLaw` of N runs (modes ``measured`` and ``integral``).

    The estimate is a pair (alpha_hat, beta_hat) of (N,) arrays, owned by the caller like
    the path parameter. ``mode`` and whether ``filter_time`` is zero are structural (the
    same for every run, else BatchUnsupported); min_speed, limit, gain, sigma and
    filter_time may differ per run.

    Parameters
    ----------
    laws : sequence of SideslipLaw
        Each run's law (``Scenario.sideslip_law``); mode ``none`` is "no law" (None).
    """

    def __init__(self, laws: Sequence[SideslipLaw]) -> None:
        if len(laws) == 0:
            raise ValueError('laws must hold at least one SideslipLaw')
        self.mode = _same(laws, 'mode', 'guidance.sideslip_compensation')
        if self.mode not in ('measured', 'integral'):
            raise BatchUnsupported(f'guidance.sideslip_compensation = {self.mode} is not '
                                   'batched (none is no law)')
        filtered = {law.filter_time != 0.0 for law in laws}
        if self.mode == 'measured' and len(filtered) != 1:
            raise BatchUnsupported('guidance.sideslip_filter_time is 0 in some runs of a batch '
                                   'and not in others')
        self.filtered = filtered.pop()
        self.n_runs = len(laws)
        self.min_speed = uniform([law.min_speed for law in laws])
        self.limit = uniform([law.limit for law in laws])
        self.gain_alpha = uniform([law.gain[0] for law in laws])
        self.gain_beta = uniform([law.gain[1] for law in laws])
        self.sigma_2 = uniform([law.sigma[0] for law in laws])
        self.sigma_3 = uniform([law.sigma[1] for law in laws])
        self.filter_time = uniform([law.filter_time for law in laws])

    def measured(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(alpha, beta) = atan2(w, max(u, min_speed)), atan2(v, max(u, min_speed)), clipped."""
        u = np.where(self.min_speed > x[5], self.min_speed, x[5])   # Python max(u, lo)
        lim = self.limit
        return (_clamp(np.arctan2(x[7], u), -lim, lim),
                _clamp(np.arctan2(x[6], u), -lim, lim))

    def initial_estimate(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the state at the first measurement: the measured angles, or zeros (rad)."""
        if self.mode == 'measured':
            return self.measured(x)
        zero = np.zeros(x.shape[1])
        return zero, zero.copy()

    def angles(self, x: np.ndarray, estimate: tuple[np.ndarray, np.ndarray]
               ) -> tuple[np.ndarray, np.ndarray]:
        """(alpha_comp, beta_comp), rad: the measured angles (filter_time 0) or the estimate."""
        if self.mode == 'measured' and not self.filtered:
            return self.measured(x)
        return estimate

    def advance(self, estimate: tuple[np.ndarray, np.ndarray], x: np.ndarray,
                err: BatchPathErrors, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Return the state after ``dt`` s: :meth:`guidance.SideslipLaw.advance` transcribed.

        ``measured``: est + k (measured - est), k = -expm1(-dt / T) (``np.expm1``, SIMD, may
        differ from ``math.expm1`` by an ulp); ``integral``: the Euler step of the ALOS law,
        projected onto [-limit, limit].
        """
        if self.mode == 'measured':
            if not self.filtered:
                return estimate
            a_m, b_m = self.measured(x)
            k = -np.expm1(-dt / np.asarray(self.filter_time))
            return estimate[0] + k * (a_m - estimate[0]), estimate[1] + k * (b_m - estimate[1])
        e, h, u_r = err.e, err.h, err.u_r
        lim = self.limit
        a = estimate[0] + dt * self.gain_alpha * u_r * h / np.sqrt(
            1.0 + (self.sigma_2 * h) ** 2)
        b = estimate[1] + dt * self.gain_beta * u_r * e / np.sqrt(
            1.0 + (self.sigma_3 * e) ** 2)
        return _clamp(a, -lim, lim), _clamp(b, -lim, lim)

