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
from collections.abc import Mapping, Sequence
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


def rate_constants(params: VehicleParams) -> tuple[float, ...]:
    """Return the coefficients of eqs (4) and (48) as one flat tuple, for :func:`rates`.

    Order: delta_1, delta_2, delta_3 of eq (48) for u, v, w, q, r (15 values), then m11,
    m22, m33, m55, m66, rho g Nabla GM_L, m33 - m11 and m11 - m22.
    """
    p = params
    return (*p.damping_linear, *p.damping_quadratic, *p.damping_cubic, p.m11, p.m22, p.m33,
            p.m55, p.m66, p.restoring_moment, p.m33 - p.m11, p.m11 - p.m22)


def rates(c: tuple[float, ...], theta: float, psi: float, u: float, v: float, w: float,
          q: float, r: float, tau_u: float, tau_q: float, tau_r: float, d_u: float, d_v: float,
          d_w: float, d_q: float, d_r: float) -> tuple[float, ...]:
    """Return dx/dt of eqs (3) and (4), f_k from eq (48), in plain floats (the hot path).

    ``c`` is :func:`rate_constants` of the vehicle; the positions do not enter. The one
    formulation of the model: :func:`derivatives` and :func:`plant_step` both evaluate it.
    """
    (l_u, l_v, l_w, l_q, l_r, q_u, q_v, q_w, q_q, q_r, c_u, c_v, c_w, c_q, c_r,
     m11, m22, m33, m55, m66, restoring, m33_m11, m11_m22) = c
    ct, st = math.cos(theta), math.sin(theta)
    x_dot, y_dot, z_dot = body_to_world(ct, st, math.cos(psi), math.sin(psi), u, v, w)
    return (
        # eq (3): kinematics, (x, y, z) = Rz(psi) Ry(theta) (u, v, w)
        x_dot, y_dot, z_dot,
        q,
        r / ct,
        # eq (4): dynamics, f_k = d1 k + d2 |k| k + d3 k^3 of eq (48) inline
        (m22 * v * r - m33 * w * q + tau_u - d_u) / m11
        - (l_u * u + q_u * abs(u) * u + c_u * u * u * u),
        (-m11 * u * r - d_v) / m22 - (l_v * v + q_v * abs(v) * v + c_v * v * v * v),
        (m11 * u * q - d_w) / m33 - (l_w * w + q_w * abs(w) * w + c_w * w * w * w),
        (m33_m11 * u * w - restoring * st + tau_q - d_q) / m55
        - (l_q * q + q_q * abs(q) * q + c_q * q * q * q),
        (m11_m22 * u * v + tau_r - d_r) / m66 - (l_r * r + q_r * abs(r) * r + c_r * r * r * r),
    )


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
        dx/dt (:func:`rates`). ``psi_dot = r / cos(theta)`` is singular at |theta| = pi/2;
        the closed loop stops a run before that (``sim.max_abs_pitch``).
    """
    _, _, _, theta, psi, u, v, w, q, r = x.tolist()
    tau_u, tau_q, tau_r = tau.tolist()
    d_u, d_v, d_w, d_q, d_r = d.tolist()
    return np.array(rates(rate_constants(params), theta, psi, u, v, w, q, r, tau_u, tau_q,
                          tau_r, d_u, d_v, d_w, d_q, d_r))


def plant_step(x: Sequence[float], tau: Sequence[float], d: Sequence[float],
               constants: tuple[float, ...], dt: float) -> list[float]:
    """One RK4 step of eqs (3)-(4) over ``dt`` s with ``tau`` and ``d`` held, in plain floats.

    The same arithmetic as ``integrate.rk4_step(derivatives, t, x, dt, tau, d, params)``,
    bit for bit (``constants = rate_constants(params)``), without numpy: the in-process
    loop's plant. The intermediate stages carry only theta..r, the states the rates depend
    on. Returns a new list of 10 floats.
    """
    half = 0.5 * dt
    sixth = dt / 6.0
    tu, tq, tr = tau
    du, dv, dw, dq, dr = d
    x0, x1, x2, th, ps, u, v, w, q, r = x
    a0, a1, a2, a3, a4, a5, a6, a7, a8, a9 = rates(
        constants, th, ps, u, v, w, q, r, tu, tq, tr, du, dv, dw, dq, dr)
    b0, b1, b2, b3, b4, b5, b6, b7, b8, b9 = rates(
        constants, th + half * a3, ps + half * a4, u + half * a5, v + half * a6,
        w + half * a7, q + half * a8, r + half * a9, tu, tq, tr, du, dv, dw, dq, dr)
    c0, c1, c2, c3, c4, c5, c6, c7, c8, c9 = rates(
        constants, th + half * b3, ps + half * b4, u + half * b5, v + half * b6,
        w + half * b7, q + half * b8, r + half * b9, tu, tq, tr, du, dv, dw, dq, dr)
    e0, e1, e2, e3, e4, e5, e6, e7, e8, e9 = rates(
        constants, th + dt * c3, ps + dt * c4, u + dt * c5, v + dt * c6, w + dt * c7,
        q + dt * c8, r + dt * c9, tu, tq, tr, du, dv, dw, dq, dr)
    return [x0 + sixth * (a0 + 2.0 * (b0 + c0) + e0), x1 + sixth * (a1 + 2.0 * (b1 + c1) + e1),
            x2 + sixth * (a2 + 2.0 * (b2 + c2) + e2), th + sixth * (a3 + 2.0 * (b3 + c3) + e3),
            ps + sixth * (a4 + 2.0 * (b4 + c4) + e4), u + sixth * (a5 + 2.0 * (b5 + c5) + e5),
            v + sixth * (a6 + 2.0 * (b6 + c6) + e6), w + sixth * (a7 + 2.0 * (b7 + c7) + e7),
            q + sixth * (a8 + 2.0 * (b8 + c8) + e8), r + sixth * (a9 + 2.0 * (b9 + c9) + e9)]
