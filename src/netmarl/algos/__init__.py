"""Algorithms: one communication protocol per file on shared actor-critic machinery.

Example:
    >>> from netmarl.envs import make
    >>> from netmarl.algos import build_policy
    >>> env = make("cacc_catchup")
    >>> policy = build_policy("imagcomm", env.spec, env.graph, seed=0)
    >>> policy.lstm.input_size
    256
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from typing import Any, Literal

import torch
from pydantic import Field

from netmarl.algos.base import CommProtocol, ProtocolContext
from netmarl.algos.policy import NetworkedPolicy
from netmarl.config import StrictModel, build
from netmarl.envs.base import EnvSpec
from netmarl.graph import AgentGraph

__all__ = ["ALGORITHMS", "ModelConfig", "protocol_class", "protocol_metrics", "build_policy",
           "algorithm_names"]

#: algorithm key -> "module:class" of its protocol (imported on first use)
ALGORITHMS: dict[str, str] = {
    "ia2c": "netmarl.algos.ia2c:IA2C",
    "ia2c_fp": "netmarl.algos.ia2c_fp:IA2CFingerprint",
    "ia2c_cu": "netmarl.algos.ia2c_cu:IA2CConsensus",
    "neurcomm": "netmarl.algos.neurcomm:NeurComm",
    "commnet": "netmarl.algos.commnet:CommNet",
    "dial": "netmarl.algos.dial:DIAL",
    "imagcomm": "netmarl.algos.imagcomm:ImagComm",
    "neurcomm_2hop": "netmarl.algos.neurcomm_2hop:NeurComm2Hop",
}


class ModelConfig(StrictModel):
    """The network's settings, shared by every protocol (the run config's ``model:``
    section)."""

    hidden: int = Field(64, ge=1, description="width of every layer and of the LSTM")
    init_gain: float = Field(1.0, gt=0, description="scale of the orthogonal initial weights "
                             "(1: the reference's PyTorch branch; 1.414...: its TensorFlow "
                             "master)")
    lstm_biases: Literal[1, 2] = Field(
        1, description="bias vectors of each LSTM cell: 1, or 2 as the reference's nn.LSTMCell "
        "(the same forward pass; RMSprop moves the gates' bias twice as far and the clip's "
        "norm counts its gradient twice)")
    share_weights: bool = Field(
        False, description="one set of weights for all agents, every protocol; the LSTM also "
        "reads the one-hot of the agent index (docs/algorithms.md, 'Parameter sharing')")


def algorithm_names() -> list[str]:
    return list(ALGORITHMS)


def protocol_class(algo: str) -> type[CommProtocol]:
    """The protocol class of ``algo``; unknown keys list the valid ones."""
    if algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {algo!r}; valid algorithms: {', '.join(ALGORITHMS)}")
    module, name = ALGORITHMS[algo].split(":")
    return getattr(importlib.import_module(module), name)


def protocol_metrics() -> tuple[str, ...]:
    """Every registered protocol's :attr:`~netmarl.algos.base.CommProtocol.metrics`, in
    registry order without repeats: the protocols' ``train.csv`` columns, the same for every
    run so that runs of different protocols read alike."""
    names = (m for algo in ALGORITHMS for m in protocol_class(algo).metrics)
    return tuple(dict.fromkeys(names))


def build_policy(algo: str, spec: EnvSpec, graph: AgentGraph, hidden: int = 64,
                 options: Mapping[str, Any] | None = None, seed: int = 0,
                 init_gain: float = 1.0, lstm_biases: int = 1,
                 rollout_value: str = "same_step", share_weights: bool = False,
                 agent_identity: bool | None = None) -> NetworkedPolicy:
    """Build the networked actor-critic of ``algo`` for a scenario.

    Args:
        algo: a key of :data:`ALGORITHMS`.
        spec: the scenario's :class:`~netmarl.envs.base.EnvSpec`.
        graph: the scenario's graph; protocols with ``hops > 1`` use its k-hop closure.
        hidden: width of every layer (64 in the paper).
        options: the protocol's own options (validated; unknown keys are errors).
        seed: seeds the weight initialisation.
        init_gain: scale of every orthogonal weight matrix (1: the reference's PyTorch
            branch; sqrt(2): its TensorFlow master); biases stay zero.
        lstm_biases: bias vectors of the LSTM cell (1; 2 as the reference's ``nn.LSTMCell``,
            which moves the gates' bias twice as far per RMSprop step).
        rollout_value: ``"same_step"``, or ``"second_step"`` for the reference's rollout value
            (quirk Q1, :class:`NetworkedPolicy`).
        share_weights: one set of weights for all agents (docs/algorithms.md, "Parameter
            sharing").
        agent_identity: the LSTM reads the one-hot of the agent index; None: with
            ``share_weights`` only (:class:`ProtocolContext`).
    """
    cls = protocol_class(algo)
    opts = build(cls.Options, options or {}, where=f"{algo} options")
    comm_graph = graph.k_hop(cls.hops) if cls.hops > 1 else graph
    gen = torch.Generator().manual_seed(seed)
    ctx = ProtocolContext(spec, comm_graph, hidden=hidden, generator=gen, init_gain=init_gain,
                          lstm_biases=lstm_biases, share_weights=share_weights,
                          agent_identity=agent_identity)
    return NetworkedPolicy(ctx, cls(ctx, opts), rollout_value=rollout_value)
