"""Figures 6-13: one PNG each, for one run and for three overlaid runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from auv_nacfb import plots
from auv_nacfb.core.runlog import PATH_ERROR_LABELS, RunLog
from auv_nacfb.plots import FIGURE_NAMES, make_figures

TELEMETRY_LABELS = ('u_c', 'theta_c', 'psi_c', 'q_c', 'r_c', 'u_cf', 'theta_cf', 'psi_cf',
                    'q_cf', 'r_cf', 'u_cf_dot', 'q_cf_dot', 'r_cf_dot', 'est_u', 'est_q',
                    'est_r')
PNG_SIGNATURE = b'\x89PNG\r\n\x1a\n'


def helix_run(rate: float, rows: int = 500, seed: int = 0,
              labels: tuple[str, ...] = TELEMETRY_LABELS) -> RunLog:
    """Build a made-up run converging onto a helix at ``rate`` 1/s, NaN rows at the end."""
    rng = np.random.default_rng(seed)
    t = np.arange(rows) * 0.1
    decay = np.exp(-rate * t)
    log = RunLog.allocate(rows + 10, labels)
    log.t[:rows] = t
    psi = 0.1 * t + 0.3 * decay
    log.state[:rows] = np.column_stack((
        20.0 * np.sin(0.1 * t) + 3.0 * decay, 20.0 * (1.0 - np.cos(0.1 * t)), 0.2 * t,
        -0.1 + 0.1 * decay, psi, 1.5 + 0.1 * decay, 0.02 * decay, 0.01 * decay,
        0.01 * decay, 0.1 + 0.05 * decay))
    log.path_error[:rows] = rng.normal(scale=0.01, size=(rows, len(PATH_ERROR_LABELS)))
    log.path_error[:rows, :3] += 3.0 * decay[:, None]
    log.path_error[:rows, PATH_ERROR_LABELS.index('psi_f')] = np.angle(np.exp(1j * 0.1 * t))
    log.tau_cmd[:rows] = np.column_stack((60.0 * decay + 20.0, 30.0 * decay, 20.0 * decay))
    log.tau_applied[:rows] = np.clip(log.tau_cmd[:rows], -50.0, 50.0)
    log.disturbance[:rows] = rng.normal(size=(rows, 5))
    log.telemetry[:rows] = rng.normal(size=(rows, len(labels)))
    log.n = rows
    return log


def desired_helix() -> np.ndarray:
    """Return the desired helix, (200, 3) m."""
    t = np.linspace(0.0, 50.0, 200)
    return np.column_stack((20.0 * np.sin(0.1 * t), 20.0 * (1.0 - np.cos(0.1 * t)), 0.2 * t))


def assert_pngs(files: list[Path], out: Path) -> None:
    """Check the eight files are named and ordered as figures 6-13 and are real PNGs."""
    assert files == [out / name for name in FIGURE_NAMES]
    for file in files:
        data = file.read_bytes()
        assert data[:8] == PNG_SIGNATURE, file
        assert len(data) > 5000, file


def test_one_run_gives_eight_pngs(tmp_path: Path) -> None:
    """One run gives the eight figure files."""
    files = make_figures([('NACFB', helix_run(0.5))], desired_helix(), tmp_path / 'one')
    assert_pngs(files, tmp_path / 'one')


def test_three_overlaid_runs_with_limits(tmp_path: Path) -> None:
    """Three runs overlay (one without NN estimates), with limits."""
    # The backstepping run has no NN estimates: figure 12 skips it, the others still draw.
    runs = [('NACFB', helix_run(0.5, seed=1)), ('SMC', helix_run(0.2, seed=2)),
            ('backstepping', helix_run(0.1, seed=3, labels=TELEMETRY_LABELS[:13]))]
    files = make_figures(runs, desired_helix(), tmp_path / 'three',
                         vehicle_limits=(50.0, 25.0, 25.0))
    assert_pngs(files, tmp_path / 'three')
    single = make_figures(runs[:1], desired_helix(), tmp_path / 'single')
    # More runs, more ink: the overlay figures differ from the single-run ones.
    for overlay, alone in zip(files, single, strict=True):
        assert overlay.read_bytes() != alone.read_bytes(), overlay.name


def test_bad_arguments(tmp_path: Path) -> None:
    """No runs, a 2D path or a short limits tuple are rejected."""
    with pytest.raises(ValueError, match='at least one'):
        make_figures([], desired_helix(), tmp_path)
    with pytest.raises(ValueError, match=r'desired_path must have shape \(M, 3\)'):
        make_figures([('a', helix_run(0.5))], desired_helix()[:, :2], tmp_path)
    with pytest.raises(ValueError, match='vehicle_limits'):
        make_figures([('a', helix_run(0.5))], desired_helix(), tmp_path,
                     vehicle_limits=(1.0, 2.0))


def test_each_figure_has_its_function(tmp_path: Path) -> None:
    """figure_path_3d ... figure_control_inputs each return their open figure, titled."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    runs = [('NACFB', helix_run(0.5).trimmed()), ('SMC', helix_run(0.2, seed=2).trimmed())]
    path = desired_helix()
    figures = [plots.figure_path_3d(runs, path), plots.figure_xy(runs, path),
               plots.figure_xz(runs, path), plots.figure_path_errors(runs),
               plots.figure_velocities(runs), plots.figure_angles(runs),
               plots.figure_nn_estimates(runs),
               plots.figure_control_inputs(runs, vehicle_limits=(50.0, 25.0, 25.0))]
    try:
        for number, fig in enumerate(figures, start=6):
            assert isinstance(fig, matplotlib.figure.Figure)
            assert plt.fignum_exists(fig.number), f'figure {number} was closed'
            assert fig.axes[0].get_title().startswith(f'Fig. {number}:'), number
    finally:
        for fig in figures:
            plt.close(fig)
