"""The package's shape: the core stays pure, and the ament packaging is consistent."""

import ast
import configparser
import pathlib
import runpy
import xml.etree.ElementTree as ET

import pytest
import setuptools

import auv_nacfb

ROOT = pathlib.Path(__file__).resolve().parents[1]
CORE = ROOT / 'auv_nacfb' / 'core'
BAG = ROOT / 'auv_nacfb' / 'bag'

# The core knows mathematics: no ROS, no message types, no files, no figures.
FORBIDDEN_IN_CORE = (
    'rclpy', 'std_msgs', 'geometry_msgs', 'nav_msgs', 'rosgraph_msgs', 'builtin_interfaces',
    'visualization_msgs', 'sensor_msgs', 'rosbags', 'mcap', 'mcap_ros2', 'yaml', 'matplotlib',
    # ... nor the package's outer rooms, which know those things.
    'auv_nacfb.ros', 'auv_nacfb.bag', 'auv_nacfb.config', 'auv_nacfb.contract',
    'auv_nacfb.plots', 'auv_nacfb.cli',
)
# The bag room reads and writes bytes (rosbags, mcap): no rclpy, no message packages, no nodes.
FORBIDDEN_IN_BAG = (
    'rclpy', 'rcl_interfaces', 'std_msgs', 'geometry_msgs', 'nav_msgs', 'rosgraph_msgs',
    'builtin_interfaces', 'visualization_msgs', 'sensor_msgs', 'tf2_msgs', 'auv_nacfb.ros',
)


def _absolute(module: str | None, level: int, path: pathlib.Path) -> str:
    """Resolve a (possibly relative) ``from`` import of the module at ``path``."""
    if level == 0:
        return module or ''
    # The package holding the module (for __init__.py, the package itself).
    package = list(path.relative_to(ROOT).parts[:-1])
    base = package[:len(package) - (level - 1)]
    return '.'.join([*base, module] if module else base)


def imported_modules(source: str, path: pathlib.Path) -> list[tuple[int, str]]:
    """Return ``(line, module)`` for every import in ``source``, relative ones resolved.

    ``importlib.import_module('x')`` and ``__import__('x')`` with a literal name count too.
    """
    found = []
    for node in ast.walk(ast.parse(source, filename=str(path))):
        if isinstance(node, ast.Import):
            found.extend((node.lineno, alias.name) for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = _absolute(node.module, node.level, path)
            found.append((node.lineno, base))
            found.extend((node.lineno, f'{base}.{alias.name}') for alias in node.names)
        elif isinstance(node, ast.Call) and node.args:
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else getattr(func, 'id', '')
            first = node.args[0]
            if name in ('import_module', '__import__') and isinstance(first, ast.Constant) \
                    and isinstance(first.value, str):
                found.append((node.lineno, first.value))
    return found


def forbidden_imports(source: str, path: pathlib.Path,
                      forbidden: tuple[str, ...] = FORBIDDEN_IN_CORE) -> list[str]:
    """Return 'file:line imports module' for each import of ``forbidden`` (the core's)."""
    shown = path.relative_to(ROOT)
    return [f'{shown}:{line} imports {module}'
            for line, module in imported_modules(source, path)
            if any(module == banned or module.startswith(f'{banned}.')
                   for banned in forbidden)]


def core_files() -> list[pathlib.Path]:
    """Return every Python file of auv_nacfb/core."""
    return sorted(CORE.rglob('*.py'))


def test_core_imports_no_ros_messages_files_or_figures():
    """No module of auv_nacfb/core imports ROS, message types, YAML, bags or plotting."""
    files = core_files()
    assert files, f'no Python files under {CORE}'
    violations = [violation for path in files
                  for violation in forbidden_imports(path.read_text(encoding='utf-8'), path)]
    assert not violations, 'auv_nacfb/core must stay pure:\n' + '\n'.join(violations)


def test_bag_imports_no_ros_nodes_or_message_packages():
    """No module of auv_nacfb/bag imports rclpy, message packages or auv_nacfb.ros."""
    files = sorted(BAG.rglob('*.py'))
    assert files, f'no Python files under {BAG}'
    violations = [violation for path in files
                  for violation in forbidden_imports(path.read_text(encoding='utf-8'), path,
                                                     FORBIDDEN_IN_BAG)]
    assert not violations, 'auv_nacfb/bag must not need ROS:\n' + '\n'.join(violations)


@pytest.mark.parametrize(('source', 'expected'), [
    ('import rclpy\n', 'imports rclpy'),
    ('import numpy as np\nfrom rclpy.node import Node\n', ':2 imports rclpy.node'),
    ('def f():\n    import yaml\n', ':2 imports yaml'),
    ('from geometry_msgs import msg\n', 'imports geometry_msgs'),
    ('from mcap.writer import Writer\n', 'imports mcap.writer'),
    ('import matplotlib.pyplot as plt\n', 'imports matplotlib.pyplot'),
    ('from .. import config\n', 'imports auv_nacfb.config'),
    ('from ..ros.conversions import to_odometry\n', 'imports auv_nacfb.ros.conversions'),
    ('import importlib\nimportlib.import_module("rclpy")\n', ':2 imports rclpy'),
])
def test_the_purity_check_catches_violations(source, expected):
    """The checker above flags each kind of forbidden import, with file and line."""
    violations = forbidden_imports(source, CORE / 'example.py')
    assert any(expected in violation for violation in violations), violations
    assert all(violation.startswith('auv_nacfb/core/example.py:') for violation in violations)


@pytest.mark.parametrize('source', [
    'import numpy as np\nfrom scipy.linalg import expm\n',
    'from auv_nacfb.core.errors import ConfigError\nfrom . import vehicle\n',
    'import rclpy_like_name_but_not_rclpy\n',
])
def test_the_purity_check_allows_the_core_its_own_tools(source):
    """numpy, scipy and the core's own modules are fine."""
    assert forbidden_imports(source, CORE / 'example.py') == []


def test_package_xml_is_format_3_ament_python_with_the_package_version():
    """package.xml parses, is format 3, builds as ament_python and has __version__."""
    root = ET.parse(ROOT / 'package.xml').getroot()
    assert root.tag == 'package'
    assert root.get('format') == '3'
    assert root.findtext('name') == 'auv_nacfb'
    assert root.findtext('version') == auv_nacfb.__version__
    assert root.findtext('export/build_type') == 'ament_python'
    exec_depends = {element.text for element in root.findall('exec_depend')}
    assert {'rclpy', 'std_msgs', 'geometry_msgs', 'nav_msgs', 'rosgraph_msgs'} <= exec_depends


@pytest.fixture(scope='module')
def setup_kwargs() -> dict:
    """Run setup.py with ``setuptools.setup`` replaced, returning its keyword arguments."""
    captured: dict = {}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(setuptools, 'setup', lambda **kwargs: captured.update(kwargs))
        patch.chdir(ROOT)
        namespace = runpy.run_path(str(ROOT / 'setup.py'), run_name='__main__')
    captured['_ROS_EXECUTABLES'] = namespace['ROS_EXECUTABLES']
    return captured


def test_setup_py_installs_the_ament_index_marker_and_package_xml(setup_kwargs):
    """data_files carry what `ros2 run` / the ament index need, and the files exist."""
    data_files = setup_kwargs['data_files']
    assert ('share/ament_index/resource_index/packages', ['resource/auv_nacfb']) in data_files
    assert ('share/auv_nacfb', ['package.xml']) in data_files
    for destination, files in data_files:
        assert destination.startswith('share/'), destination
        for name in files:
            assert (ROOT / name).is_file(), f'{name} is in data_files but does not exist'


def test_setup_py_version_and_name_match_the_package(setup_kwargs):
    """The wheel is called auv_nacfb and carries auv_nacfb.__version__."""
    assert setup_kwargs['name'] == 'auv_nacfb'
    assert setup_kwargs['version'] == auv_nacfb.__version__
    assert 'test' not in setup_kwargs['packages']
    assert 'auv_nacfb.core' in setup_kwargs['packages']


def test_console_scripts_point_at_existing_modules(setup_kwargs):
    """'auv-nacfb' and every ROS executable name a module:main of this package."""
    scripts = setup_kwargs['entry_points']['console_scripts']
    assert 'auv-nacfb = auv_nacfb.cli:main' in scripts
    for entry in setup_kwargs['_ROS_EXECUTABLES']:
        assert entry in scripts
        name, _, target = (part.strip() for part in entry.partition('='))
        module, _, function = target.partition(':')
        assert module.startswith('auv_nacfb.ros.') and function == 'main', entry
        module_path = ROOT.joinpath(*module.split('.')).with_suffix('.py')
        assert module_path.is_file(), f'{name}: {module_path} does not exist'


def test_setup_cfg_puts_executables_where_ros2_run_looks():
    """[develop] and [install] script dirs are lib/auv_nacfb, as ament_python expects."""
    parser = configparser.ConfigParser(interpolation=None)
    parser.read(ROOT / 'setup.cfg', encoding='utf-8')
    assert parser.get('develop', 'script_dir') == '$base/lib/auv_nacfb'
    assert parser.get('install', 'install_scripts') == '$base/lib/auv_nacfb'
    assert (ROOT / 'resource' / 'auv_nacfb').is_file()


# --- data flows one way: the import graph (docs/import_graph.py) ---------------------------

GRAPH_SCRIPT = ROOT / 'docs' / 'import_graph.py'
ORCHESTRATORS = ('auv_nacfb.experiment', 'auv_nacfb.sweep', 'auv_nacfb.cli', 'auv_nacfb.bench',
                 'auv_nacfb.bench_loop', 'auv_nacfb.remus_report', 'auv_nacfb.suite',
                 'auv_nacfb.tune', 'auv_nacfb.benchmark', 'auv_nacfb.ablation',
                 'auv_nacfb.noise_study', 'auv_nacfb.sweep_report')
#: The only ros/ modules that know bags: the recorder writes them, replay reads them, and
#: foxglove_bridge serves the bags' viewer topics (bag.viewer.LiveViewerTopics, the
#: recorder's) and schemas (bag.writer.ros2msg_schema) live, so that the live view and a
#: bag show the same thing.
ROS_BAG_USERS = ('auv_nacfb.ros.bag_recorder', 'auv_nacfb.ros.replay',
                 'auv_nacfb.ros.foxglove_bridge')


@pytest.fixture(scope='module')
def graph_tools() -> dict:
    """Load the functions of docs/import_graph.py."""
    return runpy.run_path(str(GRAPH_SCRIPT))


@pytest.fixture(scope='module')
def graph(graph_tools: dict) -> dict[str, set[str]]:
    """Build module -> imported package modules, of the package as it is."""
    return graph_tools['import_graph']()


def _in(module: str, prefixes: tuple[str, ...]) -> bool:
    return any(module == p or module.startswith(p + '.') for p in prefixes)


def arrows(graph: dict[str, set[str]], sources: tuple[str, ...],
           targets: tuple[str, ...], allowed: tuple[str, ...] = ()) -> list[str]:
    """List 'a -> b' for modules a under ``sources`` (not ``allowed``) importing ``targets``."""
    return [f'{a} -> {b}' for a in sorted(graph) for b in sorted(graph[a])
            if _in(a, sources) and not _in(a, allowed) and _in(b, targets)]


def test_bag_and_ros_never_import_the_orchestrators(graph) -> None:
    """bag/ and ros/ sit below experiment, sweep and cli (DESIGN.md section 2)."""
    bad = arrows(graph, ('auv_nacfb.bag', 'auv_nacfb.ros', 'auv_nacfb.core'), ORCHESTRATORS)
    assert not bad, 'imports run up to an orchestrator:\n' + '\n'.join(bad)


def test_only_the_recorder_replay_and_bridge_of_ros_know_bags(graph) -> None:
    """The nodes are thin adapters over core/: bag files are not their business."""
    bad = arrows(graph, ('auv_nacfb.ros',), ('auv_nacfb.bag',), allowed=ROS_BAG_USERS)
    assert not bad, 'ros/ modules importing bag/:\n' + '\n'.join(bad)
    assert arrows(graph, ROS_BAG_USERS, ('auv_nacfb.bag',)), 'the graph missed the bag users'


def test_the_core_imports_only_the_core(graph) -> None:
    """core/ imports nothing else of the package (test above: nothing of ROS either)."""
    bad = [line for line in arrows(graph, ('auv_nacfb.core',), ('auv_nacfb',))
           if not line.split(' -> ')[1].startswith('auv_nacfb.core')]
    assert not bad, '\n'.join(bad)


def test_no_import_cycles_and_no_arrow_up(graph, graph_tools) -> None:
    """The package's import graph has no cycle and no arrow from a lower room to a higher."""
    assert graph_tools['cycles'](graph) == []
    assert graph_tools['upward_arrows'](graph) == []


def test_the_cycle_finder_finds_cycles(graph_tools) -> None:
    """A two-module and a three-module loop are found; a chain is not a loop."""
    loops = graph_tools['cycles']({'a': {'b'}, 'b': {'a'}, 'c': {'d'}, 'd': {'e'},
                                   'e': {'c'}, 'f': {'a'}})
    assert loops == [['a', 'b'], ['c', 'd', 'e']]
    assert graph_tools['cycles']({'a': {'b'}, 'b': {'c'}, 'c': set()}) == []


def test_the_graph_sees_lazy_and_relative_imports(graph_tools, tmp_path) -> None:
    """Imports inside functions and relative ones are arrows too."""
    package = tmp_path / 'auv_nacfb'
    (package / 'sub').mkdir(parents=True)
    (package / '__init__.py').write_text('')
    (package / 'sub' / '__init__.py').write_text('')
    (package / 'sub' / 'low.py').write_text('def f():\n    from auv_nacfb import top\n')
    (package / 'top.py').write_text('from .sub import low\n')
    graph = graph_tools['import_graph'](tmp_path)
    assert graph['auv_nacfb.sub.low'] == {'auv_nacfb.top'}
    assert graph['auv_nacfb.top'] == {'auv_nacfb.sub.low'}
    assert graph_tools['cycles'](graph) == [['auv_nacfb.sub.low', 'auv_nacfb.top']]


def test_the_documented_import_graph_is_current(graph, graph_tools) -> None:
    """docs/import_graph.txt (and its picture) are regenerated with the code."""
    committed = (ROOT / 'docs' / 'import_graph.txt').read_text(encoding='utf-8').splitlines()
    assert [line for line in committed if not line.startswith('#')] == \
        graph_tools['edge_lines'](graph), 'run: make import-graph'
    assert (ROOT / 'docs' / 'import_graph.png').is_file()
