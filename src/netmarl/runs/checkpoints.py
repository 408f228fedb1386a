"""Checkpoints and RNG states: what a checkpoint may hold, its files in a run's
``checkpoints/`` (written atomically, loaded with ``weights_only=True``, the newest that loads
picked, older ones pruned), and RNG states captured as checkpoint-safe data.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import random
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from netmarl.runs.files import TMP_PREFIX, RunDirError, atomic_write, first_line, fsync_dir

__all__ = ["CHECKPOINT_RE", "CheckpointError", "CheckpointFolder", "LoadedCheckpoint",
           "rng_state", "set_rng_state"]

CHECKPOINT_RE = re.compile(r"^ckpt_(\d{10})\.pt$")
_REFUSED_RE = re.compile(r"WeightsUnpickler error: (.*?)(?: was not an allowed|\.?\n|$)")
_BLOCKED_RE = re.compile(r"unsupported GLOBAL (\S+)")  # torch >= 2.6 wording for blocked modules
_STATE_SCALARS = (bool, int, float, str, bytes, type(None), torch.Tensor, torch.Size)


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
        raise CheckpointError(f"checkpoint {path} is corrupted: {first_line(err)}") from None
    if not isinstance(state, dict):
        raise CheckpointError(f"checkpoint {path} holds a {type(state).__name__}, not a dict")
    return state


class CheckpointFolder:
    """The checkpoints of one run, ``checkpoint_dir/ckpt_<step:010d>.pt`` (a base of
    :class:`netmarl.runs.RunDir`, which sets ``checkpoint_dir``)."""

    checkpoint_dir: Path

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
            atomic_write(path, lambda fh: fh.write(buffer.getbuffer()))
        except OSError as err:
            raise RunDirError(f"cannot write {path}: {err.strerror or first_line(err)}; the "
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
            for tmp in self.checkpoint_dir.glob(TMP_PREFIX + "*"):
                tmp.unlink(missing_ok=True)

    def _prune(self, written: Path, step: int, keep: int) -> None:
        """Apply the retention of :meth:`save_checkpoint` and remove stale temp files."""
        older = [p for p in self.checkpoints() if p != written]
        newer = [p for p in older if (_checkpoint_step(p) or 0) > step]
        older = [p for p in older if p not in newer]
        for path in newer + older[: max(0, len(older) - (keep - 1))]:
            path.unlink(missing_ok=True)
        for tmp in self.checkpoint_dir.glob(TMP_PREFIX + "*"):
            tmp.unlink(missing_ok=True)
        fsync_dir(self.checkpoint_dir)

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
        fsync_dir(path.parent)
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
