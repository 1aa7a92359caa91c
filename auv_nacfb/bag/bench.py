"""Bag size and memory figures of ``auv-nacfb sim`` for the benchmark (no ROS).

:func:`bag_figures` runs ``auv-nacfb sim --duration D --out DIR --no-figures`` in a child
process for each duration, and reports the bag's bytes per simulated second (constant
within 10 % from 200 s to 2000 s: the bag grows linearly with the run) and the child's
peak resident memory (``os.wait4``'s ``ru_maxrss``, that child's alone; <= 300 MB for a
2000 s run). docs/performance.md, "Bags and memory", gives the figures measured.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

#: The command the child runs, ``auv-nacfb`` without an installed entry point.
_CLI = 'import sys; from auv_nacfb.cli import main; sys.exit(main())'


def _directory_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob('*') if p.is_file())


def measure_sim(duration: float, out: Path, figures: bool = False) -> dict:
    """Run one ``auv-nacfb sim`` of ``duration`` s into ``out`` in a child process.

    Returns
    -------
    dict
        ``bag_bytes`` (the bag directory), ``bag_bytes_per_sim_s``, ``peak_rss_bytes`` (the
        child's ``ru_maxrss``), ``wall_s``.

    Raises
    ------
    RuntimeError
        If the child exits with a non-zero status (its stderr is in the message).
    """
    root = str(Path(__file__).resolve().parents[2])    # the directory holding auv_nacfb/
    env = dict(os.environ)
    env['PYTHONPATH'] = os.pathsep.join(p for p in (root, env.get('PYTHONPATH')) if p)
    argv = [sys.executable, '-c', _CLI, 'sim', '--duration', repr(float(duration)),
            '--out', str(out), *([] if figures else ['--no-figures'])]
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as stderr:
        child = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=stderr)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        if child.returncode != 0:
            stderr.seek(0)
            raise RuntimeError(f'auv-nacfb sim --duration {duration:g} exited with '
                               f'{child.returncode}: {stderr.read().decode(errors="replace")}')
    size = _directory_bytes(out / 'bag')
    return {'bag_bytes': size, 'bag_bytes_per_sim_s': size / float(duration),
            'peak_rss_bytes': int(usage.ru_maxrss) * 1024, 'wall_s': wall}


def bag_figures(durations: Sequence[float] = (200, 2000), figures: bool = False) -> dict:
    """Measure the bag bytes per simulated second and the peak memory of ``auv-nacfb sim``.

    One child process per duration (the default scenario, its ``sim.duration`` set), into
    a temporary directory removed afterwards.

    Parameters
    ----------
    durations : sequence of float
        Simulated durations, s.
    figures : bool
        Also draw the figures (``sim`` without ``--no-figures``).

    Returns
    -------
    dict
        JSON-serialisable; durations as keys are strings (``'200'``, ``'2000'``):

        * ``durations_s``: the durations, as given;
        * ``figures``: whether the figures were drawn;
        * ``bag_bytes``: duration -> bytes of the bag directory;
        * ``bag_bytes_per_sim_s``: duration -> bag bytes per simulated second;
        * ``bytes_per_sim_s_spread``: max / min of ``bag_bytes_per_sim_s`` - 1 (0.1 is
          10 %; the bags grow linearly when it is small);
        * ``peak_rss_bytes``: duration -> the child's peak resident set size, bytes;
        * ``peak_rss_longest_bytes``: that of the longest duration (the 2000 s run);
        * ``wall_s``: duration -> wall time of the child, s (informative only).
    """
    runs = {}
    with tempfile.TemporaryDirectory(prefix='auv_nacfb_bag_bench_') as tmp:
        for k, duration in enumerate(durations):
            runs[f'{duration:g}'] = measure_sim(duration, Path(tmp) / f'run{k}', figures)
    rates = [run['bag_bytes_per_sim_s'] for run in runs.values()]
    longest = f'{max(durations):g}'
    return {
        'durations_s': list(durations),
        'figures': figures,
        'bag_bytes': {key: run['bag_bytes'] for key, run in runs.items()},
        'bag_bytes_per_sim_s': {key: run['bag_bytes_per_sim_s'] for key, run in runs.items()},
        'bytes_per_sim_s_spread': max(rates) / min(rates) - 1.0,
        'peak_rss_bytes': {key: run['peak_rss_bytes'] for key, run in runs.items()},
        'peak_rss_longest_bytes': runs[longest]['peak_rss_bytes'],
        'wall_s': {key: run['wall_s'] for key, run in runs.items()},
    }


if __name__ == '__main__':
    import json
    print(json.dumps(bag_figures(), indent=2))
