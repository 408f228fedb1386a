"""Scenarios behind one batched interface (:mod:`netmarl.envs.base`).

Example:
    >>> from netmarl.envs import make
    >>> env = make("cacc_catchup", num_envs=2, mode="test")
    >>> env.reset(seed=12).shape
    (2, 8, 5)
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from netmarl.envs.base import BatchedEnv, EnvSpec, EnvStateError

__all__ = ["make", "make_parallel_env", "env_config", "SCENARIOS", "ScenarioEntry", "BatchedEnv", "EnvSpec",
           "EnvStateError", "scenario_names"]


@dataclass(frozen=True)
class ScenarioEntry:
    """Where a scenario's factory lives and the facts ``netmarl scenarios`` prints."""

    factory: str  # "module:function", imported on first use (SUMO is never imported early)
    agents: str
    obs_sizes: str
    action_sizes: str
    episode: str
    simulator: str
    description: str


SCENARIOS: dict[str, ScenarioEntry] = {
    "cacc_catchup": ScenarioEntry(
        "netmarl.envs.cacc:make_cacc", "8 vehicles (chain)", "5", "4",
        "600 x 0.1 s", "numpy", "platoon closes a 30-50 m gap behind a 15 m/s leader"),
    "cacc_slowdown": ScenarioEntry(
        "netmarl.envs.cacc:make_cacc", "8 vehicles (chain)", "5", "4",
        "600 x 0.1 s", "numpy", "platoon follows a leader slowing from 22.5-37.5 to 15 m/s"),
    "atsc_grid": ScenarioEntry(
        "netmarl.envs.atsc:make_atsc", "25 intersections (5x5 grid)", "12", "5",
        "720 x 5 s", "SUMO", "synthetic grid, four time-varying OD flow groups"),
    "atsc_monaco": ScenarioEntry(
        "netmarl.envs.atsc:make_atsc", "28 intersections (directed graph)", "2-22", "2-6",
        "720 x 5 s", "SUMO", "Monaco city centre (MoST crop), heterogeneous junctions"),
}


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def _entry(name: str) -> ScenarioEntry:
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def env_config(name: str, **overrides: Any) -> Any:
    """Validate scenario overrides without starting anything; returns the typed config.

    Raises:
        ValueError: an unknown scenario, key or out-of-range value (one line).
    """
    _entry(name)
    if "scenario" in overrides:
        raise ValueError("'scenario' is set by the scenario name, not as an override")
    from netmarl.config import build

    if name.startswith("cacc_"):
        from netmarl.envs.cacc import CACCConfig

        return build(CACCConfig, {"scenario": name.removeprefix("cacc_"), **overrides},
                     where=name)
    from netmarl.envs.atsc.config import SCENARIO_DEFAULTS, ATSCConfig

    scenario = name.removeprefix("atsc_")
    return build(ATSCConfig, {"scenario": scenario, **SCENARIO_DEFAULTS[scenario],
                              **overrides}, where=name)


def make(name: str, num_envs: int = 1, mode: str = "train", autoreset: bool = True,
         **overrides: Any) -> BatchedEnv:
    """Build ``num_envs`` copies of scenario ``name``.

    Args:
        name: a key of :data:`SCENARIOS`.
        num_envs: ``B``, the number of independent copies stepped together.
        mode: ``"train"`` (training-only reward shaping where a scenario has it) or ``"test"``.
        autoreset: restart a copy inside ``step`` when it reports done (see ``envs.base``).
        **overrides: scenario config keys (validated; unknown keys are errors).
    """
    entry = _entry(name)
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if mode not in ("train", "test"):
        raise ValueError(f"mode must be 'train' or 'test', got {mode!r}")
    module, func = entry.factory.split(":")
    factory = getattr(importlib.import_module(module), func)
    return factory(name, num_envs=num_envs, mode=mode, autoreset=autoreset, **overrides)


def make_parallel_env(name: str, mode: str = "train", **overrides: Any):
    """A PettingZoo ``ParallelEnv`` over one copy of scenario ``name``."""
    from netmarl.envs.pettingzoo import NetmarlParallelEnv

    return NetmarlParallelEnv(make(name, num_envs=1, mode=mode, autoreset=False, **overrides))
