"""Deferred weight gradients: one batched product per weight instead of one per time step.

Backpropagating through ``T`` recurrent steps, autograd forms each weight's gradient step by
step, ``dW += x_t^T dy_t``: ``T`` small products (``R = B`` rows each) and ``T`` additions of a
full ``[N, in, out]`` tensor. Inside :func:`deferred_weight_grads`, :func:`affine` records each
step's ``x_t`` and, during backward, its ``dy_t``; once every step's backward has run, the
weight's gradient is formed once, ``dW = X^T dY`` over all steps stacked (``R = T B`` rows).
The input gradients ``dx_t = dy_t W^T`` are unchanged. Results equal the step-by-step gradient
up to float summation order.

The scope is opened by whoever spans the steps of one backward pass: the learner around the
recomputed batch (eager). It is not used when training on the rollout's own graph (B >= 4):
there every step is its own forward call with B rows, and the custom autograd nodes cost more
than the batched weight gradient saved (measured 0.92-0.94x at B = 16 and 64, against 1.09x
and 1.29x for NeurComm and ImagComm at B = 1 with recomputation;
`benchmarks/bench.py ab --a-rev/--b-rev`, machine loaded). Outside a scope, under
``torch.no_grad`` and inside ``torch.compile`` (which traces its own backward), :func:`affine` is
a plain ``torch.baddbmm``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch

__all__ = ["affine", "deferred_weight_grads"]


class _Pieces:
    """The ``x_t`` and ``dy_t`` of every deferred product with one weight, ``[N, R_t, *]``."""

    def __init__(self) -> None:
        self.inputs: list[torch.Tensor] = []
        self.grads: list[torch.Tensor] = []


class _CollectWeightGrad(torch.autograd.Function):
    """Identity on the weight; its backward (run after every product's) forms ``X^T dY``."""

    @staticmethod
    def forward(ctx: Any, weight: torch.Tensor, pieces: _Pieces) -> torch.Tensor:
        ctx.pieces = pieces
        ctx.set_materialize_grads(False)
        return weight.view_as(weight)

    @staticmethod
    def backward(ctx: Any, grad: torch.Tensor | None) -> tuple[torch.Tensor | None, None]:
        pieces = ctx.pieces
        if not pieces.grads:
            return grad, None
        x = torch.cat(pieces.inputs, dim=1)  # [N, sum R_t, in]
        dy = torch.cat(pieces.grads, dim=1)  # [N, sum R_t, out]
        pieces.inputs.clear()
        pieces.grads.clear()
        dw = torch.bmm(x.transpose(1, 2), dy)  # [N, in, out]
        return (dw if grad is None else dw + grad), None


class _DeferredProduct(torch.autograd.Function):
    """``x @ W`` whose backward returns ``dx`` and hands ``(x, dy)`` to the weight's pieces."""

    @staticmethod
    def forward(ctx: Any, x: torch.Tensor, weight: torch.Tensor, pieces: _Pieces
                ) -> torch.Tensor:
        ctx.save_for_backward(x, weight)
        ctx.pieces = pieces
        return torch.bmm(x, weight)

    @staticmethod
    def backward(ctx: Any, dy: torch.Tensor) -> tuple[torch.Tensor | None, None, None]:
        x, weight = ctx.saved_tensors
        ctx.pieces.inputs.append(x)
        ctx.pieces.grads.append(dy)
        dx = torch.bmm(dy, weight.transpose(1, 2)) if ctx.needs_input_grad[0] else None
        return dx, None, None


class _Scope:
    """The weights used inside one :func:`deferred_weight_grads` block."""

    def __init__(self) -> None:
        # id -> (weight, tied view, pieces); holding the weight keeps its id from being reused
        self.tied: dict[int, tuple[torch.Tensor, torch.Tensor, _Pieces]] = {}

    def product(self, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
        entry = self.tied.get(id(weight))
        if entry is None:
            pieces = _Pieces()
            entry = (weight, _CollectWeightGrad.apply(weight, pieces), pieces)
            self.tied[id(weight)] = entry
        return _DeferredProduct.apply(x, entry[1], entry[2])


_active: _Scope | None = None


@contextmanager
def deferred_weight_grads(enabled: bool = True) -> Iterator[None]:
    """Defer the weight gradients of every :func:`affine` inside the block (see the module
    docstring); a nested block joins the outer one. ``enabled=False`` is a no-op."""
    global _active
    if not enabled or _active is not None:
        yield
        return
    _active = _Scope()
    try:
        yield
    finally:
        _active = None


def affine(bias: torch.Tensor, x: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """``bias + x @ weight`` per agent: ``x [N, R, in]``, ``weight [N, in, out]``, ``bias``
    broadcastable to ``[N, R, out]``; inside :func:`deferred_weight_grads` the weight's gradient
    is deferred.

    A weight ``[1, in, out]`` with ``N > 1`` is shared by every agent (``model.share_weights``):
    all ``N R`` rows then go through one product, ``[1, N R, in] @ [1, in, out]``.
    """
    # is_compiling first: a compiled graph then never reads (and guards on) the scope
    scope = None if (torch.compiler.is_compiling() or not torch.is_grad_enabled()
                     or not weight.requires_grad) else _active
    if weight.shape[0] == x.shape[0]:  # one weight per agent (or a single agent)
        return torch.baddbmm(bias, x, weight) if scope is None else scope.product(x, weight) + bias
    n, r, f = x.shape
    rows = x.reshape(1, n * r, f)  # [1, N R, in]
    y = torch.bmm(rows, weight) if scope is None else scope.product(rows, weight)
    return y.view(n, r, -1) + bias
