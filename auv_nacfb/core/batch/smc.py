"""The sliding mode controller (core/controllers/smc.py) of N runs stepped together.

:class:`BatchSmcController` is ``SmcController.step_floats`` (fixed period, ``limits=None``)
and its fresh ``initial_state`` transcribed to (N,) arrays: eq (14), the stage-1 command
filter (16) (:class:`~auv_nacfb.core.batch.command_filter.BatchCommandFilter`), the sliding
surfaces, the equivalent control from eq (4) with the nominal model, the model-error bound
and the reaching law with its boundary layer; every numeric gain, the filter, the nominal
model, tau_max and ``anti_windup`` (on or off) per run. The only differences from a run
done alone are numpy's SIMD arctan, sin, cos, tanh against libm's (about 1 ulp per call).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core.batch.backstepping import nominal_constants
from auv_nacfb.core.batch.base import BatchController
from auv_nacfb.core.batch.command_filter import BatchCommandFilter, FilterState
from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.batch.laws import (
    Array,
    position_virtual_controls,
    same_across_runs,
    unknown_dynamics,
    winding,
    wrap_angle,
)
from auv_nacfb.core.controllers.base import Controller
from auv_nacfb.core.controllers.smc import SmcController


@dataclass(frozen=True)
class BatchSmcState:
    """Dynamic state of N SMC runs (replaced, never mutated)."""

    filter1: FilterState     # (value, rate), (3, N) each: u, theta, psi channels
    integral_u: np.ndarray   # (N,) eps_u = int u~ dt, m


def clip_slope(x: np.ndarray, gain: Array, limit: Array) -> tuple[np.ndarray, np.ndarray]:
    """``smc._clip_slope``: (gain x clipped to +-limit, gain inside / 0 when clipped)."""
    y = gain * x
    above = y > limit
    below = y < -limit
    clipped = above | below
    return np.where(above, limit, np.where(below, -limit, y)), np.where(clipped, 0.0, gain)


class BatchSmcController(BatchController):
    """N runs' :class:`SmcController`, fixed period."""

    name = SmcController.name
    telemetry_labels = SmcController.telemetry_labels

    def __init__(self, controllers: Sequence[Controller]) -> None:
        for c in controllers:
            if type(c) is not SmcController:
                raise BatchUnsupported(f'controller.type = {c.name} is not smc')
        self.dt = float(same_across_runs([c.dt for c in controllers], 'sim.dt'))
        # conditional integration on/off per run: a mask, or a bool when all runs agree
        windup = np.array([c.params.anti_windup for c in controllers], dtype=bool)
        self.anti_windup = bool(windup[0]) if bool(np.all(windup == windup[0])) else windup
        self.filter1 = BatchCommandFilter([c.filter1 for c in controllers])

        def stack(get) -> Array:
            return uniform([get(c.params) for c in controllers])

        def stack_own(get) -> Array:
            return uniform([get(c) for c in controllers])

        self.sig1, self.sig2, self.sig3 = (stack(lambda p, i=i: p.sigma[i]) for i in range(3))
        self.lambda_u = stack(lambda p: p.lambda_u)
        self.c_theta = stack(lambda p: p.c_theta)
        self.c_psi = stack(lambda p: p.c_psi)
        self.phi_u, self.phi_q, self.phi_r = (stack(lambda p, i=i: p.boundary_layer[i])
                                              for i in range(3))
        self.margin_u, self.margin_q, self.margin_r = (
            stack(lambda p, i=i: p.switching_margin[i]) for i in range(3))
        self.d_u, self.d_q, self.d_r = (stack(lambda p, i=i: p.disturbance_bound[i])
                                        for i in range(3))
        self.rho_inertia = stack(lambda p: p.rho_inertia)
        # model_error_bound's rho_f = ri + rd + ri rd, rounded as it rounds it
        self.rho_f = stack(lambda p: p.rho_inertia + p.rho_damping
                           + p.rho_inertia * p.rho_damping)
        self.rho_restoring = stack(lambda p: p.rho_restoring)
        self.q_max = stack_own(lambda c: c._q_max)
        self.r_max = stack_own(lambda c: c._r_max)
        self.reach_u, self.reach_q, self.reach_r = (stack_own(lambda c, i=i: c._reaching[i])
                                                    for i in range(3))
        self.integral_gain_u = stack_own(lambda c: c._integral_gain_u)
        self.lower_u = stack_own(lambda c: c._limits[0][0])
        self.upper_u = stack_own(lambda c: c._limits[1][0])
        self.nominal = nominal_constants(controllers)

        def nominal(get) -> Array:
            return uniform([get(c.nominal) for c in controllers])

        self.m33_m11 = nominal(lambda n: n.m33 - n.m11)
        self.m11_m22 = nominal(lambda n: n.m11 - n.m22)
        self.m33p_m11 = nominal(lambda n: n.m33 + n.m11)
        self.m11p_m22 = nominal(lambda n: n.m11 + n.m22)

    def initial_state(self, x: np.ndarray, err: object) -> BatchSmcState:
        """Start the filters at rest on the first commands (clipped), eps_u = 0 (fresh start)."""
        cmd = position_virtual_controls(err.s, err.e, err.h, err.u_r, self.sig1, self.sig2,
                                        self.sig3, err.alpha_comp, err.beta_comp)
        n_runs = x.shape[1]
        cmd = [np.broadcast_to(c, (n_runs,)) for c in cmd]
        return BatchSmcState(filter1=self.filter1.initial_state(cmd),
                             integral_u=np.zeros(n_runs))

    def _f(self, value: np.ndarray, k: int) -> np.ndarray:
        n = self.nominal
        return unknown_dynamics(value, n[f'lin_{k}'], n[f'quad_{k}'], n[f'cub_{k}'])

    def step(self, z: BatchSmcState, x: np.ndarray, err: object
             ) -> tuple[BatchSmcState, tuple, tuple]:
        """``SmcController.step_floats`` (dt=None, limits=None) for every run."""
        with np.errstate(all='ignore'):
            return self._law(z, x, err)

    def _law(self, z: BatchSmcState, x: np.ndarray, err: object
             ) -> tuple[BatchSmcState, tuple, tuple]:
        n = self.nominal
        theta, u, v, w, q, r = x[3], x[5], x[6], x[7], x[8], x[9]
        s, e, h, theta_e, psi_e = err.s, err.e, err.h, err.theta_e, err.psi_e
        theta_f, psi_f, u_r = err.theta_f, err.psi_f, err.u_r
        theta_f_dot, psi_f_dot = err.theta_f_dot, err.psi_f_dot
        cos_theta = np.cos(theta)
        sin_theta = np.sin(theta)
        tan_theta = sin_theta / cos_theta

        # --- guidance: eq (14) and the stage-1 command filter (16)
        u_c, theta_c, psi_c = position_virtual_controls(s, e, h, u_r, self.sig1, self.sig2,
                                                        self.sig3, err.alpha_comp,
                                                        err.beta_comp)
        cmd1 = [u_c, theta_c, psi_c]
        (u_d, theta_cf, psi_cf), (u_d_dot, theta_cf_dot, psi_cf_dot), (
            _, theta_cf_ddot, psi_cf_ddot) = self.filter1.outputs(z.filter1, cmd1)
        theta_d_dot = theta_f_dot + theta_cf_dot        # theta_F_ddot = 0 (smc.py)
        psi_d_dot = psi_f_dot + psi_cf_dot
        theta_err = theta_e - theta_cf
        psi_err = wrap_angle(psi_e - psi_cf)

        # --- sliding surfaces and the rates they ask for
        u_t = u - u_d
        s_u = u_t + self.lambda_u * z.integral_u
        slope_q, dslope_q = clip_slope(theta_err, self.c_theta, self.q_max)
        slope_r, dslope_r = clip_slope(psi_err, self.c_psi, self.r_max)
        q_c = theta_d_dot - slope_q
        psi_rate = r / cos_theta
        s_theta = q - q_c
        s_psi = psi_rate - psi_d_dot + slope_r
        r_c = (psi_d_dot - slope_r) * cos_theta

        # --- equivalent control, eq (4) with the nominal model (S_dot = 0)
        u_dot_eq = u_d_dot - self.lambda_u * u_t
        q_dot_eq = theta_cf_ddot - dslope_q * (q - theta_d_dot)
        r_dot_eq = (cos_theta * (psi_cf_ddot - dslope_r * (psi_rate - psi_d_dot))
                    - r * q * tan_theta)
        f_u = self._f(u, 0)
        f_q = self._f(q, 3)
        f_r = self._f(r, 4)
        m11, m22, m33, m55, m66 = n['m11'], n['m22'], n['m33'], n['m55'], n['m66']
        coupling_u = m22 * v * r - m33 * w * q
        coupling_q = self.m33_m11 * u * w - n['restoring_moment'] * sin_theta
        coupling_r = self.m11_m22 * u * v
        est = (m11 * (f_u + u_d_dot) - coupling_u,
               m55 * (f_q + q_dot_eq) - coupling_q,
               m66 * (f_r + r_dot_eq) - coupling_r)

        # --- switching gains from smc.model_error_bound, reaching law, boundary layer
        ri, rho_f = self.rho_inertia, self.rho_f
        inertia_u = m11 * np.abs(u_dot_eq) + m22 * np.abs(v * r) + m33 * np.abs(w * q)
        inertia_q = m55 * np.abs(q_dot_eq) + self.m33p_m11 * np.abs(u * w)
        inertia_r = m66 * np.abs(r_dot_eq) + self.m11p_m22 * np.abs(u * v)
        restoring = n['restoring_moment'] * np.abs(sin_theta)
        bound_u = rho_f * (m11 * np.abs(f_u)) + ri * inertia_u + self.d_u
        bound_q = (rho_f * (m55 * np.abs(f_q)) + ri * inertia_q
                   + self.rho_restoring * restoring + self.d_q)
        bound_r = rho_f * (m66 * np.abs(f_r)) + ri * inertia_r + self.d_r
        gains = (bound_u + self.margin_u, bound_q + self.margin_q, bound_r + self.margin_r)
        switching = (-gains[0] * np.tanh(s_u / self.phi_u),
                     -gains[1] * np.tanh(s_theta / self.phi_q),
                     -gains[2] * np.tanh(s_psi / self.phi_r))
        tau = (est[0] - self.integral_gain_u * u_t - self.reach_u * s_u + switching[0],
               est[1] - self.reach_q * s_theta + switching[1],
               est[2] - self.reach_r * s_psi + switching[2])

        d_integral = u_t
        if self.anti_windup is not False:   # conditional integration against +-tau_max
            outside = ~((self.lower_u <= tau[0]) & (tau[0] <= self.upper_u))
            wound = outside & winding(tau[0], u_t, self.lower_u, self.upper_u)
            if self.anti_windup is not True:   # the runs with anti_windup on
                wound &= self.anti_windup
            d_integral = np.where(wound, 0.0, u_t)
        z_next = BatchSmcState(filter1=self.filter1.step(z.filter1, cmd1),
                               integral_u=z.integral_u + self.dt * d_integral)
        telemetry = (
            u_c, theta_c, psi_c, q_c, r_c, u_d, theta_cf, psi_cf, q_c, r_c,
            u_d_dot, q_dot_eq, r_dot_eq, est[0], est[1], est[2],
            s_u, s_theta, s_psi, gains[0], gains[1], gains[2],
            switching[0], switching[1], switching[2], z.integral_u,
            theta_f + theta_cf, psi_f + psi_cf)
        return z_next, tau, telemetry
