"""The rollout batch an update rule trains on, and the buffer the trainer fills it in."""

from __future__ import annotations

from dataclasses import dataclass

import torch

from netmarl.algos.policy import State
from netmarl.config import check_memory

__all__ = ["Batch", "RolloutBuffer"]


@dataclass
class Batch:
    """One rollout batch, time-major. Rewards are the environment's raw local rewards."""

    obs: torch.Tensor  # [T, B, N, S]
    fingerprints: torch.Tensor  # [T, B, N, A]  policies of step t-1
    first: torch.Tensor  # [T, B] bool  step t starts an episode
    actions: torch.Tensor  # [T, B, N] int64
    rewards: torch.Tensor  # [T, B, N]
    values: torch.Tensor  # [T, B, N]  rollout values (same hidden state as the policy)
    done: torch.Tensor  # [T, B] bool  step t ended an episode
    next_obs: torch.Tensor  # [T, B, N, S]  state reached by step t (terminal one if done)
    bootstrap: torch.Tensor  # [B, N]  V after the batch (ignored where done[-1])
    start_state: State  # (h, c) before step 0, each [N, B, H]
    log_probs: torch.Tensor  # [T, B, N]  log pi_rollout of the taken actions

    def select(self, copies: torch.Tensor) -> Batch:
        """The batch of the env copies ``copies`` (int64 indices into ``B``), in that order."""
        def pick(x: torch.Tensor) -> torch.Tensor:
            return x.index_select(1, copies)

        h, c = self.start_state
        return Batch(pick(self.obs), pick(self.fingerprints), pick(self.first),
                     pick(self.actions), pick(self.rewards), pick(self.values), pick(self.done),
                     pick(self.next_obs), self.bootstrap.index_select(0, copies),
                     (pick(h), pick(c)), pick(self.log_probs))


class RolloutBuffer:
    """Preallocated storage for ``T`` steps of ``B`` copies (no allocation per step); a size
    that cannot fit in ``device``'s memory is refused before anything is allocated."""

    def __init__(self, T: int, B: int, N: int, S: int, A: int,
                 device: torch.device | str = "cpu"):
        self.T = T
        # float32 obs, next_obs [S], fingerprints [A], rewards, values, log_probs; int64
        # actions (per agent); bool first, done (per copy)
        check_memory(T * B * (N * (4 * (2 * S + A + 3) + 8) + 2),
                     f"a rollout batch of {T} steps x num_envs={B} x {N} agents",
                     torch.device(device))

        def f32(*shape: int) -> torch.Tensor:
            return torch.zeros(*shape, dtype=torch.float32, device=device)

        self.obs = f32(T, B, N, S)
        self.fingerprints = f32(T, B, N, A)
        self.first = torch.zeros(T, B, dtype=torch.bool, device=device)
        self.actions = torch.zeros(T, B, N, dtype=torch.int64, device=device)
        self.rewards = f32(T, B, N)
        self.values = f32(T, B, N)
        self.done = torch.zeros(T, B, dtype=torch.bool, device=device)
        self.next_obs = f32(T, B, N, S)
        self.log_probs = f32(T, B, N)

    def batch(self, bootstrap: torch.Tensor, start_state: State) -> Batch:
        return Batch(self.obs, self.fingerprints, self.first, self.actions, self.rewards,
                     self.values, self.done, self.next_obs, bootstrap, start_state,
                     self.log_probs)
