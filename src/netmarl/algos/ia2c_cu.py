"""IA2C-CU: consensus update (docs/algorithms.md, "Protocols"; config agent ``ma2c_cu`` in the
reference).

PROTOCOL: no communication; agent ``i`` sees only its own state, ``relu(FC(s_i))`` -> LSTM.
After every optimiser step, agent ``i``'s LSTM parameters are replaced by their mean over
``{i} u N_i`` (with ``model.share_weights`` all agents have one LSTM already: nothing to
average). The reference PyTorch code averages in place agent by agent (later agents see
already-averaged neighbours); TF assigns all at once. We average all agents simultaneously, as
TF does: one batched ``einsum``, independent of agent order.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class IA2CConsensus(CommProtocol):
    @classmethod
    def information_delay(cls, d: int, options: StrictModel) -> float:
        return 0 if d <= 0 else math.inf  # its own state only

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__(ctx, options)
        self.state_encoder = ctx.linear(ctx.obs_dim, ctx.hidden, in_mask=ctx.obs_mask)
        self.static_size = ctx.hidden
        adj = torch.as_tensor(ctx.graph.adjacency, dtype=torch.float32) + torch.eye(ctx.n_agents)
        self.register_buffer("consensus", adj / adj.sum(dim=1, keepdim=True))  # [N, N]

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        return Encoded(torch.relu(self.state_encoder(obs)), {})

    @torch.no_grad()
    def after_update(self, policy: nn.Module) -> None:
        if self.ctx.share_weights:  # one LSTM for all: every mean is that LSTM
            return
        for p in policy.get_submodule("lstm").parameters():  # weight_ih, weight_hh, bias [N, ...]
            p.copy_(torch.einsum("ij,j...->i...", self.consensus, p))
