"""IA2C-FP: IA2C plus the neighbours' fingerprints (their previous policies;
docs/algorithms.md, "Protocols").

PROTOCOL: ``[relu(FC(s_{V_i})), relu(FC(pi_{N_i,t-1}))]`` (128) enters the LSTM. Agents without
neighbours have only the state branch (their fingerprint inputs are masked to zero).
"""

from __future__ import annotations

import math

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class IA2CFingerprint(CommProtocol):
    @classmethod
    def information_delay(cls, d: int, options: StrictModel) -> float:
        return 0 if d <= 1 else math.inf  # fingerprints carry policies, not states

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__(ctx, options)
        self.state_encoder = ctx.state_encoder()
        self.fp_encoder = ctx.fingerprint_encoder()
        self.static_size = 2 * ctx.hidden

    def lstm_in_mask(self) -> torch.Tensor:
        h = self.ctx.hidden
        return torch.cat([self.ctx.block_mask(h, torch.ones_like(self.ctx.has_neighbors)),
                          self.ctx.block_mask(h)], dim=1)

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        e_s = torch.relu(self.state_encoder(self.ctx.neighborhood_states(obs)))
        e_p = torch.relu(self.fp_encoder(self.ctx.gather(fingerprints)))
        return Encoded(torch.cat([e_s, e_p], dim=-1), {})  # [N, R, 2H]
