"""Files under faults: a full disk, a read-only file system, an unwritable directory.

Each command runs as a child process (``python -m auv_nacfb.cli``), so a fault can be
injected without touching this process: a file size limit (``RLIMIT_FSIZE``; Python
ignores SIGXFSZ, so a write past it fails with EFBIG, as on a full disk, without root), a
tmpfs of a few kB (ENOSPC) or mounted read-only (EROFS) when running as root (skipped
otherwise), a path under a regular file (ENOTDIR). Every case must end with exit code 2,
one line ``auv-nacfb CMD: cannot write PATH: [Errno N] ...`` on stderr, no traceback, and no
output that looks complete (nor a temporary ``.partial`` one).
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
from pathlib import Path

import pytest

from auv_nacfb.config import resolve_config
from auv_nacfb.core.scenario import Scenario

REPO = Path(__file__).resolve().parents[1]
EFBIG = '[Errno 27] File too large'
ENOSPC = '[Errno 28] No space left on device'
EROFS = '[Errno 30] Read-only file system'
ENOTDIR = '[Errno 20] Not a directory'
#: A 5 s run: its bag (~0.6 MB) and odom.csv (~0.15 MB) exceed the limits below.
DURATION = '5.0'


@pytest.fixture(scope='module')
def run_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Return the bag of a complete 5 s run (written without faults)."""
    from auv_nacfb.experiment import simulate_to_directory
    scenario = Scenario.from_config(resolve_config(overrides=[f'sim.duration={DURATION}']))
    out = tmp_path_factory.mktemp('faults') / 'run'
    simulate_to_directory(scenario, out, figures=False)
    return out / 'bag'


def cli(args: list[str], file_size_limit: int | None = None) -> subprocess.CompletedProcess:
    """Run ``auv-nacfb ARGS`` in a child process, optionally under RLIMIT_FSIZE (bytes)."""
    def limit() -> None:   # in the child, before exec
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))

    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(REPO), *filter(None, [os.environ.get('PYTHONPATH')])]))
    return subprocess.run([sys.executable, '-m', 'auv_nacfb.cli', *args], capture_output=True,
                          text=True, timeout=120, env=env, cwd=REPO,
                          preexec_fn=limit if file_size_limit else None)


def assert_one_line(process: subprocess.CompletedProcess, command: str, path: str,
                    error: str) -> None:
    """Exit 2, no traceback, one stderr line naming the command, ``path`` (regex), the error."""
    assert process.returncode == 2, process.stderr
    assert 'Traceback' not in process.stderr, process.stderr
    lines = process.stderr.strip().splitlines()
    assert len(lines) == 1, process.stderr
    pattern = f'auv-nacfb {re.escape(command)}: cannot write {path}: {re.escape(error)}'
    assert re.fullmatch(pattern, lines[0]), (pattern, lines[0])


def assert_nothing_left(directory: Path, name: str) -> None:
    """Neither ``name`` nor a temporary ``.name.partial-*`` is in ``directory``."""
    if directory.is_dir():
        left = sorted(p.name for p in directory.iterdir()
                      if p.name == name or p.name.startswith(f'.{name}.partial-'))
        assert left == [], left


# --- auv-nacfb sim ---------------------------------------------------------------------------

def _sim(out: Path, limit: int | None = None) -> subprocess.CompletedProcess:
    return cli(['sim', '--out', str(out), '--duration', DURATION], limit)


def test_sim_past_a_file_size_limit_leaves_no_run(tmp_path: Path) -> None:
    """EFBIG while the bag is written: one line naming out/bag; no run directory is left."""
    out = tmp_path / 'run'
    process = _sim(out, limit=256 * 1024)
    assert_one_line(process, 'sim', re.escape(f'{out}/bag'), EFBIG)
    assert not out.exists()


def test_sim_on_a_full_disk_leaves_no_run(small_tmpfs) -> None:
    """ENOSPC on a 64 kB tmpfs: one line, and the file system is left empty."""
    mount = small_tmpfs('64k')
    out = mount / 'run'
    assert_one_line(_sim(out), 'sim', re.escape(f'{out}/bag'), ENOSPC)
    assert list(mount.iterdir()) == []


def test_sim_on_a_read_only_file_system(small_tmpfs) -> None:
    """EROFS: the run directory cannot even be created."""
    out = small_tmpfs('1m', readonly=True) / 'run'
    assert_one_line(_sim(out), 'sim', re.escape(str(out)), EROFS)


def test_sim_under_a_regular_file(tmp_path: Path) -> None:
    """ENOTDIR (a path under a file): one line naming it, without root."""
    (tmp_path / 'file').write_text('not a directory\n')
    out = tmp_path / 'file' / 'run'
    assert_one_line(_sim(out), 'sim', re.escape(str(out)), ENOTDIR)


def test_a_failed_overwrite_keeps_the_previous_run(tmp_path: Path, run_bag: Path) -> None:
    """--overwrite that fails (EFBIG) leaves the old run as it was, complete."""
    import shutil
    out = tmp_path / 'run'
    shutil.copytree(run_bag.parent, out)
    before = sorted((p.relative_to(out), p.stat().st_size) for p in out.rglob('*'))
    process = cli(['sim', '--out', str(out), '--duration', DURATION, '--overwrite'],
                  256 * 1024)
    assert_one_line(process, 'sim', re.escape(f'{out}/bag'), EFBIG)
    assert sorted((p.relative_to(out), p.stat().st_size) for p in out.rglob('*')) == before


# --- the bag tools -------------------------------------------------------------------------

def test_export_past_a_file_size_limit_leaves_no_csv(tmp_path: Path, run_bag: Path) -> None:
    """EFBIG on a CSV: one line naming it (its final name); no export directory is left."""
    out = tmp_path / 'csv'
    process = cli(['export', str(run_bag), '--out', str(out)], 64 * 1024)
    assert_one_line(process, 'export', re.escape(f'{out}/') + r'\w+\.csv', EFBIG)
    assert_nothing_left(tmp_path, 'csv')


def test_export_on_a_full_disk_leaves_nothing(small_tmpfs, run_bag: Path) -> None:
    """ENOSPC: nothing is left on the file system, not even the new parent directory."""
    mount = small_tmpfs('64k')
    out = mount / 'new' / 'csv'
    process = cli(['export', str(run_bag), '--out', str(out)])
    assert_one_line(process, 'export', re.escape(f'{out}/') + r'\w+\.csv', ENOSPC)
    assert list(mount.iterdir()) == []


def test_plot_on_a_full_disk_leaves_no_figures(small_tmpfs, run_bag: Path) -> None:
    """ENOSPC on the figures: one line; no figures directory with some of the eight."""
    mount = small_tmpfs('64k')
    out = mount / 'figures'
    process = cli(['plot', str(run_bag), '--out', str(out)])
    assert_one_line(process, 'plot', re.escape(str(out)) + r'(/fig\w+\.png)?', ENOSPC)
    assert list(mount.iterdir()) == []


def test_plot_on_a_read_only_file_system(small_tmpfs, run_bag: Path) -> None:
    """EROFS: one line naming the figures directory."""
    out = small_tmpfs('1m', readonly=True) / 'figures'
    process = cli(['plot', str(run_bag), '--out', str(out)])
    assert_one_line(process, 'plot', re.escape(str(out)), EROFS)


def test_compare_past_a_file_size_limit_leaves_nothing(tmp_path: Path, run_bag: Path) -> None:
    """EFBIG on a figure: one line; no comparison directory is left."""
    out = tmp_path / 'compare'
    process = cli(['compare', str(run_bag), str(run_bag), '--out', str(out)], 16 * 1024)
    assert_one_line(process, 'compare', re.escape(str(out)) + r'(/\S+)?', EFBIG)
    assert_nothing_left(tmp_path, 'compare')


def test_recover_past_a_file_size_limit_leaves_no_bag(tmp_path: Path, run_bag: Path) -> None:
    """EFBIG on the new bag: one line naming it; no half-written bag is left."""
    out = tmp_path / 'recovered'
    process = cli(['bag', 'recover', str(run_bag), '--out', str(out)], 128 * 1024)
    assert_one_line(process, 'bag recover', re.escape(str(out)), EFBIG)
    assert_nothing_left(tmp_path, 'recovered')


def test_recover_on_a_full_disk_leaves_no_bag(small_tmpfs, run_bag: Path) -> None:
    """ENOSPC on the new bag: one line; the file system is left empty."""
    mount = small_tmpfs('64k')
    out = mount / 'recovered'
    process = cli(['bag', 'recover', str(run_bag), '--out', str(out)])
    assert_one_line(process, 'bag recover', re.escape(str(out)), ENOSPC)
    assert list(mount.iterdir()) == []
