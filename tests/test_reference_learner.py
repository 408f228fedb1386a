"""The reference learner's options: two LSTM biases, the second-step rollout value (quirk Q1)
and the double step at batch boundaries (quirk Q2), each against a known answer or a plain
re-implementation (docs/algorithms.md, "Reference quirks")."""

import math

import pytest
import torch
from torch import nn

from netmarl.algos import build_policy
from netmarl.algos.optim import clip_grad_norm
from netmarl.config import ConfigError
from netmarl.nn import StackedLSTMCell
from netmarl.runconfig import resolve_config
from netmarl.runs import RunDir
from netmarl.train import Trainer, train
from tests.helpers import directed_graph, spec_for


def _cells(biases: int, seed: int = 0) -> tuple[StackedLSTMCell, nn.LSTMCell]:
    """One agent's stacked cell and an ``nn.LSTMCell`` with the same weights and (random)
    biases; with ``biases=1`` the torch cell's two biases sum to the stacked one."""
    gen = torch.Generator().manual_seed(seed)
    stacked = StackedLSTMCell(1, 3, 4, generator=gen, biases=biases)
    plain = nn.LSTMCell(3, 4)
    with torch.no_grad():
        stacked.bias.copy_(torch.randn(1, 1, 16, generator=gen))
        if stacked.bias_hh is not None:
            stacked.bias_hh.copy_(torch.randn(1, 1, 16, generator=gen))
        plain.weight_ih.copy_(stacked.weight_ih[0].T)
        plain.weight_hh.copy_(stacked.weight_hh[0].T)
        plain.bias_ih.copy_(stacked.bias[0, 0])
        plain.bias_hh.copy_(stacked.bias_hh[0, 0] if stacked.bias_hh is not None else 0.0)
    return stacked, plain


def _loss(cell_out: tuple[torch.Tensor, torch.Tensor], weights: torch.Tensor) -> torch.Tensor:
    h, c = cell_out
    return (h.reshape(-1, 4) * weights).sum() + (c.reshape(-1, 4) ** 2).sum()


def test_two_bias_lstm_trains_as_torch_lstm_cell_with_rmsprop_and_the_clip():
    """Stacked cell with two biases = ``nn.LSTMCell``: the same forward pass, the same clipped
    gradient norm (the clip active) and the same parameters after three RMSprop steps."""
    stacked, plain = _cells(biases=2)
    gen = torch.Generator().manual_seed(1)
    x = torch.randn(5, 3, generator=gen)
    h0, c0 = torch.randn(5, 4, generator=gen), torch.randn(5, 4, generator=gen)
    weights = torch.randn(5, 4, generator=gen)
    opt_s = torch.optim.RMSprop(stacked.parameters(), lr=1e-2, alpha=0.99, eps=1e-5)
    opt_p = torch.optim.RMSprop(plain.parameters(), lr=1e-2, alpha=0.99, eps=1e-5)
    for _ in range(3):
        out_s = stacked(x[None], (h0[None], c0[None]))
        out_p = plain(x, (h0, c0))
        torch.testing.assert_close(out_s[0][0], out_p[0])
        for opt, loss in ((opt_s, _loss(out_s, weights)), (opt_p, _loss(out_p, weights))):
            opt.zero_grad()
            loss.backward()
        norm_s = nn.utils.clip_grad_norm_(stacked.parameters(), 0.5)
        norm_p = nn.utils.clip_grad_norm_(plain.parameters(), 0.5)
        assert float(norm_p) > 0.5  # the clip acts
        torch.testing.assert_close(norm_s, norm_p)
        opt_s.step()
        opt_p.step()
    torch.testing.assert_close(stacked.weight_ih[0].T, plain.weight_ih)
    torch.testing.assert_close(stacked.weight_hh[0].T, plain.weight_hh)
    torch.testing.assert_close(stacked.bias[0, 0], plain.bias_ih)
    torch.testing.assert_close(stacked.bias_hh[0, 0], plain.bias_hh)


def test_two_biases_move_the_gate_bias_twice_as_far_and_count_twice_in_the_norm():
    """Hand-computed first RMSprop step (accumulator from 0): ``lr g / (sqrt(0.01 g^2) + eps)``
    per bias vector, so the gates' bias moves by twice that with two vectors; the gradient
    norm gains the bias gradient a second time."""
    lr, eps = 1e-3, 1e-5
    cells = {k: _cells(biases=k)[0] for k in (1, 2)}
    with torch.no_grad():  # the same starting gate bias in both
        cells[1].bias.copy_(cells[2].gate_bias)
    gen = torch.Generator().manual_seed(2)
    x = torch.randn(1, 6, 3, generator=gen)
    state = (torch.randn(1, 6, 4, generator=gen), torch.randn(1, 6, 4, generator=gen))
    weights = torch.randn(6, 4, generator=gen)
    moved, norms, grad = {}, {}, None
    for k, cell in cells.items():
        before = cell.gate_bias.detach().clone()
        _loss(cell(x, state), weights).backward()
        grad = cell.bias.grad.clone()
        norms[k] = math.sqrt(sum(float((p.grad ** 2).sum()) for p in cell.parameters()))
        torch.optim.RMSprop(cell.parameters(), lr=lr, alpha=0.99, eps=eps).step()
        moved[k] = cell.gate_bias.detach() - before
    step = -lr * grad / (torch.sqrt(0.01 * grad ** 2) + eps)
    torch.testing.assert_close(moved[1], step)
    torch.testing.assert_close(moved[2], 2 * step)
    assert norms[2] ** 2 == pytest.approx(norms[1] ** 2 + float((grad ** 2).sum()), rel=1e-5)


def test_one_or_two_biases_only():
    with pytest.raises(ValueError, match="1 or 2 bias vectors"):
        StackedLSTMCell(2, 3, 4, biases=3)
    with pytest.raises(ConfigError, match="lstm_biases"):
        resolve_config("cacc_catchup", "ia2c", {"model.lstm_biases": 3})


def _state(policy, gen, B=2):
    n, h = policy.ctx.n_agents, policy.ctx.hidden
    return torch.randn(n, B, h, generator=gen), torch.randn(n, B, h, generator=gen)


@pytest.mark.parametrize("algo", ["neurcomm", "dial", "commnet", "ia2c"])
def test_second_step_rollout_value_is_a_second_lstm_step_with_unmasked_messages(algo):
    """Quirk Q1: the stored value comes from the state after the policy's step, stepped again
    on the same inputs; the messages of that step are not zeroed at an episode start (the
    reference's value call reads the advanced neighbour states). The losses keep the value of
    the policy's own step."""
    graph = directed_graph()
    plain = build_policy(algo, spec_for(graph), graph, hidden=8, seed=0)
    quirk = build_policy(algo, spec_for(graph), graph, hidden=8, seed=0,
                         rollout_value="second_step")
    gen = torch.Generator().manual_seed(3)
    obs, fp = torch.randn(2, 5, 3, generator=gen), torch.rand(2, 5, 3, generator=gen)
    first = torch.tensor([True, False])  # copy 0 starts an episode
    state = _state(plain, gen)
    step = quirk.act(obs, fp, first, state, greedy=True)
    once = plain.act(obs, fp, first, state, greedy=True)
    assert torch.equal(step.actions, once.actions)
    with torch.no_grad():
        out = plain.unroll(obs[None], fp[None], first[None], state)
        again = plain.unroll(obs[None], fp[None], first[None], out.state, mask_messages=False)
        want = plain.values(again.hidden, step.actions).T  # [B, N]
    torch.testing.assert_close(step.value, want)
    assert not torch.allclose(step.value, once.value)
    torch.testing.assert_close(step.state[0], once.state[0])  # acting state: one step only
    _, tracked = quirk.act_tracked(obs, fp, first, state, torch.Generator().manual_seed(5))
    _, own = plain.act_tracked(obs, fp, first, state, torch.Generator().manual_seed(5))
    torch.testing.assert_close(tracked.value, own.value)


def test_unmasked_messages_differ_only_at_an_episode_start():
    graph = directed_graph()
    policy = build_policy("neurcomm", spec_for(graph), graph, hidden=8, seed=0)
    gen = torch.Generator().manual_seed(4)
    obs, fp = torch.randn(1, 2, 5, 3, generator=gen), torch.rand(1, 2, 5, 3, generator=gen)
    state = _state(policy, gen)
    with torch.no_grad():
        for first, same in ((torch.tensor([[False, False]]), True),
                            (torch.tensor([[True, True]]), False)):
            masked = policy.unroll(obs, fp, first, state).hidden
            sent = policy.unroll(obs, fp, first, state, mask_messages=False).hidden
            assert torch.equal(masked, sent) == same


def _trainer(boundary: str, **extra) -> Trainer:
    over = {"a2c.batch_size": 6, "a2c.batch_boundary": boundary, "log_test_episodes": False,
            **extra}
    return Trainer(resolve_config("cacc_catchup", "neurcomm", over))


def test_double_step_advances_the_acting_state_and_recomputes_from_the_last_update():
    """Quirk Q2: after a batch the bootstrap call moves the acting state one more step on the
    same observation; the next update starts from the previous recomputation's final state,
    which is not the acting state."""
    single, double = _trainer("single_step"), _trainer("double_step")
    single.collect()
    double.collect()
    assert torch.equal(single.buffer.obs, double.buffer.obs)
    advanced = single.policy.act(single.obs, single.fp, single.first, single.state,
                                 greedy=True).state
    torch.testing.assert_close(double.state[0], advanced[0])
    torch.testing.assert_close(double.state[1], advanced[1])
    for tr in (single, double):
        batch = tr.buffer.batch(tr._bootstrap, tr._start_state)
        tr.learner.update(batch, tr.env_steps)
    # single step: the recomputation ends where the (unadvanced) acting state is
    torch.testing.assert_close(single.learner.recomputed_state[0], single.state[0])
    double.train_start = double.learner.recomputed_state  # as Trainer.iteration does
    double.collect()
    assert double._start_state is double.train_start
    assert not torch.allclose(double.train_start[0], advanced[0])


def test_double_step_resumes_exactly(tmp_path):
    """The recomputation's start state is part of the checkpoint (CACC checkpoints within an
    episode, where it matters)."""
    cfg = resolve_config("cacc_catchup", "neurcomm", {
        "total_steps": 900, "checkpoint_every": 5, "a2c.batch_boundary": "double_step",
        "model.lstm_biases": 2, "a2c.rollout_value": "second_step"})
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False, stop_after_updates=7)
    train(cfg, tmp_path / "b", progress=False)
    a = RunDir(tmp_path / "a").load_latest_valid().state
    b = RunDir(tmp_path / "b").load_latest_valid().state
    assert "lstm.bias_hh" in a["policy"] and "train_h" in a["rollout"]
    for k in a["policy"]:
        assert torch.equal(a["policy"][k], b["policy"][k]), k


@pytest.mark.parametrize("extra, message", [
    ({"reuse_rollout_graph": True}, "cannot reuse the rollout graph"),
    ({"learner": "ppo"}, "one optimiser step per batch"),
])
def test_double_step_refuses_what_it_cannot_reproduce(extra, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config("cacc_catchup", "neurcomm", {"a2c.batch_boundary": "double_step",
                                                     **extra})


def test_double_step_recomputes_even_with_many_copies():
    cfg = resolve_config("cacc_catchup", "neurcomm", {"num_envs": 8,
                                                       "a2c.batch_boundary": "double_step"})
    assert not cfg.reuses_rollout_graph


def test_the_clip_norm_is_exact_on_large_stacked_gradients():
    """The joint norm of a Monaco-sized stacked gradient (28 agents' LSTM input weights, 917,504
    entries) to float64 accuracy, where float32 loses up to 2e-5 of it; the clipped gradient's
    norm is then max_norm, as torch's clip would make it."""
    g = torch.Generator().manual_seed(0)
    params = [nn.Parameter(torch.zeros(28, 128, 256)), nn.Parameter(torch.zeros(28, 256))]
    for p in params:
        p.grad = torch.rand(p.shape, generator=g) * 0.1  # all positive: float32 sums drift

    def norm64():
        return math.sqrt(sum(float((p.grad.double() ** 2).sum()) for p in params))

    want = norm64()
    assert want > 40.0  # the clip acts
    got = clip_grad_norm(params, 40.0)
    assert got.dtype == torch.float64 and abs(float(got) - want) <= 1e-12 * want
    assert norm64() == pytest.approx(40.0 * want / (want + 1e-6), rel=1e-6)
    for p in params:
        p.grad = torch.full(p.shape, 1e-4)
    small = norm64()
    assert float(clip_grad_norm(params, 40.0)) == pytest.approx(small, rel=1e-12)
    assert norm64() == pytest.approx(small, rel=1e-12)  # below max_norm: unchanged
