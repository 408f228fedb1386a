"""Information propagation (paper Lemma 1, Proposition 1), derived from each protocol's definition.

For random weights, find the earliest step t at which agent j's observation at step tau
influences agent i's hidden state h_{i,t} (autograd), for every pair, and compare it with the
protocol's rule as a function of the hop distance d(i, j).
"""

import math

import numpy as np
import pytest
import torch

from netmarl.algos import ALGORITHMS, build_policy
from netmarl.graph import AgentGraph
from tests.helpers import directed_graph, spec_for

NEVER = math.inf
T = 7


def measured_delays(policy, n, tau, seeds=(0, 1)):
    """delay[i, j] = (earliest t with dh_{i,t}/ds_{j,tau} != 0) - tau, or inf."""
    hit = np.zeros((T, n, n), dtype=bool)  # [t, i, j]
    for seed in seeds:
        gen = torch.Generator().manual_seed(seed)
        obs = torch.randn(T, 1, n, policy.ctx.obs_dim, generator=gen, requires_grad=True)
        fp = torch.rand(T, 1, n, policy.ctx.n_actions, generator=gen)
        first = torch.zeros(T, 1, dtype=torch.bool)
        first[0] = True
        state = policy.initial_state(1)
        hidden = policy.unroll(obs, fp, first, state).hidden.view(n, T, -1)
        for t in range(T):
            for i in range(n):
                (g,) = torch.autograd.grad(hidden[i, t].sum(), obs, retain_graph=True)
                hit[t, i] |= g[tau, 0].abs().sum(-1).numpy() > 0
                assert g[tau + 1:].abs().sum() == 0 or t >= tau  # causality
                if t < tau:
                    assert g[tau].abs().sum() == 0, "influence before the observation exists"
    delays = np.full((n, n), NEVER)
    for i in range(n):
        for j in range(n):
            ts = np.flatnonzero(hit[:, i, j])
            if len(ts):
                delays[i, j] = ts[0] - tau
    return delays


def expected(rule, d):
    return np.array([[NEVER if x < 0 else float(rule(int(x))) for x in row] for row in d])


def capped(value):
    return value if value <= T - 2 else NEVER  # tau = 1: delays up to T - 2 are observable


GRAPHS = {"chain": AgentGraph.chain(6), "grid": AgentGraph.grid(3, 3), "directed": directed_graph()}


@pytest.mark.parametrize("share", [False, True], ids=["per-agent", "shared"])
@pytest.mark.parametrize("graph_name", list(GRAPHS))
@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_earliest_influence_matches_protocol_rule(algo, graph_name, share):
    """Every registered protocol states its rule (``information_delay``); it is measured, with
    per-agent and with shared weights (``model.share_weights``: the same rule)."""
    graph = GRAPHS[graph_name]
    policy = build_policy(algo, spec_for(graph), graph, hidden=16, seed=3, share_weights=share)
    tau = 1
    got = measured_delays(policy, graph.n_agents, tau)
    d = graph.distances
    rule = policy.protocol.information_delay
    want = expected(lambda x: capped(rule(x, policy.protocol.options)), d)
    np.testing.assert_array_equal(got, want, err_msg=f"{algo} on {graph_name}, d=\n{d}")


def coupled_delay(d, k):
    """Neighbour-coupled k-step imagination: roll r of agent j reads rolls r - 1 of its
    neighbours, so b_j holds states up to k hops from j and hidden states h_{.,t-1} up to
    k - 1 hops from j. Same-step reach is k + 1 hops and each step adds k more."""
    return max(math.ceil((d - k - 1) / k), 0)


@pytest.mark.parametrize("k", [2, 3])
def test_k_step_imagination(k):
    """Local rolls (A14 in docs/algorithms.md, "ImagComm readings") carry no farther information
    than k = 1; neighbour-coupled rolls bring distant information earlier (the paper's
    Proposition 1)."""
    graph = AgentGraph.chain(7)
    d = graph.distances
    local = build_policy("imagcomm", spec_for(graph), graph, hidden=16, seed=3,
                         options={"imagination_steps": k})
    np.testing.assert_array_equal(measured_delays(local, 7, 1),
                                  expected(lambda x: capped(max(x - 2, 0)), d))
    coupled = build_policy("imagcomm", spec_for(graph), graph, hidden=16, seed=3,
                           options={"imagination_steps": k, "coupling": "neighbors"})
    np.testing.assert_array_equal(measured_delays(coupled, 7, 1),
                                  expected(lambda x: capped(coupled_delay(x, k)), d))
    assert coupled_delay(6, k) < max(6 - 2, 0)  # strictly earlier than one-step imagination
    stated = coupled.protocol.information_delay
    assert [stated(x, coupled.protocol.options) for x in range(7)] == [
        coupled_delay(x, k) for x in range(7)]
