"""The plant of N runs at once: eqs (3), (4) and (48) and their RK4 step, component-major.

A transcription of :func:`auv_nacfb.core.vehicle.rates` and
:func:`auv_nacfb.core.vehicle.plant_step`: the same expressions in the same order, on (N,)
rows instead of floats, so that every +, -, *, / and abs gives the scalar run's IEEE double.
The only difference is ``np.cos`` / ``np.sin`` (numpy's SIMD kernels, about 1 ulp from libm's
``math.cos`` / ``math.sin``; the same value for an element wherever it sits in the batch).
On this machine (numpy 2.4.6) they agreed: test/test_batch_plant.py found every step of 6
different runs, and 4 replayed ``closed_loop.run`` runs, bit-identical.

Where the scalar code applies one expression to u, v, w, q, r in turn (the damping f_k of
eq 48, the RK4 stages and sums), the batch applies it once to the (5, N) or (7, N) block of
those rows: elementwise, the same operations in the same order, fewer numpy calls.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from auv_nacfb.core.batch.common import uniform
from auv_nacfb.core.frames import body_to_world
from auv_nacfb.core.vehicle import N_STATE, THETA, U, VehicleParams, rate_constants

#: Entries of :func:`auv_nacfb.core.vehicle.rate_constants`.
N_CONSTANTS = 23
#: The state components the rates depend on: theta, psi, u, v, w, q, r (rows 3..9).
N_ATTITUDE_VELOCITY = N_STATE - THETA


class BatchConstants(tuple):
    """The 23 coefficients of :func:`~auv_nacfb.core.vehicle.rate_constants`, per run.

    A tuple (each entry a float when all runs share it, else an (N,) array) that also
    carries the damping coefficients of eq (48) as (5, 1) or (5, N) columns for u, v, w, q,
    r (``linear``, ``quadratic``, ``cubic``) and the inertias m11, m22, m33, m55, m66
    (``inertia``), built once by :func:`stack_constants`.
    """

    linear: np.ndarray
    quadratic: np.ndarray
    cubic: np.ndarray
    inertia: np.ndarray


def _column(entries: Sequence[float | np.ndarray]) -> np.ndarray:
    """Return five per-run entries as a (5, 1) array (all floats) or a (5, N) array."""
    if all(isinstance(entry, float) for entry in entries):
        return np.array(entries, dtype=float).reshape(len(entries), 1)
    n = max(np.size(entry) for entry in entries)
    return np.ascontiguousarray(np.stack([np.broadcast_to(entry, (n,)) for entry in entries]))


def with_columns(constants: Sequence[float | np.ndarray]) -> BatchConstants:
    """Return ``constants`` (23 entries in rate_constants order) with the (5, .) columns."""
    if len(constants) != N_CONSTANTS:
        raise ValueError(f'constants must have {N_CONSTANTS} entries (vehicle.rate_constants), '
                         f'got {len(constants)}')
    batch = BatchConstants(constants)
    batch.linear = _column(constants[0:5])
    batch.quadratic = _column(constants[5:10])
    batch.cubic = _column(constants[10:15])
    batch.inertia = _column(constants[15:20])
    return batch


def stack_constants(vehicles: Sequence[VehicleParams]) -> BatchConstants:
    """Return the rate constants of N vehicles, entry by entry (:func:`uniform` each).

    Parameters
    ----------
    vehicles : sequence of VehicleParams
        The plant of each run (N >= 1).

    Returns
    -------
    BatchConstants
        23 entries in the order of :func:`~auv_nacfb.core.vehicle.rate_constants`, each a
        float (the same for every run) or an (N,) array; m33 - m11 and m11 - m22 are the
        scalar code's differences of each run.
    """
    if len(vehicles) == 0:
        raise ValueError('vehicles must hold at least one VehicleParams')
    per_run = [rate_constants(vehicle) for vehicle in vehicles]
    return with_columns(tuple(uniform([c[i] for c in per_run]) for i in range(N_CONSTANTS)))


def _damping(c: BatchConstants, k: np.ndarray) -> np.ndarray:
    """f_k of eq (48) for the (5, N) block ``k`` of u, v, w, q, r: d1 k + d2 |k| k + d3 k^3."""
    return c.linear * k + c.quadratic * np.abs(k) * k + c.cubic * k * k * k


def _rates_block(c: BatchConstants, s: np.ndarray, tau_u, tau_q, tau_r, d_u, d_v, d_w, d_q,
                 d_r) -> np.ndarray:
    """Return dx/dt as a (10, N) array from the (7, N) block ``s`` of theta..r."""
    (_, _, _, _, _, _, _, _, _, _, _, _, _, _, _,
     m11, m22, m33, _, _, restoring, m33_m11, m11_m22) = c
    theta, psi, u, v, w, q, r = s
    trig_t = np.cos(s[0:2])
    trig_s = np.sin(s[0:2])
    ct, cp = trig_t
    st, sp = trig_s
    out = np.empty((N_STATE, s.shape[1]))
    # eq (3): kinematics, (x, y, z) = Rz(psi) Ry(theta) (u, v, w)
    out[0], out[1], out[2] = body_to_world(ct, st, cp, sp, u, v, w)
    out[3] = q
    np.divide(r, ct, out=out[4])
    # eq (4): dynamics, f_k = d1 k + d2 |k| k + d3 k^3 of eq (48), for the five rows at once
    numerator = out[U:]
    numerator[0] = m22 * v * r - m33 * w * q + tau_u - d_u
    numerator[1] = -m11 * u * r - d_v
    numerator[2] = m11 * u * q - d_w
    numerator[3] = m33_m11 * u * w - restoring * st + tau_q - d_q
    numerator[4] = m11_m22 * u * v + tau_r - d_r
    np.divide(numerator, c.inertia, out=numerator)
    np.subtract(numerator, _damping(c, s[U - THETA:]), out=numerator)
    return out


def _batch_constants(constants: Sequence[float | np.ndarray]) -> BatchConstants:
    return constants if isinstance(constants, BatchConstants) else with_columns(constants)


def rates(c: Sequence[float | np.ndarray], theta: np.ndarray, psi: np.ndarray, u: np.ndarray,
          v: np.ndarray, w: np.ndarray, q: np.ndarray, r: np.ndarray, tau_u, tau_q, tau_r,
          d_u, d_v, d_w, d_q, d_r) -> tuple[np.ndarray, ...]:
    """Return dx/dt of eqs (3) and (4) for N runs: :func:`vehicle.rates` transcribed.

    Parameters
    ----------
    c : BatchConstants or sequence of 23 floats / (N,) arrays
        :func:`stack_constants` (a plain sequence is accepted and gets its columns here).
    theta, psi, u, v, w, q, r : (N,) arrays
        The state components the rates depend on (rad, m/s, rad/s).
    tau_u, tau_q, tau_r : (N,) arrays or floats
        Applied inputs, N and N m.
    d_u, d_v, d_w, d_q, d_r : (N,) arrays or floats
        Disturbances, N and N m.

    Returns
    -------
    tuple of 10 (N,) arrays
        dx/dt; the rows of one (10, N) array.
    """
    s = np.array([theta, psi, u, v, w, q, r], dtype=float)
    return tuple(_rates_block(_batch_constants(c), s, tau_u, tau_q, tau_r, d_u, d_v, d_w,
                              d_q, d_r))


def plant_step(x: np.ndarray, tau: Sequence[np.ndarray], d: Sequence[np.ndarray],
               constants: Sequence[float | np.ndarray], dt: float) -> np.ndarray:
    """One RK4 step of eqs (3)-(4) over ``dt`` s for N runs: :func:`vehicle.plant_step`.

    Parameters
    ----------
    x : (10, N) array
        States [x, y, z, theta, psi, u, v, w, q, r] of the runs, component-major.
    tau : 3 (N,) arrays
        Applied (saturated) [tau_u, tau_q, tau_r], N and N m, held over the step.
    d : 5 (N,) arrays
        Disturbances [d_u, d_v, d_w, d_q, d_r], N and N m, held over the step.
    constants : BatchConstants
        :func:`stack_constants` of the runs' vehicles.
    dt : float
        Step, s.

    Returns
    -------
    (10, N) array
        The new states (a new C-contiguous array; ``x`` is not modified). Stages as in the
        scalar code: k2 from x + dt/2 k1, k3 from x + dt/2 k2, k4 from x + dt k3, then
        x + dt/6 (k1 + 2 (k2 + k3) + k4).
    """
    c = _batch_constants(constants)
    half = 0.5 * dt
    sixth = dt / 6.0
    tu, tq, tr = tau
    du, dv, dw, dq, dr = d
    s = x[THETA:]
    a = _rates_block(c, s, tu, tq, tr, du, dv, dw, dq, dr)
    b = _rates_block(c, s + half * a[THETA:], tu, tq, tr, du, dv, dw, dq, dr)
    c3 = _rates_block(c, s + half * b[THETA:], tu, tq, tr, du, dv, dw, dq, dr)
    e = _rates_block(c, s + dt * c3[THETA:], tu, tq, tr, du, dv, dw, dq, dr)
    return x + sixth * (a + 2.0 * (b + c3) + e)
