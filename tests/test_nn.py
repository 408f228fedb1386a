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
