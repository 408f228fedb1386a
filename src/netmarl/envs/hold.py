"""Decisions every ``k`` control steps: a batched env whose one step holds an action ``k`` steps.

The scenario keeps its own control interval, dynamics and rewards; only the policy decides less
often. One :meth:`HeldActions.step` applies the joint action for ``k`` consecutive control
steps of the wrapped env and returns:

* ``reward [B, N]``: the *sum* of the ``k`` per-step rewards, so every reward still counts and a
  decision is credited with everything that happened while it was held;
* ``info["global_reward"] [B]``: the *mean* global reward per control step over the ``k`` steps,
  so that per-step episode means (training logs, evaluation) are the scenario's own numbers;
* ``info["control_steps"]``: ``k``, the control steps the decision covered.

The other arrays are those of the last control step. Episodes must end on a decision boundary:
an episode end inside a held action is an error (``k`` must divide the episode length and, for
CACC, the granularity at which collided episodes end; the run config checks this up front).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import numpy as np

from netmarl.envs.base import Array, BatchedEnv

__all__ = ["HeldActions"]


class HeldActions(BatchedEnv):
    """``env`` seen through decisions that each last ``k`` control steps.

    Args:
        env: the scenario's batched env (its ``spec`` keeps the per-step facts).
        k: control steps per decision (``k = 1`` is the env itself).
    """

    def __init__(self, env: BatchedEnv, k: int):
        if k < 1:
            raise ValueError(f"decision interval must be >= 1 control step, got {k}")
        if env.spec.episode_steps % k:
            raise ValueError(f"decision interval {k} does not divide the episode's "
                             f"{env.spec.episode_steps} control steps")
        self.env, self.k = env, k
        self.spec = dataclasses.replace(env.spec, control_interval=env.spec.control_interval * k,
                                        episode_steps=env.spec.episode_steps // k)
        self.graph, self.num_envs = env.graph, env.num_envs
        self.mode, self.autoreset, self.tensors = env.mode, env.autoreset, env.tensors

    def reset(self, seed: int | Sequence[int] | None = None) -> Array:
        return self.env.reset(seed=seed)

    def step(self, actions: Any) -> tuple[Array, Array, Array, dict[str, Any]]:
        """Hold ``actions [B, N]`` for ``k`` control steps (see the module docstring)."""
        obs, reward_sum, done, info = self.env.step(actions)
        global_sum = info["global_reward"]
        for i in range(1, self.k):
            if done.any():
                raise RuntimeError(f"an episode ended {i} control steps into a decision "
                                   f"held for {self.k}; the decision interval must divide "
                                   "every episode's length")
            obs, reward, done, info = self.env.step(actions)
            reward_sum = reward_sum + reward
            global_sum = global_sum + info["global_reward"]
        info = {**info, "global_reward": global_sum / self.k, "control_steps": self.k}
        return obs, reward_sum, done, info

    @property
    def episode_seeds(self) -> np.ndarray:
        return self.env.episode_seeds

    def metrics(self) -> dict[str, np.ndarray]:
        return self.env.metrics()

    def close(self) -> None:
        self.env.close()

    def __getattr__(self, name: str) -> Any:
        """The wrapped env's optional parts (``state_dict``, ``terminal_metrics``, records)."""
        if name == "env":  # not set yet (during unpickling): no recursion
            raise AttributeError(name)
        return getattr(self.env, name)
