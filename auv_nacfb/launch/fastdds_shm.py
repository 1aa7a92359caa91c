"""Remove the Fast DDS shared-memory files a node killed by a signal left in ``/dev/shm``.

A node killed by a signal leaves its Fast DDS shared-memory files in ``/dev/shm``. Their
names carry no PID (``fastdds_<16 hex>``, ``fastdds_port<N>``, each with an ``_el`` lock
file, and ``sem.fastdds_port<N>_mutex``), so the launcher records which ``_el`` lock
files each child holds open (``/proc/<pid>/fd``, refreshed while it runs and just before
a SIGKILL). After a child ended by a signal, a segment of its own is removed only if
its lock file is no longer locked (``flock``) by any process, the test ``fastdds shm
clean`` uses. Nothing else in ``/dev/shm`` is touched.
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


def clean_fastdds_segments(lock_names: set[str], shm_dir: Path = SHM_DIR) -> list[str]:
    """Remove the segments of ``lock_names`` whose lock no process holds any more.

    For each ``<segment>_el`` whose ``flock`` is free: ``<segment>``, ``<segment>_el`` and
    ``sem.<segment>_mutex``. Returns the names removed.
    """
    removed = []
    for lock_name in sorted(lock_names):
        if not (lock_name.startswith('fastdds_') and lock_name.endswith('_el')):
            continue
        lock = shm_dir / lock_name
        if not lock.exists() or not _lock_is_free(lock):
            continue
        segment = lock_name[:-len('_el')]
        for name in (segment, f'sem.{segment}_mutex', lock_name):
            try:
                (shm_dir / name).unlink()
                removed.append(name)
            except FileNotFoundError:
                pass
            except OSError:
                pass
    return removed
