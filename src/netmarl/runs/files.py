"""The file-level tools every part of a run folder uses: paths kept under a root, atomic
writes of one file or a whole folder, and an ``flock`` that names its holder.

A crash or ``kill -9`` at any moment leaves either the old file (folder) or the complete new
one, never a part of one (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import socket
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

__all__ = ["RunDirError", "FileLock", "replaced_file", "replaced_folder", "resolve_under"]

#: prefix of every temp file or folder written beside its final name
TMP_PREFIX = ".tmp-"


class RunDirError(ValueError):
    """A problem with a run folder or a path, as one readable line naming the path."""


def resolve_under(root: str | Path, path: str | Path) -> Path:
    """Resolve ``path`` (relative paths against ``root``) and check that it lies under ``root``.

    Symbolic links are followed, so a link pointing out of ``root`` is rejected too (no writing
    outside the run root through ``..``).

    Args:
        root: the folder that must contain the result.
        path: an absolute path, or one relative to ``root``.

    Returns:
        The resolved absolute path.

    Raises:
        RunDirError: if the resolved path is outside ``root``.
    """
    base = Path(root).expanduser().resolve()
    target = (base / Path(path).expanduser()).resolve()
    if target != base and base not in target.parents:
        raise RunDirError(f"path {str(path)!r} resolves to {target}, outside the run root {base}")
    return target


def first_line(err: BaseException, limit: int = 200) -> str:
    text = str(err).strip().splitlines()
    line = text[0] if text else type(err).__name__
    return line if len(line) <= limit else line[: limit - 3] + "..."


def fsync_dir(folder: Path) -> None:
    """Make a rename inside ``folder`` durable (a no-op where directories cannot be opened)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def plain_mode(directory: bool = False) -> int:
    """The permission bits ``open`` or ``mkdir`` would give a new file (folder) under the
    process's umask; ``tempfile`` makes its files 0600 and folders 0700, which a rename would
    otherwise carry to results that other users of the machine should be able to read."""
    mask = os.umask(0)
    os.umask(mask)
    return (0o777 if directory else 0o666) & ~mask


def atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` via a temp file in the same folder: write, flush, fsync, rename, fsync dir.

    A crash at any moment leaves either the old file or the complete new one, never a partial
    one; on an exception the temp file is removed and the exception propagates.

    Args:
        path: the destination file.
        write: called with the open temp file (binary mode).
    """
    fd, tmp_name = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        os.fchmod(fd, plain_mode())
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_dir(path.parent)


@contextlib.contextmanager
def replaced_file(path: str | Path) -> Iterator[Path]:
    """A temp path beside ``path`` (same suffix, so tools that pick a format by the suffix
    still do) for the block to write; renamed over ``path`` when the block ends, removed if it
    raises. A kill leaves the old file or the whole new one under the final name, never a
    part of one (only a ``.tmp-*`` leftover beside it).

    Example:
        ``with replaced_file(out / "fig.png") as tmp: figure.savefig(tmp)``
    """
    path = Path(path)
    fd, name = tempfile.mkstemp(prefix=TMP_PREFIX + path.stem + ".", suffix=path.suffix,
                                dir=path.parent)
    os.fchmod(fd, plain_mode())
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _aside_name(folder: Path) -> str:
    return f"{TMP_PREFIX}{folder.name}.old"


def _restore_or_clean(target: Path) -> None:
    """Undo what a killed :func:`replaced_folder` left: a previous folder set aside while
    ``target`` is missing goes back into place; every other leftover is deleted."""
    parent = target.parent
    aside = parent / _aside_name(target)
    if aside.is_dir() and not target.exists():
        os.rename(aside, target)
    for leftover in parent.glob(f"{TMP_PREFIX}{target.name}.*"):
        shutil.rmtree(leftover, ignore_errors=True)


@contextlib.contextmanager
def replaced_folder(target: str | Path) -> Iterator[Path]:
    """A new empty folder beside ``target`` for the block to fill; when the block ends it
    takes ``target``'s place as a whole, so readers see the previous folder complete until
    then and the new one complete after (docs/reliability.md).

    POSIX cannot rename a folder over a non-empty one, so the previous folder is renamed
    aside (``.tmp-<name>.old``), the new one renamed in, then the old one deleted; a kill
    between the two renames leaves ``target`` missing, never mixed, and the next call puts the
    set-aside folder back before anything else. Writers of one ``target`` take turns on an
    ``flock`` (``.<name>.lock`` beside it), so a writer never deletes another's folder.

    Raises:
        Whatever the block raises (its new folder is then deleted, ``target`` untouched).
    """
    target = Path(target)
    parent = target.parent
    parent.mkdir(parents=True, exist_ok=True)
    lock = FileLock(parent / f".{target.name}.lock")
    lock.acquire(wait=True)
    try:
        _restore_or_clean(target)
        new = Path(tempfile.mkdtemp(prefix=f"{TMP_PREFIX}{target.name}.new-", dir=parent))
        new.chmod(plain_mode(directory=True))
        try:
            yield new
            for file in new.iterdir():
                with open(file, "rb") as fh:
                    os.fsync(fh.fileno())
            fsync_dir(new)
            aside = parent / _aside_name(target)
            if target.exists():
                os.rename(target, aside)
            os.rename(new, target)
            fsync_dir(parent)
        except BaseException:
            shutil.rmtree(new, ignore_errors=True)
            raise
        shutil.rmtree(aside, ignore_errors=True)
    finally:
        lock.release()


class FileLock:
    """An exclusive ``flock`` on one file, naming its holder.

    The kernel drops an ``flock`` when the process exits, however it dies, so a ``kill -9``
    never leaves a stale lock: the next process simply takes it over. The holder writes its
    PID and host into the file, for the message of whoever is refused. A child created by
    ``fork`` shares the lock until it exits (``spawn`` workers and exec-ed programs do not).

    Args:
        path: the lock file (created if missing; it stays after release).
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        """True while this object holds the lock."""
        return self._fd is not None

    def acquire(self, wait: bool = False) -> bool:
        """Take the lock; ``wait``: block until it is free, else return False at once if
        another process (or another FileLock in this process) holds it.

        Raises:
            RuntimeError: if this object already holds it.
        """
        if self._fd is not None:
            raise RuntimeError(f"{self.path} is already locked by this object")
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return False
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.write(fd, f"pid={os.getpid()}\nhost={socket.gethostname()}\n".encode())
        os.fsync(fd)
        self._fd = fd
        return True

    def holder(self) -> str:
        """The holder named in the lock file: ``PID N on host H``."""
        try:
            fields = dict(line.split("=", 1) for line in self.path.read_text().splitlines()
                          if "=" in line)
        except OSError:
            fields = {}
        return f"PID {fields.get('pid', 'unknown')} on host {fields.get('host', 'unknown')}"

    def release(self) -> None:
        """Release the lock (a no-op if not held)."""
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)
