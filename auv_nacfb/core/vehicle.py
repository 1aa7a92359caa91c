"""Five-DOF underactuated AUV: kinematics (3), dynamics (4), unknown dynamics (48).

State ``x = [x, y, z, theta, psi, u, v, w, q, r]`` (m, rad, m/s, rad/s), earth-fixed NED and
body FRD axes (z down, theta positive nose up). Inputs ``tau = [tau_u, tau_q, tau_r]``
(N, N m, N m) and disturbances ``d = [d_u, d_v, d_w, d_q, d_r]`` (N, N m), which enter
eq (4) with a minus sign, as in the paper.

Vehicle data: the paper's vehicle [37] is not public. The defaults (config/vehicle.yaml) are
the 5-DOF underactuated AUV of Pettersen & Egeland (1999) / K. D. Do (2013), which has
exactly the paper's model structure (the design brief, section 6).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core.errors import ConfigError
from auv_nacfb.core.frames import body_to_world
from auv_nacfb.core.validate import POSITIVE, Param, declare, read_section

N_STATE = 10
N_INPUT = 3
N_DISTURBANCE = 5
#: Index of each state component in ``x``.
X, Y, Z, THETA, PSI, U, V, W, Q, R = range(N_STATE)


#: The ``vehicle`` section (config/vehicle.yaml): physical constants, read-only in the nodes.
VEHICLE_PARAMETERS = declare(
    Param('m11', 'double', 'kg', 'surge inertia incl. added mass', read_only=True, **POSITIVE),
    Param('m22', 'double', 'kg', 'sway inertia incl. added mass', read_only=True, **POSITIVE),
    Param('m33', 'double', 'kg', 'heave inertia incl. added mass', read_only=True, **POSITIVE),
    Param('m55', 'double', 'kg m^2', 'pitch inertia incl. added mass', read_only=True,
          **POSITIVE),
    Param('m66', 'double', 'kg m^2', 'yaw inertia incl. added mass', read_only=True,
          **POSITIVE),
    Param('restoring_moment', 'double', 'N m', 'rho g Nabla GM_L, eq (4)', read_only=True,
          low=0.0),
    Param('damping_linear', 'double[]', '1/s', 'delta_1 of eq (48) for u, v, w, q, r',
          length=5, read_only=True, low=0.0),
    Param('damping_quadratic', 'double[]', '1/m', 'delta_2 of eq (48) for u, v, w, q, r',
          length=5, read_only=True, low=0.0),
    Param('damping_cubic', 'double[]', 's/m^2', 'delta_3 of eq (48) for u, v, w, q, r',
          length=5, read_only=True, low=0.0),
    Param('tau_max', 'double[]', 'N, N m, N m', 'actuator limits |tau_u|, |tau_q|, |tau_r|',
          length=3, read_only=True, **POSITIVE),
)


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters of eq (4) and (48).

    Attributes
    ----------
    m11, m22, m33, m55, m66 : float
        Inertia including added mass: surge, sway, heave (kg), pitch, yaw (kg m^2).
    restoring_moment : float
        rho g Nabla GM_L of eq (4), N m (pitch restoring moment per unit sin(theta)).
    damping_linear, damping_quadratic, damping_cubic : tuple of 5 floats
        delta_1, delta_2, delta_3 of eq (48) for k = u, v, w, q, r:
        f_k(k) = delta_1 k + delta_2 |k| k + delta_3 k^3, in acceleration units (1/s, 1/m,
        s/m^2 for the linear ones; the paper writes f_k directly in eq (4) without 1/m).
    tau_max : tuple of 3 floats
        Actuator limits |tau_u| (N), |tau_q|, |tau_r| (N m).
    """

    m11: float
    m22: float
    m33: float
    m55: float
    m66: float
    restoring_moment: float
    damping_linear: tuple[float, ...]
    damping_quadratic: tuple[float, ...]
    damping_cubic: tuple[float, ...]
    tau_max: tuple[float, float, float]

    @classmethod
    def from_config(cls, section: Mapping, prefix: str = 'vehicle') -> VehicleParams:
        """Build and validate from the ``vehicle`` section (:data:`VEHICLE_PARAMETERS`)."""
        if not isinstance(section, Mapping):
            raise ConfigError(prefix, section, 'must be a mapping')
        return cls(**read_section(VEHICLE_PARAMETERS, section, prefix))

    def nominal(self, inertia_scale: float = 1.0, damping_scale: float = 1.0,
                restoring_scale: float = 1.0) -> VehicleParams:
        """Return the model a controller believes in: these parameters, coefficients scaled.

        Inertias are multiplied by ``inertia_scale`` (model-error studies, e.g. 0.7 or 1.3),
        the damping coefficients of eq (48) by ``damping_scale`` and the restoring moment by
        ``restoring_scale``; the actuator limits are known exactly.
        """
        return VehicleParams(
            m11=self.m11 * inertia_scale, m22=self.m22 * inertia_scale,
            m33=self.m33 * inertia_scale, m55=self.m55 * inertia_scale,
            m66=self.m66 * inertia_scale,
            restoring_moment=self.restoring_moment * restoring_scale,
            damping_linear=tuple(c * damping_scale for c in self.damping_linear),
            damping_quadratic=tuple(c * damping_scale for c in self.damping_quadratic),
            damping_cubic=tuple(c * damping_scale for c in self.damping_cubic),
            tau_max=self.tau_max)


def unknown_dynamics(k: float, index: int, params: VehicleParams) -> float:
    """f_k(k) of eq (48) for component ``index`` (0..4 = u, v, w, q, r), in m/s^2 or rad/s^2."""
    return (params.damping_linear[index] * k + params.damping_quadratic[index] * abs(k) * k
            + params.damping_cubic[index] * k * k * k)


def saturate(tau: np.ndarray, params: VehicleParams) -> np.ndarray:
    """Clip the commanded ``tau`` to the actuator limits (a new array)."""
    limit = np.asarray(params.tau_max)
    return np.clip(tau, -limit, limit)


def derivatives(t: float, x: np.ndarray, tau: np.ndarray, d: np.ndarray,
                params: VehicleParams) -> np.ndarray:
    """Time derivative of the state, eqs (3) and (4) with f_k from eq (48).

    Parameters
    ----------
    t : float
        Time, s (the model is time invariant; kept for the common signature).
    x : (10,) array
        State [x, y, z, theta, psi, u, v, w, q, r].
    tau : (3,) array
        Applied [tau_u, tau_q, tau_r] (already saturated), N and N m.
    d : (5,) array
        Disturbance [d_u, d_v, d_w, d_q, d_r], N and N m, entering eq (4) as -d/m.
    params : VehicleParams

    Returns
    -------
    (10,) array
        dx/dt. ``psi_dot = r / cos(theta)`` is singular at |theta| = pi/2; the closed loop
        stops a run before that (``sim.max_abs_pitch``).
    """
    _, _, _, theta, psi, u, v, w, q, r = x.tolist()
    tau_u, tau_q, tau_r = tau.tolist()
    d_u, d_v, d_w, d_q, d_r = d.tolist()
    p = params
    lin, quad, cub = p.damping_linear, p.damping_quadratic, p.damping_cubic
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    # eq (48) inline (hot path): f_k = d1 k + d2 |k| k + d3 k^3
    f_u = lin[0] * u + quad[0] * abs(u) * u + cub[0] * u * u * u
    f_v = lin[1] * v + quad[1] * abs(v) * v + cub[1] * v * v * v
    f_w = lin[2] * w + quad[2] * abs(w) * w + cub[2] * w * w * w
    f_q = lin[3] * q + quad[3] * abs(q) * q + cub[3] * q * q * q
    f_r = lin[4] * r + quad[4] * abs(r) * r + cub[4] * r * r * r
    x_dot, y_dot, z_dot = body_to_world(ct, st, cp, sp, u, v, w)
    return np.array((
        # eq (3): kinematics, (x, y, z) = Rz(psi) Ry(theta) (u, v, w)
        x_dot, y_dot, z_dot,
        q,
        r / ct,
        # eq (4): dynamics
        (p.m22 * v * r - p.m33 * w * q + tau_u - d_u) / p.m11 - f_u,
        (-p.m11 * u * r - d_v) / p.m22 - f_v,
        (p.m11 * u * q - d_w) / p.m33 - f_w,
        ((p.m33 - p.m11) * u * w - p.restoring_moment * st + tau_q - d_q) / p.m55 - f_q,
        ((p.m11 - p.m22) * u * v + tau_r - d_r) / p.m66 - f_r,
    ))

