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
from netmarl.envs.resco import RESCO_MAPS

__all__ = ["make", "make_parallel_env", "env_config", "env_keys", "SCENARIOS", "ScenarioEntry",
           "BatchedEnv", "EnvSpec", "EnvStateError", "scenario_names", "scenario_entry",
           "scenario_family", "check_env_memory"]


@dataclass(frozen=True)
class ScenarioEntry:
    """Where a scenario's code lives, its family's facts, and what ``netmarl scenarios`` prints.

    Attributes:
        factory: ``"module:function"`` building the batched env, imported on first use (SUMO
            is never imported early).
        config: ``"module:function"`` validating overrides into the typed config, without
            starting anything.
        family: ``"cacc"`` (platoons) or ``"atsc"`` (traffic signals).
        eval_actions: how a trained policy acts in evaluation by default, one read-out of
            :data:`netmarl.rollout.ReadOut`: ``"greedy"`` (the arg-max, the reference's CACC
            protocol) or ``"sampled"`` (its ATSC one).
        records: what evaluation records: ``"platoon"`` (headway, speed and acceleration of
            every vehicle per step) or ``"traffic"`` (queues, delays and trips per second).
        agents, obs_sizes, action_sizes, episode, simulator, description: the printed facts.
    """

    factory: str
    config: str
    family: str
    eval_actions: str
    records: str
    agents: str
    obs_sizes: str
    action_sizes: str
    episode: str
    simulator: str
    description: str


_CACC = dict(factory="netmarl.envs.cacc_factory:make_cacc", config="netmarl.envs.cacc:cacc_config",
             family="cacc", eval_actions="greedy", records="platoon")
_ATSC = dict(factory="netmarl.envs.atsc:make_atsc", config="netmarl.envs.atsc:atsc_config",
             family="atsc", eval_actions="sampled", records="traffic")

SCENARIOS: dict[str, ScenarioEntry] = {
    "cacc_catchup": ScenarioEntry(
        **_CACC, agents="8 vehicles (chain)", obs_sizes="5", action_sizes="4",
        episode="600 x 0.1 s", simulator="numpy",
        description="platoon closes a 30-50 m gap behind a 15 m/s leader"),
    "cacc_slowdown": ScenarioEntry(
        **_CACC, agents="8 vehicles (chain)", obs_sizes="5", action_sizes="4",
        episode="600 x 0.1 s", simulator="numpy",
        description="platoon follows a leader slowing from 22.5-37.5 to 15 m/s"),
    "atsc_grid": ScenarioEntry(
        **_ATSC, agents="25 intersections (5x5 grid)", obs_sizes="12", action_sizes="5",
        episode="720 x 5 s", simulator="SUMO",
        description="synthetic grid, four time-varying OD flow groups"),
    "atsc_monaco": ScenarioEntry(
        **_ATSC, agents="28 intersections (directed graph)", obs_sizes="2-22",
        action_sizes="2-6", episode="720 x 5 s", simulator="SUMO",
        description="Monaco city centre (MoST crop), heterogeneous junctions"),
    "atsc_custom": ScenarioEntry(
        **_ATSC, agents="the network's traffic lights", obs_sizes="links per signal",
        action_sizes="green phases per signal", episode="episode_seconds / 5 s",
        simulator="SUMO", description="any SUMO network: env.net_file, env.route_files"),
}

#: the RESCO benchmark maps (sumo-rl's files, one simulated hour; netmarl[resco]), one entry per
#: map of their table
SCENARIOS.update({name: ScenarioEntry(
    **_ATSC, agents=f"{m.agents} intersection{'s' if m.agents > 1 else ''}",
    obs_sizes="links per signal", action_sizes="green phases per signal", episode="720 x 5 s",
    simulator="SUMO", description=m.description)
    for name, m in RESCO_MAPS.items()})


def scenario_names() -> list[str]:
    return list(SCENARIOS)


def scenario_entry(name: str) -> ScenarioEntry:
    """The registry entry of scenario ``name``.

    Raises:
        ValueError: an unknown name (one line listing the valid ones).
    """
    if name not in SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}; valid scenarios: {', '.join(SCENARIOS)}")
    return SCENARIOS[name]


def scenario_family(name: str) -> str | None:
    """``"cacc"``, ``"atsc"``, or None for a name the registry does not know (results may
    name scenarios of other versions)."""
    entry = SCENARIOS.get(name)
    return entry.family if entry is not None else None


def _load(ref: str) -> Any:
    module, func = ref.split(":")
    return getattr(importlib.import_module(module), func)


def env_config(name: str, **overrides: Any) -> Any:
    """Validate scenario overrides without starting anything; returns the typed config.

    Raises:
        ValueError: an unknown scenario, key or out-of-range value (one line).
    """
    entry = scenario_entry(name)
    if "scenario" in overrides:
        raise ValueError("'scenario' is set by the scenario name, not as an override")
    return _load(entry.config)(name, **overrides)


#: each family's config schema, read for its keys without building a config
_SCHEMAS = {"cacc": "netmarl.envs.cacc:CACCConfig", "atsc": "netmarl.envs.atsc.config:ATSCConfig"}


#: each family's check that its copies' arrays fit in memory, before any is built
_MEMORY_CHECKS = {"cacc": "netmarl.envs.cacc:check_platoon_memory",
                  "atsc": "netmarl.envs.atsc.config:check_sumo_memory"}


def check_env_memory(name: str, config: Any, num_envs: int, device: Any = None) -> None:
    """Refuse ``num_envs`` copies of scenario ``name`` with ``config`` (its
    :func:`env_config`) whose arrays cannot fit in memory, before anything is allocated;
    ``device`` is where a torch-native simulator would keep its state.

    Raises:
        ConfigError: one line naming the size and the bytes it needs.
    """
    _load(_MEMORY_CHECKS[scenario_entry(name).family])(config, num_envs, device)


def env_keys(name: str) -> list[str]:
    """The keys scenario ``name`` takes as overrides (``env.KEY`` on the command line), read
    from its config schema without building a config (``atsc_custom`` needs its files to build
    one).

    Raises:
        ValueError: an unknown scenario (one line listing the valid ones).
    """
    schema = _load(_SCHEMAS[scenario_entry(name).family])
    return [key for key in schema.model_fields if key != "scenario"]


def make(name: str, num_envs: int = 1, mode: str = "train", autoreset: bool = True,
         device: Any = None, **overrides: Any) -> BatchedEnv:
    """Build ``num_envs`` copies of scenario ``name``.

    Args:
        name: a key of :data:`SCENARIOS`.
        num_envs: ``B``, the number of independent copies stepped together.
        mode: ``"train"`` (training-only reward shaping where a scenario has it) or ``"test"``.
        autoreset: restart a copy inside ``step`` when it reports done (see ``envs.base``).
        device: where a torch-native simulator keeps its state (default: the CPU); numpy
            and SUMO simulators run on the CPU whatever it says.
        **overrides: scenario config keys (validated; unknown keys are errors).
    """
    entry = scenario_entry(name)
    if not isinstance(num_envs, int) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    if mode not in ("train", "test"):
        raise ValueError(f"mode must be 'train' or 'test', got {mode!r}")
    return _load(entry.factory)(name, num_envs=num_envs, mode=mode, autoreset=autoreset,
                                device=device, **overrides)


def make_parallel_env(name: str, mode: str = "train", **overrides: Any):
    """A PettingZoo ``ParallelEnv`` over one copy of scenario ``name``."""
    from netmarl.envs.pettingzoo import NetmarlParallelEnv

    return NetmarlParallelEnv(make(name, num_envs=1, mode=mode, autoreset=False, **overrides))
