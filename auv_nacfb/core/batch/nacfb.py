"""NACFB (core/controllers/nacfb.py, eqs (14)-(41)) for N runs stepped together.

:class:`BatchNacfbController` is the transcription of ``NacfbController.initial_state``
(fresh start, ``applied=None``) and ``step_floats`` (fixed period, ``limits=None``) to (N,)
arrays, with the shared laws of core/controllers/base.py (eq (14) with its |s| scheduling D4
and the crab compensation A5, the bounded-V1 weight D8, the coupling vectors of eq (18), the
anti-windup D10) and the RBF basis of core/rbf.py (eq (1)). The same expressions in the same
order, so + - * / sqrt give the scalar floats; every numeric gain, the nominal inertias and
tau_max may differ per run. Where the floats may differ from the scalar run:

* ``math.atan/sin/cos/tanh`` (libm) are ``np.arctan/sin/cos/tanh`` here: numpy's SIMD
  kernels differ from libm by about 1 ulp per call.
* the RBF inputs' ``math.fsum`` (RBFBank.basis) is the error-free-transformation sum Sum2
  (Ogita, Rump & Oishi 2005, SIAM J. Sci. Comput. 26(6)): as accurate as summing in twice
  the precision, so it equals the correctly rounded fsum unless the exact sum lies within
  ~1e-31 (relative) of a rounding midpoint. The exp of the basis is numpy's in both.
* ``math.remainder(x, 2 pi)`` (coupling_vectors) is CPython's own algorithm on fmod
  (exact: fmod is exact, and the half-way case is resolved as CPython does).

Not batched (:class:`BatchUnsupported`, the planner runs them scalar): ``adaptation``
projection / composite, ``filter.bypass``, and structural options that differ across the
runs (``anti_windup``, the number of RBF centres, the period).

Layout: per-run scalars are (N,) arrays (or Python floats where every run has the same
value); the RBF weights are one (3, k, N) C-contiguous array (W[i, j] = node j of W_u, W_q,
W_r of every run; the run axis last keeps numpy's inner loops long). W xi is summed over the
k nodes by :func:`pairwise_sum`, the order of numpy's own ``sum`` of the scalar's (3, k) rows
(test/test_batch_nacfb.py checks both against numpy).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from auv_nacfb.core.batch.base import BatchController
from auv_nacfb.core.batch.command_filter import BatchCommandFilter, FilterState
from auv_nacfb.core.batch.common import BatchUnsupported, uniform
from auv_nacfb.core.batch.laws import TWO_PI, coupling_vectors, target_velocity_body
from auv_nacfb.core.controllers.base import Controller
from auv_nacfb.core.controllers.nacfb import NacfbController
from auv_nacfb.core.rbf import TANH_BOUND

PI = math.pi
_PREFIX = 'controller.nacfb'


class BatchNacfbState(NamedTuple):
    """N runs' NacfbState: filters (value, rate) (n, N); tuples of (N,) arrays; W (3, k, N)."""

    filter1: FilterState     # u, theta, psi channels
    filter2: FilterState     # q, r channels
    alpha: tuple             # 5 (N,): alpha_s, alpha_e, alpha_h, alpha_theta, alpha_psi
    integral: tuple          # 3 (N,): eps_u, eps_q, eps_r
    weights: np.ndarray      # (3, k, N): W_u, W_q, W_r
    eta: tuple               # 3 (N,): eta_u, eta_q, eta_r


def sum2(terms: Sequence[np.ndarray]) -> np.ndarray:
    """Sum of arrays with Sum2 (TwoSum cascade, then the errors), ``math.fsum``'s stand-in.

    Elementwise; the result is the correctly rounded sum but for near-midpoint cases (see
    the module docstring).
    """
    s = terms[0]
    err = None
    for p in terms[1:]:
        t = s + p
        bp = t - s
        e = (s - (t - bp)) + (p - bp)   # TwoSum (Knuth): s + p = t + e exactly
        err = e if err is None else err + e
        s = t
    return s if err is None else s + err


#: numpy's pairwise summation block (PW_BLOCKSIZE): up to it, one unrolled loop of 8
PAIRWISE_BLOCK = 128


def pairwise_sum(terms: Sequence[np.ndarray]) -> np.ndarray:
    """Sum k <= 128 arrays in the order of numpy's float64 ``add.reduce`` of k values.

    numpy (umath loops, pairwise_sum): fewer than 8 values are added in turn to 0.0;
    8 to 128 values go into 8 partial sums (value j, j + 8, ...), combined as
    ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7)), then the k mod 8 rest in turn.
    So ``sum`` of a (3, k) row and this of its k (3, N) slices give the same floats.
    """
    k = len(terms)
    if k > PAIRWISE_BLOCK:
        raise ValueError(f'pairwise_sum of {k} > {PAIRWISE_BLOCK} terms')
    if k < 8:
        res = 0.0 + terms[0]
        for t in terms[1:]:
            res = res + t
        return res
    r = list(terms[:8])
    i = 8
    while i < k - k % 8:
        for j in range(8):
            r[j] = r[j] + terms[i + j]
        i += 8
    res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
    for t in terms[i:]:
        res = res + t
    return res


def _per_run(values: Sequence[float]) -> float | np.ndarray:
    return uniform([float(v) for v in values])


def _rows(values: Sequence[Sequence[float]], n_rows: int) -> tuple:
    """Per row i: the N runs' values[run][i], each a float or an (N,) array."""
    return tuple(_per_run([v[i] for v in values]) for i in range(n_rows))


class BatchNacfbController(BatchController):
    """N runs' :class:`NacfbController` (see the module docstring)."""

    name = NacfbController.name
    telemetry_labels = NacfbController.telemetry_labels

    def __init__(self, controllers: Sequence[Controller]) -> None:
        for c in controllers:
            if not isinstance(c, NacfbController):
                raise BatchUnsupported(f'controller.type = {c.name} in a batch of nacfb runs')
        first = controllers[0]
        params = [c.params for c in controllers]
        for p in params:
            if p.adaptation != 'sigma':
                raise BatchUnsupported(f'{_PREFIX}.adaptation = {p.adaptation} is not batched')
            if p.filter.bypass:
                raise BatchUnsupported(f'{_PREFIX}.filter.bypass = true is not batched')
            if p.anti_windup != params[0].anti_windup:
                raise BatchUnsupported(f'{_PREFIX}.anti_windup differs across the runs')
            if len(p.rbf_centres) != len(params[0].rbf_centres):
                raise BatchUnsupported(
                    f'{_PREFIX}.rbf_centres: the number of centres differs across the runs')
            if len(p.rbf_centres) > PAIRWISE_BLOCK:
                raise BatchUnsupported(
                    f'{_PREFIX}.rbf_centres: more than {PAIRWISE_BLOCK} centres are not batched')
        for c in controllers:
            if c.dt != first.dt:
                raise BatchUnsupported('sim.dt differs across the runs')
        self.n_runs = n = len(controllers)
        self.dt = float(first.dt)
        self.filter1 = BatchCommandFilter([c.filter1 for c in controllers])
        self.filter2 = BatchCommandFilter([c.filter2 for c in controllers])
        self.anti_windup = params[0].anti_windup
        self.k = k = len(params[0].rbf_centres)

        self.sigma = _rows([p.sigma for p in params], 3)
        self.chi_pos = _rows([p.chi_pos for p in params], 3)
        self.chi_theta = _per_run([p.chi_theta for p in params])
        self.chi_psi = _per_run([p.chi_psi for p in params])
        self.chi_vel = _rows([p.chi_vel for p in params], 3)
        self.chi_int = _rows([p.chi_int for p in params], 3)
        self.p2 = _rows([p.p2 for p in params], 3)
        self.mu = _rows([p.mu for p in params], 3)
        self.eta0 = _rows([p.eta0 for p in params], 3)
        self.bound_law = tuple(zip(_rows([p.lambda_eta for p in params], 3),
                                   _rows([p.kappa for p in params], 3), self.eta0,
                                   strict=True))
        self.neg_mass = _rows([c._neg_mass for c in controllers], 3)
        tau_max = _rows([c._tau_max for c in controllers], 3)
        self.upper = tau_max
        self.lower = tuple(-t for t in tau_max)   # scalar: tuple(-v for v in tau_max)
        rho = np.array([p.coupling_limit for p in params], dtype=float)
        scale = np.array([p.lyapunov_scale for p in params], dtype=float)
        # inf (the paper): the scalar skips the formula (masks: see _inf_mask)
        self.rho, self.rho_inf = _per_run(rho), self._inf_mask(rho)
        self.scale, self.scale_inf = _per_run(scale), self._inf_mask(scale)

        # eq (1), RBFBank.basis: each run's own constants, (3, k, N)
        def bank(name: str) -> np.ndarray:
            return np.ascontiguousarray(np.stack(
                [np.broadcast_to(getattr(c.networks, name), (3, k)) for c in controllers],
                axis=2))

        self.centres = bank('_centres')
        self.c2 = bank('_c2')
        self.neg_inv_w2 = bank('_neg_inv_w2')
        # eqs (25)-(27): -lambda_w, delta per row of W (as the scalar's arrays), (3, k, N)
        self.neg_lambda_w = np.ascontiguousarray(
            np.stack([c._neg_lambda_w for c in controllers], axis=2))
        self.delta = np.ascontiguousarray(np.stack([c._delta for c in controllers], axis=2))
        self._zeros = np.zeros(n)

    @staticmethod
    def _inf_mask(values: np.ndarray) -> np.ndarray | bool | None:
        """Return True if every run's value is inf, a mask if some are, None if none is."""
        inf = np.isinf(values)
        return True if inf.all() else (inf if inf.any() else None)

    def initial_state(self, x: np.ndarray, err) -> BatchNacfbState:
        """``NacfbController.initial_state(x_i, err_i)`` of each run (fresh start).

        Filters at rest on the measured u, theta_e, psi_e, q, r; compensations, integrals
        and weights zero; robust bounds eta_0.
        """
        n = self.n_runs
        zeros = np.zeros(n)
        eta = tuple(np.broadcast_to(np.asarray(e, dtype=float), (n,)).copy()
                    for e in self.eta0)
        return BatchNacfbState(
            filter1=self.filter1.initial_state([x[5], err.theta_e, err.psi_e]),
            filter2=self.filter2.initial_state([x[8], x[9]]),
            alpha=(zeros,) * 5, integral=(zeros,) * 3,
            weights=np.zeros((3, self.k, n)), eta=eta)

    def step(self, z: BatchNacfbState, x: np.ndarray, err
             ) -> tuple[BatchNacfbState, tuple, tuple]:
        """One control period of every run: ``NacfbController.step_floats`` transcribed.

        ``x`` (10, N); ``err`` has the fields of guidance.PathErrors as (N,) arrays
        (``alpha_comp``, ``beta_comp`` may be 0.0). Returns (next state, tau as 3 (N,)
        arrays, telemetry in :attr:`telemetry_labels` order).
        """
        with np.errstate(all='ignore'):   # the series branches' 0/0, NaN lanes
            return self._step(z, x, err)

    def _step(self, z: BatchNacfbState, x: np.ndarray, err
              ) -> tuple[BatchNacfbState, tuple, tuple]:
        dt = self.dt
        theta, u, v, w, q, r = x[3], x[5], x[6], x[7], x[8], x[9]
        s, e, h, theta_e, psi_e = err.s, err.e, err.h, err.theta_e, err.psi_e
        theta_f_dot, psi_f_dot, u_r = err.theta_f_dot, err.psi_f_dot, err.u_r
        cos_theta = np.cos(theta)
        chi_theta, chi_psi = self.chi_theta, self.chi_psi

        # --- position stage: eq (14) (base.scheduled_gains, position_virtual_controls)
        sigma_1, sigma_2, sigma_3 = self.sigma
        if self.rho_inf is not True:
            a = np.abs(s) / self.rho
            sched_2 = sigma_2 / (1.0 + sigma_2 * a)
            sched_3 = sigma_3 / (1.0 + sigma_3 * a)
            if self.rho_inf is not None:
                sched_2 = np.where(self.rho_inf, sigma_2, sched_2)
                sched_3 = np.where(self.rho_inf, sigma_3, sched_3)
            sigma_2, sigma_3 = sched_2, sched_3
        theta_c = np.arctan(sigma_2 * h)
        psi_c = -np.arctan(sigma_3 * e)
        alpha_comp, beta_comp = err.alpha_comp, err.beta_comp
        if np.any(alpha_comp) or np.any(beta_comp):   # scalar: if alpha_comp or beta_comp
            on = (alpha_comp != 0.0) | (beta_comp != 0.0)
            theta_c = np.where(on, theta_c + alpha_comp, theta_c)
            psi_c = np.where(on, psi_c - beta_comp, psi_c)
        u_c = -sigma_1 * s + u_r * np.cos(theta_c) * np.cos(psi_c)
        f1_value, f1_rate = z.filter1
        u_cf, theta_cf, psi_cf = f1_value
        u_cf_dot, theta_cf_dot, psi_cf_dot = f1_rate
        theta_t = theta_e - theta_cf                                   # th~
        psi_t = np.remainder(psi_e - psi_cf + PI, TWO_PI) - PI         # ps~ (wrap_angle)

        # base.coupling_vectors, eq (18)
        (bt_s, bt_e, bt_h), (bp_s, bp_e, bp_h) = coupling_vectors(theta_e, psi_e, theta_cf,
                                                                  psi_cf, u_r)

        a_s, a_e, a_h, a_theta, a_psi = z.alpha
        v_s, v_e, v_h = s - a_s, e - a_e, h - a_h
        v_theta, v_psi = theta_t - a_theta, psi_t - a_psi

        # --- attitude stage: eq (40) with base.lyapunov_weight (D8), eq (22)
        if self.scale_inf is True:
            g = 1.0
        else:
            scale = self.scale
            g = 1.0 / np.sqrt(1.0 + (v_s * v_s + v_e * v_e + v_h * v_h) / (scale * scale))
            if self.scale_inf is not None:
                g = np.where(self.scale_inf, 1.0, g)
        theta_bs = -g * (bt_s * v_s + bt_e * v_e + bt_h * v_h)
        psi_bs = -g * (bp_s * v_s + bp_e * v_e + bp_h * v_h)
        q_c = theta_f_dot + theta_cf_dot - chi_theta * theta_t - theta_bs
        r_c = (psi_f_dot + psi_cf_dot - chi_psi * psi_t - psi_bs) * cos_theta
        (q_cf, r_cf), (q_cf_dot, r_cf_dot) = z.filter2

        # --- velocity stage: eqs (25)-(27), (40)-(41); RBF inputs of section III.C
        e_u, e_q, e_r = u - u_cf, q - q_cf, r - r_cf
        p21, p22, p23 = self.p2
        xi = self._basis(u, v, w, q, r, theta, u_cf_dot, q_cf_dot, r_cf_dot)
        weights = z.weights
        product = weights * xi
        est_u, est_q, est_r = pairwise_sum([product[:, j] for j in range(self.k)])
        eta_u, eta_q, eta_r = z.eta
        eps_u, eps_q, eps_r = z.integral
        m_u, m_q, m_r = self.neg_mass
        chi_u, chi_q, chi_r = self.chi_vel
        chi_iu, chi_iq, chi_ir = self.chi_int
        mu_u, mu_q, mu_r = self.mu
        tau = (m_u * (chi_u * e_u + chi_iu * eps_u + g * v_s / p21) + est_u
               - eta_u * np.tanh(TANH_BOUND * eta_u * e_u / mu_u),
               m_q * (chi_q * e_q + chi_iq * eps_q + v_theta / p22) + est_q
               - eta_q * np.tanh(TANH_BOUND * eta_q * e_q / mu_q),
               m_r * (chi_r * e_r + chi_ir * eps_r + v_psi / (p23 * cos_theta)) + est_r
               - eta_r * np.tanh(TANH_BOUND * eta_r * e_r / mu_r))
        # --- anti-windup (D10, base.winding) against +-tau_max
        drive = [e_u, e_q, e_r]
        if self.anti_windup:
            for i, (t, err_k, lo, hi) in enumerate(zip(tau, drive, self.lower, self.upper,
                                                       strict=True)):
                wound = ((t > hi) & (err_k < 0.0)) | ((t < lo) & (err_k > 0.0))
                drive[i] = np.where(wound, 0.0, err_k)

        # --- the controller's own states over the period (eqs (25)-(27), sigma law)
        drive_w = np.array(drive)[:, None, :]
        weights = weights + dt * (self.neg_lambda_w * (drive_w * xi + self.delta * weights))
        drive_u, drive_q, drive_r = drive
        (gain_u, kappa_u, eta0_u), (gain_q, kappa_q, eta0_q), (gain_r, kappa_r, eta0_r) = (
            self.bound_law)
        eta_next = tuple(np.where(0.0 > nxt, 0.0, nxt) for nxt in (   # max(nxt, 0.0)
            eta_u + dt * (gain_u * (np.abs(drive_u) - kappa_u * (eta_u - eta0_u))),
            eta_q + dt * (gain_q * (np.abs(drive_q) - kappa_q * (eta_q - eta0_q))),
            eta_r + dt * (gain_r * (np.abs(drive_r) - kappa_r * (eta_r - eta0_r)))))
        # eq (31), eq (35) with base.target_velocity_body
        gc_s, gc_e, gc_h = target_velocity_body(theta_c, psi_c, u_r)
        gcf_s, gcf_e, gcf_h = target_velocity_body(theta_cf, psi_cf, u_r)
        chi_s, chi_e, chi_h = self.chi_pos
        clipped_uc = u_cf - u_c
        da_s = (r * a_e - q * a_h - chi_s * a_s + clipped_uc - (gcf_s - gc_s)
                - bt_s * a_theta - bp_s * a_psi)
        da_e = (-r * a_s - chi_e * a_e - (gcf_e - gc_e) - bt_e * a_theta - bp_e * a_psi)
        da_h = (q * a_s - chi_h * a_h - (gcf_h - gc_h) - bt_h * a_theta - bp_h * a_psi)
        da_theta = (q_cf - q_c) - chi_theta * a_theta
        da_psi = (r_cf - r_c) / cos_theta - chi_psi * a_psi

        z_next = BatchNacfbState(
            filter1=self.filter1.step(z.filter1, [u_c, theta_c, psi_c]),
            filter2=self.filter2.step(z.filter2, [q_c, r_c]),
            alpha=(a_s + dt * da_s, a_e + dt * da_e, a_h + dt * da_h,
                   a_theta + dt * da_theta, a_psi + dt * da_psi),
            integral=(eps_u + dt * drive_u, eps_q + dt * drive_q, eps_r + dt * drive_r),
            weights=weights, eta=eta_next)
        telemetry = (
            u_c, theta_c, psi_c, q_c, r_c, u_cf, theta_cf, psi_cf, q_cf, r_cf,
            u_cf_dot, q_cf_dot, r_cf_dot, est_u, est_q, est_r,
            eta_u, eta_q, eta_r, a_s, a_e, a_h, a_theta, a_psi,
            eps_u, eps_q, eps_r, theta_bs, psi_bs)
        return z_next, tau, telemetry

    def _basis(self, u, v, w, q, r, theta, u_cf_dot, q_cf_dot, r_cf_dot) -> np.ndarray:
        """Return xi of the three networks, (3, k, N): RBFBank.basis of each run (eq (1)).

        Inputs (section III.C): x_u = [u, v, w, q, r, u_cf_dot], x_q = [u, w, q, theta,
        q_cf_dot], x_r = [u, v, r, r_cf_dot]; |x|^2 and sum(x) by :func:`sum2` (fsum).
        """
        uu, vv, ww, qq, rr = u * u, v * v, w * w, q * q, r * r
        zero = self._zeros
        # rows u, q, r padded with zeros to 6 terms (adding 0 changes no exact sum)
        sq = sum2([np.array(t) for t in ((uu, uu, uu), (vv, ww, vv), (ww, qq, rr),
                                          (qq, theta * theta, r_cf_dot * r_cf_dot),
                                          (rr, q_cf_dot * q_cf_dot, zero),
                                          (u_cf_dot * u_cf_dot, zero, zero))])
        total = sum2([np.array(t) for t in ((u, u, u), (v, w, v), (w, q, r),
                                             (q, theta, r_cf_dot), (r, q_cf_dot, zero),
                                             (u_cf_dot, zero, zero))])
        twice = 2.0 * total
        return np.exp((sq[:, None, :] - twice[:, None, :] * self.centres + self.c2)
                      * self.neg_inv_w2)
