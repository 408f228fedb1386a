"""A2C machinery: returns, reward sharing, losses, gradients, equivalences."""

import numpy as np
import pytest
import torch

from netmarl.algos import algorithm_names, build_policy
from netmarl.algos.a2c import NumericalError, nstep_returns, spatial_weights, training_rewards
from netmarl.graph import AgentGraph
from netmarl.train import Trainer, resolve_config
from tests.helpers import directed_graph, spec_for


def test_nstep_returns_by_hand():
    r = torch.tensor([[[1.0]], [[2.0]], [[3.0]]])  # [T=3, B=1, N=1]
    done = torch.tensor([[False], [False], [False]])
    boot = torch.tensor([[10.0]])
    g = 0.5
    want = [1 + g * 2 + g * g * 3 + g ** 3 * 10, 2 + g * 3 + g * g * 10, 3 + g * 10]
    torch.testing.assert_close(nstep_returns(r, done, boot, g).flatten(), torch.tensor(want))
    done = torch.tensor([[False], [True], [False]])  # an episode ends after step 1
    want = [1 + g * 2, 2.0, 3 + g * 10]
    torch.testing.assert_close(nstep_returns(r, done, boot, g).flatten(), torch.tensor(want))


def test_spatial_weights_follow_the_distance_matrix():
    g = directed_graph()
    w = spatial_weights(g.distances, 0.5).numpy()
    d = g.distances
    for i in range(5):
        for j in range(5):
            assert w[i, j] == (0.0 if d[i, j] < 0 else 0.5 ** d[i, j])
    np.testing.assert_array_equal(spatial_weights(d, -1).numpy(), np.ones((5, 5)))
    np.testing.assert_array_equal(spatial_weights(d, 0.0).numpy(), np.eye(5))  # local reward
    rewards = torch.arange(5.0).expand(2, 1, 5)  # [T, B, N]
    shared = training_rewards(rewards, spatial_weights(d, -1), reward_norm=10.0)
    torch.testing.assert_close(shared, torch.full((2, 1, 5), 1.0))


def _policy_and_batch(algo="neurcomm", T=6, B=2, seed=0):
    cfg = resolve_config("cacc_catchup", algo, {"num_envs": B, "a2c.batch_size": T,
                                                 "log_test_episodes": False,
                                                 "reuse_rollout_graph": False})
    tr = Trainer(cfg)
    tr.collect()
    return tr, tr.buffer.batch(tr._bootstrap, tr._start_state)


def test_recomputed_policy_equals_behaviour_policy():
    """Q1 fixed and no batch-boundary double step: recomputation reproduces the rollout."""
    tr, batch = _policy_and_batch()
    ev = tr.learner.recompute(batch)
    T, B, N = batch.actions.shape
    torch.testing.assert_close(ev.value.T.reshape(T, B, N), batch.values, atol=1e-5, rtol=1e-5)


def _gradients(tr, terms) -> dict[str, torch.Tensor]:
    """The policy's parameter gradients of the summed loss ``terms``."""
    tr.policy.zero_grad()
    sum(terms.values()).backward()
    return {k: p.grad.clone() for k, p in tr.policy.named_parameters() if p.grad is not None}


def _assert_same_gradients(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> None:
    assert a.keys() == b.keys()
    for k in a:
        torch.testing.assert_close(a[k], b[k], atol=1e-5, rtol=1e-4, msg=k)


@pytest.mark.parametrize("algo", ["neurcomm", "imagcomm", "dial", "ia2c_fp"])
def test_rollout_graph_gives_the_same_gradients_as_recomputation(algo):
    cfg = resolve_config("cacc_catchup", algo, {"num_envs": 2, "a2c.batch_size": 8,
                                                 "log_test_episodes": False,
                                                 "reuse_rollout_graph": True})
    tr = Trainer(cfg)
    tr.collect()
    batch = tr.buffer.batch(tr._bootstrap, tr._start_state)
    returns = torch.randn_like(batch.values)
    advantages = torch.randn_like(batch.values)
    grads = [_gradients(tr, tr.learner.losses(batch, returns, advantages, tracked)[0])
             for tracked in (tr._tracked, None)]
    _assert_same_gradients(*grads)


def test_entropy_term_raises_entropy():
    tr, batch = _policy_and_batch("ia2c")
    learner = tr.learner
    before = learner.recompute(batch).entropy.mean()
    for _ in range(3):
        ev = learner.recompute(batch)
        loss = -ev.entropy.mean(dim=1).sum()
        learner.optimizer.zero_grad()
        loss.backward()
        learner.optimizer.step()
    assert learner.recompute(batch).entropy.mean() > before


def test_imagination_gradients_reach_the_right_modules():
    graph = AgentGraph.chain(4)
    policy = build_policy("imagcomm", spec_for(graph), graph, hidden=8, seed=0)
    proto = policy.protocol
    T, B, N = 3, 2, 4
    obs = torch.randn(T, B, N, 3)
    fp = torch.full((T, B, N, 3), 1 / 3)
    first = torch.zeros(T, B, dtype=torch.bool)
    first[0] = True
    out = policy.unroll(obs, fp, first, policy.initial_state(B))

    class B_:  # minimal batch for the loss
        next_obs = torch.randn(T, B, N, 3)
        done = torch.zeros(T, B, dtype=torch.bool)

    loss, _ = proto.auxiliary_loss(out.aux, B_)
    loss.backward(retain_graph=True)
    i = 2
    for layer in (proto.world_1, proto.world_2, proto.abstract, proto.state_encoder,
                  proto.target_encoder):
        assert layer.weight.grad[i].abs().sum() > 0, layer
    # agent i's RL loss (its policy at step 0) reaches neighbour j's world model via b_j
    policy.zero_grad()
    logp = policy.log_probs(out.hidden.view(N, T, B, -1)[:, 0])  # step 0: [N, B, A]
    logp[i].sum().backward()
    touched = proto.world_2.weight.grad.abs().sum(dim=(1, 2)) > 0
    assert touched.tolist() == [False, True, False, True]  # exactly N_2 = {1, 3}
    # a detached target gets no gradient from the imagination loss
    detached = build_policy("imagcomm", spec_for(graph), graph, hidden=8, seed=0,
                            options={"detach_target": True})
    out = detached.unroll(obs, fp, first, detached.initial_state(B))
    detached.protocol.auxiliary_loss(out.aux, B_)[0].backward()
    assert detached.protocol.target_encoder.weight.grad is None


def test_padding_changes_no_result():
    """Heterogeneous agents: garbage in padded state entries leaves every output unchanged."""
    graph = AgentGraph.chain(3)
    spec = spec_for(graph, obs_sizes=[2, 4, 3], action_sizes=[2, 3, 4])
    for algo in algorithm_names():
        policy = build_policy(algo, spec, graph, hidden=8, seed=1)
        obs = torch.randn(5, 1, 3, 4) * torch.as_tensor(spec.obs_mask, dtype=torch.float32)
        noisy = obs + torch.randn(5, 1, 3, 4) * ~torch.as_tensor(spec.obs_mask)
        fp = torch.as_tensor(spec.action_mask, dtype=torch.float32).expand(5, 1, 3, 4) / 4
        first = torch.zeros(5, 1, dtype=torch.bool)
        a = policy.unroll(obs, fp, first, policy.initial_state(1)).hidden
        b = policy.unroll(noisy, fp, first, policy.initial_state(1)).hidden
        torch.testing.assert_close(a, b, msg=algo)
        probs = policy.log_probs(a).exp()
        assert (probs[~torch.as_tensor(spec.action_mask)[:, None, :].expand_as(probs)] == 0).all()


def test_nan_loss_is_a_clear_error():
    tr, batch = _policy_and_batch()
    batch.rewards[0, 0, 0] = float("nan")
    with pytest.raises(NumericalError, match="at env step 7"):
        tr.learner.update(batch, 7)


def test_consensus_update_averages_lstm_weights_over_neighbourhoods():
    graph = AgentGraph.chain(3)
    policy = build_policy("ia2c_cu", spec_for(graph), graph, hidden=4, seed=0)
    before = policy.lstm.weight_hh.detach().clone()
    policy.protocol.after_update(policy)
    after = policy.lstm.weight_hh
    torch.testing.assert_close(after[0], (before[0] + before[1]) / 2)
    torch.testing.assert_close(after[1], before.mean(dim=0))


def test_masked_actions_give_finite_gradients():
    """Heterogeneous action sets (Monaco): the entropy of masked actions must not turn the
    gradient into NaN (0 * log 0)."""
    graph = AgentGraph.chain(3)
    spec = spec_for(graph, action_sizes=[2, 3, 4])
    policy = build_policy("neurcomm", spec, graph, hidden=8, seed=0)
    obs = torch.randn(4, 2, 3, 3)
    fp = torch.as_tensor(spec.action_mask, dtype=torch.float32).expand(4, 2, 3, 4) / 4
    first = torch.zeros(4, 2, dtype=torch.bool)
    hidden = policy.unroll(obs, fp, first, policy.initial_state(2)).hidden
    actions = torch.zeros(8, 3, dtype=torch.int64)
    logp, entropy, value = policy.evaluate_actions(hidden, actions)
    (logp.sum() + entropy.sum() + value.sum()).backward()
    for name, p in policy.named_parameters():
        assert torch.isfinite(p.grad).all(), name


def _graph_has(tensor: torch.Tensor, node_name: str) -> bool:
    """Whether the autograd graph behind ``tensor`` holds a node of that class name."""
    seen, todo = set(), [tensor.grad_fn]
    while todo:
        fn = todo.pop()
        if fn is None or fn in seen:
            continue
        seen.add(fn)
        if type(fn).__name__ == node_name:
            return True
        todo.extend(next_fn for next_fn, _ in fn.next_functions)
    return False


@pytest.mark.parametrize("algo", ["ia2c", "ia2c_cu", "neurcomm", "commnet", "dial", "imagcomm",
                                  "neurcomm_2hop"])
def test_deferred_weight_grads_equal_plain_autograd(algo):
    """The learner's recomputed update (weight gradients deferred over the T steps) gives the
    gradients of plain step-by-step autograd."""
    tr, batch = _policy_and_batch(algo, T=8)
    returns, advantages = torch.randn_like(batch.values), torch.randn_like(batch.values)
    scoped, _ = tr.learner.losses(batch, returns, advantages)  # the deferral scope inside
    plain, _ = tr.learner._loss_tensors(batch, returns, advantages, None,
                                        tr.learner.entropy_coef)  # no scope
    assert _graph_has(sum(scoped.values()), "_DeferredProductBackward")
    assert not _graph_has(sum(plain.values()), "_DeferredProductBackward")
    _assert_same_gradients(_gradients(tr, scoped), _gradients(tr, plain))
