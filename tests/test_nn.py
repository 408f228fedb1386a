"""Stacked per-agent layers equal a per-agent loop of torch modules with the same weights."""

import torch
from torch import nn

from netmarl.nn import StackedLinear, StackedLSTMCell, masked_log_softmax


def test_stacked_linear_equals_loop_of_linear_with_padding():
    torch.manual_seed(0)
    in_sizes, out_sizes = [3, 5, 2], [4, 2, 3]
    n, fin, fout = 3, max(in_sizes), max(out_sizes)
    in_mask = torch.arange(fin)[None] < torch.tensor(in_sizes)[:, None]
    out_mask = torch.arange(fout)[None] < torch.tensor(out_sizes)[:, None]
    layer = StackedLinear(n, fin, fout, in_mask, out_mask, torch.Generator().manual_seed(1))
    with torch.no_grad():
        layer.bias.normal_()
        layer.bias.mul_(out_mask[:, None, :])
    x = torch.randn(n, 7, fin) * in_mask[:, None, :]
    y = layer(x)
    for i in range(n):
        ref = nn.Linear(in_sizes[i], out_sizes[i])
        with torch.no_grad():
            ref.weight.copy_(layer.weight[i, : in_sizes[i], : out_sizes[i]].T)
            ref.bias.copy_(layer.bias[i, 0, : out_sizes[i]])
        torch.testing.assert_close(y[i, :, : out_sizes[i]], ref(x[i, :, : in_sizes[i]]))
        # the real block is orthogonal (gain 1), the padding exactly zero
        w = layer.weight[i, : in_sizes[i], : out_sizes[i]]
        gram = w.T @ w if in_sizes[i] >= out_sizes[i] else w @ w.T
        torch.testing.assert_close(gram, torch.eye(gram.shape[0]), atol=1e-5, rtol=0)
        assert layer.weight[i, in_sizes[i]:].abs().sum() == 0


def test_padded_weights_stay_zero_whatever_the_padding_holds():
    in_mask = torch.tensor([[True, True, False], [True, True, True]])
    layer = StackedLinear(2, 3, 2, in_mask)
    x = torch.randn(2, 4, 3)  # garbage in the padded slot of agent 0
    layer(x).sum().backward()
    assert layer.weight.grad[0, 2].abs().sum() == 0
    torch.testing.assert_close(layer(x)[0], layer(x * in_mask[:, None, :].float())[0])


def test_stacked_lstm_equals_loop_of_lstm_cells():
    torch.manual_seed(0)
    n, fin, hid, rows = 4, 6, 5, 3
    cell = StackedLSTMCell(n, fin, hid, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        cell.bias.normal_()
    x, h, c = torch.randn(n, rows, fin), torch.randn(n, rows, hid), torch.randn(n, rows, hid)
    x.requires_grad_(True)
    h2, c2 = cell(x, (h, c))
    (h2.sum() + 2 * c2.sum()).backward()
    for i in range(n):
        ref = nn.LSTMCell(fin, hid)
        with torch.no_grad():
            ref.weight_ih.copy_(cell.weight_ih[i].T)
            ref.weight_hh.copy_(cell.weight_hh[i].T)
            ref.bias_ih.copy_(cell.bias[i, 0])
            ref.bias_hh.zero_()
        xi = x[i].detach().clone().requires_grad_(True)
        rh, rc = ref(xi, (h[i], c[i]))
        torch.testing.assert_close(h2[i], rh)
        torch.testing.assert_close(c2[i], rc)
        (rh.sum() + 2 * rc.sum()).backward()
        torch.testing.assert_close(x.grad[i], xi.grad)


def test_masked_log_softmax_gives_zero_probability_to_invalid_actions():
    mask = torch.tensor([[True, True, False]])
    logp = masked_log_softmax(torch.tensor([[1.0, 2.0, 50.0]]), mask)
    assert logp.exp()[0, 2] == 0
    torch.testing.assert_close(logp.exp().sum(), torch.tensor(1.0))


def _recurrent_grads(defer: bool, steps: int = 7, rows: int = 3):
    """Gradients of a loss through ``steps`` recurrent uses of the same layers."""
    from netmarl.nn import deferred_weight_grads

    torch.manual_seed(0)
    n, h = 4, 5
    enc = StackedLinear(n, h, h, generator=torch.Generator().manual_seed(1))
    cell = StackedLSTMCell(n, h, h, generator=torch.Generator().manual_seed(2), input_split=2)
    x0 = torch.randn(n, rows, h, requires_grad=True)
    state = (torch.zeros(n, rows, h), torch.zeros(n, rows, h))
    with deferred_weight_grads(defer):
        x, loss = x0, 0.0
        for t in range(steps):
            state = cell(torch.relu(enc(x)), state)
            x = state[0]
            loss = loss + (x * (t + 1)).sum()
        static = enc(x0)  # the same weight once more, outside the recurrence (other R)
    loss = loss + static.pow(2).sum()
    params = [x0, *enc.parameters(), *cell.parameters()]
    return torch.autograd.grad(loss, params)


def test_deferred_weight_grads_equal_step_by_step_grads():
    plain, deferred = _recurrent_grads(False), _recurrent_grads(True)
    for a, b in zip(plain, deferred):
        torch.testing.assert_close(b, a, atol=1e-5, rtol=1e-5)
    assert any(g.abs().sum() > 0 for g in deferred)


def test_deferred_weight_grads_leave_no_grad_and_nested_scopes_plain():
    from netmarl.nn import affine, deferred_weight_grads

    w = torch.randn(2, 3, 4, requires_grad=True)
    x, b = torch.randn(2, 1, 3), torch.zeros(2, 1, 4)
    with deferred_weight_grads():
        with torch.no_grad():
            assert affine(b, x, w).grad_fn is None
        with deferred_weight_grads():  # joins the outer scope
            y = affine(b, x, w)
        assert "Add" in type(y.grad_fn).__name__  # deferred product + bias, not BaddbmmBackward
    (g,) = torch.autograd.grad(y.sum(), [w])
    torch.testing.assert_close(g, x.transpose(1, 2).expand(2, 3, 4))  # d sum(x W) / dW
