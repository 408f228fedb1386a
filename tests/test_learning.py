"""Learning end to end (slow): NeurComm and ImagComm beat a uniform-random policy on CACC."""

import numpy as np
import pytest

from netmarl.envs import make
from netmarl.rollout import run_episodes
from netmarl.train import Trainer, resolve_config

SEEDS = list(range(2000, 2100, 10))


def random_policy_reward():
    rng = np.random.default_rng(0)
    env = make("cacc_catchup", num_envs=len(SEEDS), mode="test")
    env.reset(seed=SEEDS)
    total, alive, steps = np.zeros(len(SEEDS)), np.ones(len(SEEDS), bool), np.zeros(len(SEEDS))
    while alive.any():
        _, _, done, info = env.step(rng.integers(0, 4, size=(len(SEEDS), 8)))
        total += np.where(alive, info["global_reward"], 0)
        steps += alive
        alive &= ~done
    return float(np.mean(total / steps))


@pytest.mark.slow
@pytest.mark.parametrize("algo", ["neurcomm", "imagcomm"])
def test_beats_random_policy_by_a_wide_margin(algo):
    cfg = resolve_config("cacc_catchup", algo, {"num_envs": 8, "total_steps": 60_000,
                                                 "log_test_episodes": False})
    trainer = Trainer(cfg)
    while trainer.env_steps < cfg.total_steps:
        trainer.iteration()
    env = make("cacc_catchup", num_envs=len(SEEDS), mode="test")
    trained = np.mean([r.mean_reward for r in run_episodes(trainer.policy, env, SEEDS,
                                                           greedy=True)])
    baseline = random_policy_reward()  # about -1440 per step
    assert trained > baseline + 700, (trained, baseline)
