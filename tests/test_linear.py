"""The linear CACC controller: hull geometry, the grid search and its seeds, evaluation, CLI."""

import json

import numpy as np
import pytest

import netmarl.linear as linear
from netmarl.baselines import evaluate_controller
from netmarl.cli import main
from netmarl.envs import make
from netmarl.envs.cacc import ACTION_GAINS
from netmarl.evaluate import DEFAULT_SEEDS
from netmarl.linear import (
    VALIDATION_SEEDS,
    LinearController,
    hull_mixture,
    in_hull,
    parse_grid_values,
    read_gains,
    score_gains,
    tune_linear,
)
from netmarl.rollout import run_episodes

FEW_SEEDS = [5000, 5010, 5020]


def test_the_levels_are_the_corners_of_a_square_and_its_points_their_mixtures():
    # the geometry hull_mixture relies on: the four levels are the corners of [0, 0.5]^2
    corners = {(a, b) for a in (0.0, 0.5) for b in (0.0, 0.5)}
    assert {tuple(g) for g in ACTION_GAINS} == corners
    rng = np.random.default_rng(0)
    inside = rng.uniform(0.0, 0.5, size=(100, 2))
    p = hull_mixture(inside)  # [100, 4]
    assert p.min() >= 0.0
    np.testing.assert_allclose(p.sum(axis=-1), 1.0)
    np.testing.assert_allclose(p @ ACTION_GAINS, inside)
    np.testing.assert_allclose(hull_mixture(ACTION_GAINS), np.eye(4), atol=1e-15)


def test_hull_membership_known_answers():
    points = [[0.0, 0.0], [0.5, 0.5], [0.25, 0.1], [0.5, 0.0], [0.51, 0.2], [0.2, -0.01],
              [1.0, 1.0], [-0.1, 0.6], [0.6, 0.6]]
    np.testing.assert_array_equal(in_hull(points),
                                  [True, True, True, True, False, False, False, False, False])


def test_grid_values():
    np.testing.assert_allclose(parse_grid_values("0:0.5:0.25"), [0.0, 0.25, 0.5])
    np.testing.assert_allclose(parse_grid_values("0:0.5:0.05"), np.arange(11) * 0.05)
    np.testing.assert_allclose(parse_grid_values("0.3, 0.1"), [0.1, 0.3])
    for bad in ("0:1:0", "1:0:0.1", "a,b", "0:1", ""):
        with pytest.raises(ValueError, match="grid values"):
            parse_grid_values(bad)


def test_a_grid_of_the_four_levels_finds_ovm_3_with_its_score(tmp_path):
    tuned = tune_linear("cacc_catchup", "hull", [0.0, 0.5], [0.0, 0.5], FEW_SEEDS,
                        root=tmp_path)
    assert tuned.gains == [(0.5, 0.5)]
    folder = tmp_path / "cacc_catchup" / "linear_hull"
    rows = (folder / "grid.csv").read_text().splitlines()
    assert rows[0] == "follower,alpha,beta,mean_reward,collisions" and len(rows) == 5
    scores = {}
    for row in rows[1:]:
        _, a, b, mean, hits = row.split(",")
        scores[float(a), float(b)] = (float(mean), int(hits))
    for level, (a, b) in enumerate(ACTION_GAINS):  # every point is one ovm_k controller
        want = evaluate_controller("cacc_catchup", f"ovm_{level}", tmp_path / "ovm",
                                   seeds=FEW_SEEDS, record=False)
        assert scores[a, b][0] == pytest.approx(want["mean_reward"], rel=1e-12)
        assert scores[a, b][1] == want["collisions"]
    assert tuned.validation_mean_reward == pytest.approx(scores[0.5, 0.5][0], rel=1e-12)
    assert read_gains(folder / "gains.json") == tuned


def test_the_best_pair_is_the_best_score_and_ties_go_to_the_first(tmp_path, monkeypatch):
    def bowl(scenario, gains, seeds, env_overrides=None):  # best at (0.3, 0.15)
        g = np.asarray(gains)
        return -((g[:, 0] - 0.3) ** 2 + (g[:, 1] - 0.15) ** 2), np.zeros(len(g), dtype=int)

    monkeypatch.setattr(linear, "score_gains", bowl)
    grid = parse_grid_values("0:0.5:0.05")
    tuned = tune_linear("cacc_slowdown", "hull", grid, grid, root=tmp_path)
    np.testing.assert_allclose(tuned.gains, [(0.3, 0.15)])

    def flat(scenario, gains, seeds, env_overrides=None):
        return np.zeros(len(gains)), np.zeros(len(gains), dtype=int)

    monkeypatch.setattr(linear, "score_gains", flat)
    assert tune_linear("cacc_slowdown", "free", [2.0, 1.0], [3.0, 0.5],
                       root=tmp_path).gains == [(1.0, 0.5)]


def test_the_per_follower_pass_finds_each_followers_best_pair(tmp_path, monkeypatch):
    targets = np.array([[0.1 * (i % 6), 0.5 - 0.05 * i] for i in range(8)])  # on the grid

    def separable(scenario, gains, seeds, env_overrides=None):  # best: follower i at target i
        g = np.broadcast_to(np.asarray(gains)[:, None, :] if np.ndim(gains) == 2 else gains,
                            (len(gains), 8, 2))
        return -((g - targets) ** 2).sum(axis=(1, 2)), np.zeros(len(g), dtype=int)

    monkeypatch.setattr(linear, "score_gains", separable)
    grid = parse_grid_values("0:0.5:0.05")
    tuned = tune_linear("cacc_catchup", "hull", grid, grid, root=tmp_path, per_follower=True)
    np.testing.assert_allclose(tuned.gains, targets, atol=1e-12)
    assert tuned.per_follower and tuned.validation_mean_reward == pytest.approx(0.0, abs=1e-20)
    folder = tmp_path / "cacc_catchup" / "linear_hull_per_follower"
    rows = (folder / "grid.csv").read_text().splitlines()
    assert len(rows) == 1 + 9 * 121 and rows[1].startswith("all,") and rows[-1].startswith("7,")


def test_the_search_plays_only_validation_episodes(tmp_path, monkeypatch):
    played = []

    def spy(actor, env, seeds, **kwargs):
        played.extend(seeds)
        return run_episodes(actor, env, seeds, **kwargs)

    monkeypatch.setattr(linear, "run_episodes", spy)
    monkeypatch.setattr(linear, "MAX_COPIES", 120)  # 2 grid points per batch: 3 batches
    tune_linear("cacc_catchup", "free", [0.5, 1.0, 2.0], [0.5, 1.0], root=tmp_path)
    assert len(played) == 6 * len(VALIDATION_SEEDS)
    assert set(played) == set(VALIDATION_SEEDS) and not set(played) & set(DEFAULT_SEEDS)
    with pytest.raises(ValueError, match="avoid the evaluation seeds"):
        tune_linear("cacc_catchup", seeds=[5000, 2010], root=tmp_path)


def test_per_follower_and_batched_gains_score_as_the_shared_pair():
    shared, _ = score_gains("cacc_slowdown", [[0.5, 0.5], [1.0, 2.0]], FEW_SEEDS)
    per_follower, _ = score_gains("cacc_slowdown", np.repeat(
        np.array([[0.5, 0.5], [1.0, 2.0]])[:, None, :], 8, axis=1), FEW_SEEDS, max_copies=3)
    np.testing.assert_array_equal(shared, per_follower)


def test_in_hull_gains_step_as_their_mixed_action():
    env = make("cacc_slowdown", num_envs=2)
    gains = np.array([0.35, 0.45])
    env.reset(seed=7)
    mixed = np.broadcast_to(hull_mixture(gains), (2, 8, 4)).copy()
    by_mixture = [env.step(mixed)[1] for _ in range(40)]
    env.reset(seed=7)
    controller = LinearController(env, gains)
    by_gains = [env.step(controller.act(None))[1] for _ in range(40)]
    np.testing.assert_allclose(by_gains, by_mixture, rtol=1e-12)


def test_linear_at_level_three_is_ovm_3(tmp_path):
    path = tmp_path / "gains.json"
    path.write_text(json.dumps({"scenario": "cacc_catchup", "region": "hull",
                                "gains": [[0.5, 0.5]]}))
    got = evaluate_controller("cacc_catchup", "linear", tmp_path, seeds=[12], gains=path)
    want = evaluate_controller("cacc_catchup", "ovm_3", tmp_path, seeds=[12])
    assert got["mean_reward"] == want["mean_reward"] == pytest.approx(-29.646, abs=1e-3)
    assert got["region"] == "hull" and got["gains"] == [[0.5, 0.5]]
    assert (tmp_path / "cacc_catchup" / "linear_hull" / "seed0" / "eval" / "summary.json"
            ).is_file()


def test_bad_gains_are_refused_in_one_line(tmp_path):
    env = make("cacc_catchup", num_envs=1)
    for gains, match in (([5.5, 0.1], "alpha = 5.5 .* outside \\[0, 5\\]"),
                         ([0.1, -0.2], "beta = -0.2"), ([np.nan, 0.1], "alpha = nan"),
                         (np.zeros((3, 2)), "linear gains must have shape"),
                         (np.zeros(3), "linear gains must have shape")):
        with pytest.raises(ValueError, match=match) as err:
            LinearController(env, gains)
        assert "\n" not in str(err.value)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"scenario": "cacc_catchup", "region": "hull",
                               "gains": [[0.6, 0.5]]}))
    with pytest.raises(ValueError, match="lie outside the hull"):
        read_gains(bad)
    bad.write_text(json.dumps({"scenario": "cacc_catchup", "region": "box", "gains": []}))
    with pytest.raises(ValueError, match="region"):
        read_gains(bad)
    bad.write_text("{")
    with pytest.raises(ValueError, match="not a JSON gains file"):
        read_gains(bad)
    with pytest.raises(ValueError, match="leaves the hull region"):
        tune_linear("cacc_catchup", "hull", [0.0, 0.6], [0.5], root=tmp_path)
    with pytest.raises(ValueError, match="leaves the free region"):
        tune_linear("cacc_catchup", "free", [0.0, 5.5], [0.5], root=tmp_path)
    with pytest.raises(ValueError, match="for CACC scenarios"):
        tune_linear("atsc_grid", root=tmp_path)


def test_cli_tune_then_evaluate_then_report(tmp_path, capsys):
    root = str(tmp_path)
    assert main(["tune-linear", "--scenario", "cacc_catchup", "--unrestricted", "--root", root,
                 "--grid", "alpha=0.5,1", "--grid", "beta=0.5,1", "--seeds", "5000,5010"]) == 0
    out = capsys.readouterr().out
    assert "linear (unrestricted)" in out and "2 x 2 pairs" in out
    assert main(["evaluate", "--controller", "linear", "--scenario", "cacc_catchup",
                 "--root", root, "--episodes", "2", "--gains",
                 str(tmp_path / "cacc_catchup" / "linear_free" / "gains.json")]) == 0
    assert "unrestricted" in capsys.readouterr().out
    assert main(["tune-linear", "--scenario", "cacc_catchup", "--root", root, "--per-follower",
                 "--grid", "alpha=0.4,0.5", "--grid", "beta=0.5", "--seeds", "5000,5010"]) == 0
    assert "per follower" in capsys.readouterr().out
    assert main(["evaluate", "--controller", "linear", "--scenario", "cacc_catchup",
                 "--root", root, "--episodes", "2", "--gains", str(
                     tmp_path / "cacc_catchup" / "linear_hull_per_follower" / "gains.json")]) == 0
    assert "linear_hull_per_follower/seed0/eval" in capsys.readouterr().out
    assert main(["evaluate", "--controller", "ovm_3", "--scenario", "cacc_catchup",
                 "--root", root, "--episodes", "2"]) == 0
    assert main(["report", root, "--out", str(tmp_path / "report.md")]) == 0
    report = (tmp_path / "report.md").read_text()
    for label in ("linear (unrestricted)", "linear (in hull, per follower)", "ovm_3"):
        assert f"| {label} |" in report
    capsys.readouterr()
    for argv, match in (
            (["tune-linear", "--scenario", "cacc_catchup", "--root", root,
              "--grid", "alpha=0:0.6:0.1"], "leaves the hull region"),
            (["tune-linear", "--scenario", "cacc_catchup", "--grid", "gamma=1"],
             "expected alpha=VALUES"),
            (["evaluate", "--controller", "linear", "--scenario", "cacc_slowdown",
              "--root", root], "no gains file"),
            (["evaluate", "--controller", "ovm_3", "--scenario", "cacc_catchup",
              "--gains", "x.json"], "gains are for the linear controller"),
            (["evaluate", "--controller", "linear", "--scenario", "cacc_slowdown", "--gains",
              str(tmp_path / "cacc_catchup" / "linear_free" / "gains.json")],
             "tuned on cacc_catchup")):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert match in err and err.count("\n") == 1
