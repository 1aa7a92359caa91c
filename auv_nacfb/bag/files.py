"""Outputs that are complete or absent, and OS errors as one line naming the path.

A full disk (ENOSPC, or EFBIG past a file size limit), a read-only file system (EROFS) or
an unwritable directory (EACCES, ENOTDIR) must not leave a file or directory that looks
finished but is not (a CSV cut mid-row, a bag without its MCAP footer, five of eight
figures). So every output of the tools is written under a temporary name beside its final
place and renamed into place once complete (``rename(2)`` in one directory is atomic):

* :func:`atomic_output` -- one file or one directory (``export --out``, ``plot --out``,
  ``compare --out``, ``bag recover --out``): written as ``.NAME.partial-XXXX/NAME`` next to
  it, renamed to ``NAME`` at the end; on a failure the temporary directory is removed;
* :func:`staged_entries` -- several entries of an existing directory (a run directory:
  ``bag/``, ``config.yaml``, ``figures/``, ``metrics.json``), staged together in
  ``DIR/.partial-XXXX/`` and renamed into ``DIR`` one by one at the end, replacing the
  entries of the previous run only then (so a failed ``--overwrite`` keeps the old run).

A failure raises :class:`OutputError`, whose message is the one line the commands print:
``cannot write runs/x/metrics.json: [Errno 28] No space left on device``. The path is the
final one (not the temporary name) where the OS error names a file, else the output.

A live recorder cannot write to a temporary name (a killed recorder's bag must be where it
was being written, for ``auv-nacfb bag recover``): it stops writing at the first error and
leaves the ``.mcap`` without footer and the bag without ``metadata.yaml``, which the
readers report as incomplete (docs/bags.md).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path


class OutputError(Exception):
    """An output could not be written; the message is one line with the path and OS error.

    Attributes
    ----------
    path : Path
        The output (its final name).
    error : OSError
        What the OS said.
    """

    def __init__(self, path: str | os.PathLike, error: OSError) -> None:
        self.path = Path(path)
        self.error = error
        super().__init__(f'cannot write {self.path}: {describe_os_error(error)}')


def describe_os_error(error: OSError) -> str:
    """Return ``[Errno 28] No space left on device`` (without the file name), else str()."""
    if error.errno is not None and error.strerror:
        return f'[Errno {error.errno}] {error.strerror}'
    return str(error) or type(error).__name__


@contextmanager
def writing(path: str | os.PathLike) -> Iterator[None]:
    """Turn an OSError of the block into :class:`OutputError` naming ``path``.

    For writes whose OSError carries no file name (``write()``/``close()`` on a full disk).
    """
    try:
        yield
    except OutputError:
        raise
    except OSError as error:
        raise OutputError(path, error) from error


def _missing_parents(directory: Path) -> list[Path]:
    """Return the missing ancestors of ``directory`` (itself included), outermost first."""
    missing = []
    for candidate in (directory, *directory.parents):
        if candidate.exists() or candidate.is_symlink():
            break
        missing.append(candidate)
    return missing[::-1]


def _make_directories(directory: Path, shown: Path) -> list[Path]:
    """Create ``directory`` and its missing parents; return those created."""
    created = _missing_parents(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        _remove_empty(created)
        raise OutputError(Path(error.filename) if error.filename else shown, error) from error
    return created


def _remove_empty(directories: Sequence[Path]) -> None:
    for directory in reversed(directories):
        try:
            directory.rmdir()
        except OSError:
            return


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except OSError:
            pass


def _final_path(path: Path, staging: Path, final: Path) -> Path | None:
    """Map a path under ``staging`` to ``final``; None if it is not under ``staging``."""
    try:
        relative = path.relative_to(staging)
    except ValueError:
        return None
    return final.joinpath(*relative.parts)


def _as_output_error(error: OSError, staging: Path, final: Path, target: Path
                     ) -> OSError | OutputError:
    """Return the OutputError of an OSError raised while writing under ``staging``.

    An error about a file outside ``staging`` (an input that cannot be read) is returned as
    it is: it is not about the output.
    """
    if isinstance(error, OutputError):
        path = _final_path(error.path, staging, final)
        return OutputError(path if path is not None else error.path, error.error)
    if error.filename:
        path = _final_path(Path(os.fsdecode(error.filename)), staging, final)
        return error if path is None else OutputError(path, error)
    return OutputError(target, error)


@contextmanager
def atomic_output(target: str | os.PathLike) -> Iterator[Path]:
    """Yield where to write ``target`` (a file or a directory); rename it into place after.

    The yielded path has ``target``'s name, inside a new directory ``.NAME.partial-XXXX``
    beside ``target`` (same file system, so the rename is atomic). When the block succeeds,
    it is renamed to ``target``; when it fails, the temporary directory is removed, and so
    are the parent directories this call created. ``target`` must not exist (callers check;
    a file would be replaced).

    Raises
    ------
    OutputError
        An OSError while writing under the yielded path (named by its final path), or while
        creating the parents or renaming.
    """
    target = Path(target)
    created = _make_directories(target.parent, target)
    try:
        staging = Path(tempfile.mkdtemp(prefix=f'.{target.name}.partial-', dir=target.parent))
    except OSError as error:
        _remove_empty(created)
        raise OutputError(target, error) from error
    try:
        yield staging / target.name
        try:
            os.rename(staging / target.name, target)
        except OSError as error:
            raise OutputError(target, error) from error
    except (OSError, OutputError) as error:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        converted = _as_output_error(error, staging, target.parent, target)
        if converted is error:
            raise
        raise converted from error
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        raise
    shutil.rmtree(staging, ignore_errors=True)


@contextmanager
def staged_entries(directory: str | os.PathLike, order: Sequence[str] = (),
                   replace: Sequence[str] = ()) -> Iterator[Path]:
    """Yield a staging directory inside ``directory``; move its entries into it at the end.

    Parameters
    ----------
    directory : path
        Created (with its parents) if missing.
    order : sequence of str
        The order of the moves (entries not named go last, by name): the one that marks
        the whole as complete (``metrics.json``) last.
    replace : sequence of str
        Entries of ``directory`` removed just before the move (a previous run's), only if
        the block succeeded.

    Raises
    ------
    OutputError
        As :func:`atomic_output`; on a failure nothing of the block is left in ``directory``
        (entries already moved are removed again, so are directories this call created).
    """
    directory = Path(directory)
    created = _make_directories(directory, directory)
    try:
        staging = Path(tempfile.mkdtemp(prefix='.partial-', dir=directory))
    except OSError as error:
        _remove_empty(created)
        raise OutputError(directory, error) from error
    moved: list[Path] = []
    try:
        yield staging
        names = sorted(os.listdir(staging),
                       key=lambda n: (order.index(n) if n in order else len(order), n))
        for name in replace:
            _remove(directory / name)
        for name in names:
            try:
                os.rename(staging / name, directory / name)
            except OSError as error:
                raise OutputError(directory / name, error) from error
            moved.append(directory / name)
    except (OSError, OutputError) as error:
        for path in moved:
            _remove(path)
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        converted = _as_output_error(error, staging, directory, directory)
        if converted is error:
            raise
        raise converted from error
    except BaseException:
        for path in moved:
            _remove(path)
        shutil.rmtree(staging, ignore_errors=True)
        _remove_empty(created)
        raise
    shutil.rmtree(staging, ignore_errors=True)
