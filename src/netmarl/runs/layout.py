"""The run folder: its layout, its lock and its config (checkpoints: :mod:`.checkpoints`)."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

import yaml

from netmarl.runs.checkpoints import CheckpointFolder
from netmarl.runs.files import FileLock, RunDirError, atomic_write, first_line, resolve_under

__all__ = ["RunDir", "RunLockedError"]

_NAME_RE = re.compile(r"^[A-Za-z0-9_.-]+$")


class RunLockedError(RuntimeError):
    """The run folder is locked by another process (or another RunDir in this process)."""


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
# The run folder
# ----------------------------------------------------------------------------------------------


class RunDir(CheckpointFolder):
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
                    f"cannot create run folder {folder}: {err.strerror or first_line(err)}"
                    f"{where}") from None
        try:  # mkdir(exist_ok=True) succeeds on a read-only folder; probe a real write.
            with tempfile.TemporaryFile(dir=self.path):
                pass
        except OSError as err:
            raise RunDirError(
                f"run folder {self.path} is not writable: {err.strerror or first_line(err)}"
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
            atomic_write(self.config_path, lambda fh: fh.write(text.encode("utf-8")))
        except OSError as err:
            raise RunDirError(
                f"cannot write {self.config_path}: {err.strerror or first_line(err)}"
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
            problem = getattr(err, "problem", None) or first_line(err)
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
