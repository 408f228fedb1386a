"""Non-learning baselines, evaluated exactly like trained runs (same seeds, same metrics).

* ATSC: ``greedy`` (per node, the phase whose green links carry the most wave),
  ``max_pressure`` (the phase of largest upstream-minus-downstream pressure) and ``fixed_time``
  (each node cycles through its phases), from :mod:`netmarl.envs.atsc.controllers`;
* CACC: ``ovm_0`` .. ``ovm_3``, every vehicle holding one constant (alpha, beta) level of the OVM
  controller (docs/environments.md, "CACC: dynamics"). A constant level can score better than a
  learned policy that sometimes collides (a collision costs -1000 per vehicle per step for the
  rest of its 60-step block), which is why the reproduction reports them beside the learned
  methods; and ``linear``, constant OVM gains chosen by a grid search on validation episodes
  (:mod:`netmarl.linear`, ``netmarl tune-linear``), inside the hull of the four levels or not.

Results go to ``<root>/<scenario>/<controller>/seed0/eval/`` (``linear``: ``linear_hull`` or
``linear_free``, its search region; on a network of the user's own,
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
from netmarl.linear import LinearController, method_name, read_gains

__all__ = ["CONTROLLERS", "CONTROLLER_NOTES", "ConstantLevel", "LinearController",
           "make_controller", "evaluate_controller", "controller_run_dir", "NETWORK_KEYS"]

CONTROLLERS = {"greedy": "atsc", "max_pressure": "atsc", "fixed_time": "atsc", "ovm_0": "cacc",
               "ovm_1": "cacc", "ovm_2": "cacc", "ovm_3": "cacc", "linear": "cacc"}


#: what each controller does, in a few words (printed beside its score)
CONTROLLER_NOTES = {
    "greedy": "per node the phase whose green links carry the most approaching traffic",
    "max_pressure": "per node the phase of largest upstream-minus-downstream pressure",
    "fixed_time": "every node cycles through its phases, 30 s each",
    "ovm_0": "alpha = beta = 0: every vehicle keeps its speed",
    "ovm_1": "alpha = 0.5, beta = 0: every vehicle follows the optimal-velocity target only",
    "ovm_2": "alpha = 0, beta = 0.5: every vehicle matches its predecessor's speed only",
    "ovm_3": "alpha = beta = 0.5: the constant OVM level that scores best",
    "linear": "constant OVM gains tuned on validation episodes",
}


class ConstantLevel:
    """Every vehicle always takes OVM action ``level`` (0: (0, 0) ... 3: (0.5, 0.5))."""

    def __init__(self, env: BatchedEnv, level: int):
        self.actions = np.full((env.num_envs, env.spec.n_agents), level, dtype=np.int64)

    def reset(self) -> None:
        """Stateless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.actions


def make_controller(name: str, env: BatchedEnv, gains: Any = None) -> Any:
    """Build controller ``name`` for ``env`` (``linear`` with its ``gains``, ``[2]`` or
    ``[N, 2]``); raises ValueError for a wrong pairing."""
    family = CONTROLLERS.get(name)
    if family is None:
        raise ValueError(f"unknown controller {name!r}; valid: {', '.join(CONTROLLERS)}")
    if scenario_family(env.spec.name) != family:
        raise ValueError(f"controller {name!r} is for {family.upper()} scenarios, not "
                         f"{env.spec.name!r}")
    if name == "linear":
        if gains is None:
            raise ValueError("the linear controller needs its gains (a gains.json file)")
        return LinearController(env, gains)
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
                        conditions: dict[str, Any] | None = None, name: str | None = None,
                        gains: str | Path | None = None) -> dict[str, Any]:
    """Evaluate a baseline on ``seeds``; writes the ``eval/`` of :func:`controller_run_dir`.

    ``env_overrides`` are the scenario's settings (a trained run's, to compare with it, or a
    network of the user's own); ``conditions`` changes them as ``netmarl.evaluate.evaluate``
    does for a run, filed beside in ``seed0/conditions/<name>/`` (default name: the
    overrides', so that a run and a controller evaluated under the same overrides share it).
    ``linear`` reads its gains from the file ``gains`` (default the hull search's
    ``<root>/<scenario>/linear_hull/gains.json``), which must be tuned on this scenario and
    ``env_overrides``, and is filed under its method (``linear_<region>``, or
    ``linear_<region>_per_follower``) instead of ``linear``.
    """
    base = dict(env_overrides or {})
    conditions = dict(conditions or {})
    overrides = {**base, **conditions}
    env_config(scenario, **overrides)  # validate before anything starts
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {', '.join(CONTROLLERS)}")
    meta: dict[str, Any] = {"scenario": scenario, "algo": controller, "seed": 0,
                            "trained_steps": 0, **network_files(scenario, overrides)}
    method, pairs = controller, None
    if controller == "linear":
        path = Path(gains) if gains is not None else \
            Path(root) / scenario / method_name("hull") / "gains.json"
        tuned = read_gains(path)
        if tuned.scenario != scenario or tuned.env != base:
            raise ValueError(f"{path} holds gains tuned on {tuned.scenario} with overrides "
                             f"{tuned.env}, not {scenario} with {base}")
        pairs = np.array(tuned.gains)  # [1, 2] shared by every follower, or [N, 2]
        method = method_name(tuned.region, tuned.per_follower)
        pairs = pairs[0] if len(pairs) == 1 else pairs
        meta.update({"region": tuned.region, "gains": [list(p) for p in tuned.gains],
                     "gains_file": str(path), "method": method})
    elif gains is not None:
        raise ValueError(f"gains are for the linear controller, not {controller!r}")
    folder = controller_run_dir(root, scenario, method, base)
    eval_dir = folder / "eval"
    if conditions or name is not None:
        if not conditions:
            raise ValueError("--name names an evaluation under changed conditions; give them "
                             "with --set env.KEY=VALUE")
        name = condition_name(conditions) if name is None else name
        eval_dir = condition_dir(folder, name, conditions)
        meta.update(condition=name, env_overrides=conditions)
    t0 = time.perf_counter()
    results, traffic, trips = play(lambda env: make_controller(controller, env, pairs),
                                   scenario, overrides, seeds, num_envs, record)
    return write_evaluation(eval_dir, meta, overrides, results, traffic, trips,
                            scenario_entry(scenario).records == "platoon" and record,
                            time.perf_counter() - t0)
