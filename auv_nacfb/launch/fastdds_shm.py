"""Remove the Fast DDS shared-memory files the nodes of a launch left in ``/dev/shm``.

A node killed by a signal leaves its Fast DDS shared-memory files in ``/dev/shm``. Their
names carry no PID (``fastdds_<16 hex>``, ``fastdds_port<N>``, each with an ``_el`` lock
file, and ``sem.fastdds_port<N>_mutex``), so the launcher records which ``_el`` lock
files each child holds open (``/proc/<pid>/fd``, refreshed while it runs and just before
a SIGKILL). After a child ended by a signal, a segment of its own is removed only if
its lock file is no longer locked (``flock``) by any process, the test ``fastdds shm
clean`` uses.

Nodes that stop cleanly at nearly the same time can also leave a port segment behind
(``fastdds_port<N>`` whose ``_el`` lock file its listener already removed: measured with
Fast DDS 3.2.3 on a loaded machine). The launcher therefore also records the segments
each child maps (``/proc/<pid>/maps``, :func:`fastdds_segments_of`) and, once every
child has stopped, removes those whose lock file is gone or free and that no process
maps or holds open (``missing_lock_is_dead``), limited to the ports of the launch's own
ROS domain (:func:`of_domain`): other port numbers (e.g. ``fastdds_port70xx``) are shared
with participants of other domains, which might be creating one right then. Nothing else
in ``/dev/shm`` is touched.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

SHM_DIR = Path('/dev/shm')


def fastdds_locks_of(pid: int) -> set[str]:
    """Names of the Fast DDS ``_el`` lock files in /dev/shm that process ``pid`` holds open."""
    names = set()
    fd_dir = Path(f'/proc/{pid}/fd')
    try:
        entries = list(fd_dir.iterdir())
    except OSError:
        return names
    for entry in entries:
        try:
            target = os.readlink(entry)
        except OSError:
            continue
        path = Path(target)
        if path.parent == SHM_DIR and path.name.startswith('fastdds_') \
                and path.name.endswith('_el'):
            names.add(path.name)
    return names


def fastdds_segments_of(pid: int) -> set[str]:
    """Return the ``_el`` lock names of the Fast DDS segments process ``pid`` maps."""
    try:
        maps = Path(f'/proc/{pid}/maps').read_text()
    except OSError:
        return set()
    names = set()
    prefix = f'{SHM_DIR}/fastdds_'
    for line in maps.splitlines():
        start = line.find(prefix)
        if start >= 0:
            name = Path(line[start:].split(' (deleted)')[0]).name
            if not name.endswith('_el'):
                names.add(f'{name}_el')
    return names


def of_domain(lock_names: set[str], domain_id: int) -> set[str]:
    """Keep the data segments and the ports of ROS domain ``domain_id`` of ``lock_names``.

    A domain's RTPS ports are ``7400 + 250 * domain_id`` and the 249 after it; data
    segments (``fastdds_<16 hex>_el``) have random names and are kept.
    """
    first = 7400 + 250 * domain_id
    kept = set()
    for name in lock_names:
        port = name[len('fastdds_port'):-len('_el')] if name.startswith('fastdds_port') \
            and name.endswith('_el') else None
        if port is None or (port.isdigit() and first <= int(port) < first + 250):
            kept.add(name)
    return kept


def _in_use(shm_dir: Path) -> set[str]:
    """Names of the files of ``shm_dir`` that a process we can inspect maps or holds open."""
    used = set()
    prefix = f'{shm_dir}/'
    for proc in Path('/proc').iterdir():
        if not proc.name.isdigit():
            continue
        try:
            for line in (proc / 'maps').read_text().splitlines():
                start = line.find(prefix)
                if start >= 0:
                    used.add(Path(line[start:].split(' (deleted)')[0]).name)
            for fd in (proc / 'fd').iterdir():
                target = os.readlink(fd)
                if target.startswith(prefix):
                    used.add(Path(target).name)
        except OSError:
            continue
    return used


def _lock_is_free(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def clean_fastdds_segments(lock_names: set[str], shm_dir: Path = SHM_DIR,
                           missing_lock_is_dead: bool = False) -> list[str]:
    """Remove the segments of ``lock_names`` whose lock no process holds any more.

    For each ``<segment>_el`` whose ``flock`` is free: ``<segment>``, ``<segment>_el`` and
    ``sem.<segment>_mutex``. With ``missing_lock_is_dead``, also a ``<segment>`` whose
    ``_el`` file is gone, if no process maps or holds open the segment or its semaphore.
    Returns the names removed.
    """
    removed = []
    used: set[str] | None = None
    for lock_name in sorted(lock_names):
        if not (lock_name.startswith('fastdds_') and lock_name.endswith('_el')):
            continue
        lock = shm_dir / lock_name
        segment = lock_name[:-len('_el')]
        if not lock.exists():
            if not missing_lock_is_dead or not (shm_dir / segment).exists():
                continue
            if used is None:
                used = _in_use(shm_dir)
            if segment in used or f'sem.{segment}_mutex' in used:
                continue
        elif not _lock_is_free(lock):
            continue
        for name in (segment, f'sem.{segment}_mutex', lock_name):
            try:
                (shm_dir / name).unlink()
                removed.append(name)
            except FileNotFoundError:
                pass
            except OSError:
                pass
    return removed
