"""The in-process closed loop: plant, disturbance, guidance and controller, no ROS.

The ROS graph (auv_nacfb/ros) runs exactly these steps, one per node, over topics; with the
same configuration and seed both give the same trajectory.

Step k (t_k = k dt):
  1. guidance: path errors of x_k with respect to P = p(varpi_k)        (eqs 5-11)
  2. controller: tau_k from (x_k, errors_k); its state advances to k+1  (eqs 14-41)
  3. plant: saturate tau_k; RK4 over [t_k, t_k+1) with tau_k, d_k held   (eqs 3-4, 48)
  4. disturbance d_k+1 (eq 47) and virtual target varpi_k+1
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from auv_nacfb.core.disturbance import GaussMarkov
from auv_nacfb.core.guidance import advance_parameter, path_errors
from auv_nacfb.core.integrate import rk4_step
from auv_nacfb.core.runlog import RunLog
from auv_nacfb.core.scenario import Scenario
from auv_nacfb.core.vehicle import derivatives


@dataclass(frozen=True)
class RunResult:
    """A finished run: its log and how it ended (``status`` 'ok' or the reason it stopped)."""

    log: RunLog
    status: str


def stop_reason(x: list[float], t: float, max_abs_pitch: float) -> str | None:
    """Why a run must stop at state ``x`` (time t, s), or None while it may go on.

    The plant guards the 1/cos(theta) singularity of eq (3) and non-finite states; the
    in-process loop and the plant_sim node stop with this message.
    """
    if not all(map(math.isfinite, x)):
        return f'state became non-finite at t = {t:.3f} s'
    if abs(x[3]) >= max_abs_pitch:
        return (f'pitch {x[3]:.3f} rad reached sim.max_abs_pitch = {max_abs_pitch:.3f} rad at '
                f't = {t:.3f} s (psi_dot = r/cos(theta) is singular at 90 deg); run stopped')
    return None


def run(scenario: Scenario, controller_name: str | None = None) -> RunResult:
    """Simulate the scenario in-process and return the preallocated, filled log."""
    sim = scenario.sim
    controller = scenario.make_controller(controller_name)
    n = sim.n_steps
    dt = sim.dt
    log = RunLog.allocate(n, controller.telemetry_labels)
    disturbance = GaussMarkov(scenario.disturbance, dt)
    d_seq = disturbance.sequence(np.random.default_rng(sim.seed), n)
    vehicle = scenario.vehicle
    tau_max = np.asarray(vehicle.tau_max)
    path = scenario.path
    u_r = scenario.guidance.reference_speed
    varpi = scenario.initial_path_parameter()
    x = np.array(sim.initial_state, dtype=float)
    xl = x.tolist()
    err = path_errors(path, varpi, xl, u_r)
    z = controller.initial_state(xl, err)
    status = 'ok'
    t_arr, state, perr, tau_cmd, tau_app, tel = (log.t, log.state, log.path_error,
                                                  log.tau_cmd, log.tau_applied, log.telemetry)
    for k in range(n):
        t = k * dt
        err = path_errors(path, varpi, xl, u_r)
        z, tau, telemetry = controller.step(z, xl, err)
        applied = np.minimum(np.maximum(tau, -tau_max), tau_max)
        t_arr[k] = t
        state[k] = x
        perr[k] = err
        tau_cmd[k] = tau
        tau_app[k] = applied
        tel[k] = telemetry
        log.n = k + 1
        if k == n - 1:
            break
        x = rk4_step(derivatives, t, x, dt, applied, d_seq[k], vehicle)
        xl = x.tolist()
        varpi = advance_parameter(path, varpi, u_r, dt)
        reason = stop_reason(xl, t + dt, sim.max_abs_pitch)
        if reason is not None:
            status = reason
            break
    log.disturbance[:log.n] = d_seq[:log.n]
    return RunResult(log.trimmed() if log.n < n else log, status)
