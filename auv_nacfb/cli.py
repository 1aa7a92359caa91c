"""The ``auv-nacfb`` command: simulate, and (later) inspect, plot and compare bags."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from auv_nacfb import __version__
from auv_nacfb.bag.files import OutputError, describe_os_error
from auv_nacfb.core.controllers import CONTROLLER_TYPES
from auv_nacfb.core.errors import ConfigError

EXIT_OK = 0
EXIT_USAGE = 2        # argparse's own code for bad arguments
EXIT_RUN_STOPPED = 3  # the simulation stopped early (e.g. pitch singularity guard)
DEMO_OUT = Path('runs/demo')
TWO_VEHICLES_OUT = Path('runs/two_vehicles')


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument('--controller', choices=CONTROLLER_TYPES,
                   help='controller to run (default: controller.type of the config)')
    p.add_argument('--config', action='append', default=[], metavar='FILE',
                   help='ROS 2 parameter file applied over the defaults (repeatable, in order)')
    p.add_argument('--set', action='append', default=[], metavar='KEY=VALUE',
                   help="override one parameter, e.g. --set controller.nacfb.sigma='[0.3, 0.2,"
                        " 0.2]' (repeatable, applied last)")
    p.add_argument('--seed', type=int, help='disturbance seed (sim.seed)')
    p.add_argument('--duration', type=float, help='simulated time in s (sim.duration)')
    p.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    p.add_argument('--overwrite', action='store_true',
                   help='replace a run already in --out (its bag, metrics, figures, config)')


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='auv-nacfb', description='3D path following of an underactuated AUV with '
        'neuro-adaptive command filtered backstepping (NACFB).')
    parser.add_argument('--version', action='version', version=f'auv_nacfb {__version__}')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    sim = sub.add_parser('sim', help='run the closed loop in-process into a run directory')
    _add_run_options(sim)
    sim.add_argument('--out', required=True, type=Path, help='run directory to write')
    demo = sub.add_parser('demo', help="the paper's spiral scenario through the ROS 2 node "
                          'graph into runs/demo')
    demo.add_argument('--out', type=Path, default=None,
                      help=f'run directory (default {DEMO_OUT}, where a previous demo is '
                      'replaced; elsewhere an existing run needs --overwrite)')
    demo.add_argument('--overwrite', action='store_true',
                      help='replace a run already in --out')
    demo.add_argument('--controller', choices=CONTROLLER_TYPES, default='nacfb')
    demo.add_argument('--no-figures', action='store_true', help='skip the PNG figures')
    demo.add_argument('--in-process', action='store_true',
                      help='run the closed loop in-process instead of the node graph')
    demo.add_argument('--two-vehicles', action='store_true',
                      help='two vehicles (NACFB and SMC, config/two_vehicles.yaml) in one graph '
                      f'and one bag, figures and KPIs per vehicle (default --out '
                      f'{TWO_VEHICLES_OUT})')
    demo.add_argument('--duration', type=float,
                      help='simulated time in s (default: sim.duration, 200)')
    demo.add_argument('--arrangement', choices=('composed', 'separate'), default='composed',
                      help='composed (default): plant, guidance, controller and disturbance in '
                           'one component_container process; separate: a process each')
    demo.add_argument('--live', action='store_true',
                      help='also start foxglove_bridge: watch the run live in Foxglove on '
                      'ws://127.0.0.1:8765 (docs/foxglove.md)')
    sweep = sub.add_parser('sweep', help='Monte Carlo / grid study from a YAML file on a Dask '
                           'LocalCluster or a scheduler and workers (docs/sweeps.md)')
    sweep.add_argument('file', type=Path,
                       help='sweep file, e.g. config/sweeps/paper_comparison.yaml')
    sweep.add_argument('--out', type=Path, help='output directory (default runs/sweeps/<name>)')
    sweep.add_argument('--jobs', type=int, help='LocalCluster worker processes (default: every '
                       'core; ignored with --scheduler)')
    sweep.add_argument('--scheduler', metavar='ADDRESS',
                       help='a running Dask scheduler: tcp://HOST:8786 or a scheduler file')
    sweep.add_argument('--timeout', type=float, default=10.0, metavar='S',
                       help='seconds to wait for --scheduler (default 10)')
    sweep.add_argument('--batch-size', type=int, metavar='B',
                       help="runs per task (default: the sweep's batch_size, else two tasks per "
                       'worker, at most 250)')
    sweep.add_argument('--resume', action='store_true',
                       help='keep the valid results already in --out and run the others')
    sweep.add_argument('--dry-run', action='store_true',
                       help='print the run count, tasks, engines and the time and disk '
                       'estimate; write nothing')
    sweep.add_argument('--bags-dir', type=Path, metavar='DIR',
                       help='where the workers write the bags (default OUT/runs; on each '
                       "worker's disk)")
    from auv_nacfb import benchmark, tune
    tune.add_arguments(sub.add_parser(
        'tune', help="tune every controller's free gains with the same tuner and budget on "
        "the benchmark suite's training subset -> runs/tune/<controller>.yaml"))
    benchmark.add_arguments(sub.add_parser(
        'benchmark', help='every controller (paper, shipped and tuned gains) on the '
        'held-out benchmark suite -> runs/benchmark/leaderboard.{md,csv,png}'))
    from auv_nacfb import bench
    bench.add_arguments(sub.add_parser(
        'bench', help='measure the loop, the node graph, latency, bags and memory; '
        'write runs/bench/bench.json, --compare OLD.json (docs/performance.md)'))
    from auv_nacfb.launch import add_arguments as add_launch_arguments
    add_launch_arguments(sub.add_parser(
        'launch', help='run a ROS 2 YAML launch file (subset; see auv_nacfb/launch/)'))
    from auv_nacfb.bag import compare, export, info, plot, recover
    from auv_nacfb.ros import replay
    for add in (info.add_info_parser, plot.add_plot_parser, compare.add_compare_parser,
                export.add_export_parser, recover.add_bag_parser, replay.add_replay_parser):
        add(sub)
    return parser


def _overrides(args: argparse.Namespace) -> list[str]:
    extra = list(args.set)
    if args.controller:
        extra.append(f'controller.type={args.controller}')
    if args.seed is not None:
        extra.append(f'sim.seed={args.seed}')
    if args.duration is not None:
        extra.append(f'sim.duration={args.duration!r}')
    return extra


def _print_summary(summary) -> None:
    from auv_nacfb.core.metrics import format_kpi_table
    kpi = summary.metrics['kpi']
    print(format_kpi_table([(str(summary.metrics['controller']), kpi)]))
    print(f"wall time (s): {summary.metrics['wall_time_s']}")
    print(f'run directory: {summary.out}')
    print(f"  bag:      {summary.out / 'bag'}")
    print(f"  metrics:  {summary.out / 'metrics.json'}")
    if summary.figures:
        print(f"  figures:  {summary.out / 'figures'} ({len(summary.figures)} PNG)")
    if summary.status != 'ok':
        print(f'run stopped early: {summary.status}', file=sys.stderr)


def _run(args: argparse.Namespace, overwrite: bool) -> int:
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.scenario import Scenario
    from auv_nacfb.experiment import simulate_to_directory
    config = resolve_config(args.config, _overrides(args))
    scenario = Scenario.from_config(config)  # every value validated before --out is touched
    summary = simulate_to_directory(scenario, args.out, overwrite=overwrite,
                                    figures=not args.no_figures)
    _print_summary(summary)
    return EXIT_OK if summary.status == 'ok' else EXIT_RUN_STOPPED


def _demo(args: argparse.Namespace) -> int:
    own = TWO_VEHICLES_OUT if args.two_vehicles else DEMO_OUT
    args.out = args.out or own
    overwrite = args.overwrite or args.out == own   # the demo's own directory is reused
    if args.in_process and args.live:
        print('auv-nacfb demo: --live needs the node graph (not --in-process)', file=sys.stderr)
        return EXIT_USAGE
    if args.two_vehicles:
        return _two_vehicles(args, overwrite)
    if args.in_process:
        args.config, args.set, args.seed = [], [], None
        return _run(args, overwrite=overwrite)
    from auv_nacfb.experiment import graph_demo
    try:
        summary = graph_demo(args.out, args.controller, figures=not args.no_figures,
                             overwrite=overwrite, live=args.live,
                             arrangement=args.arrangement, duration=args.duration)
    except RuntimeError as exc:
        print(f'auv-nacfb demo: {exc}', file=sys.stderr)
        return EXIT_RUN_STOPPED
    _print_summary(summary)
    eq = summary.metrics['equivalence']
    graph = summary.metrics['graph']
    rate = graph.get('steps_per_s')
    if rate:
        print(f"ROS graph ({graph['arrangement']}): {rate:.0f} steps/s "
              f"({graph['real_time_factor']:.1f}x real time), "
              f"{graph['steps']} steps in {graph['wall_s']:.2f} s wall")
    print(f"ROS graph vs in-process run: max position difference "
          f"{eq['max_position_difference_m']:.3g} m over {eq['rows_compared']} steps")
    return EXIT_OK if summary.status == 'ok' else EXIT_RUN_STOPPED


def _two_vehicles(args: argparse.Namespace, overwrite: bool) -> int:
    from auv_nacfb.experiment import two_vehicle_demo
    if args.in_process:
        print('auv-nacfb demo: --two-vehicles runs the node graph (no --in-process)',
              file=sys.stderr)
        return EXIT_USAGE
    try:
        fleet = two_vehicle_demo(args.out, args.duration, figures=not args.no_figures,
                                 overwrite=overwrite, live=args.live)
    except RuntimeError as exc:
        print(f'auv-nacfb demo: {exc}', file=sys.stderr)
        return EXIT_RUN_STOPPED
    print(fleet.comparison)
    print(f"wall time (s): {fleet.metrics['wall_time_s']}")
    print(f'run directory: {fleet.out}')
    print(f"  bag:      {fleet.out / 'bag'} (both vehicles)")
    for name, summary in fleet.vehicles.items():
        eq = summary.metrics['equivalence']
        print(f'  {name}: {summary.out} (metrics.json, figures); ROS graph vs in-process: '
              f"max position difference {eq['max_position_difference_m']:.3g} m over "
              f"{eq['rows_compared']} steps")
    if not args.no_figures:
        print(f"  compare:  {fleet.out / 'compare'} (both vehicles overlaid)")
    return EXIT_OK if fleet.status == 'ok' else EXIT_RUN_STOPPED


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``auv-nacfb``; returns the process exit code."""
    args = _parser().parse_args(argv)
    try:
        if args.command == 'sim':
            return _run(args, args.overwrite)
        if args.command == 'demo':
            return _demo(args)
        if args.command == 'bench':
            from auv_nacfb.bench import run_command
            return run_command(args)
        if args.command in ('tune', 'benchmark'):
            from auv_nacfb import benchmark, tune
            return (tune if args.command == 'tune' else benchmark).run_command(args)
        if args.command == 'launch':
            from auv_nacfb.launch import run as run_launch
            return run_launch(args)
        if getattr(args, 'handler', None) is not None:  # info, plot, compare, export, bag
            return args.handler(args)
        if args.command == 'sweep':
            return _sweep(args)
    except ConfigError as exc:
        print(f'auv-nacfb: configuration error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except (FileExistsError, FileNotFoundError) as exc:
        print(f'auv-nacfb: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except (OutputError, OSError) as exc:   # a full disk, a read-only file system, ...
        print(f'{_prog(args)}: {_one_line(exc)}', file=sys.stderr)
        return EXIT_USAGE
    return EXIT_USAGE


def _sweep(args: argparse.Namespace) -> int:
    from auv_nacfb.sweep import EXIT_INTERRUPTED, SweepError, run_sweep
    if args.batch_size is not None and args.batch_size < 1:
        print(f'auv-nacfb sweep: --batch-size = {args.batch_size}: must be at least 1',
              file=sys.stderr)
        return EXIT_USAGE
    try:
        outcome = run_sweep(args.file, args.out, args.jobs, scheduler=args.scheduler,
                            batch_size=args.batch_size, resume=args.resume,
                            dry=args.dry_run, bags_dir=args.bags_dir, timeout=args.timeout)
    except SweepError as exc:
        print(f'auv-nacfb sweep: {exc}', file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:   # before any task ran (cluster start-up)
        print('auv-nacfb sweep: interrupted before any run', file=sys.stderr)
        return EXIT_INTERRUPTED
    if outcome.interrupted:
        return EXIT_INTERRUPTED
    return EXIT_OK if all(r['status'] == 'ok' for r in outcome.rows) else EXIT_RUN_STOPPED


def _prog(args: argparse.Namespace) -> str:
    """Name the command in an error line: ``auv-nacfb sim``, ``auv-nacfb bag recover``."""
    words = ['auv-nacfb', args.command, getattr(args, 'bag_command', None)]
    return ' '.join(word for word in words if word)


def _one_line(exc: Exception) -> str:
    """Describe a file error in one line: ``cannot write PATH: [Errno 28] ...``."""
    if isinstance(exc, OutputError) or not isinstance(exc, OSError):
        return str(exc)
    where = f' {exc.filename}' if exc.filename else ''
    return f'cannot access{where}: {describe_os_error(exc)}'


if __name__ == '__main__':
    sys.exit(main())
