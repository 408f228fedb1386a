"""Presets: named sets of hyper-parameters per scenario and algorithm.

``paper/<scenario>.yaml`` holds the reference code's settings (the paper's recipe); every other
preset, ``<name>/<scenario>.yaml``, lists only its departures from ``paper``, each with a
comment on what it buys. A preset file has up to three sections::

    base: atsc_grid          # optional: start from this scenario's file of the same preset
    defaults: {...}          # keys of every algorithm's run config
    algos:                   # per-algorithm keys, merged over the defaults
      neurcomm: {...}

Unknown sections and algorithm keys are one-line errors (a typo never falls back silently);
the merged keys are validated by the run config itself.

Example:
    >>> from netmarl.presets import preset_names, load_preset
    >>> preset_names("cacc_catchup")
    ['paper', 'tuned']
    >>> load_preset("cacc_catchup", "imagcomm")["a2c"]["entropy_coef"]
    0.05
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from importlib import resources
from typing import Any

import yaml
from pydantic import Field

from netmarl.config import ConfigError, StrictModel, build

__all__ = ["PAPER", "preset_names", "load_preset", "listed_algorithms", "deep_merge"]

#: the reference settings every other preset departs from
PAPER = "paper"


class PresetFile(StrictModel):
    """The schema of one preset file."""

    base: str | None = Field(None, description="a scenario whose file this one extends")
    defaults: dict[str, Any] = Field(default_factory=dict)
    algos: dict[str, dict[str, Any]] = Field(default_factory=dict)


def deep_merge(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` merged in, nested mappings key by key (inputs untouched)."""
    out = copy.deepcopy(dict(base))
    for k, v in extra.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, Mapping) and isinstance(
            out.get(k), dict) else copy.deepcopy(v)
    return out


def _root(root: Any = None) -> Any:
    """The folder of preset folders: this package's own unless a test names another."""
    return resources.files(__name__) if root is None else root


def preset_names(scenario: str, root: Any = None) -> list[str]:
    """The presets that have a file for ``scenario``, ``paper`` first."""
    root = _root(root)
    names = [d.name for d in root.iterdir()
             if d.is_dir() and d.joinpath(f"{scenario}.yaml").is_file()]
    return sorted(names, key=lambda n: (n != PAPER, n))


def _read(preset: str, scenario: str, root: Any) -> PresetFile:
    path = _root(root).joinpath(preset, f"{scenario}.yaml")
    if not path.is_file():
        raise ConfigError(f"preset {preset!r} has no settings for {scenario}; presets for "
                          f"{scenario}: {', '.join(preset_names(scenario, root))}")
    where = f"preset {preset}/{scenario}.yaml"
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8")) or {}
    except yaml.YAMLError:
        raise ConfigError(f"{where}: malformed YAML") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping at the top level")
    return build(PresetFile, data, where=where)


def load_preset(scenario: str, algo: str, preset: str = PAPER, root: Any = None
                ) -> dict[str, Any]:
    """The run-config keys of ``(scenario, algo)`` under ``preset``, as a plain dict.

    ``paper``: its defaults, then its ``algos[algo]``; any other preset: that, then the
    preset's own defaults and ``algos[algo]`` over it. The dict names ``preset`` too.
    ``root``: another folder of preset folders (tests).

    Raises:
        ConfigError: an unknown scenario, algorithm or preset, or a preset file naming an
            unknown algorithm (one line).
    """
    from netmarl.algos import algorithm_names
    from netmarl.envs import scenario_names

    if scenario not in scenario_names():
        raise ConfigError(f"unknown scenario {scenario!r}; valid: {', '.join(scenario_names())}")
    if algo not in algorithm_names():
        raise ConfigError(f"unknown algorithm {algo!r}; valid: {', '.join(algorithm_names())}")
    merged: dict[str, Any] = {}
    for name in dict.fromkeys([PAPER, preset]):
        merged = _merge_file(merged, name, scenario, algo, root, set())
    return {"scenario": scenario, "algo": algo, "preset": preset, **merged}


def listed_algorithms(preset: str, scenario: str, root: Any = None) -> set[str]:
    """The algorithms that ``preset``'s file of ``scenario`` or its bases give a line."""
    part = _read(preset, scenario, root)
    below = listed_algorithms(preset, part.base, root) if part.base is not None else set()
    return set(part.algos) | below


def _merge_file(merged: dict[str, Any], name: str, scenario: str, algo: str, root: Any,
                seen: set[str]) -> dict[str, Any]:
    """``merged`` with preset ``name``'s file of ``scenario`` (after its ``base``) over it."""
    from netmarl.algos import algorithm_names
    from netmarl.envs import scenario_names

    if scenario in seen:
        raise ConfigError(f"preset {name}: the bases of {scenario}.yaml run in a circle")
    part = _read(name, scenario, root)
    unknown = sorted(set(part.algos) - set(algorithm_names()))
    if unknown:
        raise ConfigError(f"preset {name}/{scenario}.yaml: unknown algorithm "
                          f"{unknown[0]!r}; valid: {', '.join(algorithm_names())}")
    if part.base is not None:
        if part.base not in scenario_names():
            raise ConfigError(f"preset {name}/{scenario}.yaml: base {part.base!r} is not a "
                              "scenario")
        merged = _merge_file(merged, name, part.base, algo, root, seen | {scenario})
    return deep_merge(deep_merge(merged, part.defaults), part.algos.get(algo, {}))
