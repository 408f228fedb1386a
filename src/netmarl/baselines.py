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
``linear_free`` for the controller's folder) so that ``netmarl report`` shows them in the same
tables.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.envs import env_config, scenario_entry, scenario_family
from netmarl.envs.base import BatchedEnv
from netmarl.evaluate import DEFAULT_SEEDS, play, write_evaluation
from netmarl.linear import LinearController, method_name, read_gains

__all__ = ["CONTROLLERS", "CONTROLLER_NOTES", "ConstantLevel", "LinearController",
           "make_controller", "evaluate_controller"]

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


def evaluate_controller(scenario: str, controller: str, root: str | Path = "runs",
                        seeds: Sequence[int] = DEFAULT_SEEDS, num_envs: int | None = None,
                        env_overrides: dict[str, Any] | None = None, record: bool = True,
                        gains: str | Path | None = None) -> dict[str, Any]:
    """Evaluate a baseline on ``seeds``; writes ``<root>/<scenario>/<controller>/seed0/eval``.

    ``linear`` reads its gains from the file ``gains`` (default the hull search's
    ``<root>/<scenario>/linear_hull/gains.json``), which must be of this scenario and its
    overrides, and writes to its method folder (``linear_<region>``, or
    ``linear_<region>_per_follower``) instead of ``linear``.
    """
    overrides = dict(env_overrides or {})
    env_config(scenario, **overrides)  # validate before anything starts
    if controller not in CONTROLLERS:
        raise ValueError(f"unknown controller {controller!r}; valid: {', '.join(CONTROLLERS)}")
    meta: dict[str, Any] = {"scenario": scenario, "algo": controller, "seed": 0,
                            "trained_steps": 0}
    folder, pairs = controller, None
    if controller == "linear":
        path = Path(gains) if gains is not None else \
            Path(root) / scenario / method_name("hull") / "gains.json"
        tuned = read_gains(path)
        if tuned.scenario != scenario or tuned.env != overrides:
            raise ValueError(f"{path} holds gains tuned on {tuned.scenario} with overrides "
                             f"{tuned.env}, not {scenario} with {overrides}")
        pairs = np.array(tuned.gains)  # [1, 2] shared by every follower, or [N, 2]
        folder = method_name(tuned.region, tuned.per_follower)
        pairs = pairs[0] if len(pairs) == 1 else pairs
        meta.update({"region": tuned.region, "gains": [list(p) for p in tuned.gains],
                     "gains_file": str(path), "method": folder})
    elif gains is not None:
        raise ValueError(f"gains are for the linear controller, not {controller!r}")
    t0 = time.perf_counter()
    results, traffic, trips = play(lambda env: make_controller(controller, env, pairs),
                                   scenario, overrides, seeds, num_envs, record)
    eval_dir = Path(root) / scenario / folder / "seed0" / "eval"
    return write_evaluation(eval_dir, meta, overrides, results, traffic, trips,
                            scenario_entry(scenario).records == "platoon" and record,
                            time.perf_counter() - t0)
