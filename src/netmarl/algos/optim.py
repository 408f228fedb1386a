"""The learner's optimiser, RMSprop as PyTorch computes it or as TensorFlow 1 does, and the
joint gradient clip.

The two differ in two places (docs/algorithms.md, item 11), which matter early in training:

============  =========================================  =========================================
              PyTorch ``torch.optim.RMSprop``            TF1 ``tf.train.RMSPropOptimizer``
============  =========================================  =========================================
accumulator   ``v_0 = 0``                                ``v_0 = 1``
step          ``p -= lr * g / (sqrt(v) + eps)``          ``p -= lr * g / sqrt(v + eps)``
============  =========================================  =========================================

with ``v <- alpha * v + (1 - alpha) * g^2`` in both. Starting from zero, PyTorch's first steps are
about ``lr / sqrt(1 - alpha)`` = 10 ``lr`` per parameter whatever the gradient's size (``alpha =
0.99``); starting from one, TF1's are about ``lr * g``, far smaller for the small gradients of
A2C, and grow towards PyTorch's as the accumulator forgets its start (half after 69 updates).
The reference code's PyTorch branch uses the first; its TensorFlow master, which made the
reference's published ATSC learning curves, the second.

:func:`clip_grad_norm` clips the gradient of every agent's parameters by their joint L2 norm,
accumulated in float64: netmarl stacks all agents' weights in a few large tensors (close to a
million entries for Monaco's LSTM input weights), whose float32 norm loses up to 2e-5 of its
value, while the reference sums many small per-agent tensors and loses about 6e-7.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Literal, overload

import torch

__all__ = ["TF1RMSprop", "make_optimizer", "clip_grad_norm"]


class TF1RMSprop(torch.optim.Optimizer):
    """RMSprop with TensorFlow 1's conventions (no momentum, not centred): the mean-square
    accumulator starts at one and ``eps`` is added inside the square root.

    The state per parameter is ``square_avg``, as in ``torch.optim.RMSprop``. ``lr`` may be a
    float or a 0-d tensor (changed in place by a schedule under ``torch.compile``).
    """

    def __init__(self, params: Iterable[torch.Tensor], lr: float = 5e-4, alpha: float = 0.99,
                 eps: float = 1e-5):
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must lie in (0, 1), got {alpha}")
        if not eps > 0.0:
            raise ValueError(f"eps must be positive, got {eps}")
        super().__init__(params, {"lr": lr, "alpha": alpha, "eps": eps})
        for group in self.param_groups:  # here, not in step(): a compiled step has no branch
            for p in group["params"]:
                self.state[p]["square_avg"] = torch.ones_like(
                    p, memory_format=torch.preserve_format)

    # torch.optim.Optimizer's two signatures: no closure gives None, a closure its loss
    @overload
    def step(self, closure: None = None) -> None: ...

    @overload
    def step(self, closure: Callable[[], float]) -> float: ...

    @torch.no_grad()
    def step(self, closure: Callable[[], float] | None = None) -> float | None:
        loss = None
        if closure is not None:
            with torch.enable_grad():
                loss = closure()
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            if not params:
                continue
            grads = [p.grad for p in params]
            squares = [self.state[p]["square_avg"] for p in params]
            alpha, eps, lr = group["alpha"], group["eps"], group["lr"]
            torch._foreach_mul_(squares, alpha)  # v <- alpha v + (1 - alpha) g^2
            torch._foreach_addcmul_(squares, grads, grads, value=1.0 - alpha)
            denominators = torch._foreach_add(squares, eps)  # sqrt(v + eps)
            torch._foreach_sqrt_(denominators)
            steps = torch._foreach_div(grads, denominators)
            torch._foreach_mul_(steps, lr)
            torch._foreach_sub_(params, steps)
        return loss


def make_optimizer(params: Iterable[torch.Tensor], style: Literal["torch", "tf1"], lr: float,
                   alpha: float, eps: float) -> torch.optim.Optimizer:
    """The RMSprop of ``style``: ``"torch"`` (the reference's PyTorch branch, the default) or
    ``"tf1"`` (its TensorFlow master)."""
    if style == "torch":
        return torch.optim.RMSprop(params, lr=lr, alpha=alpha, eps=eps, foreach=True)
    if style == "tf1":
        return TF1RMSprop(params, lr=lr, alpha=alpha, eps=eps)
    raise ValueError(f"unknown RMSprop style {style!r}; choose 'torch' or 'tf1'")


def clip_grad_norm(params: Iterable[torch.Tensor], max_norm: float) -> torch.Tensor:
    """Scale every gradient by ``min(1, max_norm / (norm + 1e-6))``, as
    ``torch.nn.utils.clip_grad_norm_`` does, with the joint norm accumulated in float64.

    Returns:
        The joint L2 norm before clipping (a 0-d float64 tensor; ``inf`` or ``nan`` if a
        gradient is not finite, and then the gradients are not finite either).
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return torch.zeros((), dtype=torch.float64)
    norms = [torch.linalg.vector_norm(g.detach(), 2, dtype=torch.float64) for g in grads]
    total = torch.linalg.vector_norm(torch.stack(norms), 2)
    scale = torch.clamp(max_norm / (total + 1e-6), max=1.0)
    for g in grads:
        g.mul_(scale.to(g.dtype))
    return total
