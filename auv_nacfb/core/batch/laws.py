"""The shared laws of core/controllers/base.py (and two scalar helpers) over N runs.

Each function is the scalar one transcribed to (N,) arrays (any argument may also be a plain
float that broadcasts): the same expressions in the same order, so that + - * / and sqrt give
the same IEEE floats per run. The only differences from the scalar functions are numpy's SIMD
kernels of the transcendental functions (arctan, sin, cos) against libm's ``math.*``: about
1 ulp per call. Nothing reduces across the run axis.
"""

from __future__ import annotations

import math

import numpy as np

from auv_nacfb.core.batch.common import BatchUnsupported

Array = np.ndarray | float


TWO_PI = 2.0 * math.pi
#: |x| below which coupling_vectors' sin(x)/x and (cos x - 1)/x take their series
#: (core/controllers/base.py _sinc, _cos_m1_over)
SMALL_ANGLE = 1e-8


def exact_remainder(x: np.ndarray, y: float) -> np.ndarray:
    """IEEE ``remainder(x, y)`` (``math.remainder``), y > 0 finite, elementwise.

    CPython's algorithm (Modules/mathmodule.c m_remainder): m = fmod(|x|, y) is exact;
    c = y - m; the nearer of m and -c, the half-way case m - 2 fmod((|x| - m) / 2, y) (even
    quotient); the sign of x. Non-finite x gives NaN (math.remainder raises for inf).
    """
    absx = np.abs(x)
    m = np.fmod(absx, y)
    c = y - m
    half_way = m - 2.0 * np.fmod(0.5 * (absx - m), y)
    r = np.where(m < c, m, np.where(m > c, -c, half_way))
    return np.copysign(1.0, x) * r


def _small_angle_ratios(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(sin x / x, (cos x - 1) / x) with base.py's series for |x| <= 1e-8."""
    big = np.abs(x) > SMALL_ANGLE
    sinc = np.where(big, np.sin(x) / x, 1.0 - x * x / 6.0)
    half = np.sin(0.5 * x)
    cm1 = np.where(big, -2.0 * half * half / x, -0.5 * x)
    return sinc, cm1


def same_across_runs(values: list, name: str) -> object:
    """Return the value every run shares, or raise BatchUnsupported naming ``name``."""
    first = values[0]
    if any(value != first for value in values[1:]):
        raise BatchUnsupported(f'{name} differs between the runs of a batch')
    return first


def wrap_angle(angle: Array) -> Array:
    """``guidance.wrap_angle``: (angle + pi) % 2 pi - pi; np.remainder is Python's float %."""
    return np.remainder(angle + math.pi, TWO_PI) - math.pi


def unknown_dynamics(k: Array, linear: Array, quadratic: Array, cubic: Array) -> Array:
    """``vehicle.unknown_dynamics``: f_k(k) of eq (48) with one channel's coefficients."""
    return linear * k + quadratic * np.abs(k) * k + cubic * k * k * k


def position_virtual_controls(s: Array, e: Array, h: Array, u_r: Array, sigma_1: Array,
                              sigma_2: Array, sigma_3: Array, alpha_comp: Array = 0.0,
                              beta_comp: Array = 0.0) -> tuple[Array, Array, Array]:
    """Eq (14): (u_c, theta_c, psi_c) of ``base.position_virtual_controls``, per run.

    The crab compensation is added when it is not the float 0.0; an array with zeros adds
    0.0 to those runs, which changes no value (only the sign of an exact zero).
    """
    theta_c = np.arctan(sigma_2 * h)
    psi_c = -np.arctan(sigma_3 * e)
    if not (isinstance(alpha_comp, float) and alpha_comp == 0.0):
        theta_c = theta_c + alpha_comp
    if not (isinstance(beta_comp, float) and beta_comp == 0.0):
        psi_c = psi_c - beta_comp
    u_c = -sigma_1 * s + u_r * np.cos(theta_c) * np.cos(psi_c)
    return u_c, theta_c, psi_c


def scheduled_gains(s: Array, sigma_2: Array, sigma_3: Array, coupling_limit: Array
                    ) -> tuple[Array, Array]:
    """``base.scheduled_gains``: sigma / (1 + sigma |s| / rho); rho = inf keeps sigma."""
    if isinstance(coupling_limit, float) and math.isinf(coupling_limit):
        return sigma_2, sigma_3
    a = np.abs(s) / coupling_limit
    scheduled_2 = sigma_2 / (1.0 + sigma_2 * a)
    scheduled_3 = sigma_3 / (1.0 + sigma_3 * a)
    if isinstance(coupling_limit, np.ndarray):
        paper = np.isinf(coupling_limit)
        if paper.any():
            scheduled_2 = np.where(paper, sigma_2, scheduled_2)
            scheduled_3 = np.where(paper, sigma_3, scheduled_3)
    return scheduled_2, scheduled_3


def lyapunov_weight(v_s: Array, v_e: Array, v_h: Array, scale: Array) -> Array:
    """``base.lyapunov_weight``: 1 / sqrt(1 + |vartheta|^2 / Delta^2); Delta = inf gives 1."""
    if isinstance(scale, float) and math.isinf(scale):
        return 1.0
    weight = 1.0 / np.sqrt(1.0 + (v_s * v_s + v_e * v_e + v_h * v_h) / (scale * scale))
    if isinstance(scale, np.ndarray):
        paper = np.isinf(scale)
        if paper.any():
            weight = np.where(paper, 1.0, weight)
    return weight


def coupling_vectors(theta_e: Array, psi_e: Array, theta_cf: Array, psi_cf: Array,
                     u_r: Array) -> tuple[tuple[Array, Array, Array],
                                          tuple[Array, Array, Array]]:
    """``base.coupling_vectors``: b_theta, b_psi (eq 18's C f(th~), B f(ps~)), per run.

    The small-angle branches are selected per run (np.where) and math.remainder is
    exact (:func:`exact_remainder`, :func:`_small_angle_ratios`).
    """
    th = theta_e - theta_cf
    ps = exact_remainder(psi_e - psi_cf, TWO_PI)
    with np.errstate(divide='ignore', invalid='ignore'):
        sinc_t, cm1_t = _small_angle_ratios(th)
        sinc_p, cm1_p = _small_angle_ratios(ps)
    st, ct = np.sin(theta_cf), np.cos(theta_cf)
    sp, cp = np.sin(psi_cf), np.cos(psi_cf)
    dcos_t = -st * sinc_t + ct * cm1_t
    dsin_t = ct * sinc_t + st * cm1_t
    dcos_p = -sp * sinc_p + cp * cm1_p
    dsin_p = cp * sinc_p + sp * cm1_p
    cpe, spe = np.cos(psi_e), np.sin(psi_e)
    b_theta = (u_r * cpe * dcos_t, -u_r * spe * dcos_t, u_r * dsin_t)
    b_psi = (u_r * ct * dcos_p, -u_r * ct * dsin_p, 0.0)
    return b_theta, b_psi


def target_velocity_body(theta: Array, psi: Array, u_r: Array) -> tuple[Array, Array, Array]:
    """``base.target_velocity_body``: G(theta, psi) = u_r R^T-free body velocity, per run."""
    ct = np.cos(theta)
    return (u_r * ct * np.cos(psi), -u_r * ct * np.sin(psi), u_r * np.sin(theta))


def winding(tau: Array, error: Array, lower: Array, upper: Array) -> np.ndarray:
    """``base.winding`` for one channel: tau beyond [lower, upper] and k~ pushing it further.

    Returns a boolean (N,) array (the scalar function's per-channel bool, per run).
    """
    return ((tau > upper) & (error < 0.0)) | ((tau < lower) & (error > 0.0))
