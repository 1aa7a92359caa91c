"""auv_nacfb.bench_loop: the figures' structure and sanity (no timing thresholds: noisy)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from auv_nacfb.bench_loop import STAGES, instrumented_run, measure_loop
from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.scenario import Scenario

FIELDS = ('t', 'state', 'path_error', 'tau_cmd', 'tau_applied', 'disturbance', 'telemetry')


@pytest.fixture(scope='module')
def scenario() -> Scenario:
    """Return 6 s of the paper scenario (600 steps: a log block boundary inside)."""
    return Scenario.from_config(resolve_config(overrides=['sim.duration=6.0']))


@pytest.fixture(scope='module')
def figures(scenario) -> dict:
    """Return measure_loop of two controllers, with a fresh interpreter's first run."""
    return measure_loop(scenario, ('nacfb', 'smc'), repeat=1)


def test_figures_have_the_documented_keys_and_units(figures, scenario):
    """Per controller: seconds, us per step, the five stages, the first run."""
    assert set(figures) == {'nacfb', 'smc'}
    for values in figures.values():
        assert set(values) == {'cpu_s', 'wall_s', 'thread_cpu_s', 'us_per_step', 'stages_us',
                               'timer_us', 'instrumented_us', 'first_run_s', 'import_s',
                               'steps'}
        assert 0.0 < values['thread_cpu_s'] <= values['cpu_s'] + 0.01
        assert tuple(values['stages_us']) == STAGES
        assert values['steps'] == scenario.sim.n_steps == 601
        assert values['cpu_s'] > 0.0 and values['wall_s'] > 0.0
        assert values['us_per_step'] == pytest.approx(1e6 * values['cpu_s'] / 601)
        assert 0.0 < values['timer_us'] < 10.0
        assert 0.0 < values['import_s'] < values['first_run_s']
        assert all(math.isfinite(v) for v in values['stages_us'].values())


def test_stages_add_up_to_roughly_the_loop(figures):
    """The split accounts for the loop: its sum is the instrumented step, near the run's."""
    for values in figures.values():
        stages = values['stages_us']
        assert sum(stages.values()) == pytest.approx(values['instrumented_us'])
        assert min(stages[name] for name in STAGES[:-1]) > 0.0
        # the plain run costs about what the instrumented one does without its clock
        # reads: loose bounds (the machine is shared; other costs of run() are outside)
        assert 0.2 < values['instrumented_us'] / (1e6 * values['wall_s'] / values['steps']) \
            < 5.0
        # the controller is a real share of a step (not a mislabelled interval)
        assert stages['controller'] > 0.1 * values['instrumented_us']


@pytest.mark.parametrize('name', ['nacfb', 'backstepping'])
def test_the_instrumented_loop_is_closed_loop_run(scenario, name):
    """The timed copy of the loop computes the same log as run(), bit for bit."""
    timed, seconds, counts = instrumented_run(scenario, name)
    plain = run(scenario, name)
    assert timed.status == plain.status
    for field in FIELDS:
        assert np.asarray(getattr(timed.log, field)).tobytes() == \
            np.asarray(getattr(plain.log, field)).tobytes(), field
    assert counts['controller'] == plain.log.n and counts['plant'] == plain.log.n - 1
    assert seconds['loop'] >= sum(seconds[name] for name in STAGES[:-1])


def test_without_first_run_no_interpreter_is_started(scenario):
    """first_run=False leaves the first-run figures None (a quick measurement)."""
    values = measure_loop(scenario, ('backstepping',), repeat=1, first_run=False)
    assert values['backstepping']['first_run_s'] is None
    assert values['backstepping']['import_s'] is None
