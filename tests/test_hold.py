"""Held decisions (``decision_interval``): the env wrapper, the run config and evaluation."""

import numpy as np
import pytest

from netmarl.config import ConfigError
from netmarl.envs import make
from netmarl.envs.hold import HeldActions
from netmarl.evaluate import evaluate
from netmarl.runconfig import resolve_config
from netmarl.train import train


def _actions(B, N, rng):
    return rng.integers(0, 4, size=(B, N))


def test_a_held_decision_is_k_steps_of_the_env():
    rng = np.random.default_rng(0)
    plain = make("cacc_catchup", num_envs=3, mode="train")
    held = HeldActions(make("cacc_catchup", num_envs=3, mode="train"), 5)
    np.testing.assert_array_equal(plain.reset(seed=40), held.reset(seed=40))
    for _ in range(4):
        a = _actions(3, 8, rng)
        rewards, global_rewards = [], []
        for _ in range(5):
            obs, r, done, info = plain.step(a)
            rewards.append(r)
            global_rewards.append(info["global_reward"])
        h_obs, h_r, h_done, h_info = held.step(a)
        np.testing.assert_array_equal(h_obs, obs)
        np.testing.assert_allclose(h_r, np.sum(rewards, axis=0), rtol=1e-6)
        np.testing.assert_allclose(h_info["global_reward"], np.mean(global_rewards, axis=0))
        np.testing.assert_array_equal(h_done, done)
        assert h_info["control_steps"] == 5
    assert held.spec.episode_steps == 120 and held.spec.control_interval == pytest.approx(0.5)


def test_an_episode_end_inside_a_held_decision_is_an_error():
    # 10 control steps: 5 decisions of 2 end the episode on a boundary
    held = HeldActions(make("cacc_catchup", episode_seconds=1.0, done_granularity=10), 2)
    held.reset(seed=1)
    for _ in range(4):
        assert not held.step(np.full((1, 8), 3))[2].any()
    assert held.step(np.full((1, 8), 3))[2].all()
    with pytest.raises(ValueError, match="does not divide"):
        HeldActions(make("cacc_catchup"), 7)


@pytest.mark.parametrize("k, message", [(7, "episode's 600 control steps"),
                                        (8, "done_granularity=60")])
def test_decision_interval_must_divide_episode_ends(k, message):
    with pytest.raises(ConfigError, match=message):
        resolve_config("cacc_catchup", "ia2c", {"decision_interval": k})


def test_training_and_evaluation_count_control_steps(tmp_path):
    cfg = resolve_config("cacc_catchup", "ia2c", {
        "decision_interval": 10, "num_envs": 2, "a2c.batch_size": 30, "total_steps": 1200,
        "log_test_episodes": False})
    run = train(cfg, tmp_path / "run", progress=False)
    import csv

    rows = list(csv.DictReader(open(run / "train.csv")))
    assert int(rows[-1]["env_steps"]) == 1200  # 2 updates of 30 decisions x 10 steps x 2 copies
    assert all(int(r["episode_steps"]) in (60 * k for k in range(1, 11)) for r in rows)
    summary = evaluate(run, seeds=[5000, 5010])
    assert summary["decision_interval"] == 10
    episodes = list(csv.DictReader(open(run / "eval" / "episodes.csv")))
    assert {int(e["steps"]) for e in episodes} <= {60 * k for k in range(1, 11)}
    assert "sampled_mean_reward" in summary and 0 <= summary["sampled_collisions"] <= 2
    assert "mixed_mean_reward" in summary and 0 <= summary["mixed_collisions"] <= 2
