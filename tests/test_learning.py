"""Learning end to end (slow): NeurComm and ImagComm beat a uniform-random policy on CACC."""

import numpy as np
import pytest

from netmarl.envs import make
from netmarl.rollout import run_episodes
from netmarl.runconfig import resolve_config
from netmarl.train import Trainer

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
    """Greedy evaluation every 20k steps; A2C on CACC is not monotonic early on (a policy can
    swing into collisions and back), so the best of the three evaluations is compared."""
    cfg = resolve_config("cacc_catchup", algo, {"num_envs": 8, "total_steps": 60_000,
                                                 "log_test_episodes": False})
    trainer = Trainer(cfg)
    env = make("cacc_catchup", num_envs=len(SEEDS), mode="test")
    evaluations, next_eval = [], 20_000
    while trainer.env_steps < cfg.total_steps:
        trainer.iteration()
        if trainer.env_steps >= next_eval:
            next_eval += 20_000
            results = run_episodes(trainer.policy, env, SEEDS, read_out="greedy")
            evaluations.append(np.mean([r.mean_reward for r in results]))
    baseline = random_policy_reward()  # about -1300 per step
    assert len(evaluations) == 3
    assert max(evaluations) > baseline + 700, (evaluations, baseline)
