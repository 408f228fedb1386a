"""A2C as the reference code does it (docs/algorithms.md, items 8-11): one on-policy batch of
``T_B`` control steps from ``B`` env copies, n-step returns, one RMSprop step over every agent's
parameters with the joint gradient clip, the loss ``-log pi(a) A + c_v (R - V)^2 - c_e H``."""

from __future__ import annotations

import torch

from netmarl.learners.base import UpdateRule
from netmarl.learners.batch import Batch
from netmarl.learners.targets import nstep_returns

__all__ = ["A2C"]


class A2C(UpdateRule):
    """Advantage actor-critic: ``A = R - V`` with the all-n-step returns, one step per batch."""

    def targets(self, batch: Batch, rewards: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        returns = nstep_returns(rewards, batch.done, batch.bootstrap, self.gamma)
        return returns - batch.values, returns
