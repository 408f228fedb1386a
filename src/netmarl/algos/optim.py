"""The learner's optimiser: RMSprop as PyTorch computes it, or as TensorFlow 1 does.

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
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Literal, overload

import torch

__all__ = ["TF1RMSprop", "make_optimizer"]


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
