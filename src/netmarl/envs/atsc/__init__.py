"""ATSC Grid and ATSC Monaco on Eclipse SUMO (issue 4; env_spec sections 1-3).

SUMO (libsumo / TraCI) is imported only when an environment is built.

Example:
    >>> from netmarl.envs import make
    >>> env = make("atsc_grid", episode_seconds=50)          # doctest: +SKIP
    >>> env.reset(seed=12).shape                             # doctest: +SKIP
    (1, 25, 12)
"""

from __future__ import annotations

from typing import Any

from netmarl.config import build
from netmarl.envs.atsc.config import SCENARIO_DEFAULTS, ATSCConfig

__all__ = ["make_atsc", "ATSCConfig"]


def make_atsc(name: str, num_envs: int = 1, mode: str = "train", autoreset: bool = True,
              **overrides: Any):
    """Factory behind ``netmarl.envs.make("atsc_grid" | "atsc_monaco", ...)``.

    Args:
        name: ``"atsc_grid"`` or ``"atsc_monaco"``.
        num_envs: ``B``; B > 1 runs one SUMO per worker process.
        mode: ``"train"`` or ``"test"``.
        autoreset: restart a copy inside ``step`` when its episode ends.
        **overrides: :class:`ATSCConfig` keys (unknown keys are one-line errors).

    Returns:
        an :class:`~netmarl.envs.atsc.env.ATSCEnv`.
    """
    scenario = name.removeprefix("atsc_")
    if scenario not in SCENARIO_DEFAULTS:
        raise ValueError(f"unknown ATSC scenario {name!r}; valid: atsc_grid, atsc_monaco")
    if "scenario" in overrides:
        raise ValueError("'scenario' is set by the scenario name, not as an override")
    cfg = build(ATSCConfig, {"scenario": scenario, **SCENARIO_DEFAULTS[scenario], **overrides},
                where=name)
    from netmarl.envs.atsc.env import ATSCEnv

    return ATSCEnv(cfg, num_envs=num_envs, mode=mode, autoreset=autoreset)
