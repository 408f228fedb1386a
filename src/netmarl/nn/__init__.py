"""Stacked per-agent layers: every agent has its own weights, all agents run in one ``bmm``.

Tensors are laid out agent-first, ``[N, R, F]`` (N agents, R rows = time x copies, F features), so
each layer is a single ``torch.baddbmm`` with no transposes (docs/algorithms.md, "Shared
machinery"), through :func:`affine`, which can defer weight gradients over time steps
(:mod:`netmarl.nn.deferred`).

Heterogeneous agents (Monaco) and absent neighbours use padding. A layer may take an
``in_mask [N, in]`` (and ``out_mask [N, out]``) naming each agent's real inputs (outputs): the
weights are initialised exactly as a per-agent ``nn.Linear`` of the real size would be
(orthogonal, gain 1 by default, zero bias; docs/algorithms.md, item 1), are zero elsewhere, and
their gradients are masked so the padded weights stay zero: whatever sits in a padded input slot,
padding changes no result.

With ``shared=True`` (``model.share_weights``) a layer holds one weight ``[1, in, out]`` and
bias ``[1, 1, out]`` for all N agents (:func:`affine` runs all ``N R`` rows through one product).
Shared weights cannot be zero on one agent's padding and real on another's, so the masks act on
the data instead, with the same result as an unshared layer whose every block is the shared
weight restricted to the agent's mask: inputs are multiplied by ``in_mask``, outputs by
``out_mask``, and an agent with no real input at all outputs exactly zero (as its frozen zero
bias does unshared).

``allow_recompiles`` serves the optional ``torch.compile`` path of the policy and the learner.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from netmarl.nn.deferred import affine, deferred_weight_grads

__all__ = ["StackedLinear", "StackedLSTMCell", "affine", "allow_recompiles",
           "deferred_weight_grads", "masked_log_softmax", "orthogonal_stack"]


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


def _freeze_padding(weight: nn.Parameter, bias: nn.Parameter | None,
                    in_mask: torch.Tensor | None, out_mask: torch.Tensor | None) -> None:
    """Keep padded weights exactly zero: their gradients are masked on every backward.

    Padded input slots may then carry any value (a gather's padding points at the agent
    itself): they meet a zero weight, so neither outputs nor input gradients see them. An agent
    with no real input at all (an empty neighbour block) also gets a frozen zero bias, so the
    layer outputs exactly zero for it.
    """
    if in_mask is None and out_mask is None:
        return
    n, fan_in, fan_out = weight.shape
    rows = torch.ones(n, fan_in, dtype=torch.bool) if in_mask is None else in_mask.bool()
    cols = torch.ones(n, fan_out, dtype=torch.bool) if out_mask is None else out_mask.bool()
    w_mask = (rows[:, :, None] & cols[:, None, :]).to(weight.dtype)  # [N, in, out]
    weight.register_hook(_masking_hook(w_mask))
    if bias is not None:
        b_mask = (rows.any(dim=1)[:, None] & cols).to(bias.dtype)[:, None, :]  # [N, 1, out]
        bias.register_hook(_masking_hook(b_mask))


def _masking_hook(mask: torch.Tensor):
    """A gradient hook ``g -> g * mask``, with the mask copied once to each device it meets
    (a module moved to a GPU keeps its hooks)."""
    copies = {mask.device: mask}

    def hook(grad: torch.Tensor) -> torch.Tensor:
        on_device = copies.get(grad.device)
        if on_device is None:
            on_device = copies[grad.device] = mask.to(grad.device)
        return grad * on_device

    return hook


def _input_scale(mask: torch.Tensor) -> torch.Tensor:
    """``[N, F]`` bool -> ``[N, 1, F]`` float: what a shared layer multiplies its inputs by."""
    return mask.to(torch.float32)[:, None, :]


class StackedLinear(nn.Module):
    """N independent affine maps applied in one call: ``[N, R, in] -> [N, R, out]``.

    Args:
        n_agents: N.
        in_features: padded input size.
        out_features: padded output size.
        in_mask: optional ``[N, in]`` bool of each agent's real inputs.
        out_mask: optional ``[N, out]`` bool of each agent's real outputs.
        generator: torch generator for the initialisation (seeded by the trainer).
        gain: scale of the orthogonal weights (1 as ``nn.init.orthogonal_``'s default).
        shared: one weight and bias for every agent (module docstring); the masks then
            act on inputs and outputs.
    """

    def __init__(self, n_agents: int, in_features: int, out_features: int,
                 in_mask: torch.Tensor | None = None, out_mask: torch.Tensor | None = None,
                 generator: torch.Generator | None = None, gain: float = 1.0,
                 shared: bool = False):
        super().__init__()
        self.n_agents, self.in_features, self.out_features = n_agents, in_features, out_features
        self.shared = shared
        # shared: the masks as input and output factors, [N, 1, in] and [N, 1, out]
        self.register_buffer("_in_scale", None, persistent=False)
        self.register_buffer("_out_scale", None, persistent=False)
        if not shared:
            self.weight = nn.Parameter(orthogonal_stack(n_agents, in_features, out_features,
                                                        in_mask, out_mask, gain, generator))
            self.bias = nn.Parameter(torch.zeros(n_agents, 1, out_features))
            _freeze_padding(self.weight, self.bias, in_mask, out_mask)
            return
        self.weight = nn.Parameter(orthogonal_stack(1, in_features, out_features, gain=gain,
                                                    generator=generator))  # [1, in, out]
        self.bias = nn.Parameter(torch.zeros(1, 1, out_features))
        if in_mask is not None:
            self._in_scale = _input_scale(in_mask)
        if in_mask is not None or out_mask is not None:
            active = (torch.ones(n_agents, dtype=torch.bool) if in_mask is None
                      else in_mask.bool().any(dim=1))  # agents with a real input
            cols = (torch.ones(n_agents, out_features, dtype=torch.bool) if out_mask is None
                    else out_mask.bool())
            self._out_scale = _input_scale(active[:, None] & cols)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [N, R, in]`` -> ``[N, R, out]``."""
        return self.map(x, self.weight, self.bias)

    def map(self, x: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        """The layer's map, masks included, with ``weight`` and ``bias`` of its shapes in place
        of its own (ImagComm's slowly moving target copy)."""
        if x.dim() != 3 or x.shape[0] != self.n_agents or x.shape[2] != self.in_features:
            raise ValueError(f"StackedLinear expected [N={self.n_agents}, R, in="
                             f"{self.in_features}], got {tuple(x.shape)}")
        if self._in_scale is not None:
            x = x * self._in_scale
        y = affine(bias, x, weight)
        return y if self._out_scale is None else y * self._out_scale

    def extra_repr(self) -> str:
        return (f"n_agents={self.n_agents}, in={self.in_features}, out={self.out_features}"
                + (", shared" if self.shared else ""))


class StackedLSTMCell(nn.Module):
    """N independent LSTM cells (gate order i, f, g, o as ``nn.LSTMCell``).

    ``x [N, R, in]``, ``(h, c) [N, R, H]`` -> ``(h', c') [N, R, H]``. Input and recurrent
    weights are orthogonal (scale ``gain``, 1 by default) and the biases zero, as the
    reference (docs/algorithms.md, item 1).

    ``biases`` is how many bias vectors the gates add: 1 (``bias``), or 2 (``bias`` and
    ``bias_hh``) as ``nn.LSTMCell``'s ``bias_ih`` and ``bias_hh``. The forward pass is the same
    (only their sum enters the gates), the training is not: each of the two gets the gates'
    whole bias gradient, so RMSprop moves their sum twice as far per update and the joint
    gradient norm counts that gradient twice (docs/algorithms.md, "Reference learner").

    ``shared``: one cell for all agents (module docstring; ``in_mask`` then multiplies the
    inputs). ``identity``: the cell also reads the one-hot of the agent index, ``N`` more input
    rows (``weight_identity [N or 1, N, 4H]``, drawn with the input weights as their last
    rows); the one-hot times these weights is a per-agent term of the gate bias
    (:attr:`gate_bias`), which lets agents that share every weight still act differently.
    """

    _one_hot: torch.Tensor  # [N, 1, N], a buffer, with identity only

    def __init__(self, n_agents: int, input_size: int, hidden_size: int,
                 in_mask: torch.Tensor | None = None,
                 generator: torch.Generator | None = None, input_split: int | None = None,
                 gain: float = 1.0, biases: int = 1, shared: bool = False,
                 identity: bool = False):
        super().__init__()
        if biases not in (1, 2):
            raise ValueError(f"an LSTM cell has 1 or 2 bias vectors, got biases={biases}")
        self.n_agents, self.input_size, self.hidden_size = n_agents, input_size, hidden_size
        self.shared, self.identity = shared, identity
        stacks = 1 if shared else n_agents  # weight copies: one, or one per agent
        eye = torch.eye(n_agents, dtype=torch.bool)
        rows = input_size + (n_agents if identity else 0)
        init_mask = in_mask
        if identity and not shared:  # agent i's real identity input is row i
            real = torch.ones(n_agents, input_size, dtype=torch.bool) if in_mask is None else (
                in_mask.bool())
            init_mask = torch.cat([real, eye], dim=1)
        init = orthogonal_stack(stacks, rows, 4 * hidden_size, None if shared else init_mask,
                                gain=gain, generator=generator)  # [N or 1, in (+ N), 4H]
        # Input weights may be stored as two row blocks (static inputs | per-step messages) so
        # that each part multiplies its own parameter: slicing one parameter per step would make
        # every backward step allocate a gradient of the full weight.
        cuts = [0, input_split, input_size] if input_split and input_split < input_size else [
            0, input_size]
        self.weight_ih_blocks = nn.ParameterList(
            [nn.Parameter(init[:, a:b].clone()) for a, b in zip(cuts[:-1], cuts[1:])])
        #: shared: ``in_mask`` per block as ``[N, 1, rows]`` input factors (else None)
        self._block_scales: list[str | None] = []
        for k, (block, (a, b)) in enumerate(zip(self.weight_ih_blocks,
                                                zip(cuts[:-1], cuts[1:]))):
            part = None if in_mask is None else in_mask[:, a:b]
            if not shared:
                _freeze_padding(block, None, part, None)
                self._block_scales.append(None)
            elif part is None:
                self._block_scales.append(None)
            else:
                self.register_buffer(f"_in_scale_{k}", _input_scale(part), persistent=False)
                self._block_scales.append(f"_in_scale_{k}")
        self.weight_identity = None
        if identity:
            self.weight_identity = nn.Parameter(init[:, input_size:].clone())  # [N or 1, N, 4H]
            if not shared:
                _freeze_padding(self.weight_identity, None, eye, None)
            self.register_buffer("_one_hot", eye.to(torch.float32)[:, None, :],
                                 persistent=False)  # [N, 1, N]
        self.weight_hh = nn.Parameter(orthogonal_stack(stacks, hidden_size, 4 * hidden_size,
                                                       gain=gain, generator=generator))
        self.bias = nn.Parameter(torch.zeros(stacks, 1, 4 * hidden_size))  # [N or 1, 1, 4H]
        self.bias_hh = (nn.Parameter(torch.zeros(stacks, 1, 4 * hidden_size)) if biases == 2
                        else None)

    @property
    def gate_bias(self) -> torch.Tensor:
        """The bias the gates add, ``[N, 1, 4H]`` (``[1, 1, 4H]`` shared without identity):
        ``bias`` (+ ``bias_hh`` with two) (+ one-hot(i) @ ``weight_identity`` with identity)."""
        bias = self.bias if self.bias_hh is None else self.bias + self.bias_hh
        if self.weight_identity is None:
            return bias
        n = self.n_agents
        return torch.baddbmm(bias, self._one_hot, self.weight_identity.expand(n, n, -1))

    @property
    def weight_ih(self) -> torch.Tensor:
        """All input weights, ``[N, in, 4H]`` (``[1, in, 4H]`` shared), identity rows not
        included."""
        return torch.cat(list(self.weight_ih_blocks), dim=1)

    def block_gates(self, gates: torch.Tensor, x: torch.Tensor, block: int) -> torch.Tensor:
        """``gates + x @ W_block``: one input block's part of the gates, ``x [N, R, rows]`` ->
        ``[N, R, 4H]`` (block 0 the static inputs, -1 the per-step messages)."""
        scale = self._block_scales[block]
        if scale is not None:
            x = x * getattr(self, scale)
        return affine(gates, x, self.weight_ih_blocks[block])

    def input_gates(self, x: torch.Tensor) -> torch.Tensor:
        """The input part of the gates, ``[N, R, 4H]``; may be precomputed for many steps."""
        scales = [getattr(self, name) if name is not None else None
                  for name in self._block_scales]
        if any(s is not None for s in scales):
            sizes = [b.shape[1] for b in self.weight_ih_blocks]
            x = x * torch.cat([s if s is not None else x.new_ones(self.n_agents, 1, size)
                               for s, size in zip(scales, sizes)], dim=-1)
        return affine(self.gate_bias, x, self.weight_ih)

    def forward(self, x: torch.Tensor, state: tuple[torch.Tensor, torch.Tensor],
                gates_x: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        h, c = state
        if gates_x is None:
            if x.shape[0] != self.n_agents or x.shape[-1] != self.input_size:
                raise ValueError(f"StackedLSTMCell expected x [N={self.n_agents}, R, "
                                 f"{self.input_size}], got {tuple(x.shape)}")
            gates_x = self.input_gates(x)
        gates = affine(gates_x, h, self.weight_hh)  # [N, R, 4H]
        return _LSTMPointwise.apply(gates, c)


class _LSTMPointwise(torch.autograd.Function):
    """The LSTM's gate arithmetic as one autograd node (forward and backward by hand).

    With tensors this small, autograd's per-node cost, not arithmetic, dominates a backward
    pass through time; this replaces about a dozen nodes per cell step with one.
    """

    @staticmethod
    def forward(ctx, gates: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        hsz = c.shape[-1]
        act = torch.sigmoid(gates)  # i, f, o use it; g's quarter is replaced below
        g = torch.tanh(gates[..., 2 * hsz: 3 * hsz])
        i, f, o = act[..., :hsz], act[..., hsz: 2 * hsz], act[..., 3 * hsz:]
        c_new = torch.addcmul(f * c, i, g)
        tc = torch.tanh(c_new)
        h_new = o * tc
        ctx.save_for_backward(act, g, c, tc)
        return h_new, c_new

    @staticmethod
    def backward(ctx, dh: torch.Tensor, dc_new: torch.Tensor):
        act, g, c, tc = ctx.saved_tensors
        hsz = c.shape[-1]
        i, f, o = act[..., :hsz], act[..., hsz: 2 * hsz], act[..., 3 * hsz:]
        if dh is None:
            dh = torch.zeros_like(tc)
        dc = dh * o * (1 - tc * tc)
        if dc_new is not None:
            dc = dc + dc_new
        d_gates = torch.cat([dc * g * i * (1 - i), dc * c * f * (1 - f),
                             dc * i * (1 - g * g), dh * tc * o * (1 - o)], dim=-1)
        return d_gates, dc * f


def masked_log_softmax(logits: torch.Tensor, action_mask: torch.Tensor) -> torch.Tensor:
    """Log-probabilities with invalid actions at ``-inf`` (probability exactly 0).

    ``logits [..., A_max]``, ``action_mask`` broadcastable bool ``[..., A_max]``.
    """
    return torch.log_softmax(logits.masked_fill(~action_mask, -math.inf), dim=-1)


def allow_recompiles(limit: int = 64) -> None:
    """Raise dynamo's per-function recompile limit (8 by default).

    Compiled graphs are cached per Python function, and each policy (its sizes, B, grad mode)
    adds entries: a process that trains several runs in turn (a sweep worker, the benchmarks)
    would otherwise fall back to eager, with only a warning, after the eighth.
    """
    import torch._dynamo

    cfg = torch._dynamo.config
    cfg.recompile_limit = max(cfg.recompile_limit, limit)
    cfg.accumulated_recompile_limit = max(cfg.accumulated_recompile_limit, 4 * limit)
