"""Traffic-signal control on Eclipse SUMO (docs/environments.md, "ATSC").

* ``atsc_grid``: an ``n_rows x n_cols`` grid (default 5 x 5, ``nt1..nt25``) written by
  :mod:`.grid` and compiled by the wheel's ``netconvert`` into a cache; 12 links and 5 phases per
  node; E2 detectors read through the API only; wave / 5 clipped to [0, 2]; queue reward.
* ``atsc_monaco``: the packaged MoST crop (GPL-3.0, see ``netmarl/data/monaco``); 28 signals with
  the reference's phase sets, extended lanes, capacities and directed neighbour lists
  (:mod:`.monaco`); reward ``-sum min(halting, 10)``.
* ``atsc_custom``: any SUMO network and route files (``env.net_file``, ``env.route_files``),
  agents, phases and graph read from the network (:mod:`.custom`); the RESCO maps
  (``atsc_cologne8``, ``atsc_ingolstadt21``, ...) are it on the ``sumo-rl`` package's files.

Faithful by default, fixed on request (docs/environments.md, "ATSC: reference quirks"):
``dedupe_lanes`` (repeated lanes), ``fix_reset_phase`` (first transition), ``speed_dev`` (SUMO
0.32 vs >= 1.0 default). The reference's reward / metric definitions are kept as they are.

Simulation: one worker interpreter per copy (:mod:`.workers`; at B = 1 too, since SUMO in
this process is not reproducible: ``ATSCConfig.in_process``), running libsumo or, with
``backend="traci"`` (also for ``gui=True``), a SUMO server. One SUMO per copy, reloaded for
every episode.
In test mode ``record_metrics=True`` records the paper's per-second traffic rows and per-trip
rows (``env.pop_records()``). Controllers: :mod:`.controllers`.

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
from netmarl.envs.atsc.custom import resco_files
from netmarl.envs.resco import RESCO_MAPS

__all__ = ["make_atsc", "atsc_config", "ATSCConfig"]


def make_atsc(name: str, num_envs: int = 1, mode: str = "train", autoreset: bool = True,
              device: Any = None, **overrides: Any):
    """Factory behind ``netmarl.envs.make("atsc_grid" | "atsc_monaco", ...)``.

    Args:
        name: ``"atsc_grid"`` or ``"atsc_monaco"``.
        num_envs: ``B``; B > 1 runs one SUMO per worker process.
        mode: ``"train"`` or ``"test"``.
        autoreset: restart a copy inside ``step`` when its episode ends.
        device: ignored: SUMO runs on the CPU (the trainer moves its arrays).
        **overrides: :class:`ATSCConfig` keys (unknown keys are one-line errors).

    Returns:
        an :class:`~netmarl.envs.atsc.env.ATSCEnv`.
    """
    from netmarl.envs.atsc.env import ATSCEnv

    return ATSCEnv(atsc_config(name, **overrides), num_envs=num_envs, mode=mode,
                   autoreset=autoreset, name=name)


def atsc_config(name: str, **overrides: Any) -> ATSCConfig:
    """The validated :class:`ATSCConfig` of ``name`` (its scenario's defaults, then
    ``overrides``), without starting SUMO. A RESCO map (``atsc_cologne8``, ...) is
    ``atsc_custom`` on sumo-rl's files with RESCO's simulated hour."""
    if "scenario" in overrides:
        raise ValueError("'scenario' is set by the scenario name, not as an override")
    if name in RESCO_MAPS:
        net, routes = resco_files(name)
        defaults = {"net_file": net, "route_files": (routes,),
                    "begin_time": RESCO_MAPS[name].begin_time, "episode_seconds": 3600}
        return build(ATSCConfig, {"scenario": "custom", **SCENARIO_DEFAULTS["custom"],
                                  **defaults, **overrides}, where=name)
    scenario = name.removeprefix("atsc_")
    if scenario not in SCENARIO_DEFAULTS:
        raise ValueError(f"unknown ATSC scenario {name!r}; valid: atsc_grid, atsc_monaco, "
                         f"atsc_custom, {', '.join(RESCO_MAPS)}")
    return build(ATSCConfig, {"scenario": scenario, **SCENARIO_DEFAULTS[scenario], **overrides},
                 where=name)
