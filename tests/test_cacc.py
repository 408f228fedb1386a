"""CACC against the reference values (seed 12; docs/environments.md, "CACC: reference values")
and invariants."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from netmarl.envs import EnvStateError, make


def run_constant(scenario, mode, action, seed=12):
    env = make(scenario, num_envs=1, mode=mode, autoreset=False)
    env.reset(seed=seed)
    rewards = []
    while True:
        _, _, done, info = env.step(np.full((1, 8), action))
        rewards.append(info["global_reward"][0])
        if done[0]:
            return env, np.array(rewards)


def test_catchup_initial_headway():
    env = make("cacc_catchup", mode="test")
    env.reset(seed=12)
    assert env.metrics()["headway"][0, 0] == pytest.approx(33.0833, abs=1e-4)
    assert env.metrics()["headway"][0, 1:] == pytest.approx(20.0)


def test_initial_low_and_span_move_the_start_with_the_same_draw():
    u = 33.0833 / 20 - 1.5  # seed 12's draw, read off the default first gap
    env = make("cacc_catchup", mode="test", initial_low=2.5, initial_span=2.0)
    env.reset(seed=12)
    assert env.metrics()["headway"][0, 0] == pytest.approx(20 * (2.5 + 2 * u), abs=1e-3)
    assert env.metrics()["headway"][0, 1:] == pytest.approx(20.0)
    env = make("cacc_slowdown", mode="test", initial_low=1.0, initial_span=0.0)
    env.reset(seed=12)
    assert env.metrics()["speed"][0] == pytest.approx(15.0)  # starts at v*: no slow-down


@pytest.mark.parametrize("mode", ["test", "train"])
@pytest.mark.parametrize("action, steps, mean", [
    (3, 600, -29.646), (0, 600, -171.172), (2, 600, -171.172)])
def test_catchup_constant_actions(mode, action, steps, mean):
    _, r = run_constant("cacc_catchup", mode, action)
    assert len(r) == steps
    assert r.mean() == pytest.approx(mean, abs=1e-3)


@pytest.mark.parametrize("mode, mean", [("test", -1221.81), ("train", -1247.14)])
def test_catchup_collision_ends_at_step_120(mode, mean):
    _, r = run_constant("cacc_catchup", mode, 1)
    assert len(r) == 120
    assert r.mean() == pytest.approx(mean, abs=1e-2)
    assert r[-1] == -8000.0


def test_slowdown_reference_values():
    env = make("cacc_slowdown", mode="test")
    env.reset(seed=12)
    assert env.metrics()["speed"][0] == pytest.approx(24.8124, abs=1e-4)
    _, r = run_constant("cacc_slowdown", "test", 3)
    assert len(r) == 600 and r.mean() == pytest.approx(-173.682, abs=1e-3)
    assert r[0] == pytest.approx(-736.52, abs=1e-2)
    for mode, mean in [("test", -1617.91), ("train", -1648.22)]:
        _, r = run_constant("cacc_slowdown", mode, 0)
        assert len(r) == 120 and r.mean() == pytest.approx(mean, abs=1e-2)
    assert len(run_constant("cacc_slowdown", "test", 1)[1]) == 240
    assert len(run_constant("cacc_slowdown", "test", 2)[1]) == 360


def test_slowdown_quirk_kept_by_default_and_fixed_on_request():
    # seed 3 draws U > 0.5, so the reference starts above v_max = 30
    assert np.random.RandomState(3).rand() > 0.5
    env = make("cacc_slowdown", mode="test")
    env.reset(seed=3)
    assert env.metrics()["speed"][0, 0] > 30
    env.step(np.full((1, 8), 3))
    assert env.metrics()["accel"][0, 0] < -2.5  # the fake first-step deceleration
    fixed = make("cacc_slowdown", mode="test", fix_reference_quirks=True)
    fixed.reset(seed=3)
    assert fixed.metrics()["speed"][0, 0] == 30
    fixed.step(np.full((1, 8), 3))
    assert fixed.metrics()["accel"][0].min() >= -2.5 - 1e-9


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), scenario=st.sampled_from(["cacc_catchup", "cacc_slowdown"]),
       actions=st.lists(st.integers(0, 3), min_size=8 * 40, max_size=8 * 40))
def test_invariants_speed_bounds_and_trapezoid(seed, scenario, actions):
    env = make(scenario, mode="test", fix_reference_quirks=True, autoreset=False)
    env.reset(seed=seed)
    acts = np.array(actions).reshape(40, 1, 8)
    dt = env.config.control_interval
    for a in acts:
        before = env.metrics()
        _, _, done, _ = env.step(a)
        after = env.metrics()
        assert (after["speed"] >= 0).all() and (after["speed"] <= 30).all()
        if not after["collided"][0]:
            v_pred0 = np.concatenate([before["leader_speed"], before["speed"][0, :-1]])
            v_pred1 = np.concatenate([after["leader_speed"], after["speed"][0, :-1]])
            expected = before["headway"][0] + dt / 2 * (
                (v_pred0 + v_pred1) - (before["speed"][0] + after["speed"][0]))
            np.testing.assert_allclose(after["headway"][0], expected, atol=1e-9)
        if done[0]:
            break


def test_batched_equals_single_copies_and_is_deterministic():
    rng = np.random.default_rng(0)
    B, steps = 5, 300
    acts = rng.choice(4, p=[0.1, 0.1, 0.1, 0.7], size=(steps, B, 8))
    batched = make("cacc_slowdown", num_envs=B, mode="train", autoreset=False)
    ob, rb = [batched.reset(seed=100)], []
    for a in acts:
        o, r, done, _ = batched.step(a)
        ob.append(o)
        rb.append(r)
        if done.any():
            break
    assert len(rb) > 50
    for b in range(B):
        single = make("cacc_slowdown", num_envs=1, mode="train")
        os_, rs = [single.reset(seed=100 + b)], []
        for a in acts[: len(rb)]:
            o, r, _, _ = single.step(a[b:b + 1])
            os_.append(o)
            rs.append(r)
        np.testing.assert_array_equal(np.stack(os_)[:, 0], np.stack(ob)[:, b])
        np.testing.assert_array_equal(np.stack(rs)[:, 0], np.stack(rb)[:, b])


def test_autoreset_continues_with_next_seed_and_keeps_final_obs():
    env = make("cacc_catchup", num_envs=2, mode="test")
    env.reset(seed=12)
    for _ in range(120):
        obs, _, done, info = env.step(np.ones((2, 8), dtype=int))  # action 1 collides
    assert done.all()
    assert info["episode_seed"].tolist() == [12, 13]
    assert env.episode_seeds.tolist() == [14, 15]
    assert not np.array_equal(obs, info["final_obs"])
    fresh = make("cacc_catchup", num_envs=2, mode="test").reset(seed=[14, 15])
    np.testing.assert_array_equal(obs, fresh)


def test_bad_input_errors():
    env = make("cacc_catchup", autoreset=False)
    with pytest.raises(EnvStateError, match="reset"):
        env.step(np.zeros((1, 8), dtype=int))
    env.reset(seed=3)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros((1, 7), dtype=int))
    with pytest.raises(ValueError, match="agent 'v3'.*0..3"):
        bad = np.zeros((1, 8), dtype=int)
        bad[0, 3] = 4
        env.step(bad)
    with pytest.raises(ValueError, match="integers"):
        env.step(np.full((1, 8), 0.5))
    for _ in range(600):
        _, _, done, _ = env.step(np.full((1, 8), 3))
    assert done[0]
    with pytest.raises(EnvStateError, match="done"):
        env.step(np.zeros((1, 8), dtype=int))
    with pytest.raises(ValueError, match="unknown scenario 'cacc_x'.*cacc_catchup"):
        make("cacc_x")
    with pytest.raises(ValueError, match="unknown key 'n_vehicle'"):
        make("cacc_catchup", n_vehicle=4)
    with pytest.raises(ValueError, match="n_vehicles"):
        make("cacc_catchup", n_vehicles=1)


def test_any_platoon_size_and_interval():
    env = make("cacc_catchup", num_envs=3, n_vehicles=32, control_interval=0.2,
               episode_seconds=30)
    obs = env.reset(seed=0)
    assert obs.shape == (3, 32, 5) and env.spec.episode_steps == 150
    assert env.graph.n_agents == 32


def test_ovm_speed_matches_the_piecewise_definition():
    from netmarl.envs.cacc import CACCConfig, ovm_speed

    cfg = CACCConfig(headway_st=4.0, headway_go=31.0, speed_max=27.0)
    h = np.concatenate([np.linspace(-3.0, 40.0, 2001), [4.0, 31.0, np.nextafter(31.0, 0.0)]])
    ramp = 13.5 * (1.0 - np.cos(np.pi * (h - 4.0) / 27.0))
    expected = np.where(h <= 4.0, 0.0, np.where(h >= 31.0, 27.0, ramp))
    np.testing.assert_array_equal(ovm_speed(h, cfg), expected)


def test_state_round_trip_continues_the_same_trajectory():
    rng = np.random.default_rng(3)
    acts = rng.integers(0, 4, size=(200, 3, 8))
    env = make("cacc_slowdown", num_envs=3, mode="train")
    env.reset(seed=40)
    for a in acts[:90]:
        env.step(a)
    restored = make("cacc_slowdown", num_envs=3, mode="train")
    restored.load_state_dict(env.state_dict())
    for a in acts[90:]:
        expected, got = env.step(a), restored.step(a)
        for x, y in zip(expected[:3], got[:3]):
            np.testing.assert_array_equal(x, y)


def test_action_gains_of_a_mixed_action_are_the_expected_gains():
    from netmarl.envs.cacc import action_gains

    env = make("cacc_catchup", num_envs=1)
    p = np.tile([0.1, 0.2, 0.3, 0.4], (1, 8, 1))
    # levels (0,0), (.5,0), (0,.5), (.5,.5): alpha = .5 (.2 + .4), beta = .5 (.3 + .4)
    np.testing.assert_allclose(action_gains(p, env.spec, 1), np.tile([0.3, 0.35], (1, 8, 1)))
    np.testing.assert_array_equal(action_gains(np.full((1, 8), 2), env.spec, 1)[0, 0], [0, 0.5])


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_mixed_actions_step_as_their_expected_gains(backend):
    """A one-hot mixed action is the integer action; a mixed one moves every vehicle by the
    probability-weighted mean of the four levels' accelerations (none clipped here)."""
    import torch

    def as_input(x):
        return torch.from_numpy(x) if backend == "torch" else x

    env = make("cacc_catchup", num_envs=1, backend=backend, dtype="float64")
    env.reset(seed=12)
    for _ in range(50):  # still catching up: accelerations up to 2.2 m/s^2, none at a limit
        env.step(as_input(np.full((1, 8), 3)))
    start = env.state_dict()

    def accel_after(actions):
        env.load_state_dict(start)
        env.step(as_input(actions))
        return env.metrics()["accel"][0]  # [N]

    pure = np.stack([accel_after(np.full((1, 8), a)) for a in range(4)])  # [4, N]
    assert np.abs(pure).max() < 2.5  # within the limits: the step is linear in the gains
    rng = np.random.default_rng(0)
    actions = rng.integers(0, 4, size=(1, 8))
    np.testing.assert_array_equal(accel_after(np.eye(4)[actions]), accel_after(actions))
    p = rng.dirichlet(np.ones(4), size=(1, 8))  # [1, N, 4]
    np.testing.assert_allclose(accel_after(p), (p[0].T * pure).sum(axis=0), rtol=1e-9)


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_bad_mixed_actions_are_refused(backend):
    import torch

    env = make("cacc_catchup", backend=backend)
    env.reset(seed=3)
    as_input = torch.from_numpy if backend == "torch" else np.asarray
    with pytest.raises(ValueError, match="probability distribution"):
        env.step(as_input(np.full((1, 8, 4), 0.3)))
    with pytest.raises(ValueError, match="probability distribution"):
        env.step(as_input(np.tile([1.5, -0.5, 0.0, 0.0], (1, 8, 1))))
    with pytest.raises(ValueError, match=r"mixed action must be floats of shape \(num_envs=1"):
        env.step(as_input(np.full((1, 8, 3), 1 / 3)))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_gains_actions_step_as_their_gains_and_bad_ones_are_refused(backend):
    """A gains action ``[B, N, 2]`` of a level's (alpha, beta) is that level; both backends take
    larger gains alike and refuse gains outside [0, 1 / (2 dt)] in one line."""
    import torch

    from netmarl.envs.cacc import ACTION_GAINS

    def as_input(x):
        return torch.from_numpy(x) if backend == "torch" else x

    env = make("cacc_slowdown", num_envs=2, backend=backend, dtype="float64")
    reference = make("cacc_slowdown", num_envs=2)
    env.reset(seed=4)
    reference.reset(seed=4)
    levels = np.array([[1, 3, 2, 0, 3, 3, 1, 2], [3] * 8])
    for _ in range(30):
        got = env.step(as_input(ACTION_GAINS[levels].copy()))
        want = reference.step(levels)
        np.testing.assert_allclose(np.asarray(got[1]), want[1], rtol=1e-12)
    gains = np.full((2, 8, 2), 2.0)
    gains[1, :, 1] = 4.5
    for _ in range(30):
        got, want = env.step(as_input(gains)), reference.step(gains)
        np.testing.assert_allclose(np.asarray(got[0]), want[0], rtol=1e-6)
    for value, match in ((5.01, r"gain beta = 5.01 of agent .* \(copy 1\) is outside \[0, 5\]"),
                         (-1.0, "gain beta = -1"), (np.inf, "gain beta = inf")):
        bad = gains.copy()
        bad[1, 3, 1] = value
        with pytest.raises(ValueError, match=match) as err:
            env.step(as_input(bad))
        assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="or a gains action of shape"):
        env.step(as_input(np.zeros((2, 8, 3))))


@pytest.mark.parametrize("backend", ["numpy", "torch"])
def test_the_gains_option_takes_only_gains_within_its_bounds(backend):
    """``action=gains``: two continuous entries per follower in ``[0, gain_max]``, stepping as
    the same gains action of the four-level scenario; integer and mixed actions refused."""
    import torch

    def as_input(x):
        return torch.from_numpy(x) if backend == "torch" else x

    env = make("cacc_catchup", num_envs=2, action="gains", gain_max=2.0, backend=backend,
               dtype="float64")
    assert env.spec.action_sizes == (2,) * 8 and env.spec.action_bounds == (0.0, 2.0)
    levels = make("cacc_catchup", num_envs=2)
    assert levels.spec.action_bounds is None
    env.reset(seed=9)
    levels.reset(seed=9)
    gains = np.random.default_rng(1).uniform(0.0, 2.0, size=(2, 8, 2))
    for _ in range(20):
        got, want = env.step(as_input(gains)), levels.step(gains)
        np.testing.assert_allclose(np.asarray(got[1]), want[1], rtol=1e-6)
    for bad, match in ((np.full((2, 8), 3), "takes a gains action"),
                       (np.full((2, 8, 4), 0.25), "takes a gains action"),
                       (np.full((2, 8, 2), 2.5), r"outside \[0, 2\]")):
        with pytest.raises(ValueError, match=match) as err:
            env.step(as_input(bad))
        assert "\n" not in str(err.value)


def test_gains_option_bounds():
    assert make("cacc_slowdown", action="gains").spec.action_bounds == (0.0, 5.0)
    assert make("cacc_slowdown", action="gains", control_interval=0.2).spec.action_bounds == (
        0.0, 2.5)
    with pytest.raises(ValueError, match="gain_max bounds the gains of action=gains"):
        make("cacc_slowdown", gain_max=1.0)
    with pytest.raises(ValueError, match=r"gain_max \(6\) must be at most .* = 5"):
        make("cacc_slowdown", action="gains", gain_max=6.0)
    with pytest.raises(ValueError, match="action="):
        make("cacc_slowdown", action="continuous")
