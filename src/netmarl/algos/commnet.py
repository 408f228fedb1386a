"""CommNet (MA2C_CNET): mean-pooled hidden-state communication (docs/algorithms.md, "Protocols").

PROTOCOL: LSTM input is the *sum* ``act(FC([s_i, s_{N_i}])) + FC(mean_{j in N_i} h_{j,t-1})``
with a linear message term. ``act`` is relu as in the reference PyTorch code; the TF code and the
paper's appendix use tanh (``activation: tanh``). Fingerprints are unused, as in the reference.
"""

from __future__ import annotations

from typing import Literal

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class CommNetOptions(StrictModel):
    activation: Literal["relu", "tanh"] = "relu"


class CommNet(CommProtocol):
    Options = CommNetOptions
    combine = "sum"

    @classmethod
    def information_delay(cls, d: int, options: StrictModel) -> float:
        return max(d - 1, 0)  # the mean of the neighbours' hidden states, one hop per step

    def __init__(self, ctx: ProtocolContext, options: CommNetOptions):
        super().__init__(ctx, options)
        h = ctx.hidden
        self.state_encoder = ctx.state_encoder()
        self.msg_encoder = ctx.linear(h, h, in_mask=ctx.block_mask(h))
        self.act = torch.relu if options.activation == "relu" else torch.tanh
        self.static_size = self.dynamic_size = h

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        return Encoded(self.act(self.state_encoder(self.ctx.neighborhood_states(obs))), {})

    def message(self, extras: dict[str, torch.Tensor], h_prev: torch.Tensor
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        # Linear message term, zero for agents that receive nothing (bias included).
        return self.msg_encoder(self.ctx.neighbor_mean(h_prev)), {}
