"""IA2C: independent A2C learners that observe their neighbourhood (algo_spec 2.1).

PROTOCOL: no communication. Agent ``i`` encodes its neighbourhood's raw states
``x = relu(FC([s_i, s_{N_i}]))`` and feeds ``x`` to its LSTM. The reference environment builds
``s_{V_i}`` in neighbour-list order (Q5); we concatenate in ascending index order, a fixed
permutation of the inputs that changes nothing but bit-exactness.
"""

from __future__ import annotations

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel
from netmarl.nn import StackedLinear


class IA2C(CommProtocol):
    key = "ia2c"

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__(ctx, options)
        d, s, n, h = ctx.max_degree, ctx.obs_dim, ctx.n_agents, ctx.hidden
        self.state_encoder = StackedLinear(n, (1 + d) * s, h, in_mask=ctx.neighborhood_mask(
            ctx.obs_mask), generator=ctx.generator)
        self.static_size = h

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        # obs [N, R, S] -> s_V [N, R, (1 + D) S] -> e_s [N, R, H]
        s_v = torch.cat([obs, self.ctx.gather(obs)], dim=-1)
        return Encoded(torch.relu(self.state_encoder(s_v)), {})
