"""Typed configuration helpers shared by environments, algorithms and the trainer.

Every config is a pydantic model with ``extra="forbid"``: a mistyped key, an out-of-range or
non-finite value becomes one ``ConfigError`` line that names the key, instead of a traceback deep
in training. :func:`check_memory` refuses an array size the machine cannot hold before it is
allocated.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = ["ConfigError", "StrictModel", "build", "parse_value", "load_yaml", "check_memory",
           "memory_limit"]

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A bad configuration key or value (always a single readable line)."""


class StrictModel(BaseModel):
    """Base of every netmarl config: unknown keys and non-finite floats (``inf``, ``nan``) are
    errors, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True,
                              allow_inf_nan=False)


def _format(err: ValidationError, where: str) -> str:
    parts = []
    for e in err.errors():
        key = ".".join(str(p) for p in e["loc"])
        if e["type"] == "extra_forbidden":
            parts.append(f"unknown key {key!r}")
        elif not key:  # a check across keys: its message says what is wrong
            parts.append(str(e["msg"]).removeprefix("Value error, "))
        else:
            got = e.get("input")
            parts.append(f"{key}={got!r}: {e['msg']}")
    return f"{where}: " + "; ".join(parts)


def build(model: type[M], values: Mapping[str, Any] | None = None, where: str = "config") -> M:
    """Validate ``values`` into ``model``, raising a one-line :class:`ConfigError`.

    Args:
        model: the pydantic config class.
        values: keys and values (unknown keys are rejected).
        where: a prefix naming what is being configured, for the message.
    """
    try:
        return model.model_validate(dict(values or {}))
    except ValidationError as err:
        fields = ", ".join(model.model_fields)
        msg = _format(err, where)
        if any(e["type"] == "extra_forbidden" for e in err.errors()):
            msg += f" (valid keys: {fields})"
        raise ConfigError(msg) from None


def parse_value(text: str) -> Any:
    """Parse the right-hand side of ``--set key=value`` with YAML's safe scalar rules."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def load_yaml(path: str) -> dict[str, Any]:
    """Read a YAML mapping with the safe loader; malformed files are one-line errors."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{path}: file not found") from None
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        loc = f" (line {mark.line + 1})" if mark is not None else ""
        raise ConfigError(f"{path}: malformed YAML{loc}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level, got {type(data).__name__}")
    return data


def memory_limit(device: Any = None) -> int:
    """Bytes of memory arrays on ``device`` can use at most: a CUDA device's total memory, else
    the host's physical memory (or the cgroup's ``memory.max``, if lower)."""
    if device is not None and getattr(device, "type", str(device).split(":")[0]) == "cuda":
        import torch

        return int(torch.cuda.get_device_properties(device).total_memory)
    limit = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    try:
        cgroup = Path("/sys/fs/cgroup/memory.max").read_text().strip()
    except OSError:
        cgroup = "max"
    return min(limit, int(cgroup)) if cgroup.isdigit() else limit


def _gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:,.1f} GiB"


def check_memory(nbytes: int, what: str, device: Any = None) -> None:
    """Refuse, before allocating, arrays of ``nbytes`` in all that exceed :func:`memory_limit`.

    Args:
        nbytes: the bytes the arrays would take.
        what: the size and the arrays, for the message (``"num_envs=10000000 platoons of 600
            steps (state [B, T+1] and [B, N] float64)"``).
        device: where they would live (None: host memory).

    Raises:
        ConfigError: naming ``what``, the bytes needed and the bytes there are.
    """
    limit = memory_limit(device)
    if nbytes > limit:
        where = "this GPU" if device is not None and "cuda" in str(device) else "this machine"
        raise ConfigError(f"{what}: needs {_gib(nbytes)}, more than the {_gib(limit)} of "
                          f"memory {where} has")
