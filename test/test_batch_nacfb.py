"""The batched command filter and NACFB against the scalar reference (issue 12).

The command filter alone: bit for bit (``==``) against ``CommandFilter.step`` of each run,
the rate-limited mode and the magnitude clips included (its step has no transcendental
function). NACFB: the open-loop replay of docs (batch_interface): ``closed_loop.run`` of
several scenarios, their logged states and path errors fed to the batched controller, whose
tau and telemetry must equal the logged ones at every step within 1e-9 (scaled by
max(1, |value|)): numpy's SIMD exp/sin/cos/tanh/arctan differ from libm's by about 1 ulp.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_nacfb.core.batch.command_filter import BatchCommandFilter
from auv_nacfb.core.command_filter import INF, CommandFilter, FilterSpec

DT = 0.05


def _filters(rng: np.random.Generator, n_runs: int, rate_limited: bool) -> list:
    """n_runs 3-channel filters with per-run bandwidths, damping, limits (and rate limits)."""
    out = []
    for i in range(n_runs):
        rate = (rng.uniform(0.2, 2.0, 3) if rate_limited else np.full(3, INF))
        if rate_limited and i % 3 == 0:
            rate[1] = INF   # a mix of limited and unlimited channels in one batch
        out.append(CommandFilter(FilterSpec(
            omega_n=rng.uniform(5.0, 25.0, 3), zeta=rng.uniform(0.6, 1.0, 3),
            lower=np.array((0.0, -0.5, -INF)) - rng.uniform(0.0, 0.2, 3),
            upper=np.array((2.0, 0.5, INF)) + rng.uniform(0.0, 0.2, 3),
            rate_limit=rate), DT))
    return out


@pytest.mark.parametrize('rate_limited', [False, True])
def test_the_batched_filter_is_the_scalar_filter_bit_for_bit(rate_limited):
    """Per-run filters, steps with clipped and rate-limited commands: == the scalar step."""
    rng = np.random.default_rng(12)
    n_runs, n_steps = 7, 400
    filters = _filters(rng, n_runs, rate_limited)
    batch = BatchCommandFilter(filters)
    start = rng.normal(0.0, 2.0, (3, n_runs))
    scalar = [f.initial_state(start[:, i]) for i, f in enumerate(filters)]
    state = batch.initial_state(list(start))
    limited_steps = clipped_steps = 0
    for k in range(n_steps):
        # steps and ramps large enough to hit the magnitude and rate limits
        command = rng.normal(0.0, 3.0, (3, n_runs)) if k % 50 < 25 else np.full(
            (3, n_runs), math.sin(0.05 * k))
        command[:, k % n_runs] = -0.0 if k % 7 == 0 else command[:, k % n_runs]
        value, rate = state
        for i, f in enumerate(filters):
            assert [value[:, i].tolist(), rate[:, i].tolist()] == [
                list(col) for col in zip(*scalar[i], strict=True)]
            out_s = f.outputs(scalar[i], command[:, i].tolist())
            out_b = batch.outputs(state, command)
            assert [o[:, i].tolist() for o in out_b] == list(out_s)
            desired = np.abs(f._rate_gain * (np.clip(command[:, i], f.spec.lower,
                                                     f.spec.upper) - value[:, i]))
            limited_steps += int(np.any(desired > f.spec.rate_limit))
            clipped_steps += int(np.any((command[:, i] < f.spec.lower)
                                        | (command[:, i] > f.spec.upper)))
            scalar[i] = f.step(scalar[i], command[:, i].tolist())
        state = batch.step(state, list(command))
    assert clipped_steps > 100
    assert (limited_steps > 100) == rate_limited
    for i in range(n_runs):
        assert [state[0][:, i].tolist(), state[1][:, i].tolist()] == [
            list(col) for col in zip(*scalar[i], strict=True)]
