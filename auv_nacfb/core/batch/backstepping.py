"""The backstepping controller (core/controllers/backstepping.py) of N runs stepped together.

:class:`BatchBacksteppingController` is ``BacksteppingController.step_floats`` transcribed to
(N,) arrays: the same expressions in the same order (eq (14), eq (22) with the cross terms
(40), the velocity stage solved for the accelerations), every numeric gain, limit and the
nominal model per run. The complex divided differences of ``coupling_vector_rates`` are
written out in real and imaginary parts the way CPython 3.11 computes them
(``_Py_c_prod``, ``_Py_c_quot`` with a real divisor, ``cmath.exp`` of an imaginary
argument = (cos, sin)), so the only differences from a run done alone are numpy's SIMD
sin, cos, arctan against libm's (about 1 ulp per call). The law is static (no state).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_nacfb.core.batch.base import BatchController
from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.batch.laws import (
    TWO_PI,
    Array,
    coupling_vectors,
    exact_remainder,
    position_virtual_controls,
    unknown_dynamics,
    wrap_angle,
)
from auv_nacfb.core.controllers.backstepping import (
    _SERIES_THRESHOLD,
    BacksteppingController,
    BacksteppingState,
)
from auv_nacfb.core.controllers.base import Controller


def nominal_constants(controllers: Sequence[Controller]) -> dict[str, Array]:
    """Per-run nominal model of the runs' controllers: inertias, restoring, eq (48) coefficients.

    Keys m11 .. m66, restoring_moment, and lin_k, quad_k, cub_k for k = 0..4 (u, v, w, q, r).
    """
    def stack(get) -> Array:
        return uniform([get(c.nominal) for c in controllers])

    out = {name: stack(lambda n, name=name: getattr(n, name))
           for name in ('m11', 'm22', 'm33', 'm55', 'm66', 'restoring_moment')}
    for k in range(5):
        out[f'lin_{k}'] = stack(lambda n, k=k: n.damping_linear[k])
        out[f'quad_{k}'] = stack(lambda n, k=k: n.damping_quadratic[k])
        out[f'cub_{k}'] = stack(lambda n, k=k: n.damping_cubic[k])
    return out


def _phi(delta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``backstepping._phi``: (Re phi1, Im phi1, Re phi2, Im phi2), the series where small.

    CPython: 1j * d = (0, d), exp of it = (cos d, sin d), (0, d) (c, s) = (-d s, d c), and a
    complex divided by a real d is divided part by part.
    """
    with np.errstate(divide='ignore', invalid='ignore'):
        cs, sn = np.cos(delta), np.sin(delta)
        dd = delta * delta
        p1r = (cs - 1.0) / delta
        p1i = sn / delta
        p2r = (-(delta * sn) - cs + 1.0) / dd
        p2i = (delta * cs - sn) / dd
    d2 = dd
    large = np.abs(delta) > _SERIES_THRESHOLD
    return (np.where(large, p1r, -0.5 * delta + d2 * delta / 24.0),
            np.where(large, p1i, 1.0 - d2 / 6.0),
            np.where(large, p2r, -0.5 + d2 / 8.0),
            np.where(large, p2i, -delta / 3.0 + d2 * delta / 30.0))


def _divided_difference_rate(b: np.ndarray, b_dot: np.ndarray, delta: np.ndarray,
                             delta_dot: np.ndarray) -> tuple[np.ndarray, ...]:
    """``backstepping._divided_difference_rate``: (Dcos, Dsin, d/dt Dcos, d/dt Dsin)."""
    p1r, p1i, p2r, p2i = _phi(delta)
    cb, sb = np.cos(b), np.sin(b)
    # 1j b_dot phi1 + phi2 delta_dot, as CPython's complex products and sum
    sum_r = -(b_dot * p1i) + p2r * delta_dot
    sum_i = b_dot * p1r + p2i * delta_dot
    return (cb * p1r - sb * p1i, cb * p1i + sb * p1r,
            cb * sum_r - sb * sum_i, cb * sum_i + sb * sum_r)


def coupling_vector_rates(theta_e: Array, psi_e: Array, theta_c: Array, psi_c: Array,
                          u_r: Array, theta_e_dot: Array, psi_e_dot: Array,
                          theta_c_dot: Array, psi_c_dot: Array
                          ) -> tuple[tuple[Array, ...], tuple[Array, ...]]:
    """``backstepping.coupling_vector_rates`` per run (math.remainder exact)."""
    th = theta_e - theta_c
    ps = exact_remainder(psi_e - psi_c, TWO_PI)
    dcos_t, dsin_t, dcos_t_dot, dsin_t_dot = _divided_difference_rate(
        theta_c, theta_c_dot, th, theta_e_dot - theta_c_dot)
    dcos_p, dsin_p, dcos_p_dot, dsin_p_dot = _divided_difference_rate(
        psi_c, psi_c_dot, ps, psi_e_dot - psi_c_dot)
    cpe, spe = np.cos(psi_e), np.sin(psi_e)
    ct, st = np.cos(theta_c), np.sin(theta_c)
    b_theta_dot = (u_r * (cpe * dcos_t_dot - spe * psi_e_dot * dcos_t),
                   -u_r * (spe * dcos_t_dot + cpe * psi_e_dot * dcos_t),
                   u_r * dsin_t_dot)
    b_psi_dot = (u_r * (ct * dcos_p_dot - st * theta_c_dot * dcos_p),
                 -u_r * (ct * dsin_p_dot - st * theta_c_dot * dsin_p),
                 0.0)
    return b_theta_dot, b_psi_dot


def clip_inside(x: np.ndarray, low: Array, high: Array) -> tuple[np.ndarray, np.ndarray]:
    """``backstepping._clip``: (x clipped to [low, high], whether it was inside), per run."""
    above = x > high
    below = x < low
    return np.where(above, high, np.where(below, low, x)), ~(above | below)


class BatchBacksteppingController(BatchController):
    """N runs' :class:`BacksteppingController` (no dynamic state)."""

    name = BacksteppingController.name
    telemetry_labels = BacksteppingController.telemetry_labels

    def __init__(self, controllers: Sequence[Controller]) -> None:
        for c in controllers:
            if type(c) is not BacksteppingController:
                raise BatchUnsupported(f'controller.type = {c.name} is not backstepping')
        self.n_runs = len(controllers)

        def stack(get) -> Array:
            return uniform([get(c.params) for c in controllers])

        self.sig1, self.sig2, self.sig3 = (stack(lambda p, i=i: p.sigma[i]) for i in range(3))
        # the scalar law's constant sub-expressions, rounded as it rounds them
        self.m2_sig2_cubed = stack(lambda p: -2.0 * p.sigma[1] ** 3)
        self.m2_sig3_cubed = stack(lambda p: -2.0 * p.sigma[2] ** 3)
        self.chi_theta = stack(lambda p: p.chi_theta)
        self.chi_psi = stack(lambda p: p.chi_psi)
        self.chi_u, self.chi_q, self.chi_r = (stack(lambda p, i=i: p.chi_vel[i])
                                              for i in range(3))
        self.p21, self.p22, self.p23 = (stack(lambda p, i=i: p.p2[i]) for i in range(3))
        self.min_loop_factor = stack(lambda p: p.min_loop_factor)
        self.theta_limit = stack(lambda p: p.limits.theta_limit)
        self.minus_theta_limit = stack(lambda p: -p.limits.theta_limit)
        self.u_low = stack(lambda p: p.limits.u_limits[0])
        self.u_high = stack(lambda p: p.limits.u_limits[1])
        self.q_max = stack(lambda p: p.limits.rate_limits[0])
        self.r_max = stack(lambda p: p.limits.rate_limits[1])
        self.minus_q_max = stack(lambda p: -p.limits.rate_limits[0])
        self.minus_r_max = stack(lambda p: -p.limits.rate_limits[1])
        self.nominal = nominal_constants(controllers)

        def nominal(get) -> Array:
            return uniform([get(c.nominal) for c in controllers])

        self.v_gain = nominal(lambda n: -n.m11 / n.m22)
        self.w_gain = nominal(lambda n: n.m11 / n.m33)
        self.m33_m11 = nominal(lambda n: n.m33 - n.m11)
        self.m11_m22 = nominal(lambda n: n.m11 - n.m22)

    def initial_state(self, x: np.ndarray, err: object) -> BacksteppingState:
        """No dynamic state (the scalar law's ``BacksteppingState()``)."""
        return BacksteppingState()

    def _f(self, value: np.ndarray, k: int) -> np.ndarray:
        n = self.nominal
        return unknown_dynamics(value, n[f'lin_{k}'], n[f'quad_{k}'], n[f'cub_{k}'])

    def step(self, z: BacksteppingState, x: np.ndarray, err: object
             ) -> tuple[BacksteppingState, tuple, tuple]:
        """``BacksteppingController.step_floats`` (dt=None, limits=None) for every run."""
        with np.errstate(all='ignore'):
            return z, *self._law(x, err)

    def _law(self, x: np.ndarray, err: object) -> tuple[tuple, tuple]:
        n = self.nominal
        sig1, sig2, sig3 = self.sig1, self.sig2, self.sig3
        theta, u, v, w, q, r = x[3], x[5], x[6], x[7], x[8], x[9]
        s, e, h, theta_e, psi_e = err.s, err.e, err.h, err.theta_e, err.psi_e
        theta_f, theta_f_dot = err.theta_f, err.theta_f_dot
        psi_f_dot, u_r = err.psi_f_dot, err.u_r
        ct, st = np.cos(theta), np.sin(theta)
        tt = st / ct
        ctf, stf = np.cos(theta_f), np.sin(theta_f)
        cpe, spe = np.cos(psi_e), np.sin(psi_e)

        # --- kinematic error rates (backstepping.error_rates) and the nominal accelerations
        roll = -r * st / ct
        g0 = ct * ctf * cpe + st * stf
        g1 = -ctf * spe
        g2 = st * ctf * cpe - ct * stf
        s_dot = r * e - q * h + u - u_r * g0
        e_dot = roll * h - r * s + v - u_r * g1
        h_dot = q * s - roll * e + w - u_r * g2
        psi_e_dot = r / ct - psi_f_dot
        theta_e_dot = q - theta_f_dot
        v_dot = self.v_gain * u * r - self._f(v, 1)
        w_dot = self.w_gain * u * q - self._f(w, 2)
        roll_dot0 = -r * q / (ct * ct)
        g1_dot = ctf * (-cpe * psi_e_dot) + stf * theta_f_dot * spe
        g2_dot = (ct * q * ctf * cpe - st * stf * theta_f_dot * cpe - st * ctf * spe * psi_e_dot
                  + st * q * stf - ct * ctf * theta_f_dot)
        e_ddot0 = roll_dot0 * h + roll * h_dot - r * s_dot + v_dot - u_r * g1_dot
        h_ddot0 = q * s_dot - roll_dot0 * e - roll * e_dot + w_dot - u_r * g2_dot

        # --- position stage: eq (14), magnitude limits, analytic derivatives
        u_c_raw, theta_c_raw, psi_c = position_virtual_controls(
            s, e, h, u_r, sig1, sig2, sig3, err.alpha_comp, err.beta_comp)
        sig2_h = sig2 * h   # (sig2 h) ** 2 as x * x (glibc pow(x, 2.0) rounds the same)
        sig3_e = sig3 * e
        den2 = 1.0 + sig2_h * sig2_h
        den3 = 1.0 + sig3_e * sig3_e
        a2, a3 = sig2 / den2, sig3 / den3
        a2_dot = self.m2_sig2_cubed * h * h_dot / (den2 * den2)
        a3_dot = self.m2_sig3_cubed * e * e_dot / (den3 * den3)
        theta_c_raw_dot = a2 * h_dot
        psi_c_dot = -a3 * e_dot
        psi_c_ddot0 = -a3 * e_ddot0 - a3_dot * e_dot
        theta_c, theta_inside = clip_inside(theta_c_raw, self.minus_theta_limit,
                                            self.theta_limit)
        theta_c_dot = np.where(theta_inside, theta_c_raw_dot, 0.0)
        theta_c_ddot0 = np.where(theta_inside, a2 * h_ddot0 + a2_dot * h_dot, 0.0)
        a2_used = np.where(theta_inside, a2, 0.0)
        u_c, u_inside = clip_inside(u_c_raw, self.u_low, self.u_high)
        u_c_dot = np.where(u_inside,
                           -sig1 * s_dot - u_r * (np.sin(theta_c_raw) * np.cos(psi_c)
                                                  * theta_c_raw_dot
                                                  + np.cos(theta_c_raw) * np.sin(psi_c)
                                                  * psi_c_dot),
                           0.0)

        # --- attitude stage: eq (22) with the cross terms (40), no filter
        theta_t = theta_e - theta_c
        psi_t = wrap_angle(psi_e - psi_c)
        theta_t_dot = theta_e_dot - theta_c_dot
        psi_t_dot = psi_e_dot - psi_c_dot
        b_theta, b_psi = coupling_vectors(theta_e, psi_e, theta_c, psi_c, u_r)
        b_theta_dot, b_psi_dot = coupling_vector_rates(
            theta_e, psi_e, theta_c, psi_c, u_r, theta_e_dot, psi_e_dot, theta_c_dot, psi_c_dot)
        theta_bs = -(b_theta[0] * s + b_theta[1] * e + b_theta[2] * h)
        psi_bs = -(b_psi[0] * s + b_psi[1] * e + b_psi[2] * h)
        theta_bs_dot = -(b_theta_dot[0] * s + b_theta_dot[1] * e + b_theta_dot[2] * h
                         + b_theta[0] * s_dot + b_theta[1] * e_dot + b_theta[2] * h_dot)
        psi_bs_dot = -(b_psi_dot[0] * s + b_psi_dot[1] * e + b_psi_dot[2] * h
                       + b_psi[0] * s_dot + b_psi[1] * e_dot + b_psi[2] * h_dot)
        q_c, q_inside = clip_inside(
            theta_f_dot + theta_c_dot - self.chi_theta * theta_t - theta_bs,
            self.minus_q_max, self.q_max)
        yaw = psi_f_dot + psi_c_dot - self.chi_psi * psi_t - psi_bs   # r_c / cos(theta)
        r_c, r_inside = clip_inside(yaw * ct, self.minus_r_max, self.r_max)
        q0 = np.where(q_inside, theta_c_ddot0 - self.chi_theta * theta_t_dot - theta_bs_dot,
                      0.0)
        k_qq = np.where(q_inside, a2_used * s, 0.0)
        k_qr = np.where(q_inside, a2_used * e * tt, 0.0)
        r0 = np.where(r_inside,
                      (psi_c_ddot0 - self.chi_psi * psi_t_dot - psi_bs_dot) * ct - yaw * st * q,
                      0.0)
        k_rr = np.where(r_inside, ct * a3 * (s + h * tt), 0.0)

        # --- velocity stage: the closed loop asked of eq (4), solved for the accelerations
        u_t, q_t, r_t = u - u_c, q - q_c, r - r_c
        a_u = -self.chi_u * u_t - s / self.p21
        a_q = -self.chi_q * q_t - theta_t / self.p22
        a_r = -self.chi_r * r_t - psi_t / (self.p23 * ct)
        r_dot_des = (r0 + a_r) / np.maximum(1.0 - k_rr, self.min_loop_factor)
        q_dot_des = (q0 + k_qr * r_dot_des + a_q) / np.maximum(1.0 - k_qq, self.min_loop_factor)
        u_dot_des = u_c_dot + a_u
        q_c_dot = q0 + k_qq * q_dot_des + k_qr * r_dot_des
        r_c_dot = r0 + k_rr * r_dot_des

        f_u = self._f(u, 0)
        f_q = self._f(q, 3)
        f_r = self._f(r, 4)
        m11, m22, m33, m55, m66 = n['m11'], n['m22'], n['m33'], n['m55'], n['m66']
        coupling_u = m22 * v * r - m33 * w * q
        coupling_q = self.m33_m11 * u * w - n['restoring_moment'] * st
        coupling_r = self.m11_m22 * u * v
        est = (m11 * (f_u + u_c_dot) - coupling_u, m55 * (f_q + q_c_dot) - coupling_q,
               m66 * (f_r + r_c_dot) - coupling_r)
        tau = (est[0] + m11 * (u_dot_des - u_c_dot),
               est[1] + m55 * (q_dot_des - q_c_dot),
               est[2] + m66 * (r_dot_des - r_c_dot))
        telemetry = (
            u_c, theta_c, psi_c, q_c, r_c, u_c, theta_c, psi_c, q_c, r_c,
            u_c_dot, q_c_dot, r_c_dot, est[0], est[1], est[2],
            theta_c_dot, psi_c_dot, theta_t, psi_t, theta_bs, psi_bs, k_qq, k_qr, k_rr)
        return tau, telemetry
