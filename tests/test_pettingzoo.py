import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from netmarl.envs import make_parallel_env


@pytest.mark.parametrize("scenario", ["cacc_catchup", "cacc_slowdown"])
def test_parallel_api(scenario):
    parallel_api_test(make_parallel_env(scenario), num_cycles=650)


def test_collision_is_termination_full_length_is_truncation():
    env = make_parallel_env("cacc_catchup", mode="test")
    env.reset(seed=12)
    for _ in range(120):
        _, _, term, trunc, _ = env.step({a: 1 for a in env.agents})
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    obs, _ = env.reset(seed=12)
    assert set(obs) == set(env.possible_agents)
    assert obs["v0"].shape == (5,) and obs["v0"].dtype == np.float32
