"""PettingZoo ``ParallelEnv`` adapter over one copy of any netmarl scenario.

Each agent observes its own unpadded local state (``Box`` of ``spec.obs_sizes[i]`` float32) and
picks a ``Discrete(spec.action_sizes[i])`` action, or with continuous actions
(``spec.action_bounds``, CACC's ``action=gains``) a ``Box`` of ``spec.action_sizes[i]`` entries
within those bounds. An episode that runs to its full length ends in
*truncation*; one that ends early (a CACC collision) ends in *termination*. After either, the
agent list is empty until ``reset``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from netmarl.envs.base import Array, BatchedEnv

__all__ = ["NetmarlParallelEnv"]


class NetmarlParallelEnv(ParallelEnv):
    """Wrap a one-copy :class:`BatchedEnv` (built with ``autoreset=False``)."""

    metadata = {"name": "netmarl_parallel_v0", "render_modes": []}

    def __init__(self, env: BatchedEnv):
        if env.num_envs != 1 or env.autoreset:
            raise ValueError("NetmarlParallelEnv needs a batched env with num_envs=1 and "
                             "autoreset=False")
        if env.tensors:
            raise ValueError("NetmarlParallelEnv needs an env of numpy arrays, not a torch-native "
                             "one (env.backend=numpy)")
        self.env = env
        spec = env.spec
        self.possible_agents = list(spec.agent_ids)
        self.agents: list[str] = []
        self.render_mode = None
        self._obs_sizes = dict(zip(spec.agent_ids, spec.obs_sizes))
        self.observation_spaces = {
            a: spaces.Box(low=np.float32(spec.obs_low), high=np.float32(spec.obs_high),
                          shape=(n,), dtype=np.float32)
            for a, n in self._obs_sizes.items()}
        self.action_spaces: dict[str, spaces.Space] = {
            a: spaces.Discrete(n) if spec.action_bounds is None else spaces.Box(
                low=np.float32(spec.action_bounds[0]), high=np.float32(spec.action_bounds[1]),
                shape=(n,), dtype=np.float32)
            for a, n in zip(spec.agent_ids, spec.action_sizes)}
        self._next_seed: int | None = None

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    def _split(self, obs: Array) -> dict[str, np.ndarray]:
        # obs [1, N, S_max] (numpy: the constructor refuses tensors) -> per-agent unpadded
        # vectors
        host = np.asarray(obs)
        return {a: host[0, i, : self._obs_sizes[a]].copy()
                for i, a in enumerate(self.possible_agents)}

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = self._next_seed
        obs = self.env.reset(seed=seed)
        self._next_seed = int(self.env.episode_seeds[0]) + 1
        self.agents = list(self.possible_agents)
        return self._split(obs), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]):
        missing = [a for a in self.agents if a not in actions]
        if missing:
            raise ValueError(f"step() is missing actions for agents {missing}")
        if self.env.spec.action_bounds is None:
            joint = np.array([[int(actions[a]) for a in self.possible_agents]], dtype=np.int64)
        else:  # [1, N, entries]
            joint = np.array([[np.asarray(actions[a], dtype=np.float64)
                               for a in self.possible_agents]])
        obs, reward, done, info = self.env.step(joint)
        finished = bool(done[0])
        full_length = int(info["step"][0]) >= self.env.spec.episode_steps
        terminated = finished and not full_length
        truncated = finished and full_length
        agents = self.agents
        infos: dict[str, dict[str, Any]] = {a: {} for a in agents}
        out = (self._split(obs), {a: float(reward[0, i]) for i, a in enumerate(agents)},
               {a: terminated for a in agents}, {a: truncated for a in agents}, infos)
        if finished:
            self.agents = []
        return out

    def close(self) -> None:
        self.env.close()
