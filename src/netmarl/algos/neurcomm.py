"""NeurComm (MA2C_NC): differentiable neural communication (docs/algorithms.md, "Protocols").

PROTOCOL, per agent ``i`` with neighbours ``N_i`` (ascending index), per step ``t``::

    e_s = relu(FC([s_{i,t}, s_{N_i,t}]))          state of the neighbourhood
    e_p = relu(FC(pi_{N_i,t-1}))                  neighbours' fingerprints
    e_m = relu(FC(h_{N_i,t-1}))                   neighbours' hidden states (the message)
    LSTM input = [e_s, e_p, e_m]                  (192; 64 for agents without neighbours)

Messages are the raw hidden states, differentiable across agents within a batch; state
information from distance ``d`` arrives with delay ``d - 1`` (the paper's Lemma 1).
"""

from __future__ import annotations

import math
from typing import Any

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class NeurComm(CommProtocol):
    @classmethod
    def information_delay(cls, d: int, options: Any) -> float:
        """Lemma 1: distance-d states arrive after d - 1 steps (hops of the message graph)."""
        return max(math.ceil(d / cls.hops) - 1, 0)

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__(ctx, options)
        self.state_encoder = ctx.state_encoder()
        self.fp_encoder = ctx.fingerprint_encoder()
        self.msg_encoder = ctx.message_encoder()
        self.static_size = 2 * ctx.hidden
        self.dynamic_size = ctx.hidden

    def lstm_in_mask(self) -> torch.Tensor:
        h, ctx = self.ctx.hidden, self.ctx
        everyone = torch.ones_like(ctx.has_neighbors)
        blocks = [ctx.block_mask(h, everyone), ctx.block_mask(h)]
        blocks += [ctx.block_mask(h)] * (self.dynamic_size // h)
        return torch.cat(blocks, dim=1)

    def encode_state(self, obs: torch.Tensor) -> torch.Tensor:
        """``e_s = relu(FC(s_V))``: ``obs [N, R, S] -> [N, R, H]``."""
        return torch.relu(self.state_encoder(self.ctx.neighborhood_states(obs)))

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        e_s = self.encode_state(obs)
        e_p = torch.relu(self.fp_encoder(self.ctx.gather(fingerprints)))
        return Encoded(torch.cat([e_s, e_p], dim=-1), {"e_s": e_s})  # static [N, R, 2H]

    def encode_messages(self, h_prev: torch.Tensor) -> torch.Tensor:
        """``e_m = relu(FC(h_{N_i,t-1}))``: ``h_prev [N, B, H] -> [N, B, H]``."""
        return torch.relu(self.msg_encoder(self.ctx.gather(h_prev)))

    def message(self, extras: dict[str, torch.Tensor], h_prev: torch.Tensor
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        return self.encode_messages(h_prev), {}
