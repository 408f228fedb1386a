"""PPO on the shared actor-critic machinery: GAE(lambda) advantages, ``epochs`` passes over each
batch in ``minibatches`` groups of env copies, the clipped surrogate objective, value clipping
and advantage normalisation (docs/algorithms.md, "Update rules").

Each option has a value that turns it off (``gae_lambda 1``, ``epochs 1``, ``minibatches 1``,
``clip_ratio 0``, ``value_clip 0``, ``advantage_norm false``); with all of them PPO's update is
A2C's exactly (``tests/test_learners.py``).
"""

from __future__ import annotations

from collections.abc import Iterator

import torch
from pydantic import Field

from netmarl.config import StrictModel
from netmarl.learners.base import UpdateRule
from netmarl.learners.batch import Batch
from netmarl.learners.targets import gae_advantages, normalize_advantages, nstep_returns

__all__ = ["PPO", "PPOOptions"]


class PPOOptions(StrictModel):
    """PPO's own settings (``--set update.KEY=VALUE`` with ``learner=ppo``)."""

    gae_lambda: float = Field(0.95, ge=0, le=1, description="GAE(lambda); 1 = n-step returns")
    epochs: int = Field(4, ge=1, description="K optimiser passes over each batch")
    minibatches: int = Field(1, ge=1, description="groups of env copies per pass (each keeps "
                             "its whole T_B-step sequence); must divide num_envs")
    clip_ratio: float = Field(0.2, ge=0, lt=1, description="the clipped surrogate's epsilon; "
                              "0 = the plain policy gradient -log pi * A")
    value_clip: float = Field(0.0, ge=0, description="clip V - V_rollout to +-this in the value "
                              "loss; 0 = off")
    advantage_norm: bool = Field(True, description="standardise advantages per agent over "
                                 "the batch")


class PPO(UpdateRule):
    """Proximal policy optimisation with recurrent minibatches of whole env copies."""

    Options = PPOOptions
    options: PPOOptions

    @classmethod
    def steps_per_batch(cls, options: StrictModel) -> int:
        assert isinstance(options, PPOOptions)
        return options.epochs * options.minibatches

    @classmethod
    def check_run(cls, options: StrictModel, num_envs: int) -> None:
        assert isinstance(options, PPOOptions)
        if num_envs % options.minibatches:
            raise ValueError(f"update.minibatches={options.minibatches} must divide num_envs="
                             f"{num_envs} (a minibatch is a group of env copies)")

    def targets(self, batch: Batch, rewards: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        opts = self.options
        if opts.gae_lambda == 1.0:  # A2C's n-step returns, exactly
            returns = nstep_returns(rewards, batch.done, batch.bootstrap, self.gamma)
            advantages = returns - batch.values
        else:
            advantages, returns = gae_advantages(rewards, batch.done, batch.values,
                                                 batch.bootstrap, self.gamma, opts.gae_lambda)
        if opts.advantage_norm:
            advantages = normalize_advantages(advantages)
        return advantages, returns

    def parts(self, batch: Batch, returns: torch.Tensor, advantages: torch.Tensor, step: int
              ) -> Iterator[tuple[Batch, torch.Tensor, torch.Tensor]]:
        for epoch in range(self.options.epochs):
            for copies in self.minibatch_copies(batch.actions.shape[1], step, epoch):
                if copies is None:
                    yield batch, returns, advantages
                else:
                    yield (batch.select(copies), returns.index_select(1, copies),
                           advantages.index_select(1, copies))

    def minibatch_copies(self, num_envs: int, step: int, epoch: int
                         ) -> list[torch.Tensor | None]:
        """The env copies of each minibatch of one pass (``[None]``: the whole batch), drawn
        afresh from the run seed, the env step and the epoch."""
        m = self.options.minibatches
        if m == 1:
            return [None]
        self.check_run(self.options, num_envs)
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + step * 101 + epoch)
        return list(torch.randperm(num_envs, generator=gen).view(m, -1))

    def policy_loss(self, log_prob: torch.Tensor, batch: Batch, advantages: torch.Tensor,
                    logs: dict[str, torch.Tensor]) -> torch.Tensor:
        """``-min(rho A, clip(rho, 1 - eps, 1 + eps) A)`` with ``rho = pi / pi_rollout``; its
        gradient at ``rho = 1`` is A2C's ``-A grad log pi``. ``clip_ratio 0``: A2C's term."""
        eps = self.options.clip_ratio
        if eps == 0:
            return super().policy_loss(log_prob, batch, advantages, logs)
        T, B, N = batch.actions.shape
        log_ratio = log_prob - batch.log_probs.reshape(T * B, N).T  # [N, R]
        ratio = log_ratio.exp()
        clipped = ratio.clamp(1.0 - eps, 1.0 + eps)
        with torch.no_grad():
            logs["approx_kl"] = ((ratio - 1.0) - log_ratio).mean()
            logs["clip_fraction"] = ((ratio - 1.0).abs() > eps).float().mean()
        return -torch.minimum(ratio * advantages, clipped * advantages).mean(dim=1).sum()

    def value_error(self, value: torch.Tensor, batch: Batch, returns: torch.Tensor
                    ) -> torch.Tensor:
        """``max((R - V)^2, (R - V_clipped)^2)``, ``V_clipped = V_rollout + clip(V - V_rollout,
        +-c)``; ``value_clip 0``: ``(R - V)^2``."""
        err = super().value_error(value, batch, returns)
        c = self.options.value_clip
        if c == 0:
            return err
        T, B, N = batch.actions.shape
        old = batch.values.reshape(T * B, N).T  # [N, R]
        near = old + (value - old).clamp(-c, c)
        return torch.maximum(err, (returns - near) ** 2)
