"""Device-agnostic training and the torch CACC platoon (CUDA cases skip without a GPU)."""

import json

import numpy as np
import pytest
import torch

from netmarl.config import ConfigError
from netmarl.envs import make
from netmarl.runconfig import resolve_config
from netmarl.runs import RunDir
from netmarl.train import Trainer, train
from netmarl.transfer import padded_bytes, unpack

CUDA = pytest.mark.skipif(not torch.cuda.is_available(), reason="torch sees no CUDA device")


def _trajectories(scenario, dtype, steps=700, B=6, seed=2000):
    """The numpy and torch platoons under the same random actions (resets and collisions
    included): per step observations, rewards and done flags of both."""
    a = make(scenario, num_envs=B, mode="train")
    b = make(scenario, num_envs=B, mode="train", backend="torch", dtype=dtype)
    rng = np.random.default_rng(1)
    out = [(a.reset(seed=seed), b.reset(seed=seed).numpy(), None, None, None, None)]
    for _ in range(steps):
        act = rng.integers(0, 4, size=(B, 8))
        oa, ra, da, _ = a.step(act)
        ob, rb, db, _ = b.step(torch.from_numpy(act))
        out.append((oa, ob.numpy(), ra, rb.numpy(), da, db.numpy()))
    return out


@pytest.mark.parametrize("scenario", ["cacc_catchup", "cacc_slowdown"])
def test_torch_platoon_equals_numpy_in_float64(scenario):
    steps = _trajectories(scenario, "float64")
    assert any(s[4].any() for s in steps[1:])  # episodes ended (collisions) and restarted
    for oa, ob, ra, rb, da, db in steps:
        np.testing.assert_array_equal(oa, ob)
        if ra is not None:
            np.testing.assert_array_equal(ra, rb)
            np.testing.assert_array_equal(da, db)


@pytest.mark.parametrize("scenario", ["cacc_catchup", "cacc_slowdown"])
def test_torch_platoon_in_float32_is_within_its_tolerance(scenario):
    """float32 (the GPU setting): observations within 1e-4, rewards within 1e-4 relative."""
    for oa, ob, ra, rb, da, db in _trajectories(scenario, "float32", steps=300):
        np.testing.assert_allclose(ob, oa, rtol=0, atol=1e-4)
        if ra is not None:
            np.testing.assert_allclose(rb, ra, rtol=1e-4, atol=1e-3)
            np.testing.assert_array_equal(da, db)


def test_torch_and_numpy_platoons_share_their_state_format():
    a = make("cacc_slowdown", num_envs=3)
    b = make("cacc_slowdown", num_envs=3, backend="torch")
    a.reset(seed=7)
    for _ in range(45):
        a.step(np.full((3, 8), 3))
    b.load_state_dict(a.state_dict())
    oa, ra, _, _ = a.step(np.full((3, 8), 1))
    ob, rb, _, _ = b.step(torch.full((3, 8), 1))
    np.testing.assert_array_equal(oa, ob.numpy())
    np.testing.assert_array_equal(ra, rb.numpy())


def test_training_on_the_torch_platoon_equals_the_numpy_one(tmp_path):
    params = []
    for backend in ("numpy", "torch"):
        cfg = resolve_config("cacc_catchup", "imagcomm", {
            "num_envs": 4, "a2c.batch_size": 20, "total_steps": 1600,
            "log_test_episodes": False, "env.backend": backend})
        params.append(RunDir(train(cfg, tmp_path / backend, progress=False))
                      .load_checkpoint()["policy"])
    assert all(torch.equal(params[0][k], params[1][k]) for k in params[0])


def test_device_settings():
    assert resolve_config("cacc_catchup", "ia2c", {"device": "auto"}).device == "auto"
    with pytest.raises(ConfigError, match="device"):
        resolve_config("cacc_catchup", "ia2c", {"device": "tpu"})
    if not torch.cuda.is_available():
        with pytest.raises(ConfigError, match="torch sees no CUDA device"):
            resolve_config("cacc_catchup", "ia2c", {"device": "cuda"})
        trainer = Trainer(resolve_config("cacc_catchup", "ia2c", {"device": "auto",
                                                                  "a2c.batch_size": 5}))
        assert trainer.device.type == "cpu"


def test_packed_upload_round_trips_every_dtype():
    arrays = [np.arange(6, dtype=np.float32).reshape(2, 3), np.array([True, False, True]),
              np.arange(5, dtype=np.float64), np.array([3, -4], dtype=np.int64)]
    packed = torch.from_numpy(np.concatenate([padded_bytes(a) for a in arrays]))
    for a, t in zip(arrays, unpack(packed, arrays)):
        np.testing.assert_array_equal(t.numpy(), a)
        assert t.dtype == torch.from_numpy(a).dtype


@CUDA
def test_training_on_cuda_resumes_on_the_cpu(tmp_path):
    over = {"num_envs": 4, "a2c.batch_size": 20, "log_test_episodes": False,
            "env.backend": "torch", "env.dtype": "float32", "checkpoint_every": 1}
    run = tmp_path / "run"
    train(resolve_config("cacc_catchup", "imagcomm", {**over, "device": "cuda",
                                                       "total_steps": 800}), run, progress=False)
    train(resolve_config("cacc_catchup", "imagcomm", {**over, "device": "cpu",
                                                       "total_steps": 1600}), run, progress=False)
    state = RunDir(run).load_checkpoint()
    assert state["counters"]["env_steps"] == 1600
    assert all(torch.isfinite(v).all() for v in state["policy"].values())


TINY_RUN = ["--scenario", "cacc_catchup", "--algo", "ia2c", "--steps", "120", "--set",
            "env.episode_seconds=6", "--set", "a2c.batch_size=30", "--set",
            "env.done_granularity=30", "--no-progress"]


def test_the_device_flag_offers_the_config_choices():
    from typing import get_args

    from netmarl.cli import DEVICES
    from netmarl.runconfig import TrainConfig

    assert DEVICES == get_args(TrainConfig.model_fields["device"].annotation)


def test_device_flag_on_train_and_evaluate(tmp_path, monkeypatch):
    from netmarl.cli import main

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    run = tmp_path / "run"
    assert main(["train", *TINY_RUN, "--device", "auto", "--run-dir", str(run)]) == 0
    assert RunDir(run).read_config()["device"] == "auto"  # resolved at start: the CPU here
    means = []
    for flag in ([], ["--device", "cpu"], ["--device", "auto"]):
        assert main(["evaluate", str(run), "--episodes", "2", *flag]) == 0
        means.append(json.loads((run / "eval" / "summary.json").read_text())["mean_reward"])
    assert means[0] == means[1] == means[2]


def _listing(folder):
    """Every file under ``folder`` with its size and modification time."""
    return sorted((str(p), p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*"))


def test_cuda_asked_for_and_absent_is_one_line_and_writes_nothing(tmp_path, monkeypatch,
                                                                    capsys):
    from netmarl.cli import main

    run = tmp_path / "run"
    assert main(["train", *TINY_RUN, "--run-dir", str(run)]) == 0
    capsys.readouterr()
    before = _listing(run)
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for argv in (["train", *TINY_RUN, "--device", "cuda", "--run-dir", str(tmp_path / "new")],
                 ["evaluate", str(run), "--episodes", "2", "--device", "cuda"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip()
        assert "torch sees no CUDA device" in err and "\n" not in err, err
    assert not (tmp_path / "new").exists() and _listing(run) == before


def test_device_flag_is_refused_for_a_controller(capsys):
    from netmarl.cli import main

    assert main(["evaluate", "--controller", "ovm_3", "--scenario", "cacc_catchup",
                 "--device", "cpu"]) == 2
    assert "--controller has none" in capsys.readouterr().err
