"""What every communication protocol shares: the context it is built from and its interface.

A protocol decides only what enters each agent's LSTM cell (docs/algorithms.md, "Protocols"):

* :meth:`CommProtocol.encode` runs once over a whole ``[T, B]`` batch and returns the *static*
  part of the LSTM input (everything that does not depend on the recurrent state: state and
  fingerprint encoders), plus any tensors the step needs later;
* :meth:`CommProtocol.message` runs once per control step and returns the *dynamic* part, built
  from the neighbours' hidden states ``h_{N_i,t-1}`` (NeurComm, CommNet, DIAL) and imagined
  states (ImagComm).

The two parts are concatenated (``combine = "concat"``) or added (``"sum"``) into the LSTM input.
The trainer, buffer, losses, heads and optimiser are shared (:mod:`netmarl.algos.policy`,
:mod:`netmarl.learners`).

Layout: agent-first, ``[N, R, F]`` with ``R = T * B`` rows for ``encode`` and ``R = B`` for
``message``; ``D`` is the largest neighbour count of the communication graph.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from netmarl.config import StrictModel
from netmarl.envs.base import EnvSpec
from netmarl.graph import AgentGraph
from netmarl.nn import StackedLinear, StackedLSTMCell

__all__ = ["ProtocolContext", "CommProtocol", "NoOptions", "Encoded"]


class NoOptions(StrictModel):
    """Protocols without options of their own."""


@dataclass
class Encoded:
    """Output of :meth:`CommProtocol.encode`: ``static [N, R, F_static]`` plus named extras."""

    static: torch.Tensor
    extras: dict[str, torch.Tensor]


class ProtocolContext:
    """Sizes, masks and neighbour tables a protocol is built from.

    Args:
        spec: the scenario's spec (per-agent state and action sizes).
        graph: the communication graph (the scenario's graph, or its k-hop closure).
        hidden: width of every encoder and of the LSTM (64 in every reference config).
        generator: torch generator for weight initialisation.
        init_gain: scale of every orthogonal initial weight (1: the reference's PyTorch branch;
            sqrt(2): its TensorFlow master). Layers built with :meth:`linear` and
            :meth:`lstm_cell` take the generator and the scale from here.
        lstm_biases: bias vectors of the LSTM cell, 1 or 2 (``StackedLSTMCell``; 2: as
            ``nn.LSTMCell`` in the reference).
        share_weights: every layer built here holds one set of weights for all agents
            (``model.share_weights``; docs/algorithms.md, "Parameter sharing").
        agent_identity: the LSTM also reads the one-hot of the agent index; None: with
            shared weights only (unshared, it would only add a second per-agent bias).
    """

    def __init__(self, spec: EnvSpec, graph: AgentGraph, hidden: int = 64,
                 generator: torch.Generator | None = None, init_gain: float = 1.0,
                 lstm_biases: int = 1, share_weights: bool = False,
                 agent_identity: bool | None = None):
        if graph.n_agents != spec.n_agents:
            raise ValueError(f"graph has {graph.n_agents} agents, spec has {spec.n_agents}")
        if not (math.isfinite(init_gain) and init_gain > 0):
            raise ValueError(f"init_gain must be a positive finite number, got {init_gain}")
        self.spec, self.graph, self.hidden, self.generator = spec, graph, hidden, generator
        self.init_gain, self.lstm_biases = init_gain, lstm_biases
        self.share_weights = share_weights
        self.agent_identity = share_weights if agent_identity is None else agent_identity
        self.n_agents, self.obs_dim, self.n_actions = spec.n_agents, spec.obs_dim, spec.n_actions
        index, mask = graph.neighbor_index("ascending")
        self.nbr_index = torch.as_tensor(index)  # [N, D]
        self.nbr_mask = torch.as_tensor(mask)  # [N, D]
        self.max_degree = index.shape[1]
        self.obs_mask = torch.as_tensor(spec.obs_mask)  # [N, S]
        self.action_mask = torch.as_tensor(spec.action_mask)  # [N, A]
        self.has_neighbors = self.nbr_mask.any(dim=1)  # [N]
        self._nbr_weight = self.nbr_mask.to(torch.float32)[:, :, None, None]  # [N, D, 1, 1]

    #: the context's tensors, moved with the policy (:meth:`apply`)
    TENSORS = ("nbr_index", "nbr_mask", "obs_mask", "action_mask", "has_neighbors",
               "_nbr_weight")

    @property
    def device(self) -> torch.device:
        return self.nbr_index.device

    def apply(self, fn) -> None:
        """Apply ``fn`` (what ``nn.Module.to`` applies to buffers) to every tensor here."""
        for name in self.TENSORS:
            setattr(self, name, fn(getattr(self, name)))

    def gather(self, x: torch.Tensor) -> torch.Tensor:
        """Neighbours' rows, concatenated: ``x [N, R, F] -> [N, R, D * F]``.

        Padding slots repeat the agent's own row; every layer that reads a gather has frozen
        zero weights there (``netmarl.nn``), so they carry no information.
        """
        n, r, f = x.shape
        picked = x.index_select(0, self.nbr_index.flatten()).view(n, self.max_degree, r, f)
        return picked.permute(0, 2, 1, 3).reshape(n, r, self.max_degree * f)

    def neighbor_mean(self, x: torch.Tensor) -> torch.Tensor:
        """Mean over real neighbours: ``x [N, R, F] -> [N, R, F]`` (0 for agents without any)."""
        n, r, f = x.shape
        picked = x.index_select(0, self.nbr_index.flatten()).view(n, self.max_degree, r, f)
        count = self.nbr_mask.sum(dim=1).clamp(min=1).to(x.dtype)[:, None, None]
        return (picked * self._nbr_weight).sum(dim=1) / count

    def neighborhood_mask(self, own: torch.Tensor, include_self: bool = True) -> torch.Tensor:
        """Real entries of ``[own_i, own_j1, ..., own_jD]`` inputs, ``[N, (1 + D) * F]`` bool.

        Args:
            own: ``[N, F]`` bool, each agent's real entries of one block (state or actions).
            include_self: prepend the agent's own block.
        """
        blocks = own[self.nbr_index] & self.nbr_mask[:, :, None]  # [N, D, F]
        blocks = blocks.reshape(self.n_agents, -1)
        return torch.cat([own, blocks], dim=1) if include_self else blocks

    # -- per-agent layers, drawn in call order from the context's generator at its scale, and
    #    shared by all agents with share_weights
    def linear(self, in_features: int, out_features: int, in_mask: torch.Tensor | None = None,
               out_mask: torch.Tensor | None = None) -> StackedLinear:
        """One affine map per agent, ``[N, R, in] -> [N, R, out]`` (masks: real entries)."""
        return StackedLinear(self.n_agents, in_features, out_features, in_mask, out_mask,
                             generator=self.generator, gain=self.init_gain,
                             shared=self.share_weights)

    def lstm_cell(self, input_size: int, in_mask: torch.Tensor | None = None,
                  input_split: int | None = None) -> StackedLSTMCell:
        """One ``hidden``-wide LSTM cell per agent (``StackedLSTMCell``), reading the agent's
        one-hot identity too with ``agent_identity``."""
        return StackedLSTMCell(self.n_agents, input_size, self.hidden, in_mask,
                               generator=self.generator, input_split=input_split,
                               gain=self.init_gain, biases=self.lstm_biases,
                               shared=self.share_weights, identity=self.agent_identity)

    # -- the layers several protocols share
    def state_encoder(self) -> StackedLinear:
        """``FC([s_i, s_{N_i}]) : [N, R, (1 + D) S] -> [N, R, H]`` (real entries only)."""
        return self.linear((1 + self.max_degree) * self.obs_dim, self.hidden,
                           in_mask=self.neighborhood_mask(self.obs_mask))

    def fingerprint_encoder(self) -> StackedLinear:
        """``FC(pi_{N_i,t-1}) : [N, R, D A] -> [N, R, H]``."""
        return self.linear(self.max_degree * self.n_actions, self.hidden,
                           in_mask=self.neighborhood_mask(self.action_mask, include_self=False))

    def message_encoder(self, width: int | None = None) -> StackedLinear:
        """``FC([m_{j1}, ..., m_{jD}]) : [N, R, D W] -> [N, R, H]`` for W-wide messages."""
        width = width or self.hidden
        real = torch.ones(self.n_agents, width, dtype=torch.bool)
        return self.linear(self.max_degree * width, self.hidden,
                           in_mask=self.neighborhood_mask(real, include_self=False))

    def neighborhood_states(self, obs: torch.Tensor) -> torch.Tensor:
        """``s_{V_i}``: ``obs [N, R, S] -> [N, R, (1 + D) S]``."""
        return torch.cat([obs, self.gather(obs)], dim=-1)

    def block_mask(self, width: int, active: torch.Tensor | None = None) -> torch.Tensor:
        """``[N, width]`` bool, True for agents in ``active`` (default: those with neighbours)."""
        active = self.has_neighbors if active is None else active
        return active[:, None].expand(self.n_agents, width).clone()


class CommProtocol(nn.Module):
    """Base class: one subclass per algorithm, in its own small file.

    Subclasses build their layers with ``ctx.linear`` (seeded, at the run's initial scale), set
    ``static_size`` and ``dynamic_size`` (``0`` when there is no per-step message) in
    ``__init__`` and implement :meth:`encode` and, if ``dynamic_size > 0``, :meth:`message`.
    ``lstm_in_mask`` marks the LSTM inputs each agent really has.
    """

    Options: ClassVar[type[StrictModel]] = NoOptions
    combine: ClassVar[str] = "concat"
    #: hop radius of the communication graph this protocol wants (NeurComm-2Hop: 2)
    hops: ClassVar[int] = 1
    #: the ``train.csv`` columns this protocol adds: names of its :meth:`auxiliary_loss` terms
    #: and logs (TensorBoard shows every log; the trainer names none of them itself)
    metrics: ClassVar[tuple[str, ...]] = ()

    def __init__(self, ctx: ProtocolContext, options: StrictModel):
        super().__init__()
        self.ctx, self.options = ctx, options
        self.static_size = 0
        self.dynamic_size = 0

    @classmethod
    def information_delay(cls, d: int, options: Any) -> float:
        """Steps until agent ``j``'s state at step ``t`` first reaches the hidden state of an
        agent ``i`` at hop distance ``d`` from it (0: in the same step; ``math.inf``: never).

        Every protocol states its rule (the paper's Lemma 1 and Proposition 1);
        ``tests/test_propagation.py`` measures it for every registered protocol. ``options``
        is an instance of the protocol's own :attr:`Options`.
        """
        raise NotImplementedError(f"{cls.__name__} must state its information_delay(d)")

    @property
    def lstm_input_size(self) -> int:
        if self.combine == "sum":
            return self.static_size
        return self.static_size + self.dynamic_size

    def lstm_in_mask(self) -> torch.Tensor | None:
        """``[N, lstm_input_size]`` bool of real LSTM inputs, or None if all are real."""
        return None

    def encode(self, obs: torch.Tensor, fingerprints: torch.Tensor) -> Encoded:
        """Static LSTM input from ``obs [N, R, S]`` and ``fingerprints [N, R, A]`` (pi_{t-1})."""
        raise NotImplementedError

    def message(self, extras: dict[str, torch.Tensor], h_prev: torch.Tensor
                ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Dynamic LSTM input ``[N, B, dynamic_size]`` at one step, and auxiliary outputs.

        Args:
            extras: this step's rows of :attr:`Encoded.extras`, each ``[N, B, *]``.
            h_prev: every agent's hidden state of the previous step, ``[N, B, H]``.
        """
        raise NotImplementedError

    def auxiliary_loss(self, aux: dict[str, torch.Tensor], batch: Any
                       ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Extra loss terms by name (ImagComm's ``imag_loss``), added to the learner's, and
        scalar logs; all 0-d tensors, no Python floats (the loss may run inside
        ``torch.compile``). None for most protocols. Name in :attr:`metrics` those that
        ``train.csv`` should keep.

        Args:
            aux: per-step auxiliary outputs of :meth:`message`, stacked over time ``[T, ...]``.
            batch: the rollout batch (:class:`netmarl.learners.Batch`).
        """
        return {}, {}

    @torch.no_grad()
    def after_update(self, policy: nn.Module) -> None:
        """Hook run after every optimiser step (consensus averaging for IA2C-CU)."""
