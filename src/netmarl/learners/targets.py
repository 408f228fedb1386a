"""What the losses aim at: shared rewards, returns and advantages (docs/algorithms.md, items
8-9), as functions of tensors so that every update rule uses the same ones."""

from __future__ import annotations

import numpy as np
import torch

__all__ = ["spatial_weights", "training_rewards", "nstep_returns", "gae_advantages",
           "normalize_advantages"]


def spatial_weights(distances: np.ndarray, coop_gamma: float) -> torch.Tensor:
    """Reward-sharing matrix ``W [N, N]``: agent ``i`` learns from ``sum_j W[i, j] r_j``.

    ``coop_gamma < 0``: every agent gets the global reward (``W = 1``). Otherwise
    ``W[i, j] = coop_gamma ** d(i, j)``, with unreachable agents (``d = -1``) left out
    (docs/algorithms.md, item 8). ``coop_gamma = 0`` is the purely local reward
    (``0 ** 0 = 1``); the reference crashes there.
    """
    d = torch.as_tensor(np.array(distances), dtype=torch.float64)
    if coop_gamma < 0:
        return torch.ones_like(d, dtype=torch.float32)
    w = torch.where(d >= 0, torch.tensor(coop_gamma, dtype=torch.float64) ** d.clamp(min=0), 0.0)
    return w.to(torch.float32)


def training_rewards(rewards: torch.Tensor, weights: torch.Tensor, reward_norm: float,
                     reward_clip: float = -1.0) -> torch.Tensor:
    """``r~ [T, B, N]`` = shared, normalised (and optionally clipped) rewards."""
    shared = torch.einsum("tbj,ij->tbi", rewards, weights) / reward_norm
    return shared.clamp(-reward_clip, reward_clip) if reward_clip > 0 else shared


def nstep_returns(rewards: torch.Tensor, done: torch.Tensor, bootstrap: torch.Tensor,
                  gamma: float) -> torch.Tensor:
    """All-n-step bootstrapped returns (docs/algorithms.md, item 9), ``[T, B, N]``.

    ``R_t = r~_t + gamma (1 - done_t) R_{t+1}``, with ``R_T = bootstrap``.
    """
    returns = torch.empty_like(rewards)
    running = bootstrap
    keep = (~done).to(rewards.dtype)[..., None]  # [T, B, 1]
    for t in range(rewards.shape[0] - 1, -1, -1):
        running = rewards[t] + gamma * keep[t] * running
        returns[t] = running
    return returns


def gae_advantages(rewards: torch.Tensor, done: torch.Tensor, values: torch.Tensor,
                   bootstrap: torch.Tensor, gamma: float, lam: float
                   ) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimates and their returns, each ``[T, B, N]``.

    ``delta_t = r~_t + gamma (1 - done_t) V_{t+1} - V_t`` with ``V_T = bootstrap``, and
    ``A_t = delta_t + gamma lam (1 - done_t) A_{t+1}``; returns are ``A + V``. An episode end
    is terminal, as in :func:`nstep_returns`; ``lam = 1`` gives its returns exactly up to
    float rounding.
    """
    advantages = torch.empty_like(rewards)
    keep = (~done).to(rewards.dtype)[..., None]  # [T, B, 1]
    running = torch.zeros_like(bootstrap)
    next_value = bootstrap
    for t in range(rewards.shape[0] - 1, -1, -1):
        delta = rewards[t] + gamma * keep[t] * next_value - values[t]
        running = delta + gamma * lam * keep[t] * running
        advantages[t] = running
        next_value = values[t]
    return advantages, advantages + values


def normalize_advantages(advantages: torch.Tensor, eps: float = 1e-8) -> torch.Tensor:
    """``[T, B, N]`` advantages standardised per agent over the batch's ``T * B`` rows."""
    mean = advantages.mean(dim=(0, 1), keepdim=True)
    std = advantages.std(dim=(0, 1), keepdim=True, unbiased=False)
    return (advantages - mean) / (std + eps)
