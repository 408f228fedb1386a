"""AOT-compiled inference steps follow the live parameters and refuse what they cannot serve."""

import shutil

import pytest
import torch
from torch import nn

from netmarl.nn.aot import AOTStep

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None,
                       reason="AOTInductor needs a C++ compiler"),
]


class _Tiny(nn.Module):
    def __init__(self):
        super().__init__()
        self.layer = nn.Linear(4, 3)
        self.register_buffer("offset", torch.tensor([1.0, 2.0, 3.0]))

    def step(self, x: torch.Tensor, scale: torch.Tensor | None) -> dict[str, torch.Tensor]:
        y = torch.tanh(self.layer(x)) + self.offset
        return {"y": y if scale is None else y * scale}

    def branchy(self, x: torch.Tensor) -> torch.Tensor:
        if x.sum() > 0:  # data-dependent Python branch: cannot be exported
            return x + 1
        return x - 1


def test_aot_step_reads_the_live_parameters():
    torch.manual_seed(0)
    module = _Tiny()
    step = AOTStep(module, module.step)
    x, scale = torch.randn(5, 4), torch.rand(5, 1)
    with torch.no_grad():
        for s in (scale, None):  # two signatures: two libraries
            torch.testing.assert_close(step(x, s)["y"], module.step(x, s)["y"])
        assert len(step._compiled) == 2
        before = module.step(x, scale)["y"]
        # optimiser-like in-place changes of a weight, a bias and a buffer (small tensors are
        # the ones inductor would inline as literals if they were constants of the library)
        module.layer.weight.mul_(-2.0).add_(0.5)
        module.layer.bias.add_(1.0)
        module.offset.copy_(torch.tensor([-1.0, 0.0, 1.0]))
        expected = module.step(x, scale)["y"]
        assert (expected - before).abs().max() > 0.5  # the change matters
        torch.testing.assert_close(step(x, scale)["y"], expected)
        # a replaced parameter is read too
        module.layer.weight = nn.Parameter(torch.zeros(3, 4))
        torch.testing.assert_close(step(x, None)["y"], module.step(x, None)["y"])
        assert len(step._compiled) == 2  # no recompilation for any of it
    with pytest.raises(RuntimeError, match="without autograd"):
        step(x, scale)


def test_aot_step_falls_back_with_a_warning_when_export_fails():
    module = _Tiny()
    calls = []
    step = AOTStep(module, module.branchy, fallback=lambda x: calls.append(1) or module.branchy(x))
    with torch.no_grad(), pytest.warns(RuntimeWarning, match="AOT compilation of branchy failed"):
        out = step(torch.ones(2))
    torch.testing.assert_close(out, torch.full((2,), 2.0))
    with torch.no_grad():
        step(-torch.ones(2))  # same signature: straight to the fallback, no second warning
    assert calls == [1, 1]
