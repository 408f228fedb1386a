"""Training and evaluation end to end: every algorithm, run folders, resume, CLI."""

import csv
import json
import subprocess
import sys
from unittest.mock import ANY

import numpy as np
import pytest
import torch

from netmarl.algos import algorithm_names
from netmarl.cli import main
from netmarl.config import ConfigError
from netmarl.envs import scenario_names
from netmarl.evaluate import evaluate
from netmarl.presets import load_preset
from netmarl.runconfig import TrainConfig, resolve_config
from netmarl.runs import RunDir
from netmarl.train import train


def tiny(algo, scenario="cacc_catchup", **extra):
    over = {"total_steps": 180, "a2c.batch_size": 30, "checkpoint_every": 2,
            "env.episode_seconds": 6.0, "env.done_granularity": 30, **extra}
    return resolve_config(scenario, algo, over)


@pytest.mark.parametrize("algo", algorithm_names())
def test_every_algorithm_trains_checkpoints_and_evaluates(algo, tmp_path):
    cfg = tiny(algo, num_envs=2)
    path = train(cfg, tmp_path / "run", progress=False)
    run = RunDir(path)
    assert run.latest_checkpoint() is not None and run.config_path.is_file()
    rows = run.train_csv.read_text().splitlines()
    assert len(rows) > 1 and rows[0].startswith("episode,env_steps")
    summary = evaluate(path, seeds=[2000, 2010, 2020])
    assert summary["episodes"] == 3 and np.isfinite(summary["mean_reward"])
    assert (run.eval_dir / "traffic.csv").is_file()


def test_resume_reproduces_an_uninterrupted_run(tmp_path):
    cfg = resolve_config("cacc_catchup", "imagcomm", {"total_steps": 1200, "checkpoint_every": 5})
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False, stop_after_updates=7)  # "killed" after 7
    train(cfg, tmp_path / "b", progress=False)  # the same command again resumes at update 5
    a = RunDir(tmp_path / "a").load_latest_valid().state
    b = RunDir(tmp_path / "b").load_latest_valid().state
    for k in a["policy"]:
        assert torch.equal(a["policy"][k], b["policy"][k]), k
    rows_a = (tmp_path / "a" / "train.csv").read_text().splitlines()
    rows_b = (tmp_path / "b" / "train.csv").read_text().splitlines()
    episodes = [r.split(",")[0] for r in rows_b[1:]]
    assert episodes == [str(k) for k in range(1, len(rows_a))]  # no duplicates, none missing
    assert [r.split(",")[5] for r in rows_a] == [r.split(",")[5] for r in rows_b]


def test_resume_refuses_a_different_config(tmp_path):
    train(tiny("ia2c"), tmp_path / "r", progress=False)
    with pytest.raises(ValueError, match="a2c.lr"):
        train(tiny("ia2c", **{"a2c.lr": 0.01}), tmp_path / "r", progress=False)
    train(tiny("ia2c", **{"a2c.lr": 0.01}), tmp_path / "r", fresh=True, progress=False)


def test_presets_hold_the_reference_hyper_parameters():
    p = load_preset("cacc_slowdown", "ia2c_fp")
    assert p["a2c"]["coop_gamma"] == 0.9 and p["a2c"]["reward_norm"] == 800
    assert load_preset("atsc_monaco", "imagcomm")["protocol"]["imag_weight"] == 0.1
    assert load_preset("atsc_grid", "neurcomm")["a2c"]["batch_size"] == 120
    for scenario in ("cacc_catchup", "cacc_slowdown", "atsc_grid", "atsc_monaco"):
        for algo in algorithm_names():
            cfg = resolve_config(scenario, algo)
            assert cfg.total_steps == 1_000_000 and cfg.num_envs == 1


def test_cli_builds_the_same_config_as_python(tmp_path):
    run = tmp_path / "cli"
    code = main(["train", "--scenario", "cacc_catchup", "--algo", "neurcomm", "--steps", "120",
                 "--seed", "3", "--set", "a2c.lr=0.001", "--set", "env.episode_seconds=6",
                 "--set", "a2c.batch_size=30", "--set", "env.done_granularity=30",
                 "--run-dir", str(run), "--no-progress"])
    assert code == 0
    saved = TrainConfig.model_validate(RunDir(run).read_config())
    expected = resolve_config("cacc_catchup", "neurcomm", {
        "total_steps": 120, "seed": 3, "a2c.lr": 0.001, "env.episode_seconds": 6,
        "a2c.batch_size": 30, "env.done_granularity": 30})
    assert saved == expected
    assert main(["evaluate", str(run), "--episodes", "2"]) == 0
    summary = json.loads((run / "eval" / "summary.json").read_text())
    assert summary["eval_seeds"] == [2000, 2010]


@pytest.mark.parametrize("argv, message", [
    (["train", "--scenario", "nope", "--algo", "ia2c"], "unknown scenario 'nope'"),
    (["train", "--scenario", "cacc_catchup", "--algo", "x"], "unknown algorithm 'x'"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "a2c.lrr=1"],
     "--set a2c.lrr: unknown key; did you mean a2c.lr? valid: a2c.batch_size, a2c.gamma"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "a2c.gamma=2"],
     "a2c.gamma=2"),
    (["train", "--scenario", "cacc_catchup", "--algo", "imagcomm", "--set",
      "protocol.imag_wieght=1"], "did you mean protocol.imag_weight?"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "protocol.x=1"],
     "protocol (ia2c) takes no options"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "lr=1"],
     "--set lr: unknown key; did you mean a2c.lr?"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "scenario=x"],
     "scenario is chosen with --scenario"),
    (["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--set", "noequals"],
     "expected KEY=VALUE"),
    (["evaluate", "/nonexistent/run"], "not a run folder"),
    (["evaluate", ".", "--seeds", "a:b"], "START:STOP"),
])
def test_bad_input_is_one_line_on_stderr(argv, message, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err and "Traceback" not in err


def test_unknown_env_key_is_rejected_before_any_folder_is_made(tmp_path):
    with pytest.raises(ConfigError, match="env.n_vehicle: unknown key; did you mean "
                       "env.n_vehicles"):
        resolve_config("cacc_catchup", "ia2c", {"env.n_vehicle": 3})
    with pytest.raises(ConfigError, match="n_vehicles=1"):
        resolve_config("cacc_catchup", "ia2c", {"env.n_vehicles": 1})
    assert list(tmp_path.iterdir()) == []


def test_console_script_help():
    out = subprocess.run([sys.executable, "-m", "netmarl.cli", "train", "--help"],
                         capture_output=True, text=True, check=True).stdout
    assert "--scenario" in out and "--set" in out


def test_a_run_written_before_a_new_config_key_still_resumes(tmp_path):
    """Keys added to the schema later take their defaults when an older run is resumed."""
    cfg = tiny("ia2c")
    train(cfg, tmp_path / "r", progress=False)
    run = RunDir(tmp_path / "r")
    old = run.read_config()
    old.pop("keep_checkpoints")  # as if written by a version without this key
    run.write_config(old)
    train(cfg.model_copy(update={"total_steps": 240}), tmp_path / "r", progress=False)
    assert RunDir(tmp_path / "r").load_latest_valid().state["counters"]["env_steps"] >= 240


def test_play_samples_when_asked_and_takes_the_arg_max_by_default():
    from netmarl.algos import build_policy
    from netmarl.envs import make
    from netmarl.evaluate import play

    env = make("cacc_catchup")
    policy = build_policy("ia2c", env.spec, env.graph, seed=3).eval()
    env.close()
    seeds = [2000, 2010]

    def rewards(**kw):
        results, _, _ = play(policy, "cacc_catchup", {}, seeds, None, False, **kw)
        return [r.mean_reward for r in results]

    # CACC: arg-max (docs/algorithms.md, "Evaluation")
    assert rewards() == rewards(read_out="greedy")
    sampled = rewards(read_out="sampled", generator=torch.Generator().manual_seed(0))
    assert sampled == rewards(read_out="sampled", generator=torch.Generator().manual_seed(0))
    assert sampled != rewards()
    mixed = rewards(read_out="mixed")  # deterministic, and neither of the others
    assert mixed == rewards(read_out="mixed") and mixed != rewards() and mixed != sampled


def test_a_mixed_policy_controller_acts_with_its_distribution():
    from netmarl.algos import build_policy
    from netmarl.envs import make
    from netmarl.rollout import PolicyController

    env = make("cacc_catchup", num_envs=3)
    policy = build_policy("neurcomm", env.spec, env.graph, seed=1).eval()
    obs = env.reset(seed=[1, 2, 3])
    mixed = PolicyController(policy, env.spec, 3, "mixed").act(obs)
    greedy = PolicyController(policy, env.spec, 3, "greedy").act(obs)
    assert mixed.shape == (3, 8, 4) and np.allclose(mixed.sum(axis=-1), 1.0)
    np.testing.assert_array_equal(mixed.argmax(axis=-1), greedy)
    with pytest.raises(ValueError, match="read-out 'argmax'; valid: greedy, sampled, mixed"):
        PolicyController(policy, env.spec, 3, "argmax")


@pytest.fixture
def restore_torch_settings():
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    yield
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(deterministic)


@pytest.mark.parametrize("compile_, threads, update_threads, expected", [
    (True, 2, None, True), (True, 1, None, False), (False, 2, None, False), (True, 1, 2, True),
    (False, 1, 2, False)])
def test_compiled_training_on_several_threads_turns_deterministic_algorithms_on(
        restore_torch_settings, compile_, threads, update_threads, expected):
    """Compiled with several threads, inductor's scatter-adds are atomic and the update's sums
    come in another order every run (ATSC Grid: four runs, four parameter digests after the
    first update); deterministic algorithms keep them in order. Other settings stay as they are."""
    from netmarl.train import Trainer

    torch.use_deterministic_algorithms(False)
    over = {"num_envs": 1, "compile": compile_, "torch_threads": threads,
            "update_threads": update_threads, "log_test_episodes": False}
    trainer = Trainer(resolve_config("cacc_catchup", "neurcomm", over))
    try:
        assert torch.are_deterministic_algorithms_enabled() is expected
        assert torch.get_num_threads() == threads
    finally:
        trainer.close()


def test_the_update_runs_on_update_threads_and_acting_keeps_torch_threads(restore_torch_settings):
    from netmarl.learners import NumericalError
    from netmarl.train import Trainer

    over = {"num_envs": 1, "torch_threads": 1, "update_threads": 2, "a2c.batch_size": 5,
            "log_test_episodes": False}
    trainer = Trainer(resolve_config("cacc_catchup", "neurcomm", over))
    seen = {"act": set(), "update": []}
    act, update = trainer.policy.act, trainer.learner.update

    def counting_act(*args, **kwargs):
        seen["act"].add(torch.get_num_threads())
        return act(*args, **kwargs)

    def counting_update(*args, **kwargs):
        seen["update"].append(torch.get_num_threads())
        return update(*args, **kwargs)

    trainer.policy.act, trainer.learner.update = counting_act, counting_update
    try:
        trainer.iteration()
        trainer.iteration()
        assert seen == {"act": {1}, "update": [2, 2]}
        assert torch.get_num_threads() == 1

        def failing_update(*args, **kwargs):
            raise NumericalError("loss is nan")

        trainer.learner.update = failing_update
        with pytest.raises(NumericalError):
            trainer.iteration()
        assert torch.get_num_threads() == 1  # restored on the way out
    finally:
        trainer.close()


def test_update_threads_below_one_is_a_one_line_error():
    with pytest.raises(ConfigError, match="update_threads") as err:
        resolve_config("cacc_catchup", "ia2c", {"update_threads": 0})
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("scenario", scenario_names())
def test_every_algorithm_has_its_paper_preset_lines(scenario):
    """A new protocol needs its line in every paper preset (a missing one would silently train
    with another algorithm's reward settings)."""
    from netmarl.presets import listed_algorithms

    assert listed_algorithms("paper", scenario) == set(algorithm_names())


def test_a_named_preset_departs_from_the_paper_only_where_it_says():
    paper = resolve_config("cacc_catchup", "ia2c").model_dump()
    tuned = resolve_config("cacc_catchup", "ia2c", preset="tuned").model_dump()
    assert tuned["preset"] == "tuned" and paper["preset"] == "paper"
    changed = {k for k in paper if paper[k] != tuned[k]}
    assert "preset" in changed and "seed" not in changed and "scenario" not in changed
    with pytest.raises(ConfigError, match="choose it with --preset"):
        resolve_config("cacc_catchup", "ia2c", {"preset": "tuned"})
    with pytest.raises(ConfigError, match="presets for atsc_grid: paper"):
        resolve_config("atsc_grid", "ia2c", preset="nonesuch")


@pytest.mark.parametrize("text, message", [
    ("algos: {neurcom: {a2c: {lr: 0.001}}}\n", "unknown algorithm 'neurcom'"),
    ("defautls: {num_envs: 2}\n", "unknown key 'defautls'"),
    ("defaults: [1, 2]\n", "defaults"),
])
def test_a_preset_file_with_a_typo_is_refused(tmp_path, text, message):
    from netmarl.presets import load_preset as load

    for name in ("paper", "mine"):
        (tmp_path / name).mkdir()
    (tmp_path / "paper" / "cacc_catchup.yaml").write_text("defaults: {num_envs: 1}\n")
    (tmp_path / "mine" / "cacc_catchup.yaml").write_text(text)
    assert load("cacc_catchup", "ia2c", "paper", root=tmp_path)["num_envs"] == 1
    with pytest.raises(ConfigError, match=message):
        load("cacc_catchup", "neurcomm", "mine", root=tmp_path)


def test_every_protocol_module_is_registered():
    """A protocol file without its registry line would never be trained or tested."""
    import importlib
    import inspect
    import pkgutil

    import netmarl.algos as algos
    from netmarl.algos import ALGORITHMS
    from netmarl.algos.base import CommProtocol

    registered = {ref for ref in ALGORITHMS.values()}
    for info in pkgutil.iter_modules(algos.__path__):
        module = importlib.import_module(f"netmarl.algos.{info.name}")
        for name, cls in inspect.getmembers(module, inspect.isclass):
            if (issubclass(cls, CommProtocol) and cls is not CommProtocol
                    and cls.__module__ == module.__name__):
                assert f"{module.__name__}:{name}" in registered, f"{name} is not in ALGORITHMS"


def test_resume_keeps_the_tf1_rmsprop_accumulator(tmp_path):
    """A resumed run with TF1's RMSprop continues from the saved accumulator, not from ones."""
    cfg = tiny("neurcomm", **{"a2c.rms_style": "tf1", "total_steps": 360})
    train(cfg, tmp_path / "a", progress=False)
    train(cfg, tmp_path / "b", progress=False, stop_after_updates=5)
    train(cfg, tmp_path / "b", progress=False)
    a = RunDir(tmp_path / "a").load_latest_valid().state
    b = RunDir(tmp_path / "b").load_latest_valid().state
    for k in a["policy"]:
        assert torch.equal(a["policy"][k], b["policy"][k]), k
    squares = [s["square_avg"] for s in b["optimizer"]["state"].values()]
    assert squares and all(not torch.equal(s, torch.ones_like(s)) for s in squares)


# ------------------------------------------------------------------ one --set vocabulary
SHORT = ["--set", "env.episode_seconds=6", "--set", "env.done_granularity=30", "--set",
         "a2c.batch_size=30"]


@pytest.fixture(scope="module")
def trained_run(tmp_path_factory):
    """A tiny trained IA2C run at ROOT/cacc_catchup/ia2c/seed0, evaluated by default."""
    root = tmp_path_factory.mktemp("runs")
    run = root / "cacc_catchup" / "ia2c" / "seed0"
    assert main(["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--steps", "60",
                 *SHORT, "--run-dir", str(run), "--no-progress"]) == 0
    assert main(["evaluate", str(run), "--episodes", "3"]) == 0
    return run


def test_train_sweep_and_evaluate_take_the_same_dotted_keys(trained_run, capsys):
    root = trained_run.parents[2]
    # the sweep reads the same overrides into the same config: the run is found trained
    assert main(["sweep", "--root", str(root), "--scenarios", "cacc_catchup", "--algos", "ia2c",
                 "--steps", "60", *SHORT, "--eval-episodes", "3", "--dry-run"]) == 0
    assert "cacc_catchup/ia2c/seed0" in capsys.readouterr().out
    for argv in (["evaluate", str(trained_run)],
                 ["evaluate", "--controller", "ovm_3", "--scenario", "cacc_catchup",
                  "--root", str(root)]):
        assert main([*argv, "--episodes", "2", "--set", "env.episode_seconds=12"]) == 0
    for parent in (trained_run, root / "cacc_catchup" / "ovm_3" / "seed0"):
        summary = json.loads((parent / "conditions" / "episode_seconds=12" / "summary.json")
                             .read_text())
        assert summary["env_overrides"] == {"episode_seconds": 12}
        assert summary["condition"] == "episode_seconds=12"


@pytest.mark.parametrize("argv", [
    ["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--steps", "60"],
    ["sweep", "--scenarios", "cacc_catchup", "--algos", "ia2c", "--dry-run"],
    ["evaluate", "RUN"],
    ["evaluate", "--controller", "ovm_3", "--scenario", "cacc_catchup"],
])
def test_every_command_refuses_the_bare_env_key_with_the_dotted_hint(argv, trained_run, capsys,
                                                                   tmp_path):
    argv = [str(trained_run) if a == "RUN" else a for a in argv]
    flags = ["--run-dir", str(tmp_path / "r")] if argv[0] == "train" else \
        ["--root", str(tmp_path)]
    assert main([*argv, *flags, "--set", "episode_seconds=12"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--set episode_seconds: unknown key; did you mean env.episode_seconds?" in err
    assert "\n" not in err
    assert not any(tmp_path.iterdir())  # nothing written


def test_evaluate_refuses_training_settings_and_a_bad_name(trained_run, capsys):
    assert main(["evaluate", str(trained_run), "--set", "a2c.lr=0.1"]) == 2
    assert "evaluate takes env.KEY only (a2c.lr is a training setting" in \
        capsys.readouterr().err
    assert main(["evaluate", str(trained_run), "--set", "env.initial_low=2",
                 "--name", "../x"]) == 2
    assert "--name '../x': use letters, digits" in capsys.readouterr().err
    assert main(["evaluate", str(trained_run), "--name", "x"]) == 2
    assert "give them with --set env.KEY=VALUE" in capsys.readouterr().err


def test_an_override_that_changes_the_spaces_is_refused(trained_run, capsys):
    assert main(["evaluate", str(trained_run), "--episodes", "2",
                 "--set", "env.n_vehicles=4"]) == 2
    err = capsys.readouterr().err.strip()
    assert "env.n_vehicles=4 changes the run's agents (8 -> 4), observation sizes" in err
    assert "\n" not in err
    assert not (trained_run / "conditions" / "n_vehicles=4").exists()


def test_an_evaluation_under_changed_conditions_differs_and_is_filed_apart(trained_run):
    seeds = [2000, 2010, 2020]
    default_text = (trained_run / "eval" / "summary.json").read_text()
    default = json.loads(default_text)
    # the first gap 60-80 m instead of 30-50 m: the same policy, a harder start
    changed = evaluate(trained_run, seeds, env_overrides={"initial_low": 3.0})
    folder = trained_run / "conditions" / "initial_low=3"
    assert json.loads((folder / "summary.json").read_text()) == changed
    assert changed["env_overrides"] == {"initial_low": 3.0}
    assert changed["eval_seeds"] == default["eval_seeds"] == seeds
    assert changed["mean_reward"] < default["mean_reward"]
    assert (folder / "episodes.csv").is_file() and (folder / "traffic.csv").is_file()
    with open(folder / "traffic.csv", newline="") as fh:
        first_gaps = [float(row["headway_1_m"]) for row in csv.DictReader(fh)
                      if row["step"] == "0"]
    assert len(first_gaps) == 3 and all(60 <= h < 80 for h in first_gaps)
    assert (trained_run / "eval" / "summary.json").read_text() == default_text  # untouched
    # the same name again is replaced; other overrides under it are refused
    evaluate(trained_run, seeds, env_overrides={"initial_low": 3.0})
    with pytest.raises(ValueError, match="holds an evaluation under other overrides"):
        evaluate(trained_run, seeds, env_overrides={"initial_low": 2.0}, name="initial_low=3")


def test_the_read_out_flag_chooses_the_headline_and_cacc_plays_the_other_two(tmp_path):
    from netmarl.cli import READ_OUT_CHOICES
    from netmarl.rollout import READ_OUTS

    assert READ_OUT_CHOICES == READ_OUTS
    run = tmp_path / "run"
    assert main(["train", "--scenario", "cacc_catchup", "--algo", "ia2c", "--steps", "120",
                 "--set", "env.episode_seconds=6", "--set", "a2c.batch_size=30",
                 "--no-progress", "--run-dir", str(run)]) == 0

    def summary(*flag, folder="eval"):
        assert main(["evaluate", str(run), "--episodes", "2", *flag]) == 0
        return json.loads((run / folder / "summary.json").read_text())

    default = summary()
    # another read-out than the scenario's is filed apart, never in the run's own eval/
    sampled = summary("--read-out", "sampled", folder="conditions/read_out=sampled")
    assert summary("--read-out", "greedy") == {**default, "wall_s": ANY}
    assert json.loads((run / "eval" / "summary.json").read_text())["read_out"] == "greedy"
    assert default["read_out"] == "greedy" and "greedy_mean_reward" not in default
    assert sampled["read_out"] == "sampled" and "sampled_mean_reward" not in sampled
    # the same episodes, filed under the other read-out's keys
    assert sampled["mean_reward"] == default["sampled_mean_reward"]
    assert sampled["greedy_mean_reward"] == default["mean_reward"]
    assert sampled["mixed_mean_reward"] == default["mixed_mean_reward"]
    assert main(["evaluate", "--controller", "ovm_0", "--scenario", "cacc_catchup",
                 "--read-out", "mixed"]) == 2
