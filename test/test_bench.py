"""Tests of ``auv-nacfb bench`` (auv_nacfb/bench.py): the report, the comparison, the sections.

Nothing here asserts a wall time (machines are noisy): the sections run with fakes of the
measurements they call, except one short real run of the bare chain (auv_nacfb/bench_chain.py)
that checks it answered every step.
"""

from __future__ import annotations

import io
import json
import os
import sys
import types
from pathlib import Path

import pytest

from auv_nacfb import bench
from auv_nacfb.cli import main as cli_main

RED = '\033[31m'


def report_with(figures: dict, **extra) -> dict:
    """Return a minimal valid report holding ``figures`` ({name: (value, unit, better)})."""
    return dict({'schema': bench.SCHEMA, 'schema_version': bench.SCHEMA_VERSION,
                 'started': '2026-01-01T00:00:00+00:00', 'git_commit': 'abc',
                 'load': {'start': [0.5, 0.5, 0.5], 'end': [0.6, 0.5, 0.5]},
                 'figures': {name: bench.figure(value, unit, better, name)
                             for name, (value, unit, better) in figures.items()}}, **extra)


def write(path: Path, report: dict) -> Path:
    """Write ``report`` to ``path``; return the path."""
    bench.write_report(report, path)
    return path


class FakeProcesses:
    """Stands for bench_realtime.Processes inside a fake isolated_processes."""

    env = {'ROS_DOMAIN_ID': '177', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}


@pytest.fixture
def fake_domain(monkeypatch):
    """isolated_processes yields a FakeProcesses (no domain, no process)."""
    import contextlib

    from auv_nacfb import bench_realtime

    @contextlib.contextmanager
    def isolated(work):
        yield FakeProcesses()

    monkeypatch.setattr(bench_realtime, 'isolated_processes', isolated)


# --- the report file ------------------------------------------------------------------------

def test_report_round_trips_through_json(tmp_path, fake_domain, monkeypatch):
    """A report written by run_benchmark reads back equal, with schema, machine and load."""
    monkeypatch.setitem(bench.MEASURE, 'inprocess', lambda c, w, o: bench.Section(
        {'x': 1}, {'inprocess.nacfb.us_per_step': bench.figure(80.0, 'us/step', 'lower', 'x')}))
    report = bench.run_benchmark(['inprocess'], bench.settings(quick=True), tmp_path,
                                 io.StringIO())
    path = write(tmp_path / 'runs' / 'bench.json', report)
    back = bench.load_report(path)
    assert back == json.loads(json.dumps(report))
    assert back['schema_version'] == bench.SCHEMA_VERSION
    assert back['figures']['inprocess.nacfb.us_per_step'] == {
        'value': 80.0, 'unit': 'us/step', 'better': 'lower', 'label': 'x',
        'section': 'inprocess'}
    assert set(back['machine']) >= {'python', 'platform', 'cpus'}
    assert set(back['load']) == {'start', 'end'}
    assert back['started'] <= back['finished']
    assert back['sections']['inprocess']['x'] == 1


def test_a_figure_is_a_finite_number_or_none():
    """NaN and inf become None (JSON has neither); a direction other than higher/lower fails."""
    assert bench.figure(float('nan'), 'm', 'lower', 'x')['value'] is None
    assert bench.figure(3, 'm', 'higher', 'x')['value'] == 3.0
    with pytest.raises(ValueError, match='higher or lower'):
        bench.figure(1.0, 'm', 'smaller', 'x')


@pytest.mark.parametrize(('content', 'match'), [
    ('not json', 'cannot read a benchmark report'),
    ('{"figures": {}}', 'not an auv-nacfb bench report'),
    (json.dumps({'schema': bench.SCHEMA, 'schema_version': bench.SCHEMA_VERSION + 1,
                 'figures': {}}), f'schema_version {bench.SCHEMA_VERSION + 1}.*reads 1'),
    (json.dumps({'schema': bench.SCHEMA, 'schema_version': bench.SCHEMA_VERSION}),
     'no "figures"'),
])
def test_load_report_refuses_what_it_cannot_compare(tmp_path, content, match):
    """Unreadable, foreign, another schema version, no figures: a ReportError that says so."""
    path = tmp_path / 'old.json'
    path.write_text(content)
    with pytest.raises(bench.ReportError, match=match):
        bench.load_report(path)


# --- the comparison -------------------------------------------------------------------------

def test_tolerances_are_documented_and_ordered():
    """Each figure kind finds its row; the equivalence bound is absolute (1e-6 m)."""
    assert bench.tolerance('graph.composed.equivalence_m') == (0.0, 1e-6)
    assert bench.tolerance('inprocess.nacfb.stage_us.plant') == (0.30, 1.0)
    assert bench.tolerance('inprocess.nacfb.us_per_step') == (0.20, 0.0)
    doc = (Path(__file__).resolve().parents[1] / 'docs' / 'performance.md').read_text()
    for pattern, relative, _, _ in bench.TOLERANCES:
        shown = f'{round(100 * relative)} %' if relative else '-'
        assert f'| `{pattern}` | {shown} |' in doc, f'{pattern}: not as in docs/performance.md'


@pytest.mark.parametrize(('old', 'new', 'better', 'verdict'), [
    (100.0, 119.0, 'lower', 'ok'),          # 19 % slower: within the 20 %
    (100.0, 121.0, 'lower', 'REGRESSED'),
    (100.0, 70.0, 'lower', 'better'),
    (1000.0, 690.0, 'higher', 'REGRESSED'),  # graph steps/s: 30 %
    (1000.0, 710.0, 'higher', 'ok'),
    (1000.0, 1400.0, 'higher', 'better'),
])
def test_judge_applies_direction_and_tolerance(old, new, better, verdict):
    """Worse by more than the tolerance regresses, in the figure's direction."""
    name = 'inprocess.nacfb.us_per_step' if better == 'lower' else 'graph.separate.steps_per_s'
    assert bench._judge(name, old, new, 'u', better).verdict == verdict


def test_equivalence_regresses_only_past_the_bound():
    """3.6e-14 m -> 5e-7 m is fine; -> 2e-6 m regressed (an absolute bound, not a ratio)."""
    name = 'graph.separate.equivalence_m'
    assert bench._judge(name, 3.6e-14, 5e-7, 'm', 'lower').verdict == 'ok'
    assert bench._judge(name, 3.6e-14, 2e-6, 'm', 'lower').verdict == 'REGRESSED'
    # the bound holds whatever the old value: 0.9e-6 -> 1.1e-6 m is within 2x, yet above it
    assert bench._judge(name, 0.9e-6, 1.1e-6, 'm', 'lower').verdict == 'REGRESSED'


def test_cli_compare_exit_codes_and_marks(tmp_path, capsys):
    """Exit 0 without a regression, 1 with one (marked); no ANSI codes off a terminal."""
    old = write(tmp_path / 'old.json', report_with({
        'inprocess.nacfb.us_per_step': (80.0, 'us/step', 'lower'),
        'graph.separate.steps_per_s': (1000.0, 'steps/s', 'higher')}))
    same = write(tmp_path / 'same.json', report_with({
        'inprocess.nacfb.us_per_step': (85.0, 'us/step', 'lower'),
        'graph.separate.steps_per_s': (950.0, 'steps/s', 'higher')}))
    worse = write(tmp_path / 'worse.json', report_with({
        'inprocess.nacfb.us_per_step': (120.0, 'us/step', 'lower'),
        'graph.separate.steps_per_s': (990.0, 'steps/s', 'higher')}))
    assert cli_main(['bench', '--compare', str(old), str(same)]) == bench.EXIT_OK
    out = capsys.readouterr().out
    assert '0 regressed' in out and 'REGRESSED' not in out
    assert cli_main(['bench', '--compare', str(old), str(worse)]) == bench.EXIT_REGRESSED
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith('inprocess.nacfb.us_per_step'))
    assert 'REGRESSED' in line and '1.500' in line
    assert '1 regressed' in out
    assert RED not in out


def test_compare_marks_regressions_red_on_a_terminal(tmp_path, monkeypatch):
    """On a tty the regression is red; missing figures are listed, not regressions."""
    class Tty(io.StringIO):
        def isatty(self):
            return True

    old = write(tmp_path / 'old.json', report_with({
        'memory.peak_rss_2000s_mb': (1000.0, 'MiB', 'lower'),
        'bags.growth_ratio': (1.6, '1', 'lower')}))
    new = write(tmp_path / 'new.json', report_with({
        'memory.peak_rss_2000s_mb': (1200.0, 'MiB', 'lower'),
        'realtime.latency_p50_ms': (1.0, 'ms', 'lower')}))
    stream = Tty()
    monkeypatch.delenv('NO_COLOR', raising=False)
    assert bench.compare(old, new, stream) == bench.EXIT_REGRESSED
    text = stream.getvalue()
    assert f'{RED}REGRESSED' in text
    assert 'bags.growth_ratio' in text and 'missing in NEW' in text
    assert 'missing in OLD' in text
    assert '2 not compared' in text and 'a section not run or failed there' in text


def test_missing_figures_alone_do_not_fail(tmp_path, capsys):
    """A figure only one side has is reported clearly and exits 0."""
    old = write(tmp_path / 'old.json', report_with({'bags.growth_ratio': (1.6, '1', 'lower')}))
    new = write(tmp_path / 'new.json', report_with({}))
    assert cli_main(['bench', '--compare', str(old), str(new)]) == bench.EXIT_OK
    assert 'missing in NEW' in capsys.readouterr().out


def test_unit_change_is_not_compared(tmp_path, capsys):
    """A figure whose unit changed is not judged (the numbers do not mean the same)."""
    old = write(tmp_path / 'old.json', report_with({'memory.peak': (1.0, 'GiB', 'lower')}))
    new = write(tmp_path / 'new.json', report_with({'memory.peak': (900.0, 'MiB', 'lower')}))
    assert cli_main(['bench', '--compare', str(old), str(new)]) == bench.EXIT_OK
    assert 'unit or direction changed (GiB lower -> MiB lower)' in capsys.readouterr().out


def test_cli_compare_refuses_another_schema_version(tmp_path, capsys):
    """Exit 2 with the reason, nothing compared, before anything is measured."""
    old = write(tmp_path / 'old.json', report_with({}, schema_version=0))
    new = write(tmp_path / 'new.json', report_with({}))
    assert cli_main(['bench', '--compare', str(old), str(new)]) == bench.EXIT_USAGE
    err = capsys.readouterr().err
    assert 'schema_version 0' in err and 'not comparable' in err
    assert cli_main(['bench', '--compare', str(old)]) == bench.EXIT_USAGE   # before a run
    assert cli_main(['bench', '--compare', str(new), str(new), str(new)]) == bench.EXIT_USAGE


def test_quick_and_full_reports_are_not_compared(tmp_path, capsys):
    """A --quick report against a full one: exit 2, the reason said."""
    old = write(tmp_path / 'old.json', report_with({}, quick=False))
    new = write(tmp_path / 'new.json', report_with({}, quick=True))
    assert cli_main(['bench', '--compare', str(old), str(new)]) == bench.EXIT_USAGE
    assert 'one report is of --quick' in capsys.readouterr().err
    assert cli_main(['bench', '--quick', '--compare', str(old)]) == bench.EXIT_USAGE  # no run
    assert 'is not of --quick' in capsys.readouterr().err


def test_cli_rejects_unknown_sections(capsys):
    """--only / --skip take section names; an unknown one is a usage error (exit 2)."""
    with pytest.raises(SystemExit) as stop:
        cli_main(['bench', '--only', 'inprocess,warp'])
    assert stop.value.code == 2
    assert 'unknown section(s) warp' in capsys.readouterr().err


# --- the orchestration, with fakes ----------------------------------------------------------

def test_inprocess_section_reports_every_controller_and_stage(monkeypatch):
    """measure_loop's answer becomes figures per controller and per stage, all printed."""
    calls = []

    def measure_loop(scenario, controllers=(), repeat=3):
        calls.append((scenario.sim.duration, tuple(controllers), repeat))
        return {name: {'cpu_s': 0.5, 'wall_s': 0.5, 'us_per_step': 25.0, 'first_run_s': 0.9,
                       'stages_us': {'plant': 6.0, 'guidance': 4.0, 'controller': 12.0,
                                     'logging': 2.0, 'other': 1.0}}
                for name in controllers}

    monkeypatch.setitem(sys.modules, 'auv_nacfb.bench_loop',
                        types.SimpleNamespace(measure_loop=measure_loop))
    out = io.StringIO()
    section = bench.measure_inprocess(bench.settings(quick=True, repeat=2), out)
    assert calls == [(20.0, bench.CONTROLLERS, 2)]
    for name in bench.CONTROLLERS:
        assert section.figures[f'inprocess.{name}.us_per_step']['value'] == 25.0
        assert section.figures[f'inprocess.{name}.stage_us.controller']['value'] == 12.0
        assert section.figures[f'inprocess.{name}.first_run_s']['unit'] == 's'
    text = out.getvalue()
    assert 'auv_nacfb.bench_loop.measure_loop' in text
    assert text.count('      12.0') == 3


def fake_summary(rate: float, arrangement: str, equivalence: float = 3.6e-14):
    """Return a RunSummary-like result of graph_demo."""
    return types.SimpleNamespace(status='ok', metrics={
        'graph': {'steps_per_s': rate, 'arrangement': arrangement},
        'equivalence': {'max_position_difference_m': equivalence, 'rows_compared': 20001},
        'wall_time_s': {'graph': 99.0}})


def test_graph_section_measures_the_floor_around_each_arrangement(tmp_path, fake_domain,
                                                                  monkeypatch):
    """Floor, separate, floor, composed, floor; ratios to the floor median; isolated domain."""
    from auv_nacfb import experiment
    order, floors = [], iter([1000.0, 1200.0, 1100.0])

    def run_chain(procs, steps, warmup, work, index=0, executor='events'):
        order.append('floor')
        return {'steps_per_s': next(floors), 'resends': 0,
                'cpu_us_per_step_by_role': {'plant': 300.0}}

    def graph_demo(out, controller='nacfb', figures=True, stream=None, overwrite=True,
                   live=False, arrangement='separate', duration=None):
        order.append(arrangement)
        assert figures is False and stream is not None
        assert os.environ['ROS_DOMAIN_ID'] == '177'
        return fake_summary({'separate': 275.0, 'composed': 1100.0}[arrangement], arrangement)

    monkeypatch.setattr(bench, 'run_chain', run_chain)
    monkeypatch.setattr(experiment, 'graph_demo', graph_demo)
    monkeypatch.setenv('ROS_DOMAIN_ID', '3')
    out = io.StringIO()
    section = bench.measure_graph(bench.settings(), tmp_path, out)
    assert order == ['floor', 'separate', 'floor', 'composed', 'floor']
    assert os.environ['ROS_DOMAIN_ID'] == '3'      # restored
    f = section.figures
    assert f['graph.floor.steps_per_s']['value'] == 1100.0
    assert f['graph.separate.ratio_to_floor']['value'] == pytest.approx(0.25)
    assert f['graph.composed.ratio_to_floor']['value'] == pytest.approx(1.0)
    assert f['graph.composed.equivalence_m']['value'] == 3.6e-14
    assert f['graph.separate.steps_per_s']['better'] == 'higher'
    assert 'runs 1000, 1200, 1100' in out.getvalue()
    assert not section.errors


def test_a_failed_arrangement_is_an_error_and_the_rest_is_kept(tmp_path, fake_domain,
                                                                monkeypatch):
    """graph_demo raising for one arrangement: that one FAILED, the others measured."""
    from auv_nacfb import experiment

    def graph_demo(out, controller='nacfb', figures=True, stream=None, overwrite=True,
                   live=False, arrangement='separate', duration=None):
        if arrangement == 'composed':
            raise RuntimeError('the node graph did not finish cleanly')
        return fake_summary(300.0, arrangement)

    monkeypatch.setattr(bench, 'run_chain', lambda *a, **k: {
        'steps_per_s': 1000.0, 'resends': 0, 'cpu_us_per_step_by_role': {}})
    monkeypatch.setattr(experiment, 'graph_demo', graph_demo)
    section = bench.measure_graph(bench.settings(), tmp_path, io.StringIO())
    assert 'graph.separate.ratio_to_floor' in section.figures
    assert 'graph.composed.steps_per_s' not in section.figures
    assert 'did not finish cleanly' in section.errors['graph.composed']


def test_bag_values_read_bag_figures_answer():
    """Bytes per simulated second per duration and the longest run's RSS, as documented."""
    raw = {'bag_bytes_per_sim_s': {'200': 2.0e5, '2000': 2.1e5},
           'peak_rss_longest_bytes': 250.0 * 2 ** 20}
    per_s, rss = bench.bag_values(raw, (200.0, 2000.0))
    assert per_s == {200.0: 2.0e5, 2000.0: 2.1e5}
    assert rss == 250.0 * 2 ** 20


def test_bag_values_say_which_keys_they_found():
    """A figure not found: a KeyError listing the keys there are."""
    with pytest.raises(KeyError, match="no bag_bytes_per_sim_s for '2000'.*'size'"):
        bench.bag_values({'bag_bytes_per_sim_s': {'200': 1.0}, 'size': 3}, (200.0, 2000.0))


def test_bags_and_memory_share_one_call_of_bag_figures(tmp_path, monkeypatch):
    """Both sections from one bag_figures call; growth ratio long / short."""
    calls = []

    def bag_figures(durations=(200, 2000)):
        calls.append(tuple(durations))
        return {'bag_bytes_per_sim_s': {f'{d:g}': 1000.0 * (1 + d / 2000) for d in durations},
                'peak_rss_longest_bytes': 123.0 * 2 ** 20}

    monkeypatch.setitem(sys.modules, 'auv_nacfb.bag.bench',
                        types.SimpleNamespace(bag_figures=bag_figures))
    out = io.StringIO()
    report = bench.run_benchmark(['bags', 'memory'], bench.settings(), tmp_path, out)
    assert calls == [(200.0, 2000.0)]
    f = report['figures']
    assert f['bags.growth_ratio']['value'] == pytest.approx(2.0 / 1.1)
    assert f['memory.peak_rss_2000s_mb'] == {'value': 123.0, 'unit': 'MiB', 'better': 'lower',
                                             'label': 'peak RSS of a 2000 s auv-nacfb sim',
                                             'section': 'memory'}
    assert f['bags.bytes_per_sim_s.200s']['section'] == 'bags'
    assert report['sections']['memory']['same_runs_as'] == 'bags'
    assert '(d) bags' in out.getvalue() and '(e) memory' in out.getvalue()


def test_a_failing_section_is_reported_and_the_others_run(tmp_path, monkeypatch):
    """One section raising: its error in the report, exit 3, the next section still runs."""
    def broken(config, work, out):
        raise RuntimeError('plant_sim ended with 5 without samples')

    monkeypatch.setitem(bench.MEASURE, 'realtime', broken)
    monkeypatch.setitem(bench.MEASURE, 'inprocess', lambda c, w, o: bench.Section(
        {}, {'inprocess.smc.cpu_s': bench.figure(0.4, 's', 'lower', 'x')}))
    out, err = io.StringIO(), io.StringIO()
    args = types.SimpleNamespace(compare=None, only=['realtime', 'inprocess'], skip=[],
                                 quick=True, repeat=None, out=tmp_path / 'b.json',
                                 keep=tmp_path / 'work')
    assert bench.run_command(args, out, err) == bench.EXIT_SECTION_FAILED
    report = bench.load_report(tmp_path / 'b.json')
    assert report['errors'] == {'realtime': 'RuntimeError: plant_sim ended with 5 without '
                                            'samples'}
    assert report['sections_run'] == ['inprocess', 'realtime']   # the SECTIONS order
    assert 'inprocess.smc.cpu_s' in report['figures']
    assert '(realtime) FAILED' in out.getvalue() and 'failed to measure: realtime' in \
        err.getvalue()


def test_run_then_compare_in_one_command(tmp_path, monkeypatch):
    """--compare OLD alone: measure, write, then compare with what was measured."""
    monkeypatch.setitem(bench.MEASURE, 'inprocess', lambda c, w, o: bench.Section(
        {}, {'inprocess.nacfb.us_per_step': bench.figure(200.0, 'us/step', 'lower', 'x')}))
    old = write(tmp_path / 'old.json', report_with({
        'inprocess.nacfb.us_per_step': (80.0, 'us/step', 'lower')}, quick=True))
    out = io.StringIO()
    args = types.SimpleNamespace(compare=[old], only=['inprocess'], skip=[], quick=True,
                                 repeat=None, out=tmp_path / 'new.json', keep=tmp_path / 'w')
    assert bench.run_command(args, out, io.StringIO()) == bench.EXIT_REGRESSED
    assert (tmp_path / 'new.json').is_file()
    assert 'REGRESSED' in out.getvalue()


def test_interleave_puts_floor_runs_around_the_arrangements():
    """Three floor runs: before, between and after two arrangements; one: before only."""
    assert bench._interleave(3, ('a', 'b')) == ['floor', 'a', 'floor', 'b', 'floor']
    assert bench._interleave(1, ('a', 'b')) == ['floor', 'a', 'b']
    assert bench._interleave(4, ('a',)) == ['floor', 'floor', 'a', 'floor', 'floor']


# --- the bare chain, for real ---------------------------------------------------------------

def test_bench_chain_imports_nothing_of_the_package():
    """The floor must not include our code: only rclpy, message packages, numpy, stdlib."""
    import ast
    tree = ast.parse(bench.CHAIN.read_text(encoding='utf-8'))
    roots = {alias.name.split('.')[0] for node in ast.walk(tree)
             if isinstance(node, ast.Import) for alias in node.names}
    roots |= {node.module.split('.')[0] for node in ast.walk(tree)
              if isinstance(node, ast.ImportFrom) and node.module}
    assert roots <= {'__future__', 'argparse', 'json', 'sys', 'time', 'numpy', 'rclpy',
                     'geometry_msgs', 'nav_msgs', 'rosgraph_msgs', 'std_msgs'}, roots


@pytest.mark.ros
def test_bare_chain_answers_every_step(tmp_path):
    """200 timed steps after 20: the plant got the wrench of every one; all processes gone."""
    from auv_nacfb.bench_realtime import isolated_processes
    with isolated_processes(tmp_path) as procs:
        try:
            figures = bench.run_chain(procs, 200, 20, tmp_path)
        finally:
            started = [popen for _, popen in procs.started]
    assert all(popen.poll() is not None for popen in started)
    assert len(started) == 3
    assert figures['answered'] == figures['total'] == 220
    assert figures['steps'] == 200 and figures['warmup'] == 20
    assert figures['steps_per_s'] > 0
    assert set(figures['cpu_us_per_step_by_role']) == {'plant', 'guidance', 'controller'}


def test_a_figure_lost_by_a_section_that_ran_is_a_regression(tmp_path, capsys):
    """NEW ran the graph section but has no composed rate (it failed): exit 1, not a skip."""
    old = write(tmp_path / 'old.json', report_with({
        'graph.composed.steps_per_s': (1300.0, 'steps/s', 'higher'),
        'bags.growth_ratio': (1.0, '1', 'lower')}))
    new = write(tmp_path / 'new.json', report_with(
        {}, sections={'graph': {}}, errors={'graph.composed': 'the graph did not finish'}))
    assert cli_main(['bench', '--compare', str(old), str(new)]) == bench.EXIT_REGRESSED
    out = capsys.readouterr().out
    assert 'graph.composed.steps_per_s' in out and 'lost: the section ran without it' in out
    assert 'missing in NEW' in out          # bags did not run in NEW: not compared
