"""Neuro-adaptive command filtered backstepping (NACFB), eqs (14)-(41).

Three stages, each producing the virtual command of the next, filtered by the second-order
command filter (16) instead of being differentiated analytically:

1. position (eqs 12-15, 17-20, 31-33): errors (s, e, h) -> virtual (u_c, theta_c, psi_c) by
   eq (14); compensation signals alpha_s, alpha_e, alpha_h (31) remove the effect of the
   filtering (and of the filter's magnitude/rate limits) from the compensated errors
   vartheta = (s, e, h) - alpha.
2. attitude (eqs 21-23, 34-37): filtered pitch/heading errors th~ = theta_e - theta_cf,
   ps~ = psi_e - psi_cf -> virtual (q_c, r_c) by eq (22) with the cross terms theta_bs,
   psi_bs of eq (40) and compensation alpha_theta, alpha_psi (35).
3. velocity (eqs 24-30, 40-41): u~ = u - u_cf, q~ = q - q_cf, r~ = r - r_cf -> tau by
   eqs (25)-(27): PI on the filtered errors, an RBF network per channel learning the lumped
   unknown dynamics zeta_k of eq (29) and an adaptive robust term bounding the rest.

The controller knows the nominal inertias m11, m55, m66 and the actuator limits; it uses no
f_k, no restoring moment and no disturbance (its networks learn them). Deviations from the
printed paper (sign corrections, compensation inputs, anti-windup) are argued in
docs/derivation.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core import validate as cv
from auv_nacfb.core.command_filter import CommandFilter, FilterSpec
from auv_nacfb.core.controllers.base import (
    COMMON_TELEMETRY,
    Controller,
    coupling_vectors,
    lyapunov_weight,
    position_virtual_controls,
    scheduled_gains,
    target_velocity_body,
)
from auv_nacfb.core.guidance import wrap_angle
from auv_nacfb.core.rbf import TANH_BOUND, RBFNetwork, adapt_bound, adapt_weights
from auv_nacfb.core.vehicle import VehicleParams

INF = math.inf


@dataclass(frozen=True)
class FilterConfig:
    """Command filter parameters shared by the controllers (eq 16, section V)."""

    omega_n: float
    zeta: float
    u_limits: tuple[float, float]
    theta_limit: float
    rate_limits: tuple[float, float]

    @classmethod
    def from_config(cls, sec: Mapping, prefix: str) -> FilterConfig:
        """Validate ``<controller>.filter``."""
        u_lim = cv.vector(sec, 'u_limits', prefix, 2)
        if not u_lim[0] < u_lim[1]:
            raise cv.ConfigError(f'{prefix}.u_limits', list(u_lim),
                                 'must be [min, max], min < max')
        return cls(omega_n=cv.number(sec, 'omega_n', prefix, low=0.0, low_open=True),
                   zeta=cv.number(sec, 'zeta', prefix, low=0.0, high=1.0, low_open=True),
                   u_limits=u_lim,
                   theta_limit=cv.number(sec, 'theta_limit', prefix, low=0.0,
                                         high=math.pi / 2, low_open=True, high_open=True),
                   rate_limits=cv.vector(sec, 'qr_limits', prefix, 2, low=0.0, low_open=True))

    def stage1(self, dt: float) -> CommandFilter:
        """Filter of (u_c, theta_c, psi_c), with the magnitude limits on u and theta."""
        return CommandFilter(FilterSpec(
            omega_n=np.full(3, self.omega_n), zeta=np.full(3, self.zeta),
            lower=np.array((self.u_limits[0], -self.theta_limit, -INF)),
            upper=np.array((self.u_limits[1], self.theta_limit, INF)),
            rate_limit=np.full(3, INF)), dt)

    def stage2(self, dt: float) -> CommandFilter:
        """Filter of (q_c, r_c), with magnitude limits on the angular rates."""
        q_max, r_max = self.rate_limits
        return CommandFilter(FilterSpec(
            omega_n=np.full(2, self.omega_n), zeta=np.full(2, self.zeta),
            lower=np.array((-q_max, -r_max)), upper=np.array((q_max, r_max)),
            rate_limit=np.full(2, INF)), dt)


@dataclass(frozen=True)
class NacfbParams:
    """Gains of eqs (14)-(41); names follow the paper (chi_iu = chi_{iu}, ...)."""

    sigma: tuple[float, float, float]          # sigma_1, sigma_2, sigma_3 of eq (14)
    chi_pos: tuple[float, float, float]        # chi_s, chi_e, chi_h, eqs (19), (31)
    chi_theta: float                           # eqs (22), (35)
    chi_psi: float
    chi_vel: tuple[float, float, float]        # chi_u, chi_q, chi_r, eqs (25)-(27)
    chi_int: tuple[float, float, float]        # chi_iu, chi_iq, chi_ir
    p2: tuple[float, float, float]             # p21, p22, p23, eqs (40)-(41)
    rbf_centres: tuple[float, ...]
    rbf_width: float
    lambda_w: tuple[float, float, float]
    delta: tuple[float, float, float]
    lambda_eta: tuple[float, float, float]
    kappa: tuple[float, float, float]
    eta0: tuple[float, float, float]
    mu: tuple[float, float, float]
    anti_windup: bool
    coupling_limit: float                      # rho of deviation D4 (inf = paper)
    lyapunov_scale: float                      # Delta of deviation D8, m (inf = paper)
    filter: FilterConfig

    @classmethod
    def from_config(cls, sec: Mapping, prefix: str = 'controller.nacfb') -> NacfbParams:
        """Validate the ``controller.nacfb`` section."""
        pos = dict(low=0.0, low_open=True)
        return cls(
            sigma=cv.vector(sec, 'sigma', prefix, 3, **pos),
            chi_pos=cv.vector(sec, 'chi_pos', prefix, 3, **pos),
            chi_theta=cv.number(sec, 'chi_theta', prefix, **pos),
            chi_psi=cv.number(sec, 'chi_psi', prefix, **pos),
            chi_vel=cv.vector(sec, 'chi_vel', prefix, 3, **pos),
            chi_int=cv.vector(sec, 'chi_int', prefix, 3, low=0.0),
            p2=cv.vector(sec, 'p2', prefix, 3, **pos),
            rbf_centres=cv.number_list(sec, 'rbf_centres', prefix),
            rbf_width=cv.number(sec, 'rbf_width', prefix, **pos),
            lambda_w=cv.vector(sec, 'lambda_w', prefix, 3, low=0.0),
            delta=cv.vector(sec, 'delta', prefix, 3, low=0.0),
            lambda_eta=cv.vector(sec, 'lambda_eta', prefix, 3, low=0.0),
            kappa=cv.vector(sec, 'kappa', prefix, 3, low=0.0),
            eta0=cv.vector(sec, 'eta0', prefix, 3, low=0.0),
            mu=cv.vector(sec, 'mu', prefix, 3, **pos),
            anti_windup=cv.boolean(sec, 'anti_windup', prefix),
            coupling_limit=_positive_or_inf(sec, 'coupling_limit', prefix),
            lyapunov_scale=_positive_or_inf(sec, 'lyapunov_scale', prefix),
            filter=FilterConfig.from_config(cv.section(sec, 'filter', prefix),
                                            f'{prefix}.filter'))


def _positive_or_inf(sec: Mapping, key: str, prefix: str) -> float:
    """Read a number > 0, or .inf (YAML) / 'inf' meaning 'as in the paper'."""
    value = sec.get(key)
    if value in ('inf', '.inf') or (isinstance(value, float) and value == INF):
        return INF
    return cv.number(sec, key, prefix, low=0.0, low_open=True)


@dataclass(frozen=True)
class NacfbState:
    """Dynamic state of the NACFB controller (all arrays are replaced, never mutated)."""

    filter1: list            # [[value, rate]] x 3: u, theta, psi channels (never mutated)
    filter2: list            # [[value, rate]] x 2: q, r channels
    alpha: np.ndarray        # (5,) alpha_s, alpha_e, alpha_h, alpha_theta, alpha_psi
    integral: np.ndarray     # (3,) eps_u, eps_q, eps_r (integrals of u~, q~, r~)
    weights: np.ndarray      # (3, k) W_u, W_q, W_r
    eta: np.ndarray          # (3,) eta_u, eta_q, eta_r


class NacfbController(Controller):
    """NACFB of the paper. See the module docstring; ``dt`` is the control period (s)."""

    name = 'nacfb'
    telemetry_labels = COMMON_TELEMETRY + (
        'eta_u', 'eta_q', 'eta_r', 'alpha_s', 'alpha_e', 'alpha_h', 'alpha_theta',
        'alpha_psi', 'int_u', 'int_q', 'int_r', 'theta_bs', 'psi_bs')

    def __init__(self, params: NacfbParams, nominal: VehicleParams, dt: float) -> None:
        self.params = params
        self.nominal = nominal
        self.dt = dt
        self.filter1 = params.filter.stage1(dt)
        self.filter2 = params.filter.stage2(dt)
        centres = np.asarray(params.rbf_centres)
        widths = np.full(len(centres), params.rbf_width)
        # Network inputs, section III.C: x_u = [u, v, w, q, r, u_cf_dot],
        # x_q = [u, w, q, theta, q_cf_dot], x_r = [u, v, r, r_cf_dot].
        self.nets = (RBFNetwork(centres, widths, 6), RBFNetwork(centres, widths, 5),
                     RBFNetwork(centres, widths, 4))
        self._mass = (nominal.m11, nominal.m55, nominal.m66)
        self._tau_max = tuple(nominal.tau_max)
        self._lambda_w = np.array(params.lambda_w)[:, None]
        self._delta = np.array(params.delta)[:, None]
        # |x - mu_n 1|^2 = |x|^2 - 2 mu_n sum(x) + p mu_n^2, the three networks stacked
        self._centres = centres[None, :]
        self._p_c2 = np.array([[net.n_inputs] for net in self.nets]) * centres[None, :] ** 2
        self._inv_w2 = 1.0 / widths[None, :] ** 2

    def _basis(self, inputs: tuple[tuple[float, ...], ...]) -> np.ndarray:
        """xi(x_u), xi(x_q), xi(x_r) of eq (1) as rows of a (3, k) array."""
        sq = np.array([[math.fsum(v * v for v in x)] for x in inputs])
        total = np.array([[math.fsum(x)] for x in inputs])
        return np.exp(-(sq - 2.0 * total * self._centres + self._p_c2) * self._inv_w2)

    def initial_state(self, state: Sequence[float], err: Sequence[float]) -> NacfbState:
        """Bumpless start: filters at rest on the measured u, theta_e, psi_e, q, r.

        Compensations, integrals and weights start at zero and the robust bounds at eta_0.
        """
        p = self.params
        k = len(p.rbf_centres)
        return NacfbState(
            filter1=self.filter1.initial_state(np.array((state[5], err[3], err[4]))).tolist(),
            filter2=self.filter2.initial_state(np.array((state[8], state[9]))).tolist(),
            alpha=np.zeros(5), integral=np.zeros(3), weights=np.zeros((3, k)),
            eta=np.array(p.eta0, dtype=float))

    def step(self, z: NacfbState, state: Sequence[float], err: Sequence[float]
             ) -> tuple[NacfbState, np.ndarray, np.ndarray]:
        """One control period: eqs (14), (16), (22), (25)-(27), (31), (35), (40), (41)."""
        p = self.params
        dt = self.dt
        theta, u, v, w, q, r = state[3], state[5], state[6], state[7], state[8], state[9]
        s, e, h, theta_e, psi_e = err[0], err[1], err[2], err[3], err[4]
        theta_f_dot, psi_f_dot, u_r = err[7], err[8], err[9]
        cos_theta = math.cos(theta)

        # --- position stage: eq (14) and the stage-1 command filter (16)
        sigma_2, sigma_3 = scheduled_gains(s, p.sigma[1], p.sigma[2], p.coupling_limit)
        u_c, theta_c, psi_c = position_virtual_controls(s, e, h, u_r, p.sigma[0], sigma_2,
                                                        sigma_3)
        cmd1 = [u_c, theta_c, psi_c]
        (u_cf, theta_cf, psi_cf), (u_cf_dot, theta_cf_dot, psi_cf_dot), _ = (
            self.filter1.outputs_list(z.filter1, cmd1))
        theta_t = theta_e - theta_cf                       # th~
        psi_t = wrap_angle(psi_e - psi_cf)                 # ps~
        b_theta, b_psi = coupling_vectors(theta_e, psi_e, theta_cf, psi_cf, u_r)

        a_s, a_e, a_h, a_theta, a_psi = z.alpha.tolist()
        v_s, v_e, v_h = s - a_s, e - a_e, h - a_h          # compensated position errors
        v_theta, v_psi = theta_t - a_theta, psi_t - a_psi  # eq (34)

        # --- attitude stage: eq (40) cross terms, eq (22) virtual rates, stage-2 filter
        g = lyapunov_weight(v_s, v_e, v_h, p.lyapunov_scale)   # 1 for the paper's V1
        theta_bs = -g * (b_theta[0] * v_s + b_theta[1] * v_e + b_theta[2] * v_h)
        psi_bs = -g * (b_psi[0] * v_s + b_psi[1] * v_e + b_psi[2] * v_h)
        q_c = theta_f_dot + theta_cf_dot - p.chi_theta * theta_t - theta_bs
        r_c = (psi_f_dot + psi_cf_dot - p.chi_psi * psi_t - psi_bs) * cos_theta
        cmd2 = [q_c, r_c]
        (q_cf, r_cf), (q_cf_dot, r_cf_dot), _ = self.filter2.outputs_list(z.filter2, cmd2)

        # --- velocity stage: eqs (25)-(27) with the robust terms (40)-(41)
        err_vel = (u - u_cf, q - q_cf, r - r_cf)            # u~, q~, r~
        robust = (g * v_s / p.p2[0], v_theta / p.p2[1], v_psi / (p.p2[2] * cos_theta))
        xi = self._basis(((u, v, w, q, r, u_cf_dot), (u, w, q, theta, q_cf_dot),
                          (u, v, r, r_cf_dot)))
        estimate = (z.weights * xi).sum(axis=1).tolist()    # W_hat xi(x_k) ~ zeta_k, eq (29)
        eta = z.eta.tolist()
        integral = z.integral.tolist()
        tau = [0.0, 0.0, 0.0]
        for k in range(3):
            ek = err_vel[k]
            tau[k] = (-self._mass[k] * (p.chi_vel[k] * ek + p.chi_int[k] * integral[k]
                                        + robust[k])
                      + estimate[k] - eta[k] * math.tanh(TANH_BOUND * eta[k] * ek / p.mu[k]))
        err_col = np.array(err_vel)[:, None]
        d_weights = adapt_weights(z.weights, xi, err_col, self._lambda_w, self._delta)
        d_eta = [adapt_bound(eta[k], err_vel[k], p.lambda_eta[k], p.kappa[k], p.eta0[k])
                 for k in range(3)]

        # --- integrate the controller's own states over the period (inputs held)
        d_integral = list(err_vel)
        if p.anti_windup:  # conditional integration: no winding against a saturated actuator
            for k in range(3):
                # d tau / d eps = -m chi_i: integrating grows |tau| when tau and u~ differ in sign
                if abs(tau[k]) > self._tau_max[k] and tau[k] * d_integral[k] < 0.0:
                    d_integral[k] = 0.0
        # eq (31): position compensation, driven by the stage-1 filtering errors and the
        # attitude compensation; eq (35): attitude compensation, driven by stage-2 errors.
        g_c = target_velocity_body(theta_c, psi_c, u_r)
        g_cf = target_velocity_body(theta_cf, psi_cf, u_r)
        clipped_uc = u_cf - u_c
        da_s = (r * a_e - q * a_h - p.chi_pos[0] * a_s + clipped_uc - (g_cf[0] - g_c[0])
                - b_theta[0] * a_theta - b_psi[0] * a_psi)
        da_e = (-r * a_s - p.chi_pos[1] * a_e - (g_cf[1] - g_c[1])
                - b_theta[1] * a_theta - b_psi[1] * a_psi)
        da_h = (q * a_s - p.chi_pos[2] * a_h - (g_cf[2] - g_c[2])
                - b_theta[2] * a_theta - b_psi[2] * a_psi)
        da_theta = (q_cf - q_c) - p.chi_theta * a_theta
        da_psi = (r_cf - r_c) / cos_theta - p.chi_psi * a_psi
        d_alpha = np.array((da_s, da_e, da_h, da_theta, da_psi))

        z_next = NacfbState(
            filter1=self.filter1.step_list(z.filter1, cmd1),
            filter2=self.filter2.step_list(z.filter2, cmd2),
            alpha=z.alpha + dt * d_alpha,
            integral=z.integral + dt * np.array(d_integral),
            weights=z.weights + dt * d_weights,
            eta=np.maximum(z.eta + dt * np.array(d_eta), 0.0))
        telemetry = np.array((
            u_c, theta_c, psi_c, q_c, r_c, u_cf, theta_cf, psi_cf, q_cf, r_cf,
            u_cf_dot, q_cf_dot, r_cf_dot, estimate[0], estimate[1], estimate[2],
            eta[0], eta[1], eta[2], a_s, a_e, a_h, a_theta, a_psi,
            integral[0], integral[1], integral[2], theta_bs, psi_bs))
        return z_next, np.array(tau), telemetry
