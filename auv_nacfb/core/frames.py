"""The one body -> world rotation of the 5-DOF vehicle, its quaternion, and the target P.

Frames (the design brief, section 3): earth-fixed NED and body FRD. With roll absent the
attitude is ``R_b^n = Rz(psi) Ry(theta)`` (eq 3)::

    R_b^n = [[cos psi cos theta, -sin psi, cos psi sin theta],
             [sin psi cos theta,  cos psi, sin psi sin theta],
             [-sin theta,         0,       cos theta        ]]

The rotation functions take the four trigonometric values instead of the angles, so that
one expression serves a Python float (the plant's and the guidance's hot paths) and numpy
arrays (KPIs over a whole run, bag topics) alike, and a caller that needs cos(theta)
elsewhere computes it once.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np

Number = TypeVar('Number', float, np.ndarray)


def body_to_world(cos_theta: Number, sin_theta: Number, cos_psi: Number, sin_psi: Number,
                  u: Number, v: Number, w: Number) -> tuple[Number, Number, Number]:
    """``R_b^n (u, v, w)``: a body-frame (FRD) vector in world (NED) axes, eq (3).

    Parameters
    ----------
    cos_theta, sin_theta, cos_psi, sin_psi : float or array
        Trigonometric values of pitch theta and yaw psi (rad).
    u, v, w : float or array
        Body components (for eq 3 the velocities, m/s).

    Returns
    -------
    (x, y, z) : floats or arrays
        NED components.
    """
    return (u * cos_theta * cos_psi - v * sin_psi + w * sin_theta * cos_psi,
            u * cos_theta * sin_psi + v * cos_psi + w * sin_theta * sin_psi,
            -u * sin_theta + w * cos_theta)


def world_to_body(cos_theta: Number, sin_theta: Number, cos_psi: Number, sin_psi: Number,
                  x: Number, y: Number, z: Number) -> tuple[Number, Number, Number]:
    """``(R_b^n)^T (x, y, z)``: a world-frame (NED) vector in body axes, e.g. eq (6)."""
    horizontal = cos_psi * x + sin_psi * y
    return (cos_theta * horizontal - sin_theta * z,
            -sin_psi * x + cos_psi * y,
            sin_theta * horizontal + cos_theta * z)


def rotation_matrix(theta: float, psi: float) -> np.ndarray:
    """``R_b^n`` as a (3, 3) matrix, the columns being :func:`body_to_world` of e1, e2, e3."""
    trig = (np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi))
    return np.column_stack([body_to_world(*trig, *axis) for axis in np.eye(3)])


def quaternion_from_pitch_yaw(theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """Return the quaternion of ``R_b^n = Rz(psi) Ry(theta)`` (roll 0), body -> world.

    Returns
    -------
    np.ndarray
        (..., 4) as (x, y, z, w), the geometry_msgs/Quaternion field order.
    """
    ct, st = np.cos(0.5 * theta), np.sin(0.5 * theta)
    cp, sp = np.cos(0.5 * psi), np.sin(0.5 * psi)
    return np.stack((-sp * st, cp * st, sp * ct, cp * ct), axis=-1)


def pitch_yaw_from_quaternion(quaternion: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pitch theta and yaw psi of q = Rz(psi) Ry(theta) Rx(phi), in rad.

    Parameters
    ----------
    quaternion : np.ndarray
        (..., 4) as (x, y, z, w).

    Returns
    -------
    theta, psi : np.ndarray
        theta in [-pi/2, pi/2] (atan2 form, accurate near the poles), psi in (-pi, pi].
    """
    x, y, z, w = np.moveaxis(np.asarray(quaternion, dtype=float), -1, 0)
    cos_sin_psi = 2.0 * (w * z + x * y)
    cos_cos_psi = 1.0 - 2.0 * (y * y + z * z)
    theta = np.arctan2(2.0 * (w * y - x * z), np.hypot(cos_cos_psi, cos_sin_psi))
    return theta, np.arctan2(cos_sin_psi, cos_cos_psi)


def virtual_target_position(position: np.ndarray, theta: np.ndarray, psi: np.ndarray,
                            along: np.ndarray, cross: np.ndarray,
                            vertical: np.ndarray) -> np.ndarray:
    """Position of the virtual target P from the vehicle's pose and its path errors, m (NED).

    Eq (6) solved for P: ``[s, e, h] = (R_b^n)^T (eta - P)``, so ``P = eta - R_b^n [s, e, h]``.

    Parameters
    ----------
    position : (K, 3) array
        Vehicle position eta = (x, y, z), m.
    theta, psi : (K,) arrays
        Pitch and yaw, rad.
    along, cross, vertical : (K,) arrays
        The path errors s, e, h, m.

    Returns
    -------
    (K, 3) array
        x, y, z of P.
    """
    offset = body_to_world(np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi),
                           along, cross, vertical)
    return position - np.column_stack(offset)
