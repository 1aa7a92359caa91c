"""Virtual-guidance path-following errors, eqs (5)-(11), and the virtual target law.

The virtual reference point P sits on the path at parameter ``varpi`` (the paper calls it
s, which it also uses for the along-track error; here ``s`` is always the error) and moves
along the path at the reference speed u_r: ``v_F = [u_r, 0, 0]`` in the Serret-Frenet frame,
so ``d varpi / dt = u_r / |p'(varpi)|``. At the end of a finite path P stops (u_r -> 0).

Errors (6): ``[s, e, h] = R_b^n(theta, psi)^T (eta - eta_d)``: the vehicle's position relative
to P, in BODY axes (as the paper defines them; |(s, e, h)| is the distance to P).
Course angles (5): theta_F = -atan2(z_d', sqrt(x_d'^2 + y_d'^2)), psi_F = atan2(y_d', x_d')
(atan2 instead of the paper's arctan of a ratio, so every quadrant is right).
theta_e = theta - theta_F, psi_e = psi - psi_F wrapped to [-pi, pi).

Resuming after a gap in the odometry (:func:`reacquire_after_gap`): the virtual target law
moves P with the stream of states it is given. When states stop arriving for longer than
``max_gap`` (the nodes' ``safety.input_timeout``) the vehicle has moved on without P, and
moving P by the length of the gap would put it wherever u_r times the gap says, not near the
vehicle (a 3 s gap at 1.5 m/s put P 4.5 m away). P is re-acquired instead: the path point
nearest the vehicle, searched around where P was (:func:`reacquire_parameter`), the rule of
``guidance.initial_parameter: nearest`` at t = 0.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from auv_nacfb.core.frames import world_to_body
from auv_nacfb.core.paths import Path

TWO_PI = 2.0 * math.pi
#: Half width of the re-acquisition search window, in multiples of the distance from the
#: vehicle to P (every path point nearer than P lies within twice that distance of P; the
#: factor 2 more covers the change of |p'| over the window).
REACQUIRE_WINDOW_DISTANCES = 4.0
#: Smallest half width of the re-acquisition search window, m of path (at P's |p'|).
REACQUIRE_MIN_WINDOW = 1.0


class PathErrors(NamedTuple):
    """What the guidance gives the controller at one step (eqs 5-11), m, rad, rad/s, m/s.

    The field order is the layout of ``/auv/path_error`` (msg_defs/contract.yaml, after
    its leading ``t``) and of ``RunLog.path_error`` (``runlog.PATH_ERROR_LABELS``).
    """

    s: float                 # along-track error, eq (6)
    e: float                 # cross-track error
    h: float                 # vertical-track error
    theta_e: float           # theta - theta_F
    psi_e: float             # psi - psi_F, wrapped to [-pi, pi)
    theta_f: float           # path pitch theta_F, eq (5)
    psi_f: float             # path course psi_F, eq (5)
    theta_f_dot: float       # d theta_F / dt along P's motion
    psi_f_dot: float         # d psi_F / dt
    u_r: float               # actual speed of P (0 once it reached the end of the path)
    path_parameter: float    # varpi, where P is


def wrap_angle(angle: float) -> float:
    """Wrap an angle difference to [-pi, pi)."""
    return (angle + math.pi) % TWO_PI - math.pi


def parameter_rate(path: Path, varpi: float, u_r: float) -> float:
    """D varpi/dt that moves P at speed u_r along the path (0 past its ends)."""
    if (varpi >= path.s_max and u_r > 0.0) or (varpi <= path.s_min and u_r < 0.0):
        return 0.0
    dx, dy, dz = path.tangent(varpi)
    return u_r / math.sqrt(dx * dx + dy * dy + dz * dz)


def advance_parameter(path: Path, varpi: float, u_r: float, dt: float) -> float:
    """Move P for ``dt`` seconds: RK4 on d varpi/dt = u_r/|p'(varpi)|, clamped to the path."""
    k1 = parameter_rate(path, varpi, u_r)
    k2 = parameter_rate(path, varpi + 0.5 * dt * k1, u_r)
    k3 = parameter_rate(path, varpi + 0.5 * dt * k2, u_r)
    k4 = parameter_rate(path, varpi + dt * k3, u_r)
    nxt = varpi + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
    return min(max(nxt, path.s_min), path.s_max)


def path_errors(path: Path, varpi: float, x: Sequence[float], u_r: float) -> PathErrors:
    """Path-following errors of state ``x`` with respect to P = p(varpi).

    Parameters
    ----------
    path : Path
    varpi : float
        Path parameter of the virtual target P.
    x : sequence of 10 floats
        Vehicle state [x, y, z, theta, psi, u, v, w, q, r].
    u_r : float
        Commanded speed of P along the path, m/s.

    Returns
    -------
    PathErrors
        (s, e, h, theta_e, psi_e, theta_F, psi_F, theta_F_dot, psi_F_dot, u_r_eff, varpi), in
        m, rad, rad/s and m/s. ``u_r_eff`` is the actual speed of P (0 once P has reached
        the end of a finite path).
    """
    px, py, pz, theta, psi = x[0], x[1], x[2], x[3], x[4]
    (xd, yd, zd), (dx, dy, dz), (ddx, ddy, ddz) = path.derivatives(varpi)
    rho2 = dx * dx + dy * dy
    rho = math.sqrt(rho2)
    speed2 = rho2 + dz * dz
    # parameter_rate(path, varpi, u_r) from the tangent already at hand (the same floats)
    if (varpi >= path.s_max and u_r > 0.0) or (varpi <= path.s_min and u_r < 0.0):
        rate = 0.0
    else:
        rate = u_r / math.sqrt(speed2)
    u_r_eff = rate * math.sqrt(speed2)
    # eq (5) and its time derivative through d varpi/dt
    theta_f = -math.atan2(dz, rho)
    psi_f = math.atan2(dy, dx)
    if rho2 > 0.0:
        drho = (dx * ddx + dy * ddy) / rho
        theta_f_dot = -(rho * ddz - dz * drho) / speed2 * rate
        psi_f_dot = (dx * ddy - dy * ddx) / rho2 * rate
    else:  # vertical tangent: psi_F undefined, keep it still
        theta_f_dot = 0.0
        psi_f_dot = 0.0
    # eq (6): body-axis components of eta - eta_d, R_b^n = Rz(psi) Ry(theta)
    s, e, h = world_to_body(math.cos(theta), math.sin(theta), math.cos(psi), math.sin(psi),
                            px - xd, py - yd, pz - zd)
    return PathErrors(s, e, h, theta - theta_f, wrap_angle(psi - psi_f), theta_f, psi_f,
                      theta_f_dot, psi_f_dot, u_r_eff, varpi)


def reacquire_parameter(path: Path, varpi: float, position: Sequence[float]) -> float:
    """Return the parameter of the path point nearest ``position``, searched around ``varpi``.

    The window is ``varpi +/- w / |p'(varpi)|`` with ``w = max(REACQUIRE_WINDOW_DISTANCES d,
    REACQUIRE_MIN_WINDOW)`` m and d the distance from ``position`` to P = p(varpi): it
    holds every path point nearer than P (all within 2 d of P), and on a path that comes
    back near itself (the turns of a spiral, a helix seen from its axis) it keeps P on the
    stretch it was following. The search is :meth:`Path.nearest_parameter`.

    Parameters
    ----------
    path : Path
    varpi : float
        Path parameter of P before the gap.
    position : sequence of 3 floats
        Vehicle position [x, y, z] in NED, m.

    Returns
    -------
    float
        The new path parameter of P (inside the path's range).
    """
    (xd, yd, zd), (dx, dy, dz), _ = path.derivatives(varpi)
    distance = math.dist(position[:3], (xd, yd, zd))
    speed = math.sqrt(dx * dx + dy * dy + dz * dz)
    if speed == 0.0:   # a degenerate parameterisation: the whole default window
        return path.nearest_parameter(np.asarray(position[:3], dtype=float))
    half = max(REACQUIRE_WINDOW_DISTANCES * distance, REACQUIRE_MIN_WINDOW) / speed
    return path.nearest_parameter(np.asarray(position[:3], dtype=float),
                                  varpi - half, varpi + half)


def reacquire_after_gap(path: Path, varpi: float, position: Sequence[float], gap: float,
                        max_gap: float | None) -> float | None:
    """Return P re-acquired after an odometry gap longer than ``max_gap``, else None.

    The rule the guidance node applies to every state (module docstring): ``gap`` is the
    time since the last state P was moved to (s); up to ``max_gap`` P moves along the path
    by the virtual target law (:func:`advance_parameter`; the caller does that on None);
    beyond it P is re-acquired at the path point nearest the vehicle
    (:func:`reacquire_parameter`) and is not moved by the length of the gap. ``max_gap``
    None never re-acquires (lockstep: the stamps are simulated time, a missed state is a
    whole step that P advances over, as in ``closed_loop.run``).
    """
    if max_gap is None or not gap > max_gap:
        return None
    return reacquire_parameter(path, varpi, position)
