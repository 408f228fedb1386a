import importlib.util

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from netmarl.envs import SCENARIOS, make_parallel_env
from netmarl.envs.resco import RESCO_MAPS
from tests.helpers import tiny_network


@pytest.mark.parametrize("scenario", list(SCENARIOS))
def test_parallel_api(scenario, tmp_path):
    """Every registered scenario through the adapter: numpy ones past an episode end, SUMO
    ones for 30 steps of a 100 s episode (a network build and a simulator start each);
    ``atsc_custom`` on the tiny test network, the RESCO maps where sumo-rl is installed."""
    if SCENARIOS[scenario].simulator == "numpy":
        env, cycles = make_parallel_env(scenario), 650
    else:
        extra = {"cache_dir": str(tmp_path)}
        if scenario == "atsc_custom":
            net, routes = tiny_network(tmp_path)
            extra = {"net_file": net, "route_files": [routes]}
        elif scenario in RESCO_MAPS:
            if importlib.util.find_spec("sumo_rl") is None:
                pytest.skip("the RESCO maps come with sumo-rl: pip install 'netmarl[resco]'")
            extra = {}
        env, cycles = make_parallel_env(scenario, episode_seconds=100, **extra), 30
    try:
        parallel_api_test(env, num_cycles=cycles)
    finally:
        env.close()


def test_collision_is_termination_full_length_is_truncation():
    env = make_parallel_env("cacc_catchup", mode="test")
    env.reset(seed=12)
    for _ in range(120):
        _, _, term, trunc, _ = env.step({a: 1 for a in env.agents})
    assert all(term.values()) and not any(trunc.values()) and env.agents == []
    obs, _ = env.reset(seed=12)
    assert set(obs) == set(env.possible_agents)
    assert obs["v0"].shape == (5,) and obs["v0"].dtype == np.float32


def test_gains_actions_are_a_box_and_pass_the_api_test():
    env = make_parallel_env("cacc_slowdown", action="gains", gain_max=2.0)
    space = env.action_space("v0")
    assert space.shape == (2,) and float(space.low.min()) == 0.0 and float(space.high.max()) == 2.0
    parallel_api_test(env, num_cycles=650)
    env.reset(seed=3)
    _, reward, _, _, _ = env.step({a: np.array([0.5, 1.5], dtype=np.float32) for a in env.agents})
    assert len(reward) == 8


def test_a_torch_native_env_is_refused_in_one_line():
    with pytest.raises(ValueError, match="not a torch-native one"):
        make_parallel_env("cacc_catchup", backend="torch")
