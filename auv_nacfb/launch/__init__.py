"""Run a ROS 2 YAML launch file without the ``launch`` package (``auv-nacfb launch``).

The PyPI wheels of ROS 2 have no ``launch``/``ros2 launch``; this module reads the subset
of the ROS 2 YAML launch format (launch_yaml frontend, launch_ros ``node``) that the
package's launch files use, starts one process per node and supervises them. The same
file runs unchanged with ``ros2 launch auv_nacfb <file>`` on a full ROS 2 install.

Supported subset
----------------
A file is a mapping with one key, ``launch``, holding a list of entries, each a mapping
with exactly one key:

``arg``: ``name`` (required), ``default``, ``description``, ``choice`` (a list of
    ``{value: ...}``, as launch's DeclareLaunchArgument). An arg without ``default`` must
    be given on the command line as ``name:=value``.
``node``: ``pkg``, ``exec`` (required); ``name``, ``namespace``, ``output``
    (``screen`` or ``both``: output is always streamed, prefixed ``[name]``; no log
    files), ``param`` (a list of ``{from: FILE}`` -> ``--params-file FILE`` and
    ``{name: N, value: V}`` -> ``-p N:=V``, in order), ``remap`` (a list of
    ``{from: A, to: B}`` -> ``-r A:=B``), ``args`` and ``ros_args`` (strings split like a
    shell), ``on_exit`` (only ``shutdown``), ``sigterm_timeout`` and ``sigkill_timeout``
    (s, defaults 5 and 5, as launch).

Substitutions, in any string value: ``$(var NAME)`` (a declared arg) and
``$(find-pkg-share PKG)`` (for ``auv_nacfb``: the source tree or the installed share
directory, see :func:`auv_nacfb.config.find_share_file`; another package through the
ament index). Nested substitutions are not supported.

Anything else (``include``, ``group``, ``executable``, ``let``, ``set_env``, ``if``/
``unless``, other node keys, other substitutions) is an error naming the file, the entry
and the key: exit code 2.

Executables: ``pkg: auv_nacfb, exec: X`` is ``<sys.prefix>/lib/auv_nacfb/X`` if present,
else the console script ``<sys.prefix>/bin/X``. A node runs as
``X [args] --ros-args -r __node:=NAME [-r __ns:=NS] [--params-file F | -p N:=V ...]
[-r A:=B ...] [ros_args]``, in its own process group (a terminal's Ctrl-C reaches only
the launcher, which then stops the nodes in order).

Supervision and exit codes
--------------------------
Nodes start in file order and stop in reverse file order (list the recorder first so it
stops last and the bag holds everything), one at a time: SIGINT, ``sigterm_timeout`` s
of grace, SIGTERM, ``sigkill_timeout`` s, then SIGKILL (to the node's own process group).
Signals go to the PIDs the launcher started, never by name. The launch ends when

* a node marked ``on_exit: shutdown`` exits (end of the scenario: plant_sim exits 0 at
  ``sim.duration``): exit code 0 if it exited 0 and every other node stopped on SIGINT
  with code 0, else 1 (the nodes that did not are named);
* any other node exits by itself (a death): exit code 1, naming it and its exit code;
* the launcher gets SIGINT (exit code 130) or SIGTERM (143). A second signal during
  the shutdown skips the remaining grace periods.

Exit code 2: a usage or launch file error (nothing is started), or an executable that
cannot be started.

This differs from ``ros2 launch``, which keeps going when a node without ``on_exit``
dies and stops every process at once; ``on_exit: shutdown`` means the same in both.

Fast DDS shared memory
----------------------
A node killed by a signal leaves its Fast DDS shared-memory files in ``/dev/shm``. Their
names carry no PID (``fastdds_<16 hex>``, ``fastdds_port<N>``, each with an ``_el`` lock
file, and ``sem.fastdds_port<N>_mutex``), so the launcher records which ``_el`` lock
files each child holds open (``/proc/<pid>/fd``, refreshed while it runs and just before
a SIGKILL). After a child ended by a signal, a segment of its own is removed only if
its lock file is no longer locked (``flock``) by any process, the test ``fastdds shm
clean`` uses. Nothing else in ``/dev/shm`` is touched.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

import yaml

from auv_nacfb.launch.fastdds_shm import clean_fastdds_segments, fastdds_locks_of

PACKAGE_NAME = 'auv_nacfb'
EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_USAGE = 2
EXIT_SIGINT = 128 + signal.SIGINT    # 130
EXIT_SIGTERM = 128 + signal.SIGTERM  # 143
DEFAULT_SIGTERM_TIMEOUT = 5.0  # s, as launch's ExecuteProcess
DEFAULT_SIGKILL_TIMEOUT = 5.0  # s
POLL_INTERVAL = 0.05           # s, how often the supervisor looks at its children
SHM_REFRESH_INTERVAL = 1.0     # s, how often it re-reads the children's /dev/shm files
ESCALATED_GRACE = 0.2          # s, grace after a second launcher signal

ENTRY_KINDS = ('arg', 'node')
ARG_KEYS = ('name', 'default', 'description', 'choice')
NODE_KEYS = ('pkg', 'exec', 'name', 'namespace', 'output', 'param', 'remap', 'args',
             'ros_args', 'on_exit', 'sigterm_timeout', 'sigkill_timeout')
OUTPUT_VALUES = ('screen', 'both')
SUBSTITUTIONS = ('var', 'find-pkg-share')
_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
_PARAM_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$')


class LaunchError(Exception):
    """A launch file or command line the runner cannot accept (exit code 2)."""


@dataclass(frozen=True)
class ArgSpec:
    """A declared launch argument."""

    name: str
    default: str | None
    description: str
    choices: tuple[str, ...] = ()


@dataclass(frozen=True)
class NodeSpec:
    """One ``node`` entry, substitutions resolved.

    ``params`` holds ``('file', path)`` and ``('value', name, text)`` items in file order;
    ``text`` is the value as a YAML string for ``-p name:=text``.
    """

    package: str
    executable: str
    name: str
    namespace: str | None = None
    params: tuple[tuple[str, ...], ...] = ()
    remaps: tuple[tuple[str, str], ...] = ()
    args: tuple[str, ...] = ()
    ros_args: tuple[str, ...] = ()
    on_exit_shutdown: bool = False
    sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT
    sigkill_timeout: float = DEFAULT_SIGKILL_TIMEOUT

    def ros_arguments(self) -> list[str]:
        """Return the ``--ros-args ...`` part of the command line."""
        out = ['--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            out += ['-r', f'__ns:={self.namespace}']
        for item in self.params:
            if item[0] == 'file':
                out += ['--params-file', item[1]]
            else:
                out += ['-p', f'{item[1]}:={item[2]}']
        for source, target in self.remaps:
            out += ['-r', f'{source}:={target}']
        return out + list(self.ros_args)

    def command(self, executable_path: str | Path) -> list[str]:
        """Return the full command line with ``executable_path`` as argv[0]."""
        return [str(executable_path), *self.args, *self.ros_arguments()]


@dataclass(frozen=True)
class LaunchDescription:
    """A parsed launch file: its arguments (resolved values) and nodes."""

    path: Path
    args: tuple[ArgSpec, ...]
    values: Mapping[str, str]
    nodes: tuple[NodeSpec, ...]


# --- parsing ---------------------------------------------------------------------------------

class _Context:
    """Where in the file we are, for error messages, and the values of the args."""

    def __init__(self, path: Path, overrides: Mapping[str, str], listing: bool = False) -> None:
        self.path = path
        self.overrides = dict(overrides)
        self.values: dict[str, str] = {}
        self.listing = listing  # --show-args: required args and choices are not checked

    def error(self, where: str, message: str) -> LaunchError:
        return LaunchError(f'{self.path}: {where}: {message}')


def _find_pkg_share(package: str) -> Path:
    if package == PACKAGE_NAME:
        from auv_nacfb.config import find_share_file
        return find_share_file('package.xml').parent
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:
        raise LookupError(f'package {package!r}: no ament index here '
                          '(ament_index_python is not installed)') from None
    try:
        return Path(get_package_share_directory(package))
    except Exception as exc:  # PackageNotFoundError, ValueError
        raise LookupError(f'package {package!r} not found in the ament index ({exc})') from None


def _substitute(text: str, ctx: _Context, where: str) -> str:
    """Resolve ``$(var X)`` and ``$(find-pkg-share P)`` in ``text``."""
    out: list[str] = []
    pos = 0
    while True:
        start = text.find('$(', pos)
        if start < 0:
            out.append(text[pos:])
            return ''.join(out)
        end = text.find(')', start)
        if end < 0:
            raise ctx.error(where, f'unterminated substitution in {text!r}')
        body = text[start + 2:end]
        if '$(' in body:
            raise ctx.error(where, f'nested substitutions are not supported: {text!r}')
        words = body.split()
        if not words or words[0] not in SUBSTITUTIONS:
            kind = words[0] if words else ''
            raise ctx.error(where, f'unsupported substitution $({kind} ...) in {text!r}; '
                            f'supported: {", ".join(f"$({s} ...)" for s in SUBSTITUTIONS)}')
        if len(words) != 2:
            raise ctx.error(where, f'$({words[0]} ...) takes one argument, got {text!r}')
        if words[0] == 'var':
            if words[1] not in ctx.values:
                raise ctx.error(where, f'$(var {words[1]}): no such launch argument declared '
                                f'before this entry (declared: {sorted(ctx.values) or "none"})')
            value = ctx.values[words[1]]
        else:
            try:
                value = str(_find_pkg_share(words[1]))
            except (LookupError, FileNotFoundError) as exc:
                raise ctx.error(where, f'$(find-pkg-share {words[1]}): {exc}') from None
        out.append(text[pos:start])
        out.append(value)
        pos = end + 1


def _string(value: Any, ctx: _Context, where: str, key: str) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int, float)):
        raise ctx.error(where, f"key '{key}' must be a string, got {value!r}")
    return _substitute(str(value), ctx, f"{where}, key '{key}'")


def _mapping(value: Any, ctx: _Context, where: str, allowed: Sequence[str]) -> dict:
    if not isinstance(value, dict):
        raise ctx.error(where, f'must be a mapping of keys, got {value!r}')
    unknown = [str(key) for key in value if key not in allowed]
    if unknown:
        raise ctx.error(where, f"unsupported key '{unknown[0]}' (supported keys: "
                        f'{", ".join(allowed)})')
    return value


def _list_of_mappings(value: Any, ctx: _Context, where: str) -> list[dict]:
    if not isinstance(value, list) or not all(isinstance(item, dict) for item in value):
        raise ctx.error(where, f'must be a list of mappings, got {value!r}')
    return value


def _parse_arg(body: Any, ctx: _Context, where: str) -> ArgSpec:
    body = _mapping(body, ctx, where, ARG_KEYS)
    if 'name' not in body:
        raise ctx.error(where, "missing required key 'name'")
    name = body['name']
    if not isinstance(name, str) or not _NAME.match(name):
        raise ctx.error(where, f"key 'name': {name!r} is not a valid argument name")
    where = f"{where} '{name}'"
    if name in ctx.values:
        raise ctx.error(where, 'declared twice')
    default = None if body.get('default') is None else _string(body['default'], ctx, where,
                                                              'default')
    description = str(body.get('description', ''))
    choices: tuple[str, ...] = ()
    if 'choice' in body:
        items = _list_of_mappings(body['choice'], ctx, f"{where}, key 'choice'")
        for item in items:
            _mapping(item, ctx, f"{where}, key 'choice'", ('value',))
        choices = tuple(_string(item.get('value'), ctx, f"{where}, key 'choice'", 'value')
                        for item in items)
    value = ctx.overrides.pop(name, default)
    if ctx.listing:
        value = '' if value is None else value
    elif value is None:
        raise ctx.error(where, f'no default: give it on the command line, {name}:=VALUE')
    if choices and value not in choices and not ctx.listing:
        raise ctx.error(where, f'value {value!r} is not one of the choices {list(choices)}')
    ctx.values[name] = value
    return ArgSpec(name, default, description, choices)


def format_parameter(value: Any) -> str:
    """Format a launch ``param`` value as the YAML text of ``-p name:=text``.

    Strings pass as they are (rcl types them as YAML, as launch_ros does for the result
    of a substitution); numbers, booleans and lists are written in YAML flow form.
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if value == value and abs(value) != float('inf') else (
            '.nan' if value != value else ('.inf' if value > 0 else '-.inf'))
    if isinstance(value, str):
        return value
    if isinstance(value, list) and value and all(
            isinstance(item, (bool, int, float, str)) for item in value):
        return '[' + ', '.join(format_parameter(item) if not isinstance(item, str)
                               else json.dumps(item) for item in value) + ']'
    raise TypeError(f'{value!r}')


def _parse_params(value: Any, ctx: _Context, where: str) -> tuple[tuple[str, ...], ...]:
    where = f"{where}, key 'param'"
    params: list[tuple[str, ...]] = []
    for index, item in enumerate(_list_of_mappings(value, ctx, where)):
        here = f'{where}[{index}]'
        if 'from' in item:
            _mapping(item, ctx, here, ('from',))
            path = _string(item['from'], ctx, here, 'from')
            if not ctx.listing and not Path(path).is_file():
                raise ctx.error(here, f'parameter file {path} does not exist')
            params.append(('file', path))
            continue
        if 'param' in item:
            raise ctx.error(here, "nested parameter groups ('param' inside 'param') are not "
                            'supported; use a dotted name')
        _mapping(item, ctx, here, ('name', 'value'))
        if 'name' not in item or 'value' not in item:
            raise ctx.error(here, 'expected {from: FILE} or {name: N, value: V}')
        name = _string(item['name'], ctx, here, 'name')
        if not _PARAM_NAME.match(name):
            raise ctx.error(here, f"key 'name': {name!r} is not a parameter name")
        raw = item['value']
        if isinstance(raw, str):
            raw = _substitute(raw, ctx, f"{here}, key 'value'")
        elif isinstance(raw, list):
            raw = [_substitute(v, ctx, f"{here}, key 'value'") if isinstance(v, str) else v
                   for v in raw]
        try:
            text = format_parameter(raw)
        except TypeError:
            raise ctx.error(here, f"key 'value': {raw!r} is not a parameter value (a "
                            'scalar or a non-empty list of scalars)') from None
        params.append(('value', name, text))
    return tuple(params)


def _parse_remaps(value: Any, ctx: _Context, where: str) -> tuple[tuple[str, str], ...]:
    where = f"{where}, key 'remap'"
    remaps = []
    for index, item in enumerate(_list_of_mappings(value, ctx, where)):
        here = f'{where}[{index}]'
        _mapping(item, ctx, here, ('from', 'to'))
        if 'from' not in item or 'to' not in item:
            raise ctx.error(here, 'expected {from: A, to: B}')
        remaps.append((_string(item['from'], ctx, here, 'from'),
                       _string(item['to'], ctx, here, 'to')))
    return tuple(remaps)


def _timeout(body: dict, key: str, ctx: _Context, where: str, default: float) -> float:
    if key not in body:
        return default
    value = body[key]
    if isinstance(value, str):
        value = _substitute(value, ctx, f"{where}, key '{key}'")
    try:
        seconds = float(value)
    except (TypeError, ValueError):
        seconds = -1.0
    if isinstance(value, bool) or not seconds >= 0.0:
        raise ctx.error(where, f"key '{key}': {value!r} is not a time >= 0 s")
    return seconds


def _parse_node(body: Any, ctx: _Context, where: str, names: set[str]) -> NodeSpec:
    body = _mapping(body, ctx, where, NODE_KEYS)
    for required in ('pkg', 'exec'):
        if required not in body:
            raise ctx.error(where, f"missing required key '{required}'")
    package = _string(body['pkg'], ctx, where, 'pkg')
    executable = _string(body['exec'], ctx, where, 'exec')
    name = _string(body['name'], ctx, where, 'name') if 'name' in body else executable
    if not _NAME.match(name):
        raise ctx.error(where, f"key 'name': {name!r} is not a valid node name")
    where = f"{where} '{name}'"
    if name in names:
        raise ctx.error(where, 'a node of this name is declared twice (the launcher names '
                        'its output and its shutdown order by node name)')
    names.add(name)
    if 'output' in body and _string(body['output'], ctx, where, 'output') not in OUTPUT_VALUES:
        raise ctx.error(where, f"key 'output': {body['output']!r} is not supported here "
                        f'(supported: {", ".join(OUTPUT_VALUES)}; output is always streamed)')
    on_exit = False
    if 'on_exit' in body:
        if _string(body['on_exit'], ctx, where, 'on_exit') != 'shutdown':
            raise ctx.error(where, f"key 'on_exit': {body['on_exit']!r} is not supported "
                            "(only 'shutdown', as launch)")
        on_exit = True
    namespace = _string(body['namespace'], ctx, where, 'namespace') if 'namespace' in body \
        else None
    split = {}
    for key in ('args', 'ros_args'):
        try:
            split[key] = tuple(shlex.split(_string(body[key], ctx, where, key))) \
                if key in body else ()
        except ValueError as exc:
            raise ctx.error(where, f"key '{key}': {exc}") from None
    return NodeSpec(
        package=package, executable=executable, name=name, namespace=namespace,
        params=_parse_params(body['param'], ctx, where) if 'param' in body else (),
        remaps=_parse_remaps(body['remap'], ctx, where) if 'remap' in body else (),
        args=split['args'], ros_args=split['ros_args'], on_exit_shutdown=on_exit,
        sigterm_timeout=_timeout(body, 'sigterm_timeout', ctx, where, DEFAULT_SIGTERM_TIMEOUT),
        sigkill_timeout=_timeout(body, 'sigkill_timeout', ctx, where, DEFAULT_SIGKILL_TIMEOUT))


def parse_launch_text(text: str, path: str | Path, overrides: Mapping[str, str] | None = None,
                      listing: bool = False) -> LaunchDescription:
    """Parse the YAML launch ``text`` read from ``path`` (the supported subset).

    Parameters
    ----------
    text : str
        The file's content.
    path : str or Path
        Where it came from (for error messages).
    overrides : Mapping[str, str], optional
        Launch argument values from the command line (``name:=value``).
    listing : bool
        Only list the arguments: a required argument without a value is not an error.

    Raises
    ------
    LaunchError
        On anything outside the subset, an undeclared argument, a missing required
        argument, a value outside an argument's choices or a missing parameter file;
        the message names the file, the entry and the key.
    """
    ctx = _Context(Path(path), overrides or {}, listing)
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ctx.error('YAML', str(exc).replace('\n', ' ')) from None
    if not isinstance(document, dict) or list(document) != ['launch']:
        got = list(document) if isinstance(document, dict) else type(document).__name__
        raise ctx.error('top level', f"expected a mapping with the single key 'launch', "
                        f'got {got}')
    entries = document['launch']
    if not isinstance(entries, list):
        raise ctx.error("'launch'", 'must be a list of entries')
    args: list[ArgSpec] = []
    nodes: list[NodeSpec] = []
    names: set[str] = set()
    for index, entry in enumerate(entries):
        where = f'entry {index + 1}'
        if not isinstance(entry, dict) or len(entry) != 1:
            raise ctx.error(where, f'must be a mapping with one key (an action kind), got '
                            f'{entry!r}')
        kind = next(iter(entry))
        where = f'entry {index + 1} ({kind})'
        if kind not in ENTRY_KINDS:
            raise ctx.error(where, f"unsupported entry kind '{kind}' (supported: "
                            f'{", ".join(ENTRY_KINDS)}; the launcher implements a subset of '
                            'the ROS 2 YAML launch format)')
        if kind == 'arg':
            args.append(_parse_arg(entry[kind], ctx, where))
        else:
            nodes.append(_parse_node(entry[kind], ctx, where, names))
    if ctx.overrides:
        unknown = sorted(ctx.overrides)
        raise ctx.error('command line', f'unknown launch argument(s) {", ".join(unknown)} '
                        f'(declared: {", ".join(a.name for a in args) or "none"})')
    if not nodes:
        raise ctx.error("'launch'", 'declares no node')
    return LaunchDescription(Path(path), tuple(args), dict(ctx.values), tuple(nodes))


def parse_launch_file(path: str | Path, overrides: Mapping[str, str] | None = None,
                      listing: bool = False) -> LaunchDescription:
    """Read and parse a launch file; see :func:`parse_launch_text`."""
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise LaunchError(f'{path}: cannot read the launch file ({exc.strerror})') from None
    return parse_launch_text(text, path, overrides, listing)


def parse_overrides(items: Sequence[str]) -> dict[str, str]:
    """Turn ``['name:=value', ...]`` into a mapping.

    Raises
    ------
    LaunchError
        An item is not ``name:=value``.
    """
    values: dict[str, str] = {}
    for item in items:
        name, sep, value = item.partition(':=')
        if not sep or not _NAME.match(name):
            raise LaunchError(f'launch argument {item!r}: expected name:=value'
                              + (f' (options: {", ".join(LAUNCH_FLAGS)})'
                                 if item.startswith('-') else ''))
        values[name] = value
    return values


def resolve_executable(node: NodeSpec, exec_dirs: Sequence[str | Path] = ()) -> Path:
    """Find the program of ``node``.

    ``exec_dirs`` (tests) are searched first; then, for ``auv_nacfb``,
    ``<sys.prefix>/lib/auv_nacfb/<exec>`` and ``<sys.prefix>/bin/<exec>``; for another
    package ``<prefix>/lib/<pkg>/<exec>`` from the ament index.

    Raises
    ------
    LaunchError
        No executable file found; the message lists where it looked.
    """
    candidates = [Path(d) / node.executable for d in exec_dirs]
    if node.package == PACKAGE_NAME:
        prefix = Path(sys.prefix)
        candidates += [prefix / 'lib' / PACKAGE_NAME / node.executable,
                       prefix / 'bin' / node.executable]
    else:
        try:
            from ament_index_python.packages import get_package_prefix
            candidates.append(Path(get_package_prefix(node.package)) / 'lib' / node.package
                              / node.executable)
        except Exception:  # ImportError, PackageNotFoundError
            pass
    for candidate in candidates:
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return candidate
    looked = ', '.join(str(c) for c in candidates) or 'nowhere (package not in the ament index)'
    raise LaunchError(f"node '{node.name}': executable '{node.executable}' of package "
                      f"'{node.package}' not found; looked in {looked}")


# --- supervision -----------------------------------------------------------------------------

@dataclass
class _Child:
    node: NodeSpec
    command: list[str]
    process: subprocess.Popen | None = None
    reader: threading.Thread | None = None
    shm_locks: set[str] = field(default_factory=set)
    signalled: bool = False
    escalated: str | None = None  # 'SIGTERM' or 'SIGKILL' when SIGINT was not enough
    returncode: int | None = None


def describe_exit(code: int) -> str:
    """'exit code 3' or 'killed by SIGSEGV' for a Popen return code."""
    if code < 0:
        try:
            return f'killed by {signal.Signals(-code).name}'
        except ValueError:
            return f'killed by signal {-code}'
    return f'exit code {code}'


class Supervisor:
    """Start the nodes of a launch description, stream their output, stop them in order.

    Parameters
    ----------
    description : LaunchDescription
        The parsed launch file.
    exec_dirs : sequence of path, optional
        Directories searched first for the executables (tests).
    out : TextIO, optional
        Where the children's output and the launcher's messages go (default stdout).
    env : Mapping[str, str], optional
        The children's environment (default: the launcher's, with PYTHONUNBUFFERED=1).
    """

    def __init__(self, description: LaunchDescription, exec_dirs: Sequence[str | Path] = (),
                 out: TextIO | None = None, env: Mapping[str, str] | None = None) -> None:
        self.description = description
        self._out = out or sys.stdout
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._signals: list[int] = []
        self._escalated_at: float | None = None
        child_env = dict(os.environ if env is None else env)
        child_env.setdefault('PYTHONUNBUFFERED', '1')
        self._env = child_env
        self.children = [_Child(node, node.command(resolve_executable(node, exec_dirs)))
                         for node in description.nodes]

    # output
    def say(self, text: str) -> None:
        """Print a launcher message, prefixed ``[launch]``."""
        self._write(f'[launch] {text}\n')

    def _write(self, text: str) -> None:
        with self._lock:
            try:
                self._out.write(text)
                self._out.flush()
            except (OSError, ValueError):
                pass

    def _pump(self, child: _Child) -> None:
        assert child.process is not None and child.process.stdout is not None
        prefix = f'[{child.node.name}] '
        for raw in iter(child.process.stdout.readline, b''):
            self._write(prefix + raw.decode('utf-8', errors='replace').rstrip('\n') + '\n')
        child.process.stdout.close()

    # signals
    def _on_signal(self, signum: int, _frame: object) -> None:
        self._signals.append(signum)
        if len(self._signals) > 1 and self._escalated_at is None:
            self._escalated_at = time.monotonic()
        self._wake.set()

    def run(self) -> int:
        """Run the launch to its end; return the exit code (module docstring)."""
        previous = {}
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                previous[signum] = signal.signal(signum, self._on_signal)
        try:
            return self._run()
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)

    def _start(self, child: _Child) -> None:
        self.say(f'starting {child.node.name}: {shlex.join(child.command)}')
        child.process = subprocess.Popen(
            child.command, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, env=self._env, process_group=0)
        child.reader = threading.Thread(target=self._pump, args=(child,),
                                        name=f'output-{child.node.name}', daemon=True)
        child.reader.start()

    def _refresh_shm(self) -> None:
        for child in self.children:
            if child.process is not None and child.process.poll() is None:
                child.shm_locks |= fastdds_locks_of(child.process.pid)

    def _run(self) -> int:
        ended: _Child | None = None
        try:
            for child in self.children:
                if self._signals:
                    break
                try:
                    self._start(child)
                except OSError as exc:
                    self.say(f'cannot start {child.node.name}: {exc}')
                    self._shutdown(None)
                    return EXIT_USAGE
            last_refresh = 0.0
            while not self._signals and ended is None:
                for child in self.children:
                    if child.process is not None and child.process.poll() is not None:
                        ended = child
                        break
                else:
                    now = time.monotonic()
                    if now - last_refresh >= SHM_REFRESH_INTERVAL:
                        self._refresh_shm()
                        last_refresh = now
                    self._wake.wait(POLL_INTERVAL)
                    self._wake.clear()
        except BaseException:
            self._shutdown(None)
            raise
        if ended is not None:
            ended.returncode = ended.process.returncode
            how = describe_exit(ended.returncode)
            if ended.node.on_exit_shutdown and ended.returncode == 0:
                self.say(f'{ended.node.name} exited normally (on_exit: shutdown): end of the '
                         'scenario, stopping the other nodes')
            elif ended.node.on_exit_shutdown:
                self.say(f"node '{ended.node.name}' died ({how}); stopping the other nodes")
            elif ended.returncode == 0:
                self.say(f"node '{ended.node.name}' exited (exit code 0) but is not marked "
                         'on_exit: shutdown; stopping the other nodes')
            else:
                self.say(f"node '{ended.node.name}' died ({how}); stopping the other nodes")
        else:
            self.say(f'got {signal.Signals(self._signals[0]).name}: stopping the nodes')
        unclean = self._shutdown(ended)
        if unclean:
            self.say('not every node stopped cleanly: ' + '; '.join(unclean))
        if self._signals and ended is None:
            return EXIT_SIGINT if self._signals[0] == signal.SIGINT else EXIT_SIGTERM
        assert ended is not None
        if not (ended.node.on_exit_shutdown and ended.returncode == 0) or unclean:
            return EXIT_NODE_FAILED
        self.say('every node stopped cleanly')
        return EXIT_OK

    def _wait(self, child: _Child, seconds: float) -> bool:
        """Wait up to ``seconds`` for ``child``; a second launcher signal shortens it."""
        assert child.process is not None
        deadline = time.monotonic() + seconds
        while child.process.poll() is None:
            if self._escalated_at is not None:
                deadline = min(deadline, self._escalated_at + ESCALATED_GRACE)
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            time.sleep(min(POLL_INTERVAL, remaining))
        return True

    def _stop(self, child: _Child) -> None:
        process = child.process
        assert process is not None
        if process.poll() is None:
            child.shm_locks |= fastdds_locks_of(process.pid)
            child.signalled = True
            process.send_signal(signal.SIGINT)
            if not self._wait(child, child.node.sigterm_timeout):
                child.escalated = 'SIGTERM'
                self.say(f'{child.node.name} did not stop {child.node.sigterm_timeout:g} s '
                         'after SIGINT: SIGTERM')
                process.send_signal(signal.SIGTERM)
                if not self._wait(child, child.node.sigkill_timeout):
                    child.escalated = 'SIGKILL'
                    self.say(f'{child.node.name} did not stop {child.node.sigkill_timeout:g} s '
                             'after SIGTERM: SIGKILL')
                    child.shm_locks |= fastdds_locks_of(process.pid)
                    try:
                        os.killpg(process.pid, signal.SIGKILL)  # its own group, made by us
                    except ProcessLookupError:
                        pass
                    process.kill()
        child.returncode = process.wait()
        if child.reader is not None:
            child.reader.join(timeout=2.0)
        if child.returncode < 0:
            removed = clean_fastdds_segments(child.shm_locks)
            if removed:
                self.say(f"removed {len(removed)} Fast DDS shared-memory files left by "
                         f"{child.node.name} (pid {process.pid}): {', '.join(removed)}")

    def _shutdown(self, ended: _Child | None) -> list[str]:
        """Stop every started child in reverse start order; return the unclean ones."""
        unclean = []
        for child in reversed(self.children):
            if child.process is None:
                continue
            was_running = child.process.poll() is None
            self._stop(child)
            if child is ended:
                if child.returncode < 0:
                    unclean.append(f'{child.node.name}: {describe_exit(child.returncode)}')
                continue
            if not was_running:
                self.say(f'{child.node.name} had already exited '
                         f'({describe_exit(child.returncode)})')
            else:
                after = f' after {child.escalated}' if child.escalated == 'SIGTERM' else ''
                self.say(f'{child.node.name} stopped ({describe_exit(child.returncode)}{after})')
            if child.escalated == 'SIGKILL':
                unclean.append(f'{child.node.name}: ignored SIGINT and SIGTERM, killed by '
                               'SIGKILL')
            elif child.escalated:
                unclean.append(f'{child.node.name}: ignored SIGINT, stopped by SIGTERM '
                               f'({describe_exit(child.returncode)})')
            elif child.returncode != 0:
                unclean.append(f'{child.node.name}: {describe_exit(child.returncode)}')
        return unclean


# --- command line ----------------------------------------------------------------------------

LAUNCH_FLAGS = ('--show-args', '--dry-run')


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``launch`` subcommand's arguments to ``parser``.

    The flags may also follow the file among the ``name:=value`` items, as with
    ``ros2 launch``.
    """
    parser.add_argument('--show-args', action='store_true',
                        help='list the launch arguments of the file and exit')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the command line of every node and exit')
    parser.add_argument('file', type=Path, help='ROS 2 YAML launch file, e.g. '
                        'config/paper_spiral.launch.yaml')
    parser.add_argument('arguments', nargs=argparse.REMAINDER, metavar='name:=value',
                        help='launch argument values (and the flags above)')


def run(args: argparse.Namespace, exec_dirs: Sequence[str | Path] = (),
        out: TextIO | None = None) -> int:
    """Run the ``launch`` subcommand from parsed arguments; return the exit code."""
    out = out or sys.stdout
    items = [item for item in args.arguments if item not in LAUNCH_FLAGS]
    show_args = args.show_args or '--show-args' in args.arguments
    dry_run = args.dry_run or '--dry-run' in args.arguments
    try:
        if show_args:
            description = parse_launch_file(args.file, listing=True)
            for arg in description.args:
                default = '(required)' if arg.default is None else f'default {arg.default!r}'
                choices = f', one of {list(arg.choices)}' if arg.choices else ''
                out.write(f'{arg.name}: {arg.description} [{default}{choices}]\n')
            return EXIT_OK
        description = parse_launch_file(args.file, parse_overrides(items))
        if dry_run:
            for node in description.nodes:
                out.write(shlex.join(node.command(resolve_executable(node, exec_dirs)))
                          + '\n')
            return EXIT_OK
        supervisor = Supervisor(description, exec_dirs, out)
    except LaunchError as exc:
        print(f'auv-nacfb launch: error: {exc}', file=sys.stderr)
        return EXIT_USAGE
    return supervisor.run()


def main(argv: Sequence[str] | None = None, exec_dirs: Sequence[str | Path] = (),
         out: TextIO | None = None) -> int:
    """Run ``FILE [name:=value ...]`` as ``auv-nacfb launch`` does; return the exit code."""
    parser = argparse.ArgumentParser(prog='auv-nacfb launch',
                                     description='Run a ROS 2 YAML launch file (subset).')
    add_arguments(parser)
    return run(parser.parse_args(argv), exec_dirs, out)

