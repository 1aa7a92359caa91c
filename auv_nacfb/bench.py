"""The benchmark: ``make bench`` / ``auv-nacfb bench`` measures, prints and keeps the figures.

One run prints, with the load average at its start and end, the Python and the platform:

* ``inprocess``: the in-process loop's CPU time and us/step per controller and per stage
  (plant, guidance, controller, logging, other), and the first run's time;
* ``graph``: the lockstep node graph's steps/s of the paper scenario (``auv-nacfb demo``)
  for each arrangement (``separate`` processes, ``composed``), next to the bare-rclpy
  3-process chain (``auv_nacfb/bench_chain.py``, the transport floor) measured in the same
  run, as ratios graph / floor, and each arrangement's equivalence to the in-process run;
* ``realtime``: the realtime graph's odometry-to-command latency p50/p99/max
  (``bench_realtime.run_graph``, a short run);
* ``bags``: bag bytes per simulated second at 200 s and 2000 s, and their ratio;
* ``memory``: the peak RSS of a 2000 s ``auv-nacfb sim``.

Every figure goes into ``runs/bench/bench.json`` (:data:`SCHEMA_VERSION`) with its unit and
whether higher or lower is better; ``--compare OLD.json [NEW.json]`` prints old / new /
ratio per figure and exits 1 when one regressed beyond its tolerance (:data:`TOLERANCES`,
docs/performance.md, "The benchmark (make bench)"). Timing belongs here, not in unit
tests: machines are noisy.

The measurements of the in-process loop, the bags and the graph arrangements come from
``auv_nacfb.bench_loop.measure_loop``, ``auv_nacfb.bag.bench.bag_figures`` and
``auv_nacfb.experiment.graph_demo``; this module runs them, prints, compares and files.
"""

from __future__ import annotations

import argparse
import contextlib
import datetime
import fnmatch
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

#: The file's layout; :func:`load_report` refuses another (figures would not mean the same).
SCHEMA = 'auv_nacfb.bench'
SCHEMA_VERSION = 1
SECTIONS = ('inprocess', 'graph', 'realtime', 'bags', 'memory')
DEFAULT_OUT = Path('runs/bench/bench.json')
CONTROLLERS = ('nacfb', 'smc', 'backstepping')
ARRANGEMENTS = ('separate', 'composed')
STAGES = ('plant', 'guidance', 'controller', 'logging', 'other')
CHAIN = Path(__file__).with_name('bench_chain.py')
#: Exit codes: a figure regressed; a bad file or option; a section failed to measure.
EXIT_OK, EXIT_REGRESSED, EXIT_USAGE, EXIT_SECTION_FAILED = 0, 1, 2, 3


@dataclass(frozen=True)
class Settings:
    """How long each section measures (:func:`settings`: full or ``--quick``)."""

    quick: bool
    repeat: int                 # in-process runs per controller (best kept)
    inprocess_duration: float   # s simulated (None: the scenario's)
    chain_steps: int            # timed steps of one floor chain run
    chain_warmup: int
    floor_runs: int             # floor chain runs around the graph runs (median reported)
    graph_duration: float | None   # graph_demo's duration (None: the scenario's)
    realtime_s: float           # wall s of the realtime graph
    bag_durations: tuple[float, float]


def settings(quick: bool = False, repeat: int | None = None) -> Settings:
    """Return the full benchmark's settings, or the short ones of ``--quick`` (for tests)."""
    if quick:
        return Settings(True, repeat or 1, 20.0, 300, 50, 1, 20.0, 3.0, (10.0, 100.0))
    return Settings(False, repeat or 3, None, 5000, 500, 3, None, 20.0, (200.0, 2000.0))


# --- figures and their tolerances -----------------------------------------------------------

#: (pattern of figure names, relative, absolute tolerance, why). A figure regressed when it
#: is worse than the old value by more than max(relative * |old|, absolute); the first
#: pattern that matches applies (fnmatch). docs/performance.md explains the numbers.
TOLERANCES: tuple[tuple[str, float, float, str], ...] = (
    ('inprocess.*.stage_us.*', 0.30, 1.0,
     'a few us each, timer overhead and cache effects; 1 us floor'),
    ('inprocess.*.first_run_s', 0.50, 0.10, 'imports and caches of a cold process'),
    ('inprocess.*', 0.20, 0.0, 'CPU time of the best of 3 runs; 75-87 us/step on one day'),
    ('graph.*.equivalence_m', 0.0, 1e-6, 'the deliverable: <= 1e-6 m from the in-process run'),
    ('graph.*.ratio_to_floor', 0.20, 0.0,
     'same-run ratio: the machine load cancels partly, not fully'),
    ('graph.*.steps_per_s', 0.30, 0.0,
     'absolute rate of a shared 2-core machine: floor chain 3 runs spread ~25 %'),
    ('realtime.latency_p50_ms', 0.30, 0.2, 'median of ~2000 round trips'),
    ('realtime.latency_p99_ms', 0.50, 0.5, 'tail of ~2000 round trips, scheduler dependent'),
    ('realtime.latency_max_ms', 1.00, 2.0, 'one sample: informative, barely comparable'),
    ('realtime.stale_fraction', 0.0, 0.01, 'the target: <= 1 % stale commands'),
    ('bags.*', 0.02, 0.0, 'bytes of a deterministic run: only a format change moves them'),
    ('memory.*', 0.10, 0.0, 'peak RSS: allocator and import noise of a few %'),
)


#: Absolute bounds, whatever the old value: a figure above its bound regressed.
LIMITS: tuple[tuple[str, float], ...] = (
    ('graph.*.equivalence_m', 1e-6),   # the deliverable: <= 1e-6 m from the in-process run
)
#: The verdict of a figure OLD had and NEW lost although its section ran (a regression).
LOST = 'REGRESSED (lost: the section ran without it)'


def tolerance(name: str) -> tuple[float, float]:
    """Return (relative, absolute) tolerance of figure ``name`` (:data:`TOLERANCES`)."""
    for pattern, relative, absolute, _ in TOLERANCES:
        if fnmatch.fnmatchcase(name, pattern):
            return relative, absolute
    return 0.10, 0.0


def figure(value: Any, unit: str, better: str, label: str) -> dict[str, Any]:
    """Return one figure of the file: value, unit, ``better`` ('higher' | 'lower'), label."""
    if better not in ('higher', 'lower'):
        raise ValueError(f'better must be higher or lower, not {better!r}')
    number = None if value is None else float(value)
    if number is not None and not math.isfinite(number):
        number = None
    return {'value': number, 'unit': unit, 'better': better, 'label': label}


# --- the sections ---------------------------------------------------------------------------

@dataclass
class Section:
    """One section's result: its raw measurements, its figures, what failed in it."""

    raw: dict[str, Any]
    figures: dict[str, dict[str, Any]]
    errors: dict[str, str] = field(default_factory=dict)


def _scenario(duration: float | None = None):
    from auv_nacfb.config import resolve_config
    from auv_nacfb.core.scenario import Scenario
    overrides = [] if duration is None else [f'sim.duration={float(duration)!r}']
    return Scenario.from_config(resolve_config(overrides=overrides))


def measure_inprocess(config: Settings, out: TextIO) -> Section:
    """Section ``inprocess``: per controller us/step, CPU s, stages, first run."""
    scenario = _scenario(config.inprocess_duration)
    from auv_nacfb.bench_loop import measure_loop
    source = 'auv_nacfb.bench_loop.measure_loop'
    raw = measure_loop(scenario, controllers=CONTROLLERS, repeat=config.repeat)
    sim = scenario.sim
    print(f'(a) in-process loop: {sim.duration:g} s scenario ({sim.n_steps} steps), best of '
          f'{config.repeat}; {source}', file=out)
    print(f'    {"controller":13s} {"CPU s":>7s} {"wall s":>7s} {"us/step":>8s} '
          + ' '.join(f'{s:>10s}' for s in STAGES) + f' {"first run s":>11s}', file=out)
    figures = {}
    for name, r in raw.items():
        if not isinstance(r, Mapping):
            print(f'    {name:13s} unavailable ({r})', file=out)
            continue
        stages = r.get('stages_us') or {}
        key = f'inprocess.{name}'
        figures[f'{key}.us_per_step'] = figure(r.get('us_per_step'), 'us/step', 'lower',
                                               f'{name} in-process CPU per step')
        figures[f'{key}.cpu_s'] = figure(r.get('cpu_s'), 's', 'lower',
                                         f'{name} in-process CPU of the whole loop')
        figures[f'{key}.first_run_s'] = figure(r.get('first_run_s'), 's', 'lower',
                                               f'{name} first run (cold) wall time')
        for stage, value in stages.items():
            figures[f'{key}.stage_us.{stage}'] = figure(value, 'us/step', 'lower',
                                                        f'{name} stage {stage} per step')
        cells = ' '.join(f'{_num(stages.get(s), 10, 1)}' for s in STAGES)
        print(f'    {name:13s} {_num(r.get("cpu_s"), 7, 3)} {_num(r.get("wall_s"), 7, 3)} '
              f'{_num(r.get("us_per_step"), 8, 1)} {cells} {_num(r.get("first_run_s"), 11, 3)}',
              file=out)
    if raw:
        print('    stages in us/step (the sum is the CPU per step); "-": not measured',
              file=out)
    return Section({'source': source, 'steps': sim.n_steps, 'duration_s': sim.duration,
                    'repeat': config.repeat, 'controllers': raw}, figures)


def _num(value: Any, width: int, digits: int) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return f'{"-":>{width}s}'
    return f'{float(value):{width}.{digits}f}'


def chain_command(role: str, steps: int, warmup: int, out: Path, executor: str = 'events',
                  namespace: str = '/auv') -> list[str]:
    """Return the command of one process of the bare chain, with the contract's QoS."""
    from auv_nacfb.contract import load_contract
    contract = load_contract()
    state, clock = contract.topic('odom').qos, contract.topic('clock').qos
    return [sys.executable, str(CHAIN), role, '--steps', str(steps), '--warmup', str(warmup),
            '--out', str(out), '--reliability', str(state['reliability']),
            '--depth', str(state['depth']), '--clock-depth', str(clock['depth']),
            '--executor', executor, '--ros-args', '-r', f'__ns:={namespace}']


CHAIN_ROLES = ('controller', 'guidance', 'plant')   # start order: the answerers first
CHAIN_TIMEOUT_S = 60.0     # wall s for start-up and discovery, on top of the steps


def run_chain(procs, steps: int, warmup: int, work: Path, index: int = 0,
              executor: str = 'events') -> dict[str, Any]:
    """Run the bare 3-process chain once; return the plant's figures (+ each role's CPU).

    ``procs`` is a :class:`auv_nacfb.bench_realtime.Processes` (a claimed domain): the three
    processes are stopped by PID whatever happens.

    Raises
    ------
    RuntimeError
        A process did not finish with its figures (its log is in ``work``).
    """
    outs = {role: work / f'chain-{index}-{role}.json' for role in CHAIN_ROLES}
    popens = {role: procs.start(f'chain-{role}',
                                chain_command(role, steps, warmup, outs[role], executor))
              for role in CHAIN_ROLES}
    deadline = time.monotonic() + CHAIN_TIMEOUT_S + steps / 100.0
    codes = {}
    try:
        for role in reversed(CHAIN_ROLES):
            try:
                codes[role] = popens[role].wait(max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                codes[role] = None
    finally:
        for role in reversed(CHAIN_ROLES):
            procs.stop(popens[role])
    missing = [role for role in CHAIN_ROLES if codes.get(role) != 0 or not outs[role].exists()]
    if missing:
        raise RuntimeError(f'bench chain: {", ".join(missing)} ended with '
                           f'{[codes.get(r) for r in missing]} without figures; logs in {work}')
    plant = json.loads(outs['plant'].read_text(encoding='utf-8'))
    plant['cpu_us_per_step_by_role'] = {
        role: json.loads(outs[role].read_text(encoding='utf-8'))['cpu_us_per_step']
        for role in CHAIN_ROLES}
    plant['executor'] = executor
    return plant


@contextlib.contextmanager
def environment(**values: str) -> Iterator[None]:
    """Set environment variables of this process for a while (graph_demo's launcher reads them)."""
    before = {name: os.environ.get(name) for name in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def graph_figures(summary) -> dict[str, Any]:
    """Steps/s (plant_sim's, first step to last), equivalence and status of a graph_demo run."""
    graph = summary.metrics['graph']
    equivalence = summary.metrics['equivalence']
    return {'steps_per_s': graph['steps_per_s'], 'steps_per_s_source': "plant's rate",
            'arrangement': graph['arrangement'], 'status': summary.status,
            'equivalence_m': equivalence['max_position_difference_m'],
            'rows_compared': equivalence['rows_compared']}


def measure_graph(config: Settings, work: Path, out: TextIO) -> Section:
    """Section ``graph``: floor chain runs around each arrangement's graph_demo, ratios."""
    from auv_nacfb.bench_realtime import isolated_processes
    from auv_nacfb.experiment import graph_demo
    n_steps = _scenario(config.graph_duration).sim.n_steps
    floors: list[dict[str, Any]] = []
    arrangements: dict[str, dict[str, Any]] = {}
    print(f'(b) lockstep graph, paper scenario ({n_steps} steps) and the bare-rclpy '
          f'3-process chain ({config.chain_steps} steps after {config.chain_warmup}), '
          'same run', file=out)
    (work / 'graph').mkdir(parents=True, exist_ok=True)
    with isolated_processes(work / 'graph') as procs:
        domain = {name: procs.env[name]
                  for name in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
        plan = _interleave(config.floor_runs, ARRANGEMENTS)
        for step in plan:
            if step == 'floor':
                floor = run_chain(procs, config.chain_steps, config.chain_warmup,
                                  work / 'graph', len(floors))
                floors.append(floor)
                print(f'    floor run {len(floors)}: {floor["steps_per_s"]:8.1f} steps/s '
                      f'(CPU us/step by role: ' + ', '.join(
                          f'{r} {v:.0f}' for r, v in floor['cpu_us_per_step_by_role'].items())
                      + f'; resends {floor["resends"]})', file=out, flush=True)
                continue
            log = work / 'graph' / f'graph_demo-{step}.log'
            try:
                with log.open('w', encoding='utf-8') as stream, environment(**domain):
                    summary = graph_demo(work / 'graph' / step, 'nacfb', figures=False,
                                         stream=stream, arrangement=step,
                                         duration=config.graph_duration)
            except (RuntimeError, OSError) as exc:   # the graph failed: the floor still counts
                arrangements[step] = {'failed': f'{exc} (log {log})'}
                continue
            if summary.status != 'ok':   # an incomplete bag: its speed is not the graph's
                arrangements[step] = {'failed': f'run status {summary.status!r} (log {log})'}
                continue
            arrangements[step] = graph_figures(summary)
            arrangements[step]['log'] = str(log)
    rates = [f['steps_per_s'] for f in floors]
    floor_rate = statistics.median(rates) if rates else None
    figures = {'graph.floor.steps_per_s': figure(
        floor_rate, 'steps/s', 'higher', 'bare rclpy 3-process chain (median of the runs)')}
    print(f'    {"arrangement":12s} {"steps/s":>9s} {"x floor":>8s} {"equivalence m":>14s}',
          file=out)
    if rates:
        print(f'    {"floor":12s} {floor_rate:9.1f} {1.0:8.2f} {"":>14s} (runs '
              + ', '.join(f'{r:.0f}' for r in rates) + ')', file=out)
    for name in ARRANGEMENTS:
        a = arrangements.get(name, {'skipped': 'not run'})
        if 'skipped' in a or 'failed' in a:
            why = 'skipped: ' + a['skipped'] if 'skipped' in a else 'FAILED: ' + a['failed']
            print(f'    {name:12s} {why}', file=out)
            continue
        rate = a['steps_per_s']
        ratio = rate / floor_rate if rate and floor_rate else None
        a['ratio_to_floor'] = ratio
        figures[f'graph.{name}.steps_per_s'] = figure(rate, 'steps/s', 'higher',
                                                     f'node graph, {name}, lockstep')
        figures[f'graph.{name}.ratio_to_floor'] = figure(ratio, '1', 'higher',
                                                        f'{name} graph / floor chain')
        figures[f'graph.{name}.equivalence_m'] = figure(
            a['equivalence_m'], 'm', 'lower', f'{name} graph vs in-process, max position')
        print(f'    {name:12s} {_num(rate, 9, 1)} {_num(ratio, 8, 2)} '
              f'{_num_g(a["equivalence_m"], 14)} ({a["steps_per_s_source"]}; '
              f'status {a["status"]})', file=out)
    return Section({'floor_runs': floors, 'floor_steps_per_s': floor_rate,
                    'arrangements': arrangements, 'graph_steps': n_steps}, figures,
                   {f'graph.{name}': a['failed'] for name, a in arrangements.items()
                    if 'failed' in a})


def _num_g(value: Any, width: int) -> str:
    return f'{"-":>{width}s}' if value is None else f'{float(value):{width}.3g}'


def _interleave(floor_runs: int, arrangements: Sequence[str]) -> list[str]:
    """Floor runs before, between and after the arrangements (load drifts)."""
    plan: list[str] = []
    floors = max(floor_runs, 1)
    slots = len(arrangements) + 1
    for k in range(slots):
        plan += ['floor'] * (floors // slots + (1 if k < floors % slots else 0))
        if k < len(arrangements):
            plan.append(arrangements[k])
    return plan


def measure_realtime(config: Settings, work: Path, out: TextIO) -> Section:
    """Section ``realtime``: the realtime graph's latency (bench_realtime.run_graph)."""
    from auv_nacfb.bench_realtime import isolated_processes, run_graph
    with isolated_processes(work / 'realtime') as procs:
        raw = run_graph(procs, config.realtime_s, work / 'realtime', 0, {})
    lat = raw['latency_ms']
    print(f'(c) realtime graph, {config.realtime_s:g} s at 100 Hz: odometry-to-command latency '
          f'p50 {lat["p50"]:.2f}  p99 {lat["p99"]:.2f}  max {lat["max"]:.2f} ms; stale '
          f'{100 * raw["stale_fraction"]:.2f} % ({raw["stale_steps"]}/{raw["steps"]})',
          file=out)
    figures = {f'realtime.latency_{q}_ms': figure(lat[q], 'ms', 'lower',
                                                  f'realtime odom -> command latency {q}')
               for q in ('p50', 'p99', 'max')}
    figures['realtime.stale_fraction'] = figure(raw['stale_fraction'], '1', 'lower',
                                                'realtime stale command fraction')
    return Section(dict(raw, duration_s=config.realtime_s), figures)


def bag_values(raw: Mapping[str, Any],
               durations: Sequence[float]) -> tuple[dict[float, float], float | None]:
    """Read (bytes per simulated second by duration, peak RSS bytes of the longest run).

    ``raw`` is :func:`auv_nacfb.bag.bench.bag_figures`' answer (its docstring has the keys).

    Raises
    ------
    KeyError
        A figure is missing (the message lists the keys there are).
    """
    try:
        per_s = {d: float(raw['bag_bytes_per_sim_s'][f'{d:g}']) for d in durations}
    except KeyError as missing:
        raise KeyError(f'bag_figures has no bag_bytes_per_sim_s for {missing} among '
                       f'{sorted(raw)}') from None
    rss = raw.get('peak_rss_longest_bytes')
    return per_s, None if rss is None else float(rss)


def measure_bags(config: Settings, work: Path, out: TextIO) -> Section:
    """Sections ``bags`` and ``memory`` (one set of runs): bytes/simulated s, peak RSS."""
    durations = config.bag_durations
    from auv_nacfb.bag.bench import bag_figures
    source = 'auv_nacfb.bag.bench.bag_figures'
    raw = bag_figures(durations=durations)
    per_s, rss = bag_values(raw, durations)
    short, long = durations
    ratio = per_s[long] / per_s[short]
    figures = {f'bags.bytes_per_sim_s.{d:g}s': figure(v, 'B/s', 'lower',
                                                      f'bag bytes per simulated s, {d:g} s run')
               for d, v in per_s.items()}
    figures['bags.growth_ratio'] = figure(ratio, '1', 'lower',
                                          f'bytes per simulated s, {long:g} s / {short:g} s')
    figures[f'memory.peak_rss_{long:g}s_mb'] = figure(
        None if rss is None else rss / 2 ** 20, 'MiB', 'lower',
        f'peak RSS of a {long:g} s auv-nacfb sim')
    print(f'(d) bags: {short:g} s run {per_s[short] / 1e3:.1f} kB/simulated s, {long:g} s run '
          f'{per_s[long] / 1e3:.1f} kB/simulated s: ratio {ratio:.3f}; {source}', file=out)
    print(f'(e) memory: peak RSS of a {long:g} s sim '
          + ('not measured' if rss is None else f'{rss / 2 ** 20:.0f} MiB'), file=out)
    return Section({'source': source, 'durations_s': list(durations),
                    'figures': _jsonable(raw)}, figures)


def _jsonable(value: Any) -> Any:
    return json.loads(json.dumps(value, default=str))


# --- the report -----------------------------------------------------------------------------

def loadavg() -> list[float] | None:
    """Return the 1, 5 and 15 min load averages, or None where the OS has none."""
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return None


def machine() -> dict[str, Any]:
    """Describe the machine and the interpreter."""
    cpu = platform.processor()
    with contextlib.suppress(OSError):
        for line in Path('/proc/cpuinfo').read_text().splitlines():
            if line.startswith('model name'):
                cpu = line.split(':', 1)[1].strip()
                break
    return {'python': platform.python_version(), 'implementation':
            platform.python_implementation(), 'platform': platform.platform(),
            'machine': platform.machine(), 'cpus': os.cpu_count(), 'cpu': cpu,
            'hostname': platform.node()}


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec='seconds')


def _git_commit() -> str | None:
    from auv_nacfb.provenance import git_revision
    revision = git_revision()
    return None if revision == 'unknown' else revision


MEASURE = {'inprocess': lambda c, w, o: measure_inprocess(c, o),
           'graph': measure_graph, 'realtime': measure_realtime}


def run_benchmark(sections: Sequence[str], config: Settings, work: Path,
                  out: TextIO | None = None) -> dict[str, Any]:
    """Measure ``sections`` (in :data:`SECTIONS` order), print them; return the report.

    A section that fails is reported (``errors``) and the others still run.
    """
    out = out or sys.stdout
    from auv_nacfb import __version__
    report: dict[str, Any] = {
        'schema': SCHEMA, 'schema_version': SCHEMA_VERSION, 'package_version': __version__,
        'git_commit': _git_commit(), 'machine': machine(), 'quick': config.quick,
        'sections_run': [s for s in SECTIONS if s in sections],
        'started': _now(), 'load': {'start': loadavg()}, 'sections': {}, 'figures': {},
        'errors': {}}
    m = report['machine']
    print(f'auv-nacfb bench{" --quick" if config.quick else ""}: python {m["python"]} on '
          f'{m["platform"]}, {m["cpus"]} CPUs ({m["cpu"]}); git {report["git_commit"]}',
          file=out)
    print(f'load average at start: {_load_text(report["load"]["start"])}', file=out, flush=True)
    bag_section: Section | None = None
    for name in report['sections_run']:
        t0 = time.perf_counter()
        try:
            if name in ('bags', 'memory'):
                if bag_section is None:
                    bag_section = measure_bags(config, work, out)
                section = Section(bag_section.raw, {k: v for k, v in bag_section.figures.items()
                                                    if k.startswith(f'{name}.')})
            else:
                section = MEASURE[name](config, work, out)
        except Exception as exc:   # noqa: BLE001 - one section's failure is reported
            report['errors'][name] = f'{type(exc).__name__}: {exc}'
            print(f'({name}) FAILED: {report["errors"][name]}', file=out)
            continue
        finally:
            out.flush()
        shared = name == 'memory' and 'bags' in report['sections_run']
        report['sections'][name] = dict({'same_runs_as': 'bags'} if shared else section.raw,
                                        wall_s=round(time.perf_counter() - t0, 2))
        report['errors'].update(section.errors)
        for key, value in section.figures.items():
            report['figures'][key] = dict(value, section=name)
    report['finished'] = _now()
    report['load']['end'] = loadavg()
    print(f'load average at end: {_load_text(report["load"]["end"])}', file=out)
    return report


def _load_text(load: Sequence[float] | None) -> str:
    return 'unknown' if load is None else ' '.join(f'{v:.2f}' for v in load) + ' (1/5/15 min)'


def write_report(report: Mapping[str, Any], path: Path) -> None:
    """Write ``report`` as JSON to ``path`` (its directory created)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2, default=str) + '\n', encoding='utf-8')


class ReportError(ValueError):
    """A benchmark file cannot be compared (unreadable, not a report, another schema)."""


def load_report(path: Path) -> dict[str, Any]:
    """Read a benchmark file; refuse one of another schema version.

    Raises
    ------
    ReportError
        Unreadable, not JSON, not a benchmark report, or another ``schema_version``.
    """
    try:
        report = json.loads(Path(path).read_text(encoding='utf-8'))
    except (OSError, ValueError) as exc:
        raise ReportError(f'{path}: cannot read a benchmark report ({exc})') from None
    if not isinstance(report, dict) or report.get('schema') != SCHEMA:
        raise ReportError(f'{path}: not an auv-nacfb bench report (no "schema": "{SCHEMA}")')
    version = report.get('schema_version')
    if version != SCHEMA_VERSION:
        raise ReportError(f'{path}: schema_version {version!r}, this auv-nacfb reads '
                          f'{SCHEMA_VERSION}: its figures are not comparable; rerun the '
                          'benchmark with the same version on both sides')
    if not isinstance(report.get('figures'), dict):
        raise ReportError(f'{path}: no "figures" object')
    return report


@dataclass(frozen=True)
class Comparison:
    """One figure of two reports."""

    name: str
    old: float | None
    new: float | None
    unit: str
    better: str
    verdict: str          # 'ok', 'better', 'REGRESSED', or why it was not compared
    allowed: float | None = None

    @property
    def ratio(self) -> float | None:
        """Return new / old where both are numbers and old is not 0."""
        if self.old is None or self.new is None or self.old == 0:
            return None
        return self.new / self.old


def compare_figures(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[Comparison]:
    """Compare the figures of two reports, every name of either, in sorted order."""
    result = []
    for name in sorted(set(old['figures']) | set(new['figures'])):
        a, b = old['figures'].get(name), new['figures'].get(name)
        ran = name.split('.', 1)[0] in (new.get('sections') or {})
        if a is not None and a.get('value') is not None and ran and (
                b is None or b.get('value') is None):
            # the section ran in NEW and lost a figure OLD had (it failed, or measured
            # nothing): a regression, not a figure to skip
            result.append(Comparison(name, a['value'], None, a.get('unit', ''),
                                     a.get('better', ''), LOST))
            continue
        if a is None or b is None:
            side = 'OLD' if a is None else 'NEW'
            here = b or a
            result.append(Comparison(name, a and a.get('value'), b and b.get('value'),
                                     here.get('unit', ''), here.get('better', ''),
                                     f'missing in {side}'))
            continue
        if a.get('unit') != b.get('unit') or a.get('better') != b.get('better'):
            result.append(Comparison(name, a.get('value'), b.get('value'), b.get('unit', ''),
                                     b.get('better', ''),
                                     f'unit or direction changed ({a.get("unit")} '
                                     f'{a.get("better")} -> {b.get("unit")} {b.get("better")})'))
            continue
        result.append(_judge(name, a.get('value'), b.get('value'), b['unit'], b['better']))
    return result


def _judge(name: str, old: float | None, new: float | None, unit: str,
           better: str) -> Comparison:
    if old is None or new is None:
        return Comparison(name, old, new, unit, better,
                          f'no value in {"OLD" if old is None else "NEW"}')
    limit = next((bound for pattern, bound in LIMITS if fnmatch.fnmatchcase(name, pattern)),
                 None)
    if limit is not None and new > limit:
        return Comparison(name, old, new, unit, better, 'REGRESSED', limit)
    relative, absolute = tolerance(name)
    allowed = max(relative * abs(old), absolute)
    worse = new - old if better == 'lower' else old - new
    verdict = 'REGRESSED' if worse > allowed else ('better' if worse < -allowed else 'ok')
    return Comparison(name, old, new, unit, better, verdict, allowed)


def format_comparison(rows: Sequence[Comparison], colour: bool) -> str:
    """Return the comparison table; regressions in red when ``colour``."""
    red, green, reset = ('\033[31m', '\033[32m', '\033[0m') if colour else ('', '', '')
    width = max([len(r.name) for r in rows] + [6])
    lines = [f'{"figure":{width}s} {"old":>11s} {"new":>11s} {"new/old":>8s} '
             f'{"unit":8s} {"better":6s} verdict']
    for r in rows:
        ratio = '-' if r.ratio is None else f'{r.ratio:.3f}'
        verdict = r.verdict
        if r.verdict == 'REGRESSED':
            verdict = f'{red}REGRESSED (worse by more than {r.allowed:.3g} {r.unit}){reset}'
            limit = next((b for p, b in LIMITS if fnmatch.fnmatchcase(r.name, p)), None)
            if limit is not None and r.new is not None and r.new > limit:
                verdict = f'{red}REGRESSED (above the bound {limit:.3g} {r.unit}){reset}'
        elif r.verdict == LOST:
            verdict = f'{red}{LOST}{reset}'
        elif r.verdict == 'better':
            verdict = f'{green}better{reset}'
        lines.append(f'{r.name:{width}s} {_num_g(r.old, 11)} {_num_g(r.new, 11)} '
                     f'{ratio:>8s} {r.unit:8s} {r.better:6s} {verdict}')
    regressed = sum(r.verdict in ('REGRESSED', LOST) for r in rows)
    skipped = [r for r in rows if r.verdict not in ('ok', 'better', 'REGRESSED', LOST)]
    lines.append(f'{regressed} regressed, {len(rows) - regressed - len(skipped)} within '
                 f'tolerance or better, {len(skipped)} not compared'
                 + (' (missing on one side: a section not run or failed there)'
                    if skipped else ''))
    return '\n'.join(lines)


def compare(old_path: Path, new: Mapping[str, Any] | Path, out: TextIO | None = None) -> int:
    """Print the comparison of two reports; return 1 if a figure regressed, else 0.

    Raises
    ------
    ReportError
        A report cannot be read, is of another schema version, or only one is ``quick``.
    """
    out = out or sys.stdout
    old = load_report(old_path)
    new = load_report(new) if isinstance(new, (str, Path)) else new
    if bool(old.get('quick')) != bool(new.get('quick')):
        raise ReportError('one report is of --quick, the other not: their runs have other '
                          'lengths, the figures are not comparable')
    for label, report in (('old', old), ('new', new)):
        load = (report.get('load') or {})
        print(f'{label}: {report.get("started")} git {report.get("git_commit")} load '
              f'{_load_text(load.get("start"))} -> {_load_text(load.get("end"))}', file=out)
    rows = compare_figures(old, new)
    print(format_comparison(rows, colour=_is_tty(out)), file=out)
    return EXIT_REGRESSED if any(r.verdict in ('REGRESSED', LOST) for r in rows) else EXIT_OK


def _is_tty(out: TextIO) -> bool:
    try:
        return out.isatty() and os.environ.get('NO_COLOR') is None
    except (AttributeError, ValueError):
        return False


# --- the command ----------------------------------------------------------------------------

def _sections(text: str) -> list[str]:
    names = [s.strip() for s in text.split(',') if s.strip()]
    unknown = [s for s in names if s not in SECTIONS]
    if unknown:
        raise argparse.ArgumentTypeError(f'unknown section(s) {", ".join(unknown)}; '
                                         f'choose from {", ".join(SECTIONS)}')
    return names


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the options of ``auv-nacfb bench`` / ``python -m auv_nacfb.bench``."""
    parser.add_argument('--only', type=_sections, default=None, metavar='S1,S2',
                        help=f'run only these sections ({",".join(SECTIONS)})')
    parser.add_argument('--skip', type=_sections, default=[], metavar='S1,S2',
                        help='run every section but these')
    parser.add_argument('--quick', action='store_true',
                        help='short runs (20 s scenario, 300 chain steps, 3 s realtime, '
                        '10 s / 100 s bags): a smoke test, figures not comparable to a '
                        'full run')
    parser.add_argument('--repeat', type=int, default=None,
                        help='in-process runs per controller, best kept (default 3)')
    parser.add_argument('--out', type=Path, default=DEFAULT_OUT,
                        help=f'JSON report to write (default {DEFAULT_OUT})')
    parser.add_argument('--keep', type=Path, default=None,
                        help='keep the logs, bags and samples in this directory')
    parser.add_argument('--compare', nargs='+', type=Path, default=None,
                        metavar=('OLD.json', 'NEW.json'),
                        help='compare with OLD.json: NEW.json if given (nothing run), else '
                        'the figures of this run; exit 1 if one regressed beyond its '
                        'tolerance (docs/performance.md)')


def run_command(args: argparse.Namespace, out: TextIO | None = None,
                err: TextIO | None = None) -> int:
    """Run the benchmark (and/or the comparison) the parsed ``args`` ask for; exit code."""
    out, err = out or sys.stdout, err or sys.stderr
    prog = 'auv-nacfb bench'
    if args.compare is not None and len(args.compare) > 2:
        print(f'{prog}: --compare takes OLD.json and at most one NEW.json', file=err)
        return EXIT_USAGE
    try:
        if args.compare is not None:
            old = load_report(args.compare[0])     # refuse a bad OLD before measuring
            if len(args.compare) == 2:
                return compare(args.compare[0], args.compare[1], out)
            if bool(old.get('quick')) != args.quick:
                raise ReportError(f'{args.compare[0]} is {"" if old.get("quick") else "not "}'
                                  'of --quick, this run would be the other: not comparable')
        sections = [s for s in (args.only or SECTIONS) if s not in args.skip]
        if not sections:
            print(f'{prog}: no section left to run', file=err)
            return EXIT_USAGE
        with contextlib.ExitStack() as stack:
            work = args.keep or Path(stack.enter_context(
                tempfile.TemporaryDirectory(prefix='auv_nacfb_bench_')))
            work.mkdir(parents=True, exist_ok=True)
            report = run_benchmark(sections, settings(args.quick, args.repeat), work, out)
        write_report(report, args.out)
        print(f'wrote {args.out}', file=out)
        code = EXIT_OK
        if args.compare is not None:
            code = compare(args.compare[0], report, out)
        if report['errors']:
            print(f'{prog}: failed to measure: {", ".join(report["errors"])}', file=err)
            code = code or EXIT_SECTION_FAILED
        return code
    except ReportError as exc:
        print(f'{prog}: {exc}', file=err)
        return EXIT_USAGE


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m auv_nacfb.bench`` (``make bench``)."""
    parser = argparse.ArgumentParser(prog='python -m auv_nacfb.bench',
                                     description=__doc__.split('\n')[0])
    add_arguments(parser)
    return run_command(parser.parse_args(argv))


if __name__ == '__main__':
    raise SystemExit(main())
