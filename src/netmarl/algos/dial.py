"""DIAL (MA2C_DIAL): differentiable inter-agent learning (docs/algorithms.md, "Protocols").

PROTOCOL: LSTM input is the *sum*::

    relu(FC([s_i, s_{N_i}])) + relu(FC([m_{j1}, ..., m_{jn}])) + onehot_64(argmax pi_{i,t-1})

with ``m_j = h_{j,t-1}`` (reference PyTorch) or, with ``sender_layer: true``, ``m_j =
relu(FC_j(h_{j,t-1}))`` computed by the sender (TF, and the paper's "relu(relu(h))"). The one-hot
marks the arg-max of the agent's own previous policy (index 0 at episode start) and, as in the
reference, is added only for agents with neighbours. Needs ``A_max <= hidden``.
"""

from __future__ import annotations

import torch

from netmarl.algos.base import CommProtocol, Encoded, ProtocolContext
from netmarl.config import StrictModel


class DIALOptions(StrictModel):
    sender_layer: bool = False


class DIAL(CommProtocol):
    Options = DIALOptions
    combine = "sum"

    @classmethod
    def information_delay(cls, d: int, options: StrictModel) -> float:
        return max(d - 1, 0)  # the neighbours' hidden states, one hop per step

    def __init__(self, ctx: ProtocolContext, options: DIALOptions):
        super().__init__(ctx, options)
        h = ctx.hidden
        if ctx.n_actions > h:
            raise ValueError(f"DIAL needs n_actions <= hidden ({ctx.n_actions} > {h})")
        self.state_encoder = ctx.state_encoder()
        self.msg_encoder = ctx.message_encoder()
        self.sender = ctx.linear(h, h) if options.sender_layer else None
        self.static_size = self.dynamic_size = h
        self._has_nbr = ctx.has_neighbors.to(torch.float32)[:, None, None]  # [N, 1, 1]

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        e_s = torch.relu(self.state_encoder(self.ctx.neighborhood_states(obs)))
        own_prev = fingerprints.argmax(dim=-1)  # [N, R]; uniform start -> index 0
        onehot = torch.nn.functional.one_hot(own_prev, self.ctx.hidden).to(obs.dtype)
        return Encoded(e_s + onehot * self._has_nbr, {})

    def message(self, extras: dict[str, torch.Tensor], h_prev: torch.Tensor
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        sent = torch.relu(self.sender(h_prev)) if self.sender is not None else h_prev
        return torch.relu(self.msg_encoder(self.ctx.gather(sent))), {}
