"""``compile: true`` trains like eager: same actions, parameters equal up to float rounding."""

import shutil

import pytest
import torch
from torch._dynamo.utils import counters

from netmarl.runconfig import resolve_config
from netmarl.train import Trainer

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None,
                       reason="torch.compile (inductor) needs a C++ compiler"),
]


def _trainer(compile_: bool, reuse: bool, rms_style: str) -> Trainer:
    # a linearly decaying rate: the compiled RMSprop step must follow it without recompiling
    over = {"num_envs": 2, "a2c.batch_size": 5, "model.hidden": 16, "log_test_episodes": False,
            "reuse_rollout_graph": reuse, "compile": compile_, "total_steps": 40,
            "a2c.lr_decay": "linear", "a2c.rms_style": rms_style}
    return Trainer(resolve_config("cacc_catchup", "imagcomm", over))


@pytest.mark.parametrize("reuse, rms_style", [(False, "torch"), (True, "torch"), (False, "tf1")],
                         ids=["recompute", "rollout-graph", "recompute-tf1-rmsprop"])
def test_compiled_training_matches_eager(reuse, rms_style):
    eager, compiled = _trainer(False, reuse, rms_style), _trainer(True, reuse, rms_style)
    graphs = counters["stats"]
    for i in range(3):
        if i == 1:  # everything is compiled by now
            compiled_graphs = graphs["unique_graphs"]
        eager.iteration()
        compiled.iteration()
        assert compiled._last_logs["lr"] == eager._last_logs["lr"] < 5e-4 * (1 - 10 * i / 40)
        # the same sampled actions: the uniform draws stay outside the compiled step
        torch.testing.assert_close(compiled.buffer.actions, eager.buffer.actions)
        for key in ("imag_loss", "value_loss", "entropy"):
            assert compiled._last_logs[key] == pytest.approx(eager._last_logs[key], rel=1e-4)
    assert graphs["unique_graphs"] == compiled_graphs  # a new learning rate did not recompile
    params = dict(eager.policy.named_parameters())
    padded = 0
    for name, p in compiled.policy.named_parameters():
        torch.testing.assert_close(p, params[name], atol=1e-5, rtol=1e-4, msg=name)
        # padded weights (end vehicles have one neighbour, not two) stay exactly zero
        zero = params[name] == 0
        assert (p[zero] == 0).all(), name
        padded += int(zero.sum())
    assert padded > 0
