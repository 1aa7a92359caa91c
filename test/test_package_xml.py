"""package.xml: valid format 3, and every module the package imports is a declared key."""

from __future__ import annotations

import ast
import re
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

from auv_nacfb import __version__

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_XML = ROOT / 'package.xml'
INSTALL_DOC = ROOT / 'docs' / 'install.md'

#: Top-level Python module -> the rosdep key or ROS package that provides it (docs/install.md
#: lists where each key is defined). ROS packages are their own key.
MODULE_KEYS = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'yaml': 'python3-yaml',
    'matplotlib': 'python3-matplotlib',
    'rosbags': 'python3-rosbags-pip',
    'mcap': 'mcap-ros2-support',           # mcap has no key; mcap-ros2-support pip-needs it
    'mcap_ros2': 'mcap-ros2-support',
    'pytest': 'python3-pytest',
    'catkin_pkg': 'python3-catkin-pkg',
    'setuptools': 'python3-setuptools',
    'websockets': 'python3-websockets',
    'tqdm': 'python3-tqdm',
    **{name: name for name in ('rclpy', 'ament_index_python', 'rcl_interfaces',
                               'builtin_interfaces', 'std_msgs', 'geometry_msgs', 'nav_msgs',
                               'rosgraph_msgs', 'visualization_msgs', 'diagnostic_msgs',
                               'sensor_msgs', 'tf2_msgs', 'foxglove_msgs')},
}
#: Modules with no rosdep key in ros/rosdistro: installed with pip from requirements.txt
#: (docs/install.md says so), and therefore not in package.xml.
NO_ROSDEP_KEY = {
    'pytest_rerunfailures': 'pytest-rerunfailures',
    'foxglove': 'foxglove-sdk',
    'dask': 'dask',
    'distributed': 'distributed',
    'pyarrow': 'pyarrow',
}


@pytest.fixture(scope='module')
def package():
    """Return the parsed package.xml and the warnings catkin_pkg gave while parsing it."""
    warnings: list[str] = []
    return parse_package(str(PACKAGE_XML), warnings=warnings), warnings


def keys(package, *kinds: str) -> set[str]:
    """Return the names of the dependencies of the given kinds (``'exec'``, ``'test'``, ...)."""
    return {dep.name for kind in kinds for dep in getattr(package, f'{kind}_depends')}


def third_party_imports(paths, local: set[str]) -> dict[str, set[str]]:
    """Return top-level module -> files, for every absolute import that is not stdlib/local.

    Imports inside functions (lazy ones) and under ``try`` count as well.
    """
    found: dict[str, set[str]] = {}
    for path in paths:
        for node in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split('.')[0]
                if top not in sys.stdlib_module_names and top not in local:
                    found.setdefault(top, set()).add(str(path.relative_to(ROOT)))
    return found


def contract_message_packages() -> set[str]:
    """Return the message packages of msg_defs/contract.yaml (imported by name at run time)."""
    text = (ROOT / 'msg_defs' / 'contract.yaml').read_text(encoding='utf-8')
    return set(re.findall(r'\btype:\s*([a-z][a-z0-9_]*)/msg/', text))


def undeclared(modules, declared: set[str]) -> list[str]:
    """Return a line for each module whose key is not in ``declared``."""
    problems = []
    for module in sorted(modules):
        if module in NO_ROSDEP_KEY:
            continue
        key = MODULE_KEYS.get(module)
        if key is None:
            problems.append(f'{module}: no rosdep key known (add it to MODULE_KEYS, '
                            'package.xml and docs/install.md)')
        elif key not in declared:
            problems.append(f'{module}: {key} is not declared in package.xml')
    return problems


def test_package_xml_is_a_valid_format_3_manifest(package):
    """catkin_pkg parses and validates it, with no warning; name and version match."""
    manifest, warnings = package
    manifest.validate()
    assert manifest.package_format == 3
    assert warnings == []
    assert manifest.name == 'auv_nacfb'
    assert manifest.version == __version__
    assert [e.content for e in manifest.exports if e.tagname == 'build_type'] == ['ament_python']


def test_every_module_the_package_imports_is_an_exec_depend(package):
    """Each third-party import of auv_nacfb/ (lazy ones too) and each contract message package."""
    modules = third_party_imports(sorted((ROOT / 'auv_nacfb').rglob('*.py')), {'auv_nacfb'})
    modules.update({name: {'msg_defs/contract.yaml'} for name in contract_message_packages()})
    assert {'numpy', 'rclpy', 'nav_msgs', 'rosbags', 'mcap_ros2'} <= set(modules)
    assert undeclared(modules, keys(package[0], 'exec')) == []


def test_every_module_the_tests_import_is_declared(package):
    """The tests may use the run-time keys, the build tools and the test_depend keys."""
    tests = sorted((ROOT / 'test').glob('*.py'))
    local = {'auv_nacfb', *(path.stem for path in tests)}
    modules = third_party_imports(tests, local)
    assert 'pytest' in modules
    assert undeclared(modules, keys(package[0], 'exec', 'test', 'buildtool')) == []


def test_the_pytest_plugins_the_configuration_needs_are_declared(package):
    """pytest.ini's ``timeout`` needs pytest-timeout; the DDS re-runs pytest-rerunfailures."""
    ini = (ROOT / 'pytest.ini').read_text(encoding='utf-8')
    assert re.search(r'^timeout\s*=', ini, re.MULTILINE)
    assert 'python3-pytest-timeout' in keys(package[0], 'test')
    requirements = (ROOT / 'requirements.txt').read_text(encoding='utf-8')
    for pip_name in NO_ROSDEP_KEY.values():
        assert re.search(rf'^{re.escape(pip_name)}==', requirements, re.MULTILINE), pip_name


def test_every_declared_key_has_its_source_in_the_install_doc(package):
    """docs/install.md's table names the rosdistro file and line of every declared key."""
    text = INSTALL_DOC.read_text(encoding='utf-8')
    table = dict(re.findall(r'^\| `([^`]+)` \| [^|]*\| ([^|]+) \|', text, re.MULTILINE))
    declared = keys(package[0], 'exec', 'test', 'buildtool', 'build')
    missing = sorted(key for key in declared if key not in table)
    assert missing == [], f'keys without a source in {INSTALL_DOC.name}: {missing}'
    for key in declared:
        assert re.search(r'(distribution|python|base)\.yaml:\d+', table[key]), (key, table[key])


def test_setup_py_test_extra_matches_the_test_depends():
    """setup.py's extras_require['test'] (what `colcon test` looks for) names pytest."""
    text = (ROOT / 'setup.py').read_text(encoding='utf-8')
    extra = re.search(r"'test': \[(.*?)\]", text, re.DOTALL)
    assert extra, 'setup.py declares no test extra: colcon test would run no test'
    names = set(re.findall(r"'([A-Za-z0-9_.-]+)'", extra.group(1)))
    assert {'pytest', 'pytest-timeout', 'pytest-rerunfailures', 'catkin-pkg'} <= names
