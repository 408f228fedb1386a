"""Typed configuration helpers shared by environments, algorithms and the trainer.

Every config is a pydantic model with ``extra="forbid"``: a mistyped key or an out-of-range value
becomes one ``ConfigError`` line that names the key, instead of a traceback deep in training.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, TypeVar

import yaml
from pydantic import BaseModel, ConfigDict, ValidationError

__all__ = ["ConfigError", "StrictModel", "build", "parse_value", "load_yaml"]

M = TypeVar("M", bound=BaseModel)


class ConfigError(ValueError):
    """A bad configuration key or value (always a single readable line)."""


class StrictModel(BaseModel):
    """Base of every netmarl config: unknown keys are errors, instances are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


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
