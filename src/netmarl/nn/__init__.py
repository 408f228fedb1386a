"""Stacked per-agent layers: every agent has its own weights, all agents run in one ``bmm``.

Tensors are laid out agent-first, ``[N, R, F]`` (N agents, R rows = time x copies, F features), so
each layer is a single ``torch.baddbmm`` with no transposes (DESIGN.md, "The data path").

Heterogeneous agents (Monaco) use zero-padded inputs. A layer may take an ``in_mask [N, in]``
(and ``out_mask [N, out]``) naming each agent's real inputs (outputs): the weights are
initialised exactly as a per-agent ``nn.Linear`` of the real size would be (orthogonal, gain 1,
zero bias; algo_spec 1.10) and are zero elsewhere. Padded inputs are zero, so they receive zero
gradient and the padded weights stay zero: padding changes no result.
"""

from __future__ import annotations

import math

import torch
from torch import nn

__all__ = ["StackedLinear", "StackedLSTMCell", "masked_log_softmax", "orthogonal_stack"]


def orthogonal_stack(n: int, fan_in: int, fan_out: int, in_mask: torch.Tensor | None = None,
                     out_mask: torch.Tensor | None = None, gain: float = 1.0,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """Per-agent orthogonal weights ``[N, fan_in, fan_out]``, zero outside each agent's mask.

    Agent ``i``'s block of real inputs x real outputs is a (semi-)orthogonal matrix, drawn like
    ``nn.init.orthogonal_`` on an ``nn.Linear(in_i, out_i)`` weight (shape ``[out_i, in_i]``).
    """
    weight = torch.zeros(n, fan_in, fan_out)
    for i in range(n):  # init only, not a hot path
        rows = (torch.arange(fan_in) if in_mask is None else in_mask[i].nonzero().flatten())
        cols = (torch.arange(fan_out) if out_mask is None else out_mask[i].nonzero().flatten())
        if len(rows) == 0 or len(cols) == 0:
            continue
        block = torch.empty(len(cols), len(rows))
        _orthogonal_(block, gain, generator)
        weight[i, rows[:, None], cols[None, :]] = block.T
    return weight


def _orthogonal_(t: torch.Tensor, gain: float, generator: torch.Generator | None) -> None:
    """``nn.init.orthogonal_`` with an explicit generator (QR of a Gaussian matrix)."""
    rows, cols = t.shape
    flat = torch.randn(rows, cols, generator=generator)
    if rows < cols:
        flat = flat.T
    q, r = torch.linalg.qr(flat)
    q = q * torch.sign(torch.diagonal(r))
    if rows < cols:
        q = q.T
    with torch.no_grad():
        t.copy_(q * gain)


class StackedLinear(nn.Module):
    """N independent affine maps applied in one call: ``[N, R, in] -> [N, R, out]``.

    Args:
        n_agents: N.
        in_features: padded input size.
        out_features: padded output size.
        in_mask: optional ``[N, in]`` bool of each agent's real inputs.
        out_mask: optional ``[N, out]`` bool of each agent's real outputs.
        generator: torch generator for the initialisation (seeded by the trainer).
    """

    def __init__(self, n_agents: int, in_features: int, out_features: int,
                 in_mask: torch.Tensor | None = None, out_mask: torch.Tensor | None = None,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.n_agents, self.in_features, self.out_features = n_agents, in_features, out_features
        self.weight = nn.Parameter(orthogonal_stack(n_agents, in_features, out_features,
                                                    in_mask, out_mask, generator=generator))
        self.bias = nn.Parameter(torch.zeros(n_agents, 1, out_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [N, R, in]`` -> ``[N, R, out]``."""
        if x.dim() != 3 or x.shape[0] != self.n_agents or x.shape[2] != self.in_features:
            raise ValueError(f"StackedLinear expected [N={self.n_agents}, R, in="
                             f"{self.in_features}], got {tuple(x.shape)}")
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"n_agents={self.n_agents}, in={self.in_features}, out={self.out_features}"


class StackedLSTMCell(nn.Module):
    """N independent LSTM cells (gate order i, f, g, o as ``nn.LSTMCell``).

    ``x [N, R, in]``, ``(h, c) [N, R, H]`` -> ``(h', c') [N, R, H]``. Input and recurrent
    weights are orthogonal (gain 1) and both biases zero, as the reference (algo_spec 1.10).
    """

    def __init__(self, n_agents: int, input_size: int, hidden_size: int,
                 in_mask: torch.Tensor | None = None,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.n_agents, self.input_size, self.hidden_size = n_agents, input_size, hidden_size
        self.weight_ih = nn.Parameter(orthogonal_stack(n_agents, input_size, 4 * hidden_size,
                                                       in_mask, generator=generator))
        self.weight_hh = nn.Parameter(orthogonal_stack(n_agents, hidden_size, 4 * hidden_size,
                                                       generator=generator))
        # nn.LSTMCell has two biases; their sum is all that matters, both start at zero.
        self.bias = nn.Parameter(torch.zeros(n_agents, 1, 4 * hidden_size))

    def input_gates(self, x: torch.Tensor) -> torch.Tensor:
        """The input part of the gates, ``[N, R, 4H]``; may be precomputed for many steps."""
        return torch.baddbmm(self.bias, x, self.weight_ih)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor],
                gates_x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        if gates_x is None:
            if x.shape[0] != self.n_agents or x.shape[-1] != self.input_size:
                raise ValueError(f"StackedLSTMCell expected x [N={self.n_agents}, R, "
                                 f"{self.input_size}], got {tuple(x.shape)}")
            gates_x = self.input_gates(x)
        gates = torch.baddbmm(gates_x, h, self.weight_hh)  # [N, R, 4H]
        i, f, g, o = gates.chunk(4, dim=-1)
        c_new = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h_new = torch.sigmoid(o) * torch.tanh(c_new)
        return h_new, c_new


def masked_log_softmax(logits: torch.Tensor, action_mask: torch.Tensor) -> torch.Tensor:
    """Log-probabilities with invalid actions at ``-inf`` (probability exactly 0).

    ``logits [..., A_max]``, ``action_mask`` broadcastable bool ``[..., A_max]``.
    """
    return torch.log_softmax(logits.masked_fill(~action_mask, -math.inf), dim=-1)
