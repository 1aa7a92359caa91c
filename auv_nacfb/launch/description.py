"""The launch description and the parser of the ROS 2 YAML launch subset.

The PyPI wheels of ROS 2 have no ``launch``/``ros2 launch``; this module reads the subset
of the ROS 2 YAML launch format (launch_yaml frontend, launch_ros ``node``) that the
package's launch files use into a :class:`LaunchDescription`. The same file runs
unchanged with ``ros2 launch auv_nacfb <file>`` on a full ROS 2 install.

Supported subset
----------------
A file is a mapping with one key, ``launch``, holding a list of entries, each a mapping
with exactly one key:

``arg``: ``name`` (required), ``default``, ``description``, ``choice`` (a list of
    ``{value: ...}``, as launch's DeclareLaunchArgument). An arg without ``default`` must
    be given on the command line as ``name:=value``.
``set_env``: ``name``, ``value`` (both required; launch's SetEnvironmentVariable). The
    variable is set in the environment of every node declared after it in the file (as
    ``ros2 launch`` does: actions run in file order); a later ``set_env`` of the same name
    wins. The launcher's own environment is not changed.
``node``: ``pkg``, ``exec`` (required); ``name``, ``namespace`` (made absolute as launch_ros
    does: ``auv`` -> ``/auv``), ``output``
    (``screen`` or ``both``: output is always streamed, prefixed ``[name]``; no log
    files), ``param`` (a list of ``{from: FILE}`` -> ``--params-file FILE`` and
    ``{name: N, value: V}`` -> ``-p N:=V``, in order), ``remap`` (a list of
    ``{from: A, to: B}`` -> ``-r A:=B``), ``args`` and ``ros_args`` (strings split like a
    shell), ``on_exit`` (only ``shutdown``), ``sigterm_timeout`` and ``sigkill_timeout``
    (s, defaults 5 and 5, as launch), ``if`` and ``unless`` (launch's IfCondition and
    UnlessCondition: ``true``/``1`` or ``false``/``0`` after substitution, e.g.
    ``if: $(var composed)``; a node whose condition fails is not launched).

Substitutions, in any string value: ``$(var NAME)`` (a declared arg) and
``$(find-pkg-share PKG)`` (for ``auv_nacfb``: the source tree or the installed share
directory, see :func:`auv_nacfb.locate.share_directory`; another package through the
ament index). Nested substitutions are not supported.

Anything else (``include``, ``group``, ``executable``, ``let``, ``unset_env``, conditions
on other entries, other node keys, other substitutions) is an error naming the file, the entry
and the key: exit code 2.

Executables: ``pkg: auv_nacfb, exec: X`` is found by :func:`auv_nacfb.locate.find_executable`
(the ament index's ``<prefix>/lib/auv_nacfb/X``, ``<sys.prefix>/lib/auv_nacfb/X``, the console
script ``<sys.prefix>/bin/X``; :func:`resolve_executable`). A node runs
as ``X [args] --ros-args [-r __node:=NAME] [-r __ns:=NS] [--params-file F | -p N:=V ...]
[-r A:=B ...] [ros_args]`` (:meth:`NodeSpec.command`), with the ``set_env`` variables
before it in ``NodeSpec.env``.
"""

from __future__ import annotations

import json
import os
import re
import shlex
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from auv_nacfb.locate import PACKAGE_NAME, executable_candidates, share_directory

DEFAULT_SIGTERM_TIMEOUT = 5.0  # s, as launch's ExecuteProcess
DEFAULT_SIGKILL_TIMEOUT = 5.0  # s

ENTRY_KINDS = ('arg', 'set_env', 'node')
ARG_KEYS = ('name', 'default', 'description', 'choice')
SET_ENV_KEYS = ('name', 'value')
NODE_KEYS = ('pkg', 'exec', 'name', 'namespace', 'output', 'param', 'remap', 'args',
             'ros_args', 'on_exit', 'sigterm_timeout', 'sigkill_timeout', 'if', 'unless')
#: launch's condition values (IfCondition / UnlessCondition, case-insensitive).
CONDITION_VALUES = {'true': True, '1': True, 'false': False, '0': False}
OUTPUT_VALUES = ('screen', 'both')
SUBSTITUTIONS = ('var', 'find-pkg-share')
_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*$')
_NAMESPACE = re.compile(r'^(/[A-Za-z_][A-Za-z0-9_]*)+$')
_PARAM_NAME = re.compile(r'^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$')
LAUNCH_FLAGS = ('--show-args', '--dry-run', '--live')  # the command's flags (parse_overrides)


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
    ``text`` is the value as a YAML string for ``-p name:=text``. ``env`` holds the
    ``(name, value)`` pairs of the ``set_env`` entries before the node, added to the
    node's environment. ``renamed``: the entry gave ``name``, so the node is renamed
    (``-r __node:=NAME``, as launch_ros); without it ``name`` is the executable's name,
    used only by the launcher (a ``component_container`` must not rename its nodes).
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
    env: tuple[tuple[str, str], ...] = ()
    renamed: bool = True

    @property
    def label(self) -> str:
        """The node as the launcher names it: ``plant_sim``, ``vehicle1/path_guidance``."""
        return f'{self.namespace.strip("/")}/{self.name}' if self.namespace else self.name

    def ros_arguments(self) -> list[str]:
        """Return the ``--ros-args ...`` part of the command line."""
        out = ['--ros-args'] + (['-r', f'__node:={self.name}'] if self.renamed else [])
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

    def shell_line(self, executable_path: str | Path) -> str:
        """Return :meth:`command` as one shell line, preceded by ``NAME=VALUE`` of ``env``."""
        assignments = [f'{name}={shlex.quote(value)}' for name, value in self.env]
        return ' '.join([*assignments, shlex.join(self.command(executable_path))])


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
        return share_directory()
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


def _parse_set_env(body: Any, ctx: _Context, where: str) -> tuple[str, str]:
    body = _mapping(body, ctx, where, SET_ENV_KEYS)
    for required in SET_ENV_KEYS:
        if required not in body:
            raise ctx.error(where, f"missing required key '{required}'")
    name = _string(body['name'], ctx, where, 'name')
    if not _NAME.match(name):
        raise ctx.error(where, f"key 'name': {name!r} is not an environment variable name")
    return name, _string(body['value'], ctx, f"{where} '{name}'", 'value')


def _condition(body: Mapping[str, Any], ctx: _Context, where: str) -> bool:
    """Whether a node entry is launched: its ``if`` true and its ``unless`` false."""
    active = True
    if 'if' in body and 'unless' in body:
        raise ctx.error(where, "'if' and 'unless' cannot be used together (as launch)")
    for key, wanted in (('if', True), ('unless', False)):
        if key not in body:
            continue
        text = _string(body[key], ctx, where, key)
        if text.lower() not in CONDITION_VALUES:
            raise ctx.error(where, f"key '{key}': {text!r} is not a condition (true, false, "
                            '1 or 0, as launch)')
        active = active and CONDITION_VALUES[text.lower()] == wanted
    return active


def _parse_node(body: Any, ctx: _Context, where: str, names: set[str],
                env: Mapping[str, str]) -> NodeSpec | None:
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
    if namespace is not None:
        # launch_ros makes a relative namespace absolute (no group namespace here): auv -> /auv
        namespace = '/' + namespace.strip('/') if namespace.strip('/') else None
        if namespace is not None and not _NAMESPACE.match(namespace):
            raise ctx.error(where, f"key 'namespace': {namespace!r} is not a ROS namespace "
                            '(names of letters, digits and _ separated by /)')
    full_name = f'{namespace}/{name}' if namespace else f'/{name}'
    active = _condition(body, ctx, where)
    if active and 'name' not in body:
        # no name: the node is not renamed, the launcher labels it by its executable
        # (two component_containers in one namespace: component_container, ..._2)
        base, count = name, 1
        while full_name in names:
            count += 1
            name = f'{base}_{count}'
            full_name = f'{namespace}/{name}' if namespace else f'/{name}'
    if active and full_name in names:
        raise ctx.error(where, f'a node {full_name} is declared twice (the launcher names '
                        'its output and its shutdown order by node name)')
    if active:
        names.add(full_name)
    split = {}
    for key in ('args', 'ros_args'):
        try:
            split[key] = tuple(shlex.split(_string(body[key], ctx, where, key))) \
                if key in body else ()
        except ValueError as exc:
            raise ctx.error(where, f"key '{key}': {exc}") from None
    spec = NodeSpec(
        package=package, executable=executable, name=name, namespace=namespace,
        renamed='name' in body,
        params=_parse_params(body['param'], ctx, where) if 'param' in body else (),
        remaps=_parse_remaps(body['remap'], ctx, where) if 'remap' in body else (),
        args=split['args'], ros_args=split['ros_args'], on_exit_shutdown=on_exit,
        sigterm_timeout=_timeout(body, 'sigterm_timeout', ctx, where, DEFAULT_SIGTERM_TIMEOUT),
        sigkill_timeout=_timeout(body, 'sigkill_timeout', ctx, where, DEFAULT_SIGKILL_TIMEOUT),
        env=tuple(env.items()))
    return spec if active else None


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
    env: dict[str, str] = {}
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
        elif kind == 'set_env':
            name, value = _parse_set_env(entry[kind], ctx, where)
            env.pop(name, None)  # the later value wins, and comes last
            env[name] = value
        else:
            node = _parse_node(entry[kind], ctx, where, names, env)
            if node is not None:
                nodes.append(node)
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

    ``exec_dirs`` (tests) are searched first; then, for ``auv_nacfb``, the places of
    :func:`auv_nacfb.locate.find_executable` (ament index, ``<sys.prefix>/lib/auv_nacfb``,
    ``<sys.prefix>/bin``); for another package ``<prefix>/lib/<pkg>/<exec>`` from the
    ament index.

    Raises
    ------
    LaunchError
        No executable file found; the message lists where it looked.
    """
    candidates = [Path(d) / node.executable for d in exec_dirs]
    if node.package == PACKAGE_NAME:
        candidates += executable_candidates(node.executable)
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
