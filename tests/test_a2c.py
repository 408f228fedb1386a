"""A2C machinery: returns, reward sharing, losses, gradients, equivalences."""

import numpy as np
import pytest
import torch

from netmarl.algos import algorithm_names, build_policy
from netmarl.algos.optim import TF1RMSprop, make_optimizer
from netmarl.config import ConfigError
from netmarl.graph import AgentGraph
from netmarl.learners import NumericalError
from netmarl.learners.targets import (
    gae_advantages,
    normalize_advantages,
    nstep_returns,
    spatial_weights,
    training_rewards,
)
from netmarl.runconfig import resolve_config
from netmarl.train import Trainer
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


def _policy_and_batch(algo="neurcomm", T=6, B=2, seed=0, **over):
    cfg = resolve_config("cacc_catchup", algo, {"num_envs": B, "a2c.batch_size": T,
                                                 "log_test_episodes": False,
                                                 "reuse_rollout_graph": False, **over})
    tr = Trainer(cfg)
    tr.collect()
    return tr, tr.buffer.batch(tr._bootstrap, tr._start_state)


def test_recomputed_policy_equals_behaviour_policy():
    """Q1 fixed and no batch-boundary double step (Q2; docs/algorithms.md, items 6 and 7):
    recomputation reproduces the rollout."""
    tr, batch = _policy_and_batch()
    ev, _ = tr.learner.recompute(batch)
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
    before = learner.recompute(batch)[0].entropy.mean()
    for _ in range(3):
        ev, _ = learner.recompute(batch)
        loss = -ev.entropy.mean(dim=1).sum()
        learner.optimizer.zero_grad()
        loss.backward()
        learner.optimizer.step()
    assert learner.recompute(batch)[0].entropy.mean() > before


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

    terms, _ = proto.auxiliary_loss(out.aux, B_)
    terms["imag_loss"].backward(retain_graph=True)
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
    detached.protocol.auxiliary_loss(out.aux, B_)[0]["imag_loss"].backward()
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


@pytest.mark.parametrize("algo", algorithm_names())
def test_deferred_weight_grads_equal_plain_autograd(algo):
    """The learner's recomputed update (weight gradients deferred over the T steps) gives the
    gradients of plain step-by-step autograd."""
    tr, batch = _policy_and_batch(algo, T=8)
    returns, advantages = torch.randn_like(batch.values), torch.randn_like(batch.values)
    scoped, _ = tr.learner.losses(batch, returns, advantages)  # the deferral scope inside
    plain, _, _ = tr.learner._loss_tensors(batch, returns, advantages, None,
                                           tr.learner.entropy_coef)  # no scope
    assert _graph_has(sum(scoped.values()), "_DeferredProductBackward")
    assert not _graph_has(sum(plain.values()), "_DeferredProductBackward")
    _assert_same_gradients(_gradients(tr, scoped), _gradients(tr, plain))


# ------------------------------------------------------------------ PPO-style options
def test_gae_by_hand():
    r = torch.tensor([1.0, 2.0, 3.0]).view(3, 1, 1)  # [T=3, B=1, N=1]
    v = torch.tensor([0.5, 1.0, 1.5]).view(3, 1, 1)
    boot = torch.tensor([[4.0]])
    g, lam = 0.9, 0.5
    done = torch.tensor([[False], [True], [False]])  # the episode ends after step 1
    d2 = 3 + g * 4 - 1.5
    d1 = 2 - 1.0  # terminal: no bootstrap, no carry
    d0 = 1 + g * 1.0 - 0.5
    want = torch.tensor([d0 + g * lam * d1, d1, d2])
    adv, ret = gae_advantages(r, done, v, boot, g, lam)
    torch.testing.assert_close(adv.flatten(), want)
    torch.testing.assert_close(ret.flatten(), want + v.flatten())


def test_gae_with_lambda_one_equals_nstep_returns():
    gen = torch.Generator().manual_seed(3)
    r, v = torch.randn(7, 2, 3, generator=gen), torch.randn(7, 2, 3, generator=gen)
    boot = torch.randn(2, 3, generator=gen)
    done = torch.zeros(7, 2, dtype=torch.bool)
    done[2, 0] = done[5, 1] = True
    adv, ret = gae_advantages(r, done, v, boot, 0.95, 1.0)
    torch.testing.assert_close(ret, nstep_returns(r, done, boot, 0.95))
    torch.testing.assert_close(adv, nstep_returns(r, done, boot, 0.95) - v)


def test_advantage_normalisation_is_per_agent():
    adv = torch.randn(5, 3, 2) * torch.tensor([1.0, 100.0]) + torch.tensor([3.0, -7.0])
    out = normalize_advantages(adv)
    torch.testing.assert_close(out.mean(dim=(0, 1)), torch.zeros(2), atol=1e-5, rtol=0)
    torch.testing.assert_close(out.std(dim=(0, 1), unbiased=False), torch.ones(2))


def _two_learners(over_a, over_b, algo="neurcomm"):
    """Two trainers with the same weights and the same collected batch."""
    base = {"num_envs": 2, "a2c.batch_size": 6, "log_test_episodes": False,
            "reuse_rollout_graph": False}
    trs = [Trainer(resolve_config("cacc_catchup", algo, {**base, **o})) for o in (over_a, over_b)]
    for tr in trs:
        tr.collect()
    return trs


def test_clipped_surrogate_by_hand():
    """One agent, rho = pi / pi_old in and out of the clip range, positive and negative A."""
    tr, batch = _policy_and_batch("ia2c", T=2, B=1, learner="ppo", **{"update.clip_ratio": 0.2})
    learner = tr.learner
    ev, _ = learner.recompute(batch)
    N = ev.log_prob.shape[0]
    # old log-probs chosen so that rho is 1.5 at row 0 and 0.5 at row 1 for every agent
    old = (ev.log_prob.detach() - torch.log(torch.tensor([1.5, 0.5]))[None, :]).T  # [R, N]
    batch.log_probs = old.reshape(2, 1, N)
    adv = torch.tensor([2.0, -1.0])[:, None, None].expand(2, 1, N)
    terms, logs = learner.losses(batch, torch.zeros(2, 1, N), adv)
    # row 0: min(1.5 * 2, 1.2 * 2) = 2.4; row 1: min(0.5 * -1, 0.8 * -1) = -0.8
    want = -N * (2.4 - 0.8) / 2
    torch.testing.assert_close(terms["policy_loss"], torch.tensor(want), rtol=1e-5, atol=1e-5)
    assert logs["clip_fraction"] == pytest.approx(1.0)


def test_single_pass_ppo_has_the_gradient_of_a2c():
    """K = 1, one minibatch: clipping (surrogate and value) leaves A2C's gradient unchanged."""
    a2c, ppo = _two_learners({}, {"learner": "ppo", "update.clip_ratio": 0.2,
                                  "update.value_clip": 0.1, "update.epochs": 1,
                                  "update.gae_lambda": 1.0, "update.advantage_norm": False})
    batches = [tr.buffer.batch(tr._bootstrap, tr._start_state) for tr in (a2c, ppo)]
    returns = torch.randn_like(batches[0].values)
    adv = torch.randn_like(batches[0].values)
    grads = [_gradients(tr, tr.learner.losses(b, returns, adv)[0])
             for tr, b in zip((a2c, ppo), batches)]
    _assert_same_gradients(*grads)


def test_epochs_and_minibatches_take_that_many_optimiser_steps():
    tr = Trainer(resolve_config("cacc_catchup", "imagcomm", {
        "num_envs": 4, "a2c.batch_size": 5, "log_test_episodes": False, "learner": "ppo",
        "update.epochs": 3, "update.minibatches": 2, "update.clip_ratio": 0.2}))
    steps = []
    original = tr.learner._optimizer_step
    tr.learner._optimizer_step = lambda: (steps.append(1), original())
    tr.iteration()
    assert len(steps) == 6
    assert 0 <= tr._last_logs["clip_fraction"] <= 1


def test_minibatch_order_repeats_for_the_same_step():
    tr, _ = _policy_and_batch("ia2c", T=2, B=4, learner="ppo", **{"update.minibatches": 2})
    a = [x.tolist() for x in tr.learner.minibatch_copies(4, 120, 0)]
    assert a == [x.tolist() for x in tr.learner.minibatch_copies(4, 120, 0)]
    assert sorted(sum(a, [])) == [0, 1, 2, 3]


def test_batch_select_keeps_the_chosen_copies():
    tr, batch = _policy_and_batch("neurcomm", T=3, B=3)
    part = batch.select(torch.tensor([2, 0]))
    torch.testing.assert_close(part.obs, batch.obs[:, [2, 0]])
    torch.testing.assert_close(part.bootstrap, batch.bootstrap[[2, 0]])
    torch.testing.assert_close(part.start_state[0], batch.start_state[0][:, [2, 0]])
    torch.testing.assert_close(part.log_probs, batch.log_probs[:, [2, 0]])


def test_entropy_coefficient_decays_linearly():
    tr, _ = _policy_and_batch("ia2c")
    learner = tr.learner
    learner.config = learner.config.model_copy(update={"entropy_decay": "linear",
                                                       "entropy_coef": 0.04,
                                                       "entropy_final": 0.0})
    learner.total_steps = 1000
    learner.set_progress(250)
    assert float(learner.entropy_coef) == pytest.approx(0.03)
    learner.set_progress(5000)  # past the budget: stays at the final value
    assert float(learner.entropy_coef) == pytest.approx(0.0)


def test_multi_pass_updates_refuse_the_rollout_graph():
    with pytest.raises(ConfigError, match="reuse_rollout_graph"):
        resolve_config("cacc_catchup", "ia2c", {"num_envs": 4, "learner": "ppo",
                                                 "reuse_rollout_graph": True})
    with pytest.raises(ConfigError, match="must divide num_envs"):
        resolve_config("cacc_catchup", "ia2c", {"num_envs": 3, "learner": "ppo",
                                                 "update.minibatches": 2})
    cfg = resolve_config("cacc_catchup", "ia2c", {"num_envs": 8, "learner": "ppo"})
    assert not cfg.reuses_rollout_graph  # the default turns itself off


# ------------------------------------------------------------------ ImagComm's targets
def _imagcomm_batch(options, T=4, B=2, N=4):
    graph = AgentGraph.chain(N)
    policy = build_policy("imagcomm", spec_for(graph), graph, hidden=8, seed=0, options=options)
    gen = torch.Generator().manual_seed(5)
    obs = torch.randn(T, B, N, 3, generator=gen)
    fp = torch.full((T, B, N, 3), 1 / 3)
    first = torch.zeros(T, B, dtype=torch.bool)
    first[0] = True
    out = policy.unroll(obs, fp, first, policy.initial_state(B))

    class Batch_:  # what the imagination loss reads
        pass

    batch = Batch_()
    batch.obs, batch.first = obs, first
    batch.next_obs = torch.cat([obs[1:], torch.randn(1, B, N, 3, generator=gen)])
    batch.done = torch.zeros(T, B, dtype=torch.bool)
    return policy, out, batch


def test_abstract_target_is_the_next_abstract_state_without_gradient():
    policy, out, batch = _imagcomm_batch({"target": "abstract"})
    proto = policy.protocol
    targets = proto.imagination_targets(batch, out.aux)  # [N, T-1, B, H]
    assert targets.shape == (4, 3, 2, 8) and not targets.requires_grad
    # by hand for step u = 2: z^0 = tanh(f([e_s(s_V at u), h_{u-1}])), h_{u-1} = hidden of u-1
    u = 2
    s_v = proto.ctx.neighborhood_states(batch.obs[u].transpose(0, 1))  # [N, B, (1+D) S]
    e_s = torch.relu(proto.state_encoder(s_v))
    h_prev = out.hidden.view(4, 4, 2, 8)[:, u - 1]
    want = torch.tanh(proto.abstract(torch.cat([e_s, h_prev], dim=-1)))
    torch.testing.assert_close(targets[:, u - 1], want.detach())
    terms, logs = proto.auxiliary_loss(out.aux, batch)
    terms["imag_loss"].backward()
    assert proto.world_2.weight.grad.abs().sum() > 0  # the predictions are trained


def test_slow_target_weights_follow_the_online_ones():
    policy, _, _ = _imagcomm_batch({"target": "abstract", "target_ema": 0.75})
    proto = policy.protocol
    before = proto._slow_abstract_weight.clone()
    with torch.no_grad():
        proto.abstract.weight.add_(1.0)
    proto.after_update(policy)
    torch.testing.assert_close(proto._slow_abstract_weight,
                               0.75 * before + 0.25 * proto.abstract.weight)
    assert "protocol._slow_abstract_weight" in policy.state_dict()  # saved in checkpoints


def test_normalised_target_has_unit_variance_per_feature():
    policy, out, batch = _imagcomm_batch({"normalize_target": True}, T=6, B=3)
    targets = policy.protocol.imagination_targets(batch, out.aux)  # [N, T, B, F]
    flat = targets.reshape(4, 18, -1)
    torch.testing.assert_close(flat.mean(dim=1), torch.zeros(4, 8), atol=1e-5, rtol=0)
    torch.testing.assert_close(flat.std(dim=1), torch.ones(4, 8), atol=1e-3, rtol=0)


def test_target_ema_needs_the_abstract_target():
    graph = AgentGraph.chain(3)
    with pytest.raises(ConfigError, match="target_ema applies to target='abstract'"):
        build_policy("imagcomm", spec_for(graph), graph, options={"target_ema": 0.9})


def test_tf1_rmsprop_by_hand():
    """TF1: v starts at 1, p -= lr g / sqrt(v + eps); torch: v starts at 0, eps outside."""
    lr, alpha, eps = 0.1, 0.9, 1e-5
    grads = [torch.tensor([0.5, -0.01]), torch.tensor([0.2, -0.03])]
    expected = {}
    for style, v0, step in (("tf1", 1.0, lambda g, v: lr * g / np.sqrt(v + eps)),
                            ("torch", 0.0, lambda g, v: lr * g / (np.sqrt(v) + eps))):
        p, v = np.array([1.0, -2.0]), np.full(2, v0)
        for g in grads:
            v = alpha * v + (1 - alpha) * g.numpy().astype(np.float64) ** 2
            p = p - step(g.numpy().astype(np.float64), v)
        expected[style] = p
    for style in ("tf1", "torch"):
        param = torch.nn.Parameter(torch.tensor([1.0, -2.0]))
        opt = make_optimizer([param], style, lr=lr, alpha=alpha, eps=eps)
        for g in grads:
            param.grad = g.clone()
            opt.step()
        np.testing.assert_allclose(param.detach().numpy(), expected[style], rtol=1e-6)
    # a small gradient moves torch's parameter by about lr / sqrt(1 - alpha) at once, TF1's barely
    assert abs(expected["torch"][1] + 2.0) > 0.3 and abs(expected["tf1"][1] + 2.0) < 0.01


def test_tf1_rmsprop_accepts_a_tensor_learning_rate():
    """The compiled step holds lr as a 0-d tensor; the update is the float one's."""
    a, b = (torch.nn.Parameter(torch.tensor([1.0, -2.0])) for _ in range(2))
    opt_a = TF1RMSprop([a], lr=0.1)
    opt_b = TF1RMSprop([b], lr=torch.tensor(0.1))
    for p, opt in ((a, opt_a), (b, opt_b)):
        p.grad = torch.tensor([0.5, 1.0])
        opt.step()
    torch.testing.assert_close(a, b)


def test_unknown_rmsprop_style_is_a_config_error():
    with pytest.raises(ConfigError, match="rms_style"):
        resolve_config("cacc_catchup", "ia2c", {"a2c.rms_style": "tf2"})


@pytest.mark.parametrize("algo", algorithm_names())
def test_init_gain_scales_every_initial_weight_and_no_bias(algo):
    """init_gain = sqrt(2) (the TF master's orthogonal scale) multiplies each weight of the
    gain-1 draw of every protocol's layers; biases and padded blocks stay zero, ImagComm's slow
    copies follow."""
    graph = directed_graph()
    spec = spec_for(graph, obs_sizes=[3, 2, 3, 1, 2])  # heterogeneous: padded weight blocks
    options = {"target": "abstract", "target_ema": 0.9} if algo == "imagcomm" else None
    plain = build_policy(algo, spec, graph, hidden=8, options=options, seed=4)
    scaled = build_policy(algo, spec, graph, hidden=8, options=options, seed=4,
                          init_gain=2 ** 0.5)
    before = dict(plain.named_parameters())
    for name, p in scaled.named_parameters():
        factor = 1.0 if name.endswith("bias") else 2 ** 0.5
        torch.testing.assert_close(p, before[name] * factor, msg=name)
    assert any((p == 0).any() for name, p in scaled.named_parameters()
               if not name.endswith("bias"))  # padded blocks exist and stay zero
    if algo == "imagcomm":
        torch.testing.assert_close(scaled.protocol._slow_abstract_weight,
                                   scaled.protocol.abstract.weight)


def test_init_gain_must_be_positive():
    with pytest.raises(ConfigError, match="init_gain"):
        resolve_config("cacc_catchup", "ia2c", {"model.init_gain": 0})
    graph = directed_graph()
    with pytest.raises(ValueError, match="init_gain"):
        build_policy("ia2c", spec_for(graph), graph, init_gain=float("nan"))
