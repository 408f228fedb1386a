"""Run folders: layout, lock, config, atomic checkpoints, RNG states and logs.

One training run lives in ``runs/<scenario>/<algo>/seed<k>/``::

    config.yaml      the full resolved config (YAML, safe loader only)
    train.csv        one row per episode (CsvLog)
    tb/              TensorBoard scalars (ScalarLog)
    checkpoints/     ckpt_<step:010d>.pt, written atomically, loaded with weights_only=True
    eval/            evaluation results
    conditions/      evaluations under changed env settings, one folder each (netmarl.evaluate)
    .lock            flock()-ed by the process that trains in the folder

Every failure a user can cause (unwritable folder, a path escaping the run root, a config that does
not match the run being resumed, a corrupted checkpoint, a folder in use) is one readable line
naming the file (docs/reliability.md). Nothing here keeps global state.

Example:
    >>> import tempfile
    >>> root = tempfile.mkdtemp()
    >>> run = RunDir.standard(root, "cacc_catchup", "imagcomm", seed=0)
    >>> with run.lock():
    ...     _ = run.write_config({"seed": 0, "algo": {"lr": 0.001}})
    ...     path = run.save_checkpoint({"step": 10}, step=10)
    >>> run.load_checkpoint()["step"]
    10
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import os
import pickle
import random
import re
import shutil
import socket
import tempfile
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import torch
import yaml

__all__ = [
    "CheckpointError",
    "CsvLog",
    "FileLock",
    "LoadedCheckpoint",
    "RunDir",
    "RunDirError",
    "RunLockedError",
    "ScalarLog",
    "replaced_file",
    "replaced_folder",
    "resolve_under",
    "upgrade_csv_header",
    "rng_state",
    "set_rng_state",
]

CHECKPOINT_RE = re.compile(r"^ckpt_(\d{10})\.pt$")
_TMP_PREFIX = ".tmp-"
_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
_REFUSED_RE = re.compile(r"WeightsUnpickler error: (.*?)(?: was not an allowed|\.?\n|$)")
_BLOCKED_RE = re.compile(r"unsupported GLOBAL (\S+)")  # torch >= 2.6 wording for blocked modules
_STATE_SCALARS = (bool, int, float, str, bytes, type(None), torch.Tensor, torch.Size)


class RunDirError(ValueError):
    """A problem with a run folder or a path, as one readable line naming the path."""


class RunLockedError(RuntimeError):
    """The run folder is locked by another process (or another RunDir in this process)."""


class CheckpointError(ValueError):
    """A checkpoint is missing, truncated, corrupted or holds objects that are not plain data."""


@dataclass(frozen=True)
class LoadedCheckpoint:
    """The result of :meth:`RunDir.load_latest_valid`.

    Attributes:
        state: the loaded state dict.
        path: the checkpoint file it came from.
        skipped: ``(path, reason)`` for every newer checkpoint that failed to load.
    """

    state: dict[str, Any]
    path: Path
    skipped: tuple[tuple[Path, str], ...]


# ----------------------------------------------------------------------------------------------
# Paths and atomic files
# ----------------------------------------------------------------------------------------------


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


def _first_line(err: BaseException, limit: int = 200) -> str:
    text = str(err).strip().splitlines()
    line = text[0] if text else type(err).__name__
    return line if len(line) <= limit else line[: limit - 3] + "..."


def _fsync_dir(folder: Path) -> None:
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


def _atomic_write(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` via a temp file in the same folder: write, flush, fsync, rename, fsync dir.

    A crash at any moment leaves either the old file or the complete new one, never a partial
    one; on an exception the temp file is removed and the exception propagates.

    Args:
        path: the destination file.
        write: called with the open temp file (binary mode).
    """
    fd, tmp_name = tempfile.mkstemp(prefix=_TMP_PREFIX + path.name + ".", dir=path.parent)
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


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
    fd, name = tempfile.mkstemp(prefix=_TMP_PREFIX + path.stem + ".", suffix=path.suffix,
                                dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _aside_name(folder: Path) -> str:
    return f"{_TMP_PREFIX}{folder.name}.old"


def _restore_or_clean(target: Path) -> None:
    """Undo what a killed :func:`replaced_folder` left: a previous folder set aside while
    ``target`` is missing goes back into place; every other leftover is deleted."""
    parent = target.parent
    aside = parent / _aside_name(target)
    if aside.is_dir() and not target.exists():
        os.rename(aside, target)
    for leftover in parent.glob(f"{_TMP_PREFIX}{target.name}.*"):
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
        new = Path(tempfile.mkdtemp(prefix=f"{_TMP_PREFIX}{target.name}.new-", dir=parent))
        try:
            yield new
            for file in new.iterdir():
                with open(file, "rb") as fh:
                    os.fsync(fh.fileno())
            _fsync_dir(new)
            aside = parent / _aside_name(target)
            if target.exists():
                os.rename(target, aside)
            os.rename(new, target)
            _fsync_dir(parent)
        except BaseException:
            shutil.rmtree(new, ignore_errors=True)
            raise
        shutil.rmtree(aside, ignore_errors=True)
    finally:
        lock.release()


# ----------------------------------------------------------------------------------------------
# Config helpers
# ----------------------------------------------------------------------------------------------


def _plain(value: Any, key: str) -> Any:
    """Convert ``value`` to YAML-safe plain data (dicts, lists, scalars), naming a bad key."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{key}.{k}" if key else str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (bool, int, float, str, type(None))):
        return value
    if isinstance(value, Path):
        return str(value)
    raise RunDirError(
        f"config key {key or '<root>'!r} holds a {type(value).__name__}; "
        "only dicts, lists, str, int, float, bool and None can be written"
    )


def _flatten(data: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in data.items():
        key = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping) and v:
            out.update(_flatten(v, key))
        else:
            out[key] = v
    return out


def _ignored(key: str, ignore: set[str] | frozenset[str]) -> bool:
    """True if ``key`` (dotted) is ``ignore``-d: exactly, by a parent key, or by its leaf name."""
    parts = key.split(".")
    prefixes = {".".join(parts[: i + 1]) for i in range(len(parts))}
    return bool(prefixes & ignore) or parts[-1] in ignore


# ----------------------------------------------------------------------------------------------
# Checkpoint helpers
# ----------------------------------------------------------------------------------------------


def _check_state(value: Any, key: str = "state") -> None:
    """Refuse values that ``torch.load(weights_only=True)`` would refuse later, at save time."""
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, (str, int)):
                raise CheckpointError(f"{key}: key {k!r} is a {type(k).__name__}, not str or int")
            _check_state(v, f"{key}.{k}")
    elif isinstance(value, (list, tuple)):
        for i, v in enumerate(value):
            _check_state(v, f"{key}[{i}]")
    elif isinstance(value, (np.generic, np.ndarray)):  # np.float64 subclasses float
        raise CheckpointError(
            f"{key} is a numpy {type(value).__name__}, which weights_only loading refuses "
            "(convert with float(), int() or torch.as_tensor())"
        )
    elif not isinstance(value, _STATE_SCALARS):
        raise CheckpointError(
            f"{key} is a {type(value).__name__}, which weights_only loading refuses"
        )


def _checkpoint_step(path: Path) -> int | None:
    match = CHECKPOINT_RE.match(path.name)
    return int(match.group(1)) if match else None


def _load_file(path: Path) -> dict[str, Any]:
    """Load one checkpoint file safely, mapping every failure to a one-line CheckpointError."""
    if not path.is_file():
        raise CheckpointError(f"checkpoint {path} does not exist")
    try:
        state = torch.load(path, weights_only=True, map_location="cpu")
    except pickle.UnpicklingError as err:
        found = _REFUSED_RE.search(str(err))
        what = found.group(1).strip() if found else ""
        blocked = _BLOCKED_RE.search(str(err))
        what = what or (f"GLOBAL {blocked.group(1)}" if blocked else "")
        if not what:  # garbage bytes (e.g. "Unsupported operand"), not a refused object
            raise CheckpointError(
                f"checkpoint {path} is corrupted: not a readable torch checkpoint"
            ) from None
        raise CheckpointError(
            f"checkpoint {path} holds objects that weights_only loading refuses ({what})"
        ) from None
    except Exception as err:  # truncated or garbled: RuntimeError, EOFError, ...
        raise CheckpointError(f"checkpoint {path} is corrupted: {_first_line(err)}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(state).__name__}, not a dict")
    return state


# ----------------------------------------------------------------------------------------------
# RNG states
# ----------------------------------------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def rng_state(
    np_rng: np.random.Generator | None = None,
    torch_gen: torch.Generator | None = None,
    py_rng: random.Random | None = None,
    torch_global: bool = True,
) -> dict[str, Any]:
    """Capture RNG states as checkpoint-safe data (loadable with ``weights_only=True``).

    numpy's bit-generator state holds 128-bit ints (PCG64) or arrays (MT19937); it is stored as a
    JSON string, which keeps every int exact whatever the torch version's unpickler allows.

    Args:
        np_rng: a numpy Generator (its ``bit_generator.state`` is captured).
        torch_gen: an explicit CPU ``torch.Generator``.
        py_rng: a ``random.Random`` instance.
        torch_global: also capture torch's default CPU generator (used by ``nn.init`` and
            ``torch.distributions`` sampling, which take no generator argument).

    Returns:
        A dict with the keys ``torch_cpu``, ``torch_generator`` (uint8 tensors), ``numpy`` and
        ``python`` (JSON strings), each present only if captured.
    """
    out: dict[str, Any] = {}
    if torch_global:
        out["torch_cpu"] = torch.get_rng_state()
    if torch_gen is not None:
        out["torch_generator"] = torch_gen.get_state()
    if np_rng is not None:
        out["numpy"] = json.dumps(_jsonable(np_rng.bit_generator.state))
    if py_rng is not None:
        out["python"] = json.dumps(_jsonable(py_rng.getstate()))
    return out


def set_rng_state(
    state: Mapping[str, Any],
    np_rng: np.random.Generator | None = None,
    torch_gen: torch.Generator | None = None,
    py_rng: random.Random | None = None,
    torch_global: bool = True,
) -> None:
    """Restore states captured by :func:`rng_state` into the given generators, in place.

    Args:
        state: the dict returned by :func:`rng_state` (possibly after a checkpoint round trip).
        np_rng: the numpy Generator to restore (same bit-generator type as when captured).
        torch_gen: the torch Generator to restore.
        py_rng: the ``random.Random`` to restore.
        torch_global: also restore torch's default CPU generator, if captured.

    Raises:
        CheckpointError: if a generator is given but ``state`` holds no state for it.
    """
    targets = {"numpy": np_rng, "torch_generator": torch_gen, "python": py_rng}
    for key, target in targets.items():
        if target is not None and key not in state:
            raise CheckpointError(f"RNG state has no {key!r} entry (has: {sorted(state)})")
    if torch_global and "torch_cpu" in state:
        torch.set_rng_state(state["torch_cpu"])
    if torch_gen is not None:
        torch_gen.set_state(state["torch_generator"])
    if np_rng is not None:
        np_rng.bit_generator.state = json.loads(state["numpy"])
    if py_rng is not None:
        version, internal, gauss = json.loads(state["python"])
        py_rng.setstate((version, tuple(internal), gauss))


# ----------------------------------------------------------------------------------------------
# Locks
# ----------------------------------------------------------------------------------------------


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


# ----------------------------------------------------------------------------------------------
# The run folder
# ----------------------------------------------------------------------------------------------


class RunDir:
    """One run folder: its layout, its lock, its config and its checkpoints.

    Args:
        path: the run folder (relative paths are taken relative to ``root`` if given).
        root: if given, ``path`` must resolve to a folder under it (``..`` and symbolic links
            out of it are rejected).

    Raises:
        RunDirError: if ``path`` escapes ``root``.
    """

    LOCK_NAME = ".lock"

    def __init__(self, path: str | Path, root: str | Path | None = None) -> None:
        if root is not None:
            self.path = resolve_under(root, path)
        else:
            self.path = Path(path).expanduser().resolve()
        self.config_path = self.path / "config.yaml"
        self.train_csv = self.path / "train.csv"
        self.tb_dir = self.path / "tb"
        self.checkpoint_dir = self.path / "checkpoints"
        self.eval_dir = self.path / "eval"
        self.lock_path = self.path / self.LOCK_NAME
        self._lock = FileLock(self.lock_path)

    @classmethod
    def standard(cls, root: str | Path, scenario: str, algo: str, seed: int) -> RunDir:
        """The standard folder ``<root>/<scenario>/<algo>/seed<seed>``.

        Args:
            root: the runs root (e.g. ``runs``).
            scenario: scenario key, e.g. ``cacc_catchup``.
            algo: algorithm key, e.g. ``imagcomm``.
            seed: the run's seed (a non-negative integer).

        Raises:
            RunDirError: if a name is not a plain folder name or the seed is negative.
        """
        for what, name in (("scenario", scenario), ("algo", algo)):
            if not _NAME_RE.match(name) or name in (".", ".."):
                raise RunDirError(f"{what} {name!r} is not a plain folder name")
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise RunDirError(f"seed {seed!r} must be a non-negative integer")
        return cls(Path(scenario) / algo / f"seed{seed}", root=root)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    @property
    def exists(self) -> bool:
        """True if the folder holds a ``config.yaml`` (a run was started here)."""
        return self.config_path.is_file()

    def create(self) -> RunDir:
        """Create the folder and its ``tb/``, ``checkpoints/`` and ``eval/`` subfolders.

        Returns:
            ``self``, for chaining.

        Raises:
            RunDirError: if a folder cannot be created or written (one line naming the path).
        """
        for folder in (self.path, self.tb_dir, self.checkpoint_dir, self.eval_dir):
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as err:
                existing = next((p for p in folder.parents if p.exists()), None)
                where = (f" ({existing} refuses new folders)"
                         if existing is not None and not os.access(existing, os.W_OK) else "")
                raise RunDirError(
                    f"cannot create run folder {folder}: {err.strerror or _first_line(err)}"
                    f"{where}") from None
        try:  # mkdir(exist_ok=True) succeeds on a read-only folder; probe a real write.
            with tempfile.TemporaryFile(dir=self.path):
                pass
        except OSError as err:
            raise RunDirError(
                f"run folder {self.path} is not writable: {err.strerror or _first_line(err)}"
            ) from None
        return self

    def clear(self) -> None:
        """Delete this run's files (config, train.csv, tb/, checkpoints/, eval/, conditions/)
        to start over.

        Other files in the folder are left alone. The lock must be held, so a running run is
        never wiped.

        Raises:
            RuntimeError: if this RunDir does not hold the lock.
        """
        if not self._lock.held:
            raise RuntimeError(f"clear() needs the lock on {self.path}; call acquire() first")
        for file in (self.config_path, self.train_csv):
            file.unlink(missing_ok=True)
        for folder in (self.tb_dir, self.checkpoint_dir, self.eval_dir, self.path / "conditions"):
            shutil.rmtree(folder, ignore_errors=True)
        self.create()

    # -- locking --------------------------------------------------------------------------------

    @property
    def locked(self) -> bool:
        """True while this RunDir holds the folder's lock."""
        return self._lock.held

    def acquire(self) -> None:
        """Create the folder and take its lock (non-blocking).

        The lock is an ``flock`` on ``.lock``, so the kernel drops it when the process exits,
        however it dies: a ``kill -9`` never leaves a stale lock. The holder's PID and host are
        written into the file for the error message. Note: a child created by ``fork`` shares
        the lock until it exits (``spawn``/``forkserver`` workers and exec-ed programs do not).

        Raises:
            RunLockedError: if another process, or another RunDir in this process, holds it.
            RuntimeError: if this RunDir already holds it.
        """
        if self._lock.held:
            raise RuntimeError(f"{self!r} already holds its lock")
        self.create()
        if not self._lock.acquire():
            raise RunLockedError(f"run folder {self.path} is in use by {self._lock.holder()} "
                                 f"(lock file {self.lock_path})")

    def release(self) -> None:
        """Release the lock (a no-op if not held). The lock file itself stays."""
        self._lock.release()

    @contextlib.contextmanager
    def lock(self) -> Iterator[RunDir]:
        """Hold the lock for the ``with`` block: ``with run.lock(): ...``.

        Yields:
            ``self``.

        Raises:
            RunLockedError: if the folder is in use.
        """
        self.acquire()
        try:
            yield self
        finally:
            self.release()

    # -- config ---------------------------------------------------------------------------------

    def write_config(self, data: Mapping[str, Any]) -> Path:
        """Write ``config.yaml`` atomically (``yaml.safe_dump``, keys in the given order).

        Args:
            data: the full resolved config as plain data (nested dicts, lists, scalars).

        Returns:
            The path of ``config.yaml``.

        Raises:
            RunDirError: if a value is not plain data (naming its key) or the folder is unwritable.
        """
        text = yaml.safe_dump(
            _plain(data, ""), sort_keys=False, default_flow_style=False, allow_unicode=True
        )
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            _atomic_write(self.config_path, lambda fh: fh.write(text.encode("utf-8")))
        except OSError as err:
            raise RunDirError(
                f"cannot write {self.config_path}: {err.strerror or _first_line(err)}"
            ) from None
        return self.config_path

    def read_config(self) -> dict[str, Any]:
        """Read ``config.yaml`` with ``yaml.safe_load`` (never executes anything from the file).

        Returns:
            The config as a dict.

        Raises:
            RunDirError: if the file is missing, malformed or not a mapping.
        """
        try:
            text = self.config_path.read_text(encoding="utf-8")
        except OSError as err:
            raise RunDirError(f"cannot read {self.config_path}: {err.strerror}") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as err:
            mark = getattr(err, "problem_mark", None)
            where = f" (line {mark.line + 1}, column {mark.column + 1})" if mark else ""
            problem = getattr(err, "problem", None) or _first_line(err)
            raise RunDirError(f"malformed YAML in {self.config_path}{where}: {problem}") from None
        if not isinstance(data, dict):
            raise RunDirError(f"{self.config_path} holds a {type(data).__name__}, not a mapping")
        return data

    def check_config_matches(
        self,
        data: Mapping[str, Any],
        ignore: set[str] | frozenset[str] = frozenset({"total_steps"}),
        saved: Mapping[str, Any] | None = None,
    ) -> None:
        """Check that ``data`` equals the run folder's config before resuming it.

        Both sides are compared after a YAML round trip (so tuples equal lists, as on disk).

        Args:
            data: the config of the command now being run.
            saved: the folder's config as the caller reads it (for example with defaults filled
                in for keys added to the schema since the run was written); default: the file.
            ignore: keys allowed to differ (a resume may extend ``total_steps``). An entry
                matches a dotted key exactly (``train.total_steps``), a whole subtree
                (``train``), or a leaf name anywhere (``total_steps``).

        Raises:
            RunDirError: naming the first differing keys, e.g.
                ``algo.lr: 0.0005 in the run folder vs 0.001 now``.
        """
        saved = _flatten(self.read_config() if saved is None else dict(saved))
        now = _flatten(yaml.safe_load(yaml.safe_dump(_plain(data, ""))) or {})
        missing = object()
        diffs = []
        for key in list(saved) + [k for k in now if k not in saved]:
            old, new = saved.get(key, missing), now.get(key, missing)
            if old != new and not _ignored(key, ignore):
                old_s = "missing" if old is missing else repr(old)
                new_s = "missing" if new is missing else repr(new)
                diffs.append(f"{key}: {old_s} in the run folder vs {new_s} now")
        if diffs:
            more = f" (and {len(diffs) - 3} more)" if len(diffs) > 3 else ""
            raise RunDirError(
                f"config does not match the run in {self.path}: "
                + "; ".join(diffs[:3])
                + more
                + "; use the same config to resume, or start over"
            )

    # -- checkpoints ----------------------------------------------------------------------------

    def checkpoint_path(self, step: int) -> Path:
        """The file name of the checkpoint at ``step``: ``checkpoints/ckpt_<step:010d>.pt``."""
        return self.checkpoint_dir / f"ckpt_{step:010d}.pt"

    def checkpoints(self) -> list[Path]:
        """Complete checkpoint files, oldest step first (never the temp files of a write)."""
        if not self.checkpoint_dir.is_dir():
            return []
        found = [(_checkpoint_step(p), p) for p in self.checkpoint_dir.iterdir() if p.is_file()]
        return [p for step, p in sorted((s, p) for s, p in found if s is not None)]

    def latest_checkpoint(self) -> Path | None:
        """The complete checkpoint with the highest step, or ``None`` if there is none."""
        found = self.checkpoints()
        return found[-1] if found else None

    def save_checkpoint(self, state: Mapping[str, Any], step: int, keep: int = 3) -> Path:
        """Write ``state`` as the checkpoint of ``step`` atomically, then apply retention.

        The file is written to a temp file in ``checkpoints/``, flushed and fsync-ed, renamed
        over ``ckpt_<step:010d>.pt`` and the folder fsync-ed, so a crash or ``kill -9`` at any
        moment leaves only complete checkpoints. Afterwards the ``keep`` newest checkpoints are
        kept (always including this one); checkpoints with a step above ``step`` are deleted too,
        as they belong to a continuation abandoned by resuming from an earlier checkpoint, and
        would otherwise be picked as "latest". Temp files left by interrupted writes are removed.

        Args:
            state: plain data (tensors, ints, floats, str, bool, None, lists/tuples/dicts of
                those), e.g. ``{"policy": model.state_dict(), "rng": rng_state(...)}``.
            step: the training step (env steps or updates; >= 0).
            keep: how many checkpoints to keep (>= 1).

        Returns:
            The path of the checkpoint written.

        Raises:
            CheckpointError: if ``state`` holds a value that ``weights_only`` loading refuses.
            ValueError: if ``step`` < 0 or ``keep`` < 1.
        """
        if step < 0 or keep < 1:
            raise ValueError(f"need step >= 0 and keep >= 1, got step={step}, keep={keep}")
        _check_state(dict(state))
        path = self.checkpoint_path(step)
        # serialised in memory first: torch.save on a full disk fails with an unreadable
        # "enforce fail" error, a plain write with the OS's reason (ENOSPC and so on)
        buffer = io.BytesIO()
        torch.save(dict(state), buffer)
        try:
            self.checkpoint_dir.mkdir(parents=True, exist_ok=True)
            _atomic_write(path, lambda fh: fh.write(buffer.getbuffer()))
        except OSError as err:
            raise RunDirError(f"cannot write {path}: {err.strerror or _first_line(err)}; the "
                              "previous checkpoint is kept") from None
        self._prune(path, step, keep)
        return path

    def apply_retention(self, keep: int) -> None:
        """Keep the ``keep`` newest checkpoints and delete the temp files of interrupted
        writes, as :meth:`save_checkpoint` does after each write.

        A ``kill -9`` between a checkpoint's rename and its retention leaves at most
        ``keep + 1`` complete checkpoints (and a kill inside a write one ``.tmp-*`` file);
        training calls this at every start, so the next start prunes them before it trains.
        """
        found = self.checkpoints()
        if found:
            self._prune(found[-1], _checkpoint_step(found[-1]) or 0, keep)
        elif self.checkpoint_dir.is_dir():
            for tmp in self.checkpoint_dir.glob(_TMP_PREFIX + "*"):
                tmp.unlink(missing_ok=True)

    def _prune(self, written: Path, step: int, keep: int) -> None:
        """Apply the retention of :meth:`save_checkpoint` and remove stale temp files."""
        older = [p for p in self.checkpoints() if p != written]
        newer = [p for p in older if (_checkpoint_step(p) or 0) > step]
        older = [p for p in older if p not in newer]
        for path in newer + older[: max(0, len(older) - (keep - 1))]:
            path.unlink(missing_ok=True)
        for tmp in self.checkpoint_dir.glob(_TMP_PREFIX + "*"):
            tmp.unlink(missing_ok=True)
        _fsync_dir(self.checkpoint_dir)

    def load_checkpoint(self, path: str | Path | None = None) -> dict[str, Any]:
        """Load a checkpoint with ``torch.load(weights_only=True, map_location="cpu")``.

        Args:
            path: the file to load; the latest checkpoint if ``None``.

        Returns:
            The state dict.

        Raises:
            CheckpointError: if there is no checkpoint, or the file is truncated, corrupted or
                holds objects that are not plain data (one line naming the file).
        """
        if path is None:
            path = self.latest_checkpoint()
            if path is None:
                raise CheckpointError(f"no checkpoint in {self.checkpoint_dir}")
        return _load_file(Path(path))

    def set_aside(self, path: Path) -> Path:
        """Rename an unreadable checkpoint to ``<name>.unreadable``, out of the resume order:
        nothing netmarl does deletes it, and it is never picked as the newest again."""
        target = path.with_name(path.name + ".unreadable")
        os.replace(path, target)
        _fsync_dir(path.parent)
        return target

    def load_latest_valid(self) -> LoadedCheckpoint | None:
        """Load the newest checkpoint that loads, skipping corrupted newer ones.

        Returns:
            The state, its path and the ``(path, reason)`` of each skipped newer checkpoint; or
            ``None`` if the folder has no checkpoint at all (a fresh run).

        Raises:
            CheckpointError: if checkpoints exist but none of them loads.
        """
        skipped: list[tuple[Path, str]] = []
        for path in reversed(self.checkpoints()):
            try:
                state = _load_file(path)
            except CheckpointError as err:
                skipped.append((path, str(err)))
                continue
            return LoadedCheckpoint(state=state, path=path, skipped=tuple(skipped))
        if skipped:
            names = ", ".join(p.name for p, _ in skipped)
            raise CheckpointError(f"no checkpoint in {self.checkpoint_dir} loads ({names})")
        return None


# ----------------------------------------------------------------------------------------------
# Logs
# ----------------------------------------------------------------------------------------------


def upgrade_csv_header(path: Path, fieldnames: list[str]) -> None:
    """Append the last of ``fieldnames`` to the header of a CSV written before that column
    existed (a ``train.csv`` from before ``env_restarts``).

    Old rows keep one field fewer, which CSV readers read as an empty last column.
    """
    if not path.is_file():
        return
    text = path.read_text(encoding="utf-8")
    header, sep, rest = text.partition("\n")
    if sep and header == ",".join(fieldnames[:-1]):
        tmp = path.with_name(path.name + ".upgrade")
        tmp.write_text(",".join(fieldnames) + "\n" + rest, encoding="utf-8")
        os.replace(tmp, path)


class CsvLog:
    """An append-only CSV log (``train.csv``: one row per episode), flushed after every row.

    Opening an existing file checks its header against ``fieldnames`` and drops a torn last
    line (a write cut short by a crash), so appended rows never merge with it.

    Args:
        path: the CSV file (created with a header if missing or empty).
        fieldnames: the columns, in order.
        fsync: also ``os.fsync`` after every row (durable against power loss; slower).

    Raises:
        ValueError: if the file's header differs from ``fieldnames``.
    """

    def __init__(self, path: str | Path, fieldnames: list[str], fsync: bool = False) -> None:
        self.path = Path(path)
        self.fieldnames = list(fieldnames)
        self._fsync = fsync
        if len(set(self.fieldnames)) != len(self.fieldnames) or not self.fieldnames:
            raise ValueError(f"fieldnames must be non-empty and unique, got {self.fieldnames}")
        text = self.path.read_text(encoding="utf-8") if self.path.is_file() else ""
        complete = text[: text.rfind("\n") + 1]
        if complete:
            self._check_header(complete)
        if complete != text:
            with open(self.path, "r+b") as fh:
                fh.truncate(len(complete.encode("utf-8")))
        self._fh = open(self.path, "a", encoding="utf-8", newline="", buffering=1)
        self._writer = csv.DictWriter(self._fh, self.fieldnames, restval="", lineterminator="\n")
        if not complete:
            self._writer.writeheader()
            self._sync()

    def _check_header(self, text: str) -> None:
        header = next(csv.reader([text.split("\n", 1)[0]]), [])
        if header != self.fieldnames:
            raise ValueError(
                f"{self.path} has columns {header}, expected {self.fieldnames}; "
                "it belongs to a different run layout"
            )

    @classmethod
    def resume(
        cls, path: str | Path, fieldnames: list[str], keep_until: int | float, key: str = "episode"
    ) -> CsvLog:
        """Open a log for a resumed run, dropping rows written after its checkpoint.

        Rows whose ``key`` is above ``keep_until`` and a torn last line are removed, and the file
        is rewritten atomically, so the resumed run appends with no duplicated or missing rows.

        Args:
            path: the CSV file (a missing file starts a new log).
            fieldnames: the columns, in order (must contain ``key``).
            keep_until: the last ``key`` value covered by the checkpoint being resumed.
            key: the column counting rows, e.g. ``episode``.

        Returns:
            The opened log.

        Raises:
            ValueError: if the header differs or a complete row has a non-numeric ``key``.
        """
        path = Path(path)
        if key not in fieldnames:
            raise ValueError(f"key {key!r} is not one of the fieldnames {list(fieldnames)}")
        if path.is_file():
            text = path.read_text(encoding="utf-8")
            complete = text[: text.rfind("\n") + 1]
            rows = list(csv.reader(complete.splitlines()))
            if rows and rows[0] != list(fieldnames):
                raise ValueError(f"{path} has columns {rows[0]}, expected {list(fieldnames)}")
            col = list(fieldnames).index(key)
            kept = [r for r in rows[1:] if cls._row_key(path, r, col, key) <= keep_until]
            _atomic_write(path, lambda fh: cls._write_rows(fh, list(fieldnames), kept))
        return cls(path, fieldnames)

    @staticmethod
    def _row_key(path: Path, row: list[str], col: int, key: str) -> float:
        try:
            return float(row[col])
        except (IndexError, ValueError):
            raise ValueError(f"{path}: row {row} has no numeric {key!r}") from None

    @staticmethod
    def _write_rows(fh: IO[bytes], fieldnames: list[str], rows: list[list[str]]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows([fieldnames, *rows])
        fh.write(buf.getvalue().encode("utf-8"))

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row and flush it (missing fields are written empty).

        Args:
            row: values by column name.

        Raises:
            ValueError: if ``row`` has a field that is not a column.
        """
        unknown = [k for k in row if k not in self.fieldnames]
        if unknown:
            raise ValueError(f"{self.path}: unknown fields {unknown} (columns: {self.fieldnames})")
        self._writer.writerow(row)
        self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if not self._fh.closed:
            self._sync()
            self._fh.close()

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ScalarLog:
    """TensorBoard scalars via ``torch.utils.tensorboard.SummaryWriter``.

    If tensorboard cannot be imported, the log becomes a no-op after one warning.

    Args:
        tb_dir: the event-file folder (the run folder's ``tb/``).
        purge_step: on resume, the step resumed from; TensorBoard then hides events at or after
            it that an interrupted earlier process wrote, so curves have no doubled segment.
    """

    def __init__(self, tb_dir: str | Path, purge_step: int | None = None) -> None:
        self.tb_dir = Path(tb_dir)
        self._writer: Any = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as err:
            warnings.warn(
                f"TensorBoard logging disabled ({_first_line(err)}); CSV logs are still written",
                RuntimeWarning,
                stacklevel=2,
            )
            return
        self._writer = SummaryWriter(str(self.tb_dir), purge_step=purge_step)

    @property
    def enabled(self) -> bool:
        """False if tensorboard is unavailable (every call is then a no-op)."""
        return self._writer is not None

    def scalars(self, step: int, /, **values: float | None) -> None:
        """Log scalars at ``step``; ``None`` values are skipped.

        Tags with a ``/`` group curves: ``log.scalars(step, **{"loss/policy": 0.3})``.

        Args:
            step: the x-axis value (env steps).
            **values: tag -> number.
        """
        if self._writer is None:
            return
        for tag, value in values.items():
            if value is not None:
                self._writer.add_scalar(tag, float(value), global_step=step)

    def flush(self) -> None:
        """Write pending events to disk."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close the event file (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> ScalarLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
