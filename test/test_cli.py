"""Tests of the ``auv-nacfb`` command (auv_nacfb.cli.main), called in-process."""

import contextlib
import io
import json
import re

import pytest

from auv_nacfb.cli import EXIT_OK, EXIT_RUN_STOPPED, main
from auv_nacfb.config import config_sha256, resolve_config

FIGURES = ('fig06_path_3d.png', 'fig07_xy.png', 'fig08_xz.png', 'fig09_path_errors.png',
           'fig10_velocities.png', 'fig11_angles.png', 'fig12_nn_estimates.png',
           'fig13_control_inputs.png')
ERROR_KEYS = {'s', 'e', 'h', 'theta_e', 'psi_e'}
TAU_KEYS = {'tau_u', 'tau_q', 'tau_r'}
PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def first_run(tmp_path_factory):
    """``auv-nacfb sim --out DIR --duration 5`` with figures: (exit code, DIR, stdout, stderr)."""
    out = tmp_path_factory.mktemp('cli') / 'run'
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = main(['sim', '--out', str(out), '--duration', '5'])
    return code, out, stdout.getvalue(), stderr.getvalue()


def test_sim_writes_metrics_figures_and_bag(first_run):
    """Exit 0; DIR holds metrics.json, the 8 figures, the bag and the resolved config."""
    code, out, stdout, stderr = first_run
    assert code == EXIT_OK, stderr
    assert stderr == ''
    assert sorted(p.name for p in (out / 'figures').iterdir()) == sorted(FIGURES)
    for name in FIGURES:
        assert (out / 'figures' / name).read_bytes()[:8] == PNG_MAGIC
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert len(list((out / 'bag').glob('*.mcap'))) == 1
    assert (out / 'config.yaml').is_file()
    assert str(out) in stdout


def test_metrics_json_has_the_documented_keys(first_run):
    """metrics.json: run identity and the kpi object with its named, per-signal entries."""
    _, out, _, _ = first_run
    metrics = json.loads((out / 'metrics.json').read_text())
    assert {'controller', 'seed', 'duration_s', 'dt_s', 'config_sha256', 'kpi'} <= set(metrics)
    assert metrics['controller'] == 'nacfb'
    assert metrics['seed'] == 0
    assert metrics['duration_s'] == pytest.approx(5.0)
    assert metrics['dt_s'] == pytest.approx(0.01)
    assert re.fullmatch(r'[0-9a-f]{64}', metrics['config_sha256'])
    resolved = resolve_config(overrides=['sim.duration=5.0'])
    assert metrics['config_sha256'] == config_sha256(resolved)
    kpi = metrics['kpi']
    assert {'convergence_time_s', 'convergence_radius_m', 'steady_window_s', 'rms', 'max_abs',
            'control_energy', 'saturated_fraction'} <= set(kpi)
    assert kpi['convergence_radius_m'] == 1.0
    assert len(kpi['steady_window_s']) == 2
    for group in ('rms', 'max_abs'):
        assert set(kpi[group]) == ERROR_KEYS
        assert all(value >= 0.0 for value in kpi[group].values())
    for group in ('control_energy', 'saturated_fraction'):
        assert set(kpi[group]) == TAU_KEYS
    assert all(0.0 <= value <= 1.0 for value in kpi['saturated_fraction'].values())
    # 5 s from 32 m behind P: not converged yet
    assert kpi['convergence_time_s'] is None
    assert kpi['max_abs']['s'] >= kpi['rms']['s'] > 1.0


def test_no_figures_skips_the_figures(tmp_path, capsys):
    """--no-figures: metrics and bag, no figures directory."""
    out = tmp_path / 'run'
    assert main(['sim', '--out', str(out), '--duration', '2', '--no-figures']) == EXIT_OK
    assert (out / 'metrics.json').is_file()
    assert (out / 'bag' / 'metadata.yaml').is_file()
    assert not (out / 'figures').exists()
    assert 'figures:' not in capsys.readouterr().out


def test_rerun_without_overwrite_refuses_and_keeps_the_first_run(tmp_path, capsys):
    """A second run into the same DIR exits non-zero and changes nothing; --overwrite replaces."""
    out = tmp_path / 'run'
    assert main(['sim', '--out', str(out), '--duration', '2', '--no-figures']) == EXIT_OK
    files = sorted(p for p in out.rglob('*') if p.is_file())
    before = {p: p.read_bytes() for p in files}
    capsys.readouterr()
    code = main(['sim', '--out', str(out), '--duration', '3', '--no-figures', '--seed', '4'])
    assert code != EXIT_OK
    err = capsys.readouterr().err
    assert 'already holds a run' in err and '--overwrite' in err
    assert sorted(p for p in out.rglob('*') if p.is_file()) == files
    assert all(p.read_bytes() == content for p, content in before.items())
    code = main(['sim', '--out', str(out), '--duration', '3', '--no-figures', '--seed', '4',
                 '--overwrite'])
    assert code == EXIT_OK
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['seed'] == 4 and metrics['duration_s'] == pytest.approx(3.0)


def test_a_stopped_run_exits_with_its_own_code(tmp_path, capsys):
    """The pitch guard stops the run: exit 3, the reason on stderr, the run still written."""
    out = tmp_path / 'run'
    code = main(['sim', '--out', str(out), '--duration', '30', '--no-figures',
                 '--set', 'path.type=line',
                 '--set', 'path.line={start: [0.0, 0.0, 0.0], direction: [1.0, 0.0, 0.6]}',
                 '--set', 'guidance.initial_parameter=0.0',
                 '--set', 'sim.initial_state=[0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]',
                 '--set', 'sim.max_abs_pitch=0.05'])
    assert code == EXIT_RUN_STOPPED
    assert 'max_abs_pitch' in capsys.readouterr().err
    assert (out / 'metrics.json').is_file()


BAD_SETS = {
    'unknown controller': (['--set', 'controller.type=foo'],
                           r"controller\.type = 'foo': must be one of nacfb, smc, backstepping"),
    'unknown path': (['--set', 'path.type=bogus'],
                     r"path\.type = 'bogus': must be one of spiral, helix, line, waypoints"),
    'negative gain': (['--set', 'controller.nacfb.chi_vel=[-1.0, 8.0, 8.0]'],
                      r'controller\.nacfb\.chi_vel\[0\] = -1\.0: must be > 0'),
    'zeta above 1': (['--set', 'controller.nacfb.filter.zeta=1.5'],
                     r'controller\.nacfb\.filter\.zeta = 1\.5: must be in \(0, 1\]'),
    'zeta zero': (['--set', 'controller.nacfb.filter.zeta=0.0'],
                  r'controller\.nacfb\.filter\.zeta = 0\.0: must be in \(0, 1\]'),
    'dt zero': (['--set', 'sim.dt=0.0'], r'sim\.dt = 0\.0: must be in \(0, 1\]'),
    'dt negative': (['--set', 'sim.dt=-0.01'], r'sim\.dt = -0\.01: must be in \(0, 1\]'),
    # an override replaces a whole group: this one drops filter.zeta
    'missing key': (['--set', 'controller.nacfb.filter={omega_n: 20.0, u_limits: [0.0, 2.0], '
                     'theta_limit: 0.5, qr_limits: [0.5, 0.5]}'],
                    r'controller\.nacfb\.filter\.zeta = None: required parameter is missing'),
}


def assert_one_line_error(capsys, pattern: str) -> str:
    """Stderr is exactly one line, a configuration error matching ``pattern``."""
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert re.search(pattern, lines[0]), lines[0]
    return lines[0]


@pytest.mark.parametrize('name', list(BAD_SETS))
def test_bad_override_exits_with_one_line_and_creates_nothing(tmp_path, capsys, name):
    """Each bad value: non-zero exit, one stderr line (parameter, value, range), no --out."""
    extra, pattern = BAD_SETS[name]
    out = tmp_path / 'run'
    code = main(['sim', '--out', str(out), '--duration', '5', *extra])
    assert code != EXIT_OK
    line = assert_one_line_error(capsys, pattern)
    assert line.startswith('auv-nacfb: configuration error: ')
    assert not out.exists()


def write_params(path, body: str):
    """Write a ROS 2 parameter file with ``body`` under /**: ros__parameters."""
    path.write_text('/**:\n  ros__parameters:\n' + body)
    return path


@pytest.mark.parametrize('name, body, pattern', [
    # null is a value, not a deletion: the validator names it as not a number
    ('null value', '    guidance: {reference_speed: null}\n',
     r'guidance\.reference_speed = None: must be a finite number'),
    ('yaml syntax', '    sim: {dt: [0.01\n    guidance: {}\n',
     r"config = '.*bad\.yaml': YAML syntax error at line \d+, column \d+"),
    ('not parameters', '    - 1\n    - 2\n', r"config = '.*bad\.yaml'"),
])
def test_bad_config_file_exits_with_one_line_and_creates_nothing(tmp_path, capsys, name, body,
                                                                 pattern):
    """A --config file with a null value, a YAML syntax error or no parameters is refused."""
    config = write_params(tmp_path / 'bad.yaml', body)
    out = tmp_path / 'run'
    assert main(['sim', '--out', str(out), '--config', str(config)]) != EXIT_OK
    assert_one_line_error(capsys, pattern)
    assert not out.exists()


def test_missing_config_file_exits_with_one_line_and_creates_nothing(tmp_path, capsys):
    """--config naming a file that does not exist."""
    out = tmp_path / 'run'
    missing = tmp_path / 'nope.yaml'
    assert main(['sim', '--out', str(out), '--config', str(missing)]) != EXIT_OK
    assert_one_line_error(capsys, r"config = '.*nope\.yaml': file not found")
    assert not out.exists()


def test_config_file_values_are_applied(tmp_path, capsys):
    """A valid --config file is merged over the defaults (here: the seed and the duration)."""
    config = write_params(tmp_path / 'good.yaml', '    sim: {seed: 7, duration: 1.0}\n')
    out = tmp_path / 'run'
    assert main(['sim', '--out', str(out), '--config', str(config), '--no-figures']) == EXIT_OK
    metrics = json.loads((out / 'metrics.json').read_text())
    assert metrics['seed'] == 7 and metrics['duration_s'] == pytest.approx(1.0)


@pytest.mark.parametrize(('override', 'suggestion'), [
    ('controller.nacfb.sigmaa=1.0', 'controller.nacfb.sigma'),
    ('path.helix.raduis=3.0', 'path.helix.radius'),
    ('sim.durration=5.0', 'sim.duration'),
])
def test_a_misspelt_parameter_is_refused_with_the_closest_name(tmp_path, capsys, override,
                                                               suggestion):
    """A typo is not silently ignored: exit 2, one line naming it and the closest name."""
    out = tmp_path / 'run'
    assert main(['sim', '--out', str(out), '--set', override]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert f"unknown parameter; did you mean '{suggestion}'?" in err[0]
    assert override.split('=')[0] in err[0]
    assert not out.exists()
