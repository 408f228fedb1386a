"""Parameter sharing (``model.share_weights``): one set of weights for all agents, with the
agent's one-hot identity into the LSTM, for every protocol.

The known answer: a shared policy equals the unshared policy fed the same identity input whose
every agent's block is the shared weights restricted to that agent's real entries, and its
gradient is the sum of that policy's per-agent gradients.
"""

from types import SimpleNamespace

import pytest
import torch

from netmarl.algos import ALGORITHMS, build_policy
from netmarl.envs import make
from netmarl.graph import AgentGraph
from netmarl.nn import StackedLinear, deferred_weight_grads
from netmarl.runconfig import make_policy, resolve_config
from netmarl.runs import RunDir
from netmarl.train import train
from tests.helpers import directed_graph, spec_for, tiny_network

#: heterogeneous agents as Monaco: padded states and actions; the directed graph has agents
#: without neighbours (empty blocks) and one-way links
SPECS = {
    "chain": (AgentGraph.chain(3), dict(obs_sizes=[2, 4, 3], action_sizes=[2, 3, 4])),
    "directed": (directed_graph(), dict(obs_sizes=[3, 1, 2, 3, 2],
                                        action_sizes=[3, 2, 3, 1, 2])),
}
CASES = [(algo, {}) for algo in ALGORITHMS] + [
    ("imagcomm", {"target": "raw"}),
    ("imagcomm", {"target": "abstract", "target_ema": 0.5}),
    ("imagcomm", {"imagination_steps": 2, "coupling": "neighbors"}),
    ("dial", {"sender_layer": True}),
    ("commnet", {"activation": "tanh"}),
]


def _real_entries(param: torch.Tensor) -> torch.Tensor:
    """Which entries of an unshared parameter are real: the gradient of its sum through the
    layer's padding hooks (1 real, 0 frozen padding)."""
    (mask,) = torch.autograd.grad(param.sum(), param)
    return mask


def _copies_of(shared, algo, spec, graph, options):
    """The unshared policy with the identity input, every agent's block set to ``shared``'s
    weights on its real entries (float64)."""
    ref = build_policy(algo, spec, graph, hidden=8, options=options, seed=5,
                       share_weights=False, agent_identity=True).double()
    weights = dict(shared.named_parameters())
    masks = {name: _real_entries(p) for name, p in ref.named_parameters()}
    with torch.no_grad():
        for name, p in ref.named_parameters():
            p.copy_(weights[name].expand_as(p) * masks[name])
        layers = {"state": "protocol.state_encoder", "abstract": "protocol.abstract"}
        for name, buf in ref.named_buffers():  # ImagComm's slow target copies
            if "_slow_" in name:
                layer, kind = name.split("_slow_")[1].rsplit("_", 1)
                mask = masks[f"{layers[layer]}.{kind}"]
                buf.copy_(dict(shared.named_buffers())[name].expand_as(buf) * mask)
    return ref, masks


def _randomise(policy, seed):
    """Every parameter (biases too) and slow buffer away from its initial value."""
    gen = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for p in policy.parameters():
            p.add_(0.3 * torch.randn(p.shape, generator=gen, dtype=p.dtype))
        for name, buf in policy.named_buffers():
            if "_slow_" in name:
                buf.add_(0.3 * torch.randn(buf.shape, generator=gen, dtype=buf.dtype))


def _batch(spec, T=4, B=2, seed=0):
    """A batch whose padded state entries hold garbage."""
    gen = torch.Generator().manual_seed(seed)
    n, s, a = spec.n_agents, spec.obs_dim, spec.n_actions
    obs = torch.randn(T + 1, B, n, s, generator=gen, dtype=torch.float64)
    obs = obs + 5.0 * ~torch.as_tensor(spec.obs_mask)  # garbage where a state is padded
    fp = torch.rand(T, B, n, a, generator=gen, dtype=torch.float64)
    fp = fp * torch.as_tensor(spec.action_mask)  # policies: 0 on invalid actions
    first = torch.zeros(T, B, dtype=torch.bool)
    first[0, 0] = first[2, 1] = True
    sizes = torch.as_tensor(spec.action_sizes)
    actions = (torch.rand(T, B, n, generator=gen) * sizes).long()
    done = torch.zeros(T, B, dtype=torch.bool)
    done[1, 1] = True
    return SimpleNamespace(obs=obs[:T], next_obs=obs[1:], fingerprints=fp, first=first,
                           actions=actions, done=done)


def _forward(policy, batch):
    T, B = batch.first.shape
    h0 = torch.rand(policy.ctx.n_agents, B, policy.ctx.hidden, dtype=torch.float64,
                    generator=torch.Generator().manual_seed(9))
    out = policy.unroll(batch.obs, batch.fingerprints, batch.first, (h0, torch.tanh(h0)))
    actions = batch.actions.reshape(T * B, -1)
    logp, entropy, value = policy.evaluate_actions(out.hidden, actions)
    terms, _ = policy.protocol.auxiliary_loss(out.aux, batch)
    aux_loss = sum(terms.values(), torch.zeros((), dtype=torch.float64))
    loss = logp.sum() + entropy.sum() + value.sum() + aux_loss + out.state[1].sum()
    return {"hidden": out.hidden, "log_probs": policy.log_probs(out.hidden),
            "value": value, "aux_loss": aux_loss}, loss


@pytest.mark.parametrize("spec_name", list(SPECS))
@pytest.mark.parametrize("algo,options", CASES,
                         ids=[f"{a}-{'-'.join(map(str, o.values())) or 'default'}"
                              for a, o in CASES])
def test_shared_policy_equals_copies_of_its_weights_with_the_identity_input(
        algo, options, spec_name):
    graph, sizes = SPECS[spec_name]
    spec = spec_for(graph, **sizes)
    shared = build_policy(algo, spec, graph, hidden=8, options=options, seed=5,
                          share_weights=True).double()
    assert all(p.shape[0] == 1 for p in shared.parameters())  # one set for all agents
    _randomise(shared, seed=1)
    ref, masks = _copies_of(shared, algo, spec, graph, options)
    batch = _batch(spec)
    got, loss_shared = _forward(shared, batch)
    want, loss_ref = _forward(ref, batch)
    for key in got:
        torch.testing.assert_close(got[key], want[key], msg=f"{algo} {key}")
    invalid = ~torch.as_tensor(spec.action_mask)[:, None, :].expand_as(got["log_probs"])
    assert (got["log_probs"][invalid].exp() == 0).all()  # padded actions: probability 0
    # the shared gradient is the sum over agents of the copies' (padding-masked) gradients
    loss_shared.backward()
    loss_ref.backward()
    for name, p in shared.named_parameters():
        q = dict(ref.named_parameters())[name]
        if p.grad is None:  # a layer this loss does not reach (abstract target: g unused)
            assert q.grad is None, name
            continue
        torch.testing.assert_close(p.grad, q.grad.sum(dim=0, keepdim=True), msg=name)
        assert (q.grad * (1 - masks[name])).abs().sum() == 0, name


@pytest.mark.parametrize("algo", list(ALGORITHMS))
def test_shared_policy_ignores_what_the_padding_holds(algo):
    graph, sizes = SPECS["directed"]
    spec = spec_for(graph, **sizes)
    policy = build_policy(algo, spec, graph, hidden=8, seed=2, share_weights=True).double()
    _randomise(policy, seed=3)
    batch = _batch(spec)
    clean = SimpleNamespace(**vars(batch))
    clean.obs = batch.obs * torch.as_tensor(spec.obs_mask)
    clean.next_obs = batch.next_obs * torch.as_tensor(spec.obs_mask)
    a, _ = _forward(policy, batch)
    b, _ = _forward(policy, clean)
    for key in a:
        torch.testing.assert_close(a[key], b[key], msg=f"{algo} {key}")


def test_agents_with_identical_inputs_act_differently_only_through_their_identity():
    graph = AgentGraph.chain(4)
    spec = spec_for(graph)
    obs = torch.randn(3, 1, 1, 3).expand(3, 1, 4, 3)  # every agent sees the same state
    fp = torch.full((3, 1, 4, 3), 1 / 3)
    first = torch.zeros(3, 1, dtype=torch.bool)
    for identity, differ in ((True, True), (False, False)):
        policy = build_policy("ia2c_cu", spec, graph, hidden=8, seed=0, share_weights=True,
                              agent_identity=identity)
        hidden = policy.unroll(obs, fp, first, policy.initial_state(1)).hidden
        assert (not torch.allclose(hidden[0], hidden[1])) == differ


def test_deferred_weight_gradients_of_a_shared_layer_equal_autograd():
    mask = torch.tensor([[True, True, False], [True, False, False], [False, False, False]])
    layer = StackedLinear(3, 3, 2, in_mask=mask, shared=True,
                          generator=torch.Generator().manual_seed(0))
    xs = [torch.randn(3, 4, 3) for _ in range(5)]
    grads = []
    for deferred in (False, True):
        layer.zero_grad()
        with deferred_weight_grads(deferred):
            out = sum((layer(x) ** 2).sum() for x in xs)
            out.backward()
        grads.append(layer.weight.grad.clone())
        assert (layer(xs[0])[2] == 0).all()  # no real input: exactly zero, bias included
    torch.testing.assert_close(grads[0], grads[1])


def test_share_weights_is_a_model_option_that_resumes_exactly(tmp_path):
    over = {"total_steps": 180, "a2c.batch_size": 30, "checkpoint_every": 2,
            "env.episode_seconds": 6.0, "env.done_granularity": 30,
            "model.share_weights": True}
    cfg = resolve_config("cacc_catchup", "imagcomm", over)
    assert cfg.model.share_weights
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False, stop_after_updates=3)  # stopped after 3
    train(cfg, tmp_path / "b", progress=False)  # resumes from the checkpoint of update 2
    a = RunDir(tmp_path / "a").load_latest_valid().state["policy"]
    b = RunDir(tmp_path / "b").load_latest_valid().state["policy"]
    assert a.keys() == b.keys() and a["lstm.weight_hh"].shape[0] == 1
    for k in a:
        assert torch.equal(a[k], b[k]), k
    unshared = resolve_config("cacc_catchup", "imagcomm",
                              {**over, "model.share_weights": False})
    with pytest.raises(ValueError, match="share_weights"):
        train(unshared, tmp_path / "b", progress=False)  # a different network: refused


def test_shared_policy_trains_on_a_heterogeneous_sumo_network(tmp_path):
    """A 4-way and a 3-way signal (different state and phase counts, as Monaco's)."""
    net, routes = tiny_network(tmp_path)
    over = {"total_steps": 24, "a2c.batch_size": 12, "env.net_file": net,
            "env.route_files": [routes], "env.episode_seconds": 60,
            "model.share_weights": True}
    cfg = resolve_config("atsc_custom", "neurcomm", over)
    env = make("atsc_custom", net_file=net, route_files=[routes], episode_seconds=60)
    try:
        spec = env.spec
        assert spec.obs_sizes[0] != spec.obs_sizes[1]
        policy = make_policy(cfg, env)
        assert policy.actor.weight.shape == (1, cfg.model.hidden, spec.n_actions)
    finally:
        env.close()
    run = RunDir(train(cfg, tmp_path / "run", progress=False))
    state = run.load_latest_valid().state["policy"]
    assert all(torch.isfinite(v).all() for v in state.values())
    assert state["lstm.weight_identity"].shape == (1, 2, 4 * cfg.model.hidden)
