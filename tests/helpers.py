"""Small scenario specs and graphs for algorithm tests (no simulator needed)."""

from __future__ import annotations

from netmarl.envs.base import EnvSpec
from netmarl.graph import AgentGraph


def spec_for(graph: AgentGraph, obs_sizes=None, action_sizes=None) -> EnvSpec:
    n = graph.n_agents
    return EnvSpec(name="synthetic", agent_ids=graph.agent_ids,
                   obs_sizes=tuple(obs_sizes or [3] * n),
                   action_sizes=tuple(action_sizes or [3] * n),
                   control_interval=1.0, episode_steps=100, simulator="numpy")


def directed_graph() -> AgentGraph:
    """5 agents: a -> b -> c chain of listening, d listens to a, e isolated."""
    return AgentGraph(list("abcde"), {"a": ["b"], "b": ["c"], "d": ["a"], "c": []})
