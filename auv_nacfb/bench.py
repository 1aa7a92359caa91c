"""Benchmarks: ``make bench`` (``python -m auv_nacfb.bench``) prints wall-time figures.

Timing belongs here, not in unit tests (machines are noisy). Each figure is the best of
``--repeat`` runs of the paper's 200 s scenario, in-process.
"""

from __future__ import annotations

import argparse
import platform
import time
from collections.abc import Sequence

from auv_nacfb.config import resolve_config
from auv_nacfb.core.closed_loop import run
from auv_nacfb.core.controllers import CONTROLLER_TYPES
from auv_nacfb.core.scenario import Scenario

#: Issue target: 200 s of the paper's scenario in <= 2 s wall, in-process.
TARGET_S = 2.0


def _time(func, repeat: int) -> float:
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        func()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv: Sequence[str] | None = None) -> int:
    """Print the in-process loop's wall time per controller (and the bag write/read)."""
    parser = argparse.ArgumentParser(prog='python -m auv_nacfb.bench')
    parser.add_argument('--repeat', type=int, default=3, help='runs per figure (best kept)')
    parser.add_argument('--controllers', nargs='+', default=list(CONTROLLER_TYPES),
                        choices=CONTROLLER_TYPES)
    args = parser.parse_args(argv)
    scenario = Scenario.from_config(resolve_config())
    print(f'python {platform.python_version()} on {platform.machine()}, '
          f'{scenario.sim.duration:g} s scenario at dt = {scenario.sim.dt:g} s '
          f'({scenario.sim.n_steps} steps), best of {args.repeat}')
    for name in args.controllers:
        try:
            wall = _time(lambda name=name: run(scenario, name), args.repeat)
        except ImportError as exc:  # a controller not built yet
            print(f'  {name:13s} unavailable ({exc})')
            continue
        verdict = 'ok' if wall <= TARGET_S else f'SLOWER than the {TARGET_S:g} s target'
        print(f'  {name:13s} {wall:6.3f} s wall  {scenario.sim.duration / wall:7.1f}x real time'
              f'  {1e6 * wall / scenario.sim.n_steps:6.1f} us/step  {verdict}')
    result = run(scenario, 'nacfb')
    import tempfile
    from pathlib import Path

    from auv_nacfb.bag.reader import read_run_bag
    from auv_nacfb.bag.writer import write_run_bag
    with tempfile.TemporaryDirectory() as tmp:
        counter = iter(range(10 ** 6))

        def write() -> None:
            write_run_bag(Path(tmp) / f'bag{next(counter)}', result.log,
                          scenario.desired_path_points(), {'bench': True})
        print(f'  bag write     {_time(write, args.repeat):6.3f} s for {result.log.n} rows')
        read = _time(lambda: read_run_bag(Path(tmp) / 'bag0'), args.repeat)
        print(f'  bag read      {read:6.3f} s')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
