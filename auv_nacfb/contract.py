"""The topic contract: topic names, types, frames, QoS and field mappings (msg_defs/contract.yaml).

Nothing else in the package hard-codes a topic name: nodes, the bag writer/reader and the
tests ask :func:`load_contract` for a :class:`TopicSpec`. This module imports no ROS
package; the ROS adapters turn :attr:`TopicSpec.qos` (a plain mapping) into QoS objects.
"""

from __future__ import annotations

import functools
import re
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import yaml

CONTRACT_RELPATH = Path('msg_defs') / 'contract.yaml'
QOS_KEYS = ('reliability', 'durability', 'history', 'depth')
QOS_VALUES = {
    'reliability': ('reliable', 'best_effort', 'system_default'),
    'durability': ('volatile', 'transient_local', 'system_default'),
    'history': ('keep_last', 'keep_all', 'system_default'),
}
_TYPE_PATTERN = re.compile(r'^[A-Za-z][A-Za-z0-9_]*/msg/[A-Z][A-Za-z0-9]*$')
_TOPIC_PATTERN = re.compile(r'^/[A-Za-z0-9_/]+$')


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract.

    Attributes
    ----------
    key : str
        The contract key (``'odom'``, ``'path_error'``, ...).
    name : str
        The ROS topic name, e.g. ``'/auv/odom'``.
    type : str
        The full message type, e.g. ``'nav_msgs/msg/Odometry'``.
    qos_profile : str
        The name of the QoS profile in the contract (``'state'``, ``'latched'``, ...).
    qos : Mapping[str, Any]
        The resolved profile: ``reliability``, ``durability``, ``history``, ``depth``
        (read-only; ``dict(spec.qos)`` for a copy).
    frame_id, child_frame_id : str or None
        Header frame ids, None where the message has no header or the contract sets none.
    labels, units : tuple of str
        For ``Float64MultiArray`` topics: the ',' joined ``layout.dim[0].label`` entries
        and their units (empty when the contract lists none).
    fields : Mapping[str, Mapping[str, str]]
        Signal name -> ``{'field': message field path, 'unit': ..., 'note': ...}``.
    publisher : str or None
        The node that publishes the topic.
    note : str or None
        Free text from the contract.
    """

    key: str
    name: str
    type: str
    qos_profile: str
    qos: Mapping[str, Any]
    frame_id: str | None = None
    child_frame_id: str | None = None
    labels: tuple[str, ...] = ()
    units: tuple[str, ...] = ()
    fields: Mapping[str, Mapping[str, str]] = field(
        default_factory=lambda: MappingProxyType({}))
    publisher: str | None = None
    note: str | None = None


@dataclass(frozen=True)
class Contract:
    """The whole topic contract.

    Attributes
    ----------
    path : pathlib.Path
        The file it was read from.
    version : int
        The contract's ``version`` entry.
    frames : Mapping[str, str]
        ``{'world': 'world_ned', 'body': 'base_link_frd'}``.
    qos_profiles : Mapping[str, Mapping[str, Any]]
        Named QoS profiles.
    topics : Mapping[str, TopicSpec]
        Contract key -> topic.
    """

    path: Path
    version: int
    frames: Mapping[str, str]
    qos_profiles: Mapping[str, Mapping[str, Any]]
    topics: Mapping[str, TopicSpec]

    def topic(self, key: str) -> TopicSpec:
        """Return the topic with contract key ``key`` (``'odom'``, not ``'/auv/odom'``).

        Raises
        ------
        KeyError
            If the contract has no such key; the message lists the keys it has.
        """
        try:
            return self.topics[key]
        except KeyError:
            raise KeyError(f'no topic {key!r} in the contract {self.path}; '
                           f'known keys: {sorted(self.topics)}') from None

    def by_name(self, name: str) -> TopicSpec:
        """Return the topic whose ROS name is ``name`` (e.g. ``'/auv/odom'``)."""
        for spec in self.topics.values():
            if spec.name == name:
                return spec
        raise KeyError(f'no topic named {name!r} in the contract {self.path}')


def contract_path() -> Path:
    """Locate contract.yaml: the source tree first, then the installed share directory.

    Raises
    ------
    FileNotFoundError
        If neither location holds the file; the message names both.
    """
    candidates = (Path(__file__).resolve().parents[1] / CONTRACT_RELPATH,
                  Path(sys.prefix) / 'share' / 'auv_nacfb' / CONTRACT_RELPATH)
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    raise FileNotFoundError('topic contract not found; looked for '
                            + ' and '.join(str(c) for c in candidates))


def _validate_qos(profile: str, qos: Any, where: Path) -> Mapping[str, Any]:
    if not isinstance(qos, dict) or set(qos) != set(QOS_KEYS):
        raise ValueError(f'{where}: qos profile {profile!r} must have exactly the keys '
                         f'{QOS_KEYS}, got {qos!r}')
    for key, allowed in QOS_VALUES.items():
        if qos[key] not in allowed:
            raise ValueError(f'{where}: qos profile {profile!r}: {key} = {qos[key]!r}, '
                             f'expected one of {allowed}')
    depth = qos['depth']
    if not isinstance(depth, int) or isinstance(depth, bool) or depth < 0:
        raise ValueError(f'{where}: qos profile {profile!r}: depth = {depth!r}, '
                         'expected an integer >= 0')
    return MappingProxyType(dict(qos))


def _topic_spec(key: str, entry: Any, profiles: Mapping[str, Mapping[str, Any]],
                where: Path) -> TopicSpec:
    if not isinstance(entry, dict):
        raise ValueError(f'{where}: topic {key!r} must be a mapping, got {entry!r}')
    for required in ('name', 'type', 'qos'):
        if required not in entry:
            raise ValueError(f'{where}: topic {key!r} has no {required!r} entry')
    name, msgtype, qos_name = entry['name'], entry['type'], entry['qos']
    if not isinstance(name, str) or not _TOPIC_PATTERN.match(name):
        raise ValueError(f'{where}: topic {key!r}: name {name!r} is not an absolute '
                         'ROS topic name')
    if not isinstance(msgtype, str) or not _TYPE_PATTERN.match(msgtype):
        raise ValueError(f'{where}: topic {key!r}: type {msgtype!r} is not of the form '
                         'pkg/msg/Name')
    if qos_name not in profiles:
        raise ValueError(f'{where}: topic {key!r}: qos {qos_name!r} is not one of the '
                         f'profiles {sorted(profiles)}')
    labels = tuple(str(label) for label in entry.get('labels', ()))
    units = tuple(str(unit) for unit in entry.get('units', ()))
    if units and len(units) != len(labels):
        raise ValueError(f'{where}: topic {key!r}: {len(labels)} labels but '
                         f'{len(units)} units')
    if any(',' in label for label in labels) or len(set(labels)) != len(labels):
        raise ValueError(f'{where}: topic {key!r}: labels must be unique and contain no '
                         f'comma, got {labels}')
    fields = {str(signal): MappingProxyType({k: str(v) for k, v in spec.items()})
              for signal, spec in (entry.get('fields') or {}).items()}
    return TopicSpec(key=key, name=name, type=msgtype, qos_profile=qos_name,
                     qos=profiles[qos_name], frame_id=entry.get('frame_id'),
                     child_frame_id=entry.get('child_frame_id'), labels=labels,
                     units=units, fields=MappingProxyType(fields),
                     publisher=entry.get('publisher'), note=entry.get('note'))


def parse_contract(text: str, where: Path) -> Contract:
    """Build and validate a :class:`Contract` from the YAML ``text`` read from ``where``.

    Raises
    ------
    ValueError
        On a malformed entry; the message names the file, the topic and the entry.
    """
    raw = yaml.safe_load(text)
    if not isinstance(raw, dict):
        raise ValueError(f'{where}: the contract must be a YAML mapping')
    for required in ('version', 'frames', 'qos_profiles', 'topics'):
        if required not in raw:
            raise ValueError(f'{where}: missing top-level entry {required!r}')
    profiles = MappingProxyType({name: _validate_qos(name, qos, where)
                                 for name, qos in raw['qos_profiles'].items()})
    topics = {key: _topic_spec(key, entry, profiles, where)
              for key, entry in raw['topics'].items()}
    names = [spec.name for spec in topics.values()]
    if len(set(names)) != len(names):
        raise ValueError(f'{where}: topic names are not unique: {sorted(names)}')
    return Contract(path=where, version=int(raw['version']),
                    frames=MappingProxyType(dict(raw['frames'])), qos_profiles=profiles,
                    topics=MappingProxyType(topics))


@functools.lru_cache(maxsize=4)
def load_contract(path: str | Path | None = None) -> Contract:
    """Load the topic contract (cached; the returned object is read-only).

    Parameters
    ----------
    path : str or Path, optional
        A contract file; by default the one found by :func:`contract_path`.

    Returns
    -------
    Contract
    """
    where = Path(path) if path is not None else contract_path()
    return parse_contract(where.read_text(encoding='utf-8'), where)
