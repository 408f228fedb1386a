"""IA2C: independent A2C learners that observe their neighbourhood (docs/algorithms.md,
"Protocols").

PROTOCOL: no communication. Agent ``i`` encodes its neighbourhood's raw states
``x = relu(FC([s_i, s_{N_i}]))`` and feeds ``x`` to its LSTM. The reference environment builds
``s_{V_i}`` in neighbour-list order (quirk Q5, docs/algorithms.md, "Reference quirks"); we
concatenate in ascending index order, a fixed permutation of the inputs that changes nothing but
bit-exactness.
"""

from __future__ import annotations

import math

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class IA2C(CommProtocol):
    @classmethod
    def information_delay(cls, d: int, options: StrictModel) -> float:
        return 0 if d <= 1 else math.inf  # its neighbourhood's states, nothing else

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__(ctx, options)
        self.state_encoder = ctx.state_encoder()
        self.static_size = ctx.hidden

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        # obs [N, R, S] -> s_V [N, R, (1 + D) S] -> e_s [N, R, H]
        e_s = torch.relu(self.state_encoder(self.ctx.neighborhood_states(obs)))
        return Encoded(e_s, {})
