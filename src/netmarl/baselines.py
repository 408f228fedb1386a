"""Non-learning baselines, evaluated exactly like trained runs (same seeds, same metrics).

* ATSC: ``greedy`` (per node, the phase whose green links carry the most wave),
  ``max_pressure`` (the phase of largest upstream-minus-downstream pressure) and ``fixed_time``
  (each node cycles through its phases), from :mod:`netmarl.envs.atsc.controllers`;
* CACC: ``ovm_0`` .. ``ovm_3``, every vehicle holding one constant (alpha, beta) level of the OVM
  controller (docs/environments.md, "CACC: dynamics"). A constant level can score better than a
  learned policy that sometimes collides (a collision costs -1000 per vehicle per step for the
  rest of its 60-step block), which is why the reproduction reports them beside the learned
  methods.

Results go to ``<root>/<scenario>/<controller>/seed0/eval/`` (on a network of the user's own,
``<controller>__net=<network>``; ``conditions/<name>/`` beside ``eval/`` under changed
conditions) so that ``netmarl report`` shows them in the same tables.
"""

from __future__ import annotations

import re
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.envs import env_config, scenario_entry, scenario_family
from netmarl.envs.base import BatchedEnv
from netmarl.evaluate import (
    DEFAULT_SEEDS,
    condition_dir,
    condition_name,
    network_files,
    play,
    write_evaluation,
)

__all__ = ["CONTROLLERS", "CONTROLLER_NOTES", "ConstantLevel", "make_controller",
           "evaluate_controller", "controller_run_dir", "NETWORK_KEYS"]

CONTROLLERS = {"greedy": "atsc", "max_pressure": "atsc", "fixed_time": "atsc", "ovm_0": "cacc",
               "ovm_1": "cacc", "ovm_2": "cacc", "ovm_3": "cacc"}


#: what each controller does, in a few words (printed beside its score)
CONTROLLER_NOTES = {
    "greedy": "per node the phase whose green links carry the most approaching traffic",
    "max_pressure": "per node the phase of largest upstream-minus-downstream pressure",
    "fixed_time": "every node cycles through its phases, 30 s each",
    "ovm_0": "alpha = beta = 0: every vehicle keeps its speed",
    "ovm_1": "alpha = 0.5, beta = 0: every vehicle follows the optimal-velocity target only",
    "ovm_2": "alpha = 0, beta = 0.5: every vehicle matches its predecessor's speed only",
    "ovm_3": "alpha = beta = 0.5: the constant OVM level that scores best",
}


class ConstantLevel:
    """Every vehicle always takes OVM action ``level`` (0: (0, 0) ... 3: (0.5, 0.5))."""

    def __init__(self, env: BatchedEnv, level: int):
        self.actions = np.full((env.num_envs, env.spec.n_agents), level, dtype=np.int64)

    def reset(self) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actions


def make_controller(name: str, env: BatchedEnv) -> Any:
    """Build controller ``name`` for ``env``; raises ValueError for a wrong pairing."""
    family = CONTROLLERS.get(name)
    if family is None:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    if scenario_family(env.spec.name) != family:
        raise ValueError(f"controller {name!r} is for {family.upper()} scenarios, not "
                         f"{env.spec.name!r}")
    if family == "cacc":
        return ConstantLevel(env, int(name[-1]))
    from netmarl.envs.atsc import controllers

    return {"greedy": controllers.GreedyController,
            "max_pressure": controllers.MaxPressureController,
            "fixed_time": controllers.FixedTimeController}[name](env)


def controller_run_dir(root: str | Path, scenario: str, controller: str,
                       env_overrides: dict[str, Any] | None = None) -> Path:
    """Where a controller's evaluation is filed: ``<root>/<scenario>/<controller>/seed0``, or
    for a network of the user's own (``net_file`` given) ``<controller>__net=<network>``, the
    net file's name without ``.net.xml``, so that two networks never share a folder (or a
    row of the report's tables)."""
    method = controller
    net_file = (env_overrides or {}).get("net_file")
    if net_file:
        network = Path(str(net_file)).name.removesuffix(".xml").removesuffix(".net")
        method += f"__net={_UNSAFE.sub('-', network)}"
    return Path(root) / scenario / method / "seed0"


#: the settings that choose the network itself: a controller's base, never a condition
NETWORK_KEYS = ("net_file", "route_files")
#: characters a network name may not bring into a folder name
_UNSAFE = re.compile(r"[^A-Za-z0-9_.=+-]")


def evaluate_controller(scenario: str, controller: str, root: str | Path = "runs",
                        seeds: Sequence[int] = DEFAULT_SEEDS, num_envs: int | None = None,
                        env_overrides: dict[str, Any] | None = None, record: bool = True,
                        conditions: dict[str, Any] | None = None, name: str | None = None
                        ) -> dict[str, Any]:
    """Evaluate a baseline on ``seeds``; writes the ``eval/`` of :func:`controller_run_dir`.

    ``env_overrides`` are the scenario's settings (a trained run's, to compare with it, or a
    network of the user's own); ``conditions`` changes them as ``netmarl.evaluate.evaluate``
    does for a run, filed beside in ``seed0/conditions/<name>/`` (default name: the
    overrides', so that a run and a controller evaluated under the same overrides share it).
    """
    conditions = dict(conditions or {})
    overrides = {**(env_overrides or {}), **conditions}
    env_config(scenario, **overrides)  # validate before anything starts
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {', '.join(CONTROLLERS)}")
    folder = controller_run_dir(root, scenario, controller, env_overrides)
    meta: dict[str, Any] = {"scenario": scenario, "algo": controller, "seed": 0,
                            "trained_steps": 0, **network_files(scenario, overrides)}
    eval_dir = folder / "eval"
    if conditions or name is not None:
        if not conditions:
            raise ValueError("--name names an evaluation under changed conditions; give them "
                             "with --set env.KEY=VALUE")
        name = condition_name(conditions) if name is None else name
        eval_dir = condition_dir(folder, name, conditions)
        meta.update(condition=name, env_overrides=conditions)
    t0 = time.perf_counter()
    results, traffic, trips = play(lambda env: make_controller(controller, env), scenario,
                                   overrides, seeds, num_envs, record)
    return write_evaluation(eval_dir, meta, overrides, results, traffic, trips,
                            scenario_entry(scenario).records == "platoon" and record,
                            time.perf_counter() - t0)
