"""Fault injection: kill -9, numerical faults, bad input, safe files, resources, locks.

Each test names the fault it injects; ``docs/reliability.md`` maps every fault to its test.
Subprocess tests run the real ``python -m netmarl.cli`` so that a kill is a real ``SIGKILL``.
"""

from __future__ import annotations

import hashlib
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from netmarl.cli import main
from netmarl.config import ConfigError, load_yaml
from netmarl.runconfig import resolve_config
from netmarl.runs import CheckpointError, RunDir, RunDirError
from netmarl.train import Trainer, train

#: a neurcomm CACC run of 60-step episodes, one update per 30 steps, a checkpoint every 2
TINY = ["--scenario", "cacc_catchup", "--algo", "neurcomm", "--set", "checkpoint_every=2",
        "--set", "env.episode_seconds=6", "--set", "env.done_granularity=30",
        "--set", "a2c.batch_size=30", "--no-progress"]
TINY_OVERRIDES = {"checkpoint_every": 2, "env.episode_seconds": 6.0,
                  "env.done_granularity": 30, "a2c.batch_size": 30}
SRC = str(Path(__file__).resolve().parents[1] / "src")

#: run the CLI with every os.fsync slowed down, so a checkpoint write lasts long enough to be
#: killed in the middle (between its temp file appearing and the atomic rename)
SLOW_FSYNC = ("import os, sys, time\n"
              "_fsync = os.fsync\n"
              "os.fsync = lambda fd: (time.sleep(0.3), _fsync(fd))[1]\n"
              "from netmarl.cli import main\n"
              "sys.exit(main(sys.argv[1:]))\n")


def cli_command(*args: str, slow_fsync: bool = False) -> list[str]:
    """``python -m netmarl.cli ARGS`` (optionally with the slow-fsync hook)."""
    if slow_fsync:
        return [sys.executable, "-c", SLOW_FSYNC, *args]
    return [sys.executable, "-m", "netmarl.cli", *args]


def _default_stop_signals() -> None:
    """SIGINT and SIGTERM at their default in the child, as a terminal starts a command.

    A shell without job control starts background commands (``cmd &``) with SIGINT ignored,
    children inherit that, and netmarl leaves an ignored signal alone (a sweep's workers rely
    on it); the stop-signal tests must not depend on how the suite was started.
    """
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def spawn(cmd: list[str], new_session: bool = False) -> subprocess.Popen[str]:
    """``cmd`` as a child; ``new_session``: in its own process group (``os.killpg`` reaches it
    and its children, and nothing else)."""
    env = {**os.environ, "PYTHONPATH": SRC + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, preexec_fn=_default_stop_signals,
                            start_new_session=new_session)


def run_cli(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """``netmarl ARGS`` in this process; returns (exit code, stdout, stderr)."""
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    """Exit 2, exactly one line on stderr, no traceback, every needle in it."""
    assert code == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], lines[0]


def wait_for(predicate, timeout: float, what: str, interval: float = 0.005) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(interval)


def lock_holder(run: RunDir) -> int | None:
    """The PID written into the run folder's lock file, if any."""
    try:
        text = run.lock_path.read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("pid="):
            return int(line[4:])
    return None


def tiny_run(tmp_path: Path, name: str = "run", steps: int = 120, algo: str = "neurcomm",
             **extra: object) -> Path:
    cfg = resolve_config("cacc_catchup", algo,
                         {**TINY_OVERRIDES, "total_steps": steps, **extra})
    return train(cfg, tmp_path / name, progress=False)


# ---------------------------------------------------------------------------------------------
# 1. kill -9 at random moments, one of them inside a checkpoint write
# ---------------------------------------------------------------------------------------------


def check_checkpoints(run: RunDir, baseline: RunDir) -> None:
    """Every listed checkpoint loads, is the step its name says, and equals the baseline's."""
    for path in run.checkpoints():
        state = run.load_checkpoint(path)
        step = int(path.stem.split("_")[1])
        assert state["counters"]["env_steps"] == step, path
        reference = baseline.load_checkpoint(baseline.checkpoint_path(step))["policy"]
        for key, value in state["policy"].items():
            assert torch.equal(value, reference[key]), (path, key)


def logged_episodes(run: RunDir) -> int:
    """Complete rows in the run's ``train.csv`` (0 if there is none)."""
    try:
        text = run.train_csv.read_text()
    except OSError:
        return 0
    return max(0, text.count("\n") - 1)


def kill_at_random(cmd: list[str], run: RunDir, episodes: int, delay: float) -> int | None:
    """Start ``cmd``; SIGKILL it ``delay`` s after ``train.csv`` holds ``episodes`` rows (and at
    least one more than when it started). Returns its rc if it finished first, else None."""
    target = max(episodes, logged_episodes(run) + 1)
    proc = spawn(cmd)
    try:
        wait_for(lambda: logged_episodes(run) >= target or proc.poll() is not None, 180,
                 f"episode {target} to be logged")
        time.sleep(delay)
        if proc.poll() is not None:
            return proc.returncode
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate(timeout=60)
    return None


def kill_inside_checkpoint_write(cmd: list[str], run: RunDir) -> bool:
    """Start ``cmd`` (slow fsync), SIGKILL it while a checkpoint temp file exists."""
    def new_tmp_files() -> set[Path]:
        return set(run.checkpoint_dir.glob(".tmp-*")) - stale

    stale = set(run.checkpoint_dir.glob(".tmp-*"))  # left by an earlier kill
    proc = spawn(cmd)
    try:
        # a write after the first checkpoint, so that the rerun resumes rather than restarts
        wait_for(lambda: (bool(run.checkpoints()) and bool(new_tmp_files()))
                 or proc.poll() is not None, 180, "a checkpoint write")
        if proc.poll() is not None:
            return False
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.communicate(timeout=60)
    return bool(new_tmp_files())


@pytest.mark.slow
def test_kill_9_at_random_moments_resumes_to_the_uninterrupted_result(tmp_path):
    args = ["train", *TINY, "--steps", "480", "--set", "keep_checkpoints=100"]
    assert main([*args, "--run-dir", str(tmp_path / "base")]) == 0  # uninterrupted, in-process
    baseline, run = RunDir(tmp_path / "base"), RunDir(tmp_path / "killed")
    cmd = cli_command(*args, "--run-dir", str(run.path))

    rng = random.Random(int(os.environ.get("NETMARL_KILL_SEED", "7")))
    for episodes in sorted(rng.sample(range(1, 7), 2)):  # of 8; a random moment within it
        kill_at_random(cmd, run, episodes, delay=rng.uniform(0.0, 0.3))
        check_checkpoints(run, baseline)
    slow = cli_command(*args, "--run-dir", str(run.path), slow_fsync=True)
    assert kill_inside_checkpoint_write(slow, run)  # a temp file was left mid-write ...
    check_checkpoints(run, baseline)  # ... and is never listed, so never loaded
    resumed_from = run.latest_checkpoint()
    written_at = resumed_from.stat().st_mtime_ns

    for _ in range(3):  # the same command again until it completes
        proc = spawn(cmd)
        _, err = proc.communicate(timeout=300)
        if proc.returncode == 0:
            break
    assert proc.returncode == 0, err
    assert resumed_from.stat().st_mtime_ns == written_at  # resumed from it, not started over
    assert not list(run.checkpoint_dir.glob(".tmp-*"))  # leftovers of the torn write removed
    check_checkpoints(run, baseline)
    assert run.latest_checkpoint() == run.checkpoint_path(480)  # compared by check_checkpoints
    rows = run.train_csv.read_text().splitlines()
    rows_base = baseline.train_csv.read_text().splitlines()
    assert [r.split(",")[0] for r in rows[1:]] == [str(k) for k in range(1, len(rows_base))]
    assert [r.split(",")[:8] for r in rows] == [r.split(",")[:8] for r in rows_base]


# ---------------------------------------------------------------------------------------------
# 2. numerical faults
# ---------------------------------------------------------------------------------------------


def assert_last_checkpoint_finite(path: Path) -> None:
    state = RunDir(path).load_checkpoint()
    assert all(torch.isfinite(v).all() for v in state["policy"].values())


def test_inf_parameters_from_a_huge_learning_rate_stop_with_the_parameter_named(tmp_path,
                                                                              capsys):
    # lr 3e38 is a finite float32, but one RMSprop step overflows the weights to +-inf
    # while the loss and the clipped gradient of that step are finite.
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "600",
                           "--run-dir", str(tmp_path / "r"), "--set", "a2c.lr=3e38")
    assert_one_line_error(code, err, "parameter", "non-finite", "env step 30")
    assert RunDir(tmp_path / "r").latest_checkpoint() is None  # nothing bad was written


def test_nan_parameter_after_an_update_keeps_the_last_good_checkpoint(tmp_path, capsys,
                                                                      monkeypatch):
    real_step = torch.optim.RMSprop.step
    calls = {"n": 0}

    def poisoned_step(self, *args, **kwargs):
        out = real_step(self, *args, **kwargs)
        calls["n"] += 1
        if calls["n"] == 5:  # after checkpoints at updates 2 and 4
            self.param_groups[0]["params"][0].data.view(-1)[0] = float("nan")
        return out

    monkeypatch.setattr(torch.optim.RMSprop, "step", poisoned_step)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "600",
                           "--run-dir", str(tmp_path / "r"))
    assert_one_line_error(code, err, "parameter", "nan", "env step 150")
    run = RunDir(tmp_path / "r")
    assert run.latest_checkpoint() == run.checkpoint_path(120)
    assert_last_checkpoint_finite(run.path)


def test_nan_rewards_stop_with_the_loss_term_and_step_named(tmp_path, capsys, monkeypatch):
    from netmarl.envs.cacc import CACCEnv

    real_step = CACCEnv.step
    calls = {"n": 0}

    def nan_reward_step(self, actions):
        obs, reward, done, info = real_step(self, actions)
        calls["n"] += 1
        return obs, reward * np.nan if calls["n"] > 100 else reward, done, info

    monkeypatch.setattr(CACCEnv, "step", nan_reward_step)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "600",
                           "--run-dir", str(tmp_path / "r"))
    assert_one_line_error(code, err, "_loss is nan at env step")  # the term and the step
    assert_last_checkpoint_finite(tmp_path / "r")


def test_inf_gradient_with_a_finite_loss_names_the_parameter():
    from netmarl.learners import NumericalError

    cfg = resolve_config("cacc_catchup", "neurcomm", {**TINY_OVERRIDES, "total_steps": 60})
    trainer = Trainer(cfg)
    name, param = next(iter(trainer.policy.named_parameters()))
    param.register_hook(lambda grad: grad * float("inf"))
    before = {k: v.clone() for k, v in trainer.policy.state_dict().items()}
    with pytest.raises(NumericalError, match=rf"gradient norm is (inf|nan) at env step 30 "
                                             rf"\(first in {name}\)"):
        trainer.iteration()
    for key, value in trainer.policy.state_dict().items():  # raised before the optimiser step
        assert torch.equal(value, before[key]), key
    trainer.close()


@pytest.mark.parametrize("value", ["0", ".inf", ".nan", "-1"])
def test_reward_norm_that_could_divide_by_zero_is_a_config_error(value, tmp_path, capsys):
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r"), "--set", f"a2c.reward_norm={value}")
    assert_one_line_error(code, err, "a2c.reward_norm")


# ---------------------------------------------------------------------------------------------
# 3. bad input: one line on stderr, exit 2, no traceback
# ---------------------------------------------------------------------------------------------


def test_run_folder_with_a_different_config(tmp_path, capsys):
    tiny_run(tmp_path)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "120",
                           "--run-dir", str(tmp_path / "run"), "--set", "a2c.lr=0.01")
    assert_one_line_error(code, err, "config does not match", "a2c.lr")


def test_corrupted_newest_checkpoint_is_skipped_with_a_note(tmp_path, capsys):
    path = tiny_run(tmp_path, steps=120)
    run = RunDir(path)
    newest = run.latest_checkpoint()
    newest.write_bytes(b"garbage, not a checkpoint\n")
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "180", "--run-dir", str(path))
    assert code == 0, err
    assert f"set aside unreadable checkpoint {newest.name}" in err and "corrupted" in err
    assert len(err.strip().splitlines()) == 1
    state = run.load_checkpoint()
    assert state["counters"]["env_steps"] == 180
    # kept for inspection, out of the resume order: never deleted, never picked again
    assert newest.with_name(newest.name + ".unreadable").read_bytes().startswith(b"garbage")


def test_all_checkpoints_corrupted_is_one_line(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=120))
    for ckpt in run.checkpoints():
        ckpt.write_bytes(ckpt.read_bytes()[:100])  # truncated
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "180", "--run-dir", str(run.path))
    assert_one_line_error(code, err, "no checkpoint in", "loads")
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "1")
    assert_one_line_error(code, err, "no checkpoint in", "loads")


def test_evaluate_without_a_checkpoint(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=60))
    for ckpt in run.checkpoints():
        ckpt.unlink()
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "1")
    assert_one_line_error(code, err, "holds no checkpoint to evaluate")
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "1",
                           "--checkpoint", str(tmp_path / "nope.pt"))
    assert_one_line_error(code, err, "nope.pt", "does not exist")
    code, _, err = run_cli(capsys, "evaluate", str(tmp_path / "not-a-run"))
    assert_one_line_error(code, err, "is not a run folder")


def test_checkpoint_of_another_model_is_one_line(tmp_path, capsys):
    mine = RunDir(tiny_run(tmp_path, "mine", steps=60))
    other = resolve_config("cacc_catchup", "ia2c", {**TINY_OVERRIDES, "total_steps": 60})
    foreign = RunDir(train(other, tmp_path / "other", progress=False)).latest_checkpoint()
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(foreign))
    assert_one_line_error(code, err, f"checkpoint {foreign} belongs to another run",
                          "algo 'ia2c' in the checkpoint vs 'neurcomm' in the run")
    wider = RunDir(tiny_run(tmp_path, "wider", steps=60, **{"env.n_vehicles": 6}))
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(wider.latest_checkpoint()))
    assert_one_line_error(code, err, "does not fit this run's model", "size mismatch")
    assert not (mine.eval_dir / "summary.json").exists()
    torch.save({"policy": {}}, tmp_path / "bare.pt")
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(tmp_path / "bare.pt"))
    assert_one_line_error(code, err, "is not a netmarl training checkpoint", "'counters'")
    (mine.checkpoint_dir / "ckpt_0000000090.pt").write_bytes(foreign.read_bytes())
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "120", "--run-dir", str(mine.path))
    assert_one_line_error(code, err, "ckpt_0000000090.pt does not fit this run's model")


def test_checkpoint_of_another_scenario_or_protocol_is_refused(tmp_path, capsys):
    """Same algorithm and shapes, another scenario or protocol setting: the policy would load,
    so the run record in the checkpoint is what refuses it (nothing is written)."""
    mine = RunDir(tiny_run(tmp_path, "mine", steps=60))
    slowdown = resolve_config("cacc_slowdown", "neurcomm", {**TINY_OVERRIDES, "total_steps": 60})
    other = RunDir(train(slowdown, tmp_path / "slowdown", progress=False))
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(other.latest_checkpoint()))
    assert_one_line_error(code, err, "belongs to another run", str(mine.path),
                          "scenario 'cacc_slowdown' in the checkpoint vs 'cacc_catchup'")
    assert not (mine.eval_dir / "summary.json").exists()

    relu = RunDir(tiny_run(tmp_path, "relu", steps=60, algo="commnet"))
    tanh = RunDir(tiny_run(tmp_path, "tanh", steps=60, algo="commnet",
                           **{"protocol.activation": "tanh"}))
    code, _, err = run_cli(capsys, "evaluate", str(relu.path), "--episodes", "1",
                           "--checkpoint", str(tanh.latest_checkpoint()))
    assert_one_line_error(code, err, "protocol.activation 'tanh' in the checkpoint vs 'relu'")

    legacy = other.load_checkpoint()  # written before checkpoints carried their run
    del legacy["run"]
    torch.save(legacy, tmp_path / "loose.pt")
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(tmp_path / "loose.pt"))
    assert_one_line_error(code, err, "records no run")
    torch.save(legacy, other.latest_checkpoint())  # its own folder's config.yaml tells
    code, _, err = run_cli(capsys, "evaluate", str(mine.path), "--episodes", "1",
                           "--checkpoint", str(other.latest_checkpoint()))
    assert_one_line_error(code, err, "scenario 'cacc_slowdown' in the checkpoint")
    code, _, err = run_cli(capsys, "evaluate", str(other.path), "--episodes", "1")
    assert code == 0, err


@pytest.mark.parametrize("content, needle", [
    (None, "not found"),
    ("<net><edge id='e'", "not a valid SUMO network file"),
    ("<net><edge id='e'/></net>", "no signal links"),
])
def test_missing_or_invalid_monaco_net_file(content, needle, tmp_path, capsys):
    net = tmp_path / "net.xml"
    if content is not None:
        net.write_text(content)
    code, _, err = run_cli(capsys, "train", "--scenario", "atsc_monaco", "--algo", "ia2c",
                           "--steps", "10", "--no-progress", "--run-dir", str(tmp_path / "r"),
                           "--set", f"env.net_file={net}")
    assert_one_line_error(code, err, needle, str(net))
    assert not (tmp_path / "r" / "config.yaml").exists()  # failed before the run started


def test_unwritable_run_folder(tmp_path, capsys):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(blocker / "run"))
    assert_one_line_error(code, err, "cannot create run folder", "Not a directory")


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    """A tiny trained run with an evaluation of 2 episodes, shared by the bad-value tests."""
    path = tiny_run(tmp_path_factory.mktemp("trained"), steps=60)
    assert main(["evaluate", str(path), "--episodes", "2"]) == 0
    return path


@pytest.mark.parametrize("value", ["env.episode_seconds=inf", "env.episode_seconds=nan",
                                   "env.speed_max=-inf", "a2c.lr=inf", "model.init_gain=nan"])
def test_non_finite_values_are_refused_before_anything_starts(value, tmp_path, capsys):
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r"), "--set", value)
    assert_one_line_error(code, err, value.split("=")[0].split(".")[-1], "finite number")
    assert not (tmp_path / "r").exists()


def test_an_episode_too_long_for_a_float_is_one_line(tmp_path, capsys):
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r"), "--set", "env.episode_seconds=1e308")
    assert_one_line_error(code, err, "episode_seconds / control_interval", "float's range")


@pytest.mark.parametrize("args, needle", [
    (["train", *TINY, "--envs", "10000000"], "num_envs=10000000 platoons of 8 vehicles"),
    (["train", *TINY, "--set", "env.episode_seconds=1e12"], "over 10,000,000,000,000 steps"),
    (["train", *TINY, "--envs", "1000000", "--set", "env.backend=torch"], "num_envs=1000000"),
    (["train", "--scenario", "atsc_grid", "--algo", "ia2c", "--envs", "10000000",
      "--no-progress"], "num_envs=10000000 SUMO copies"),
])
def test_sizes_that_cannot_fit_in_memory_are_refused_before_a_run_folder(args, needle, tmp_path,
                                                                          capsys, monkeypatch):
    monkeypatch.setattr("netmarl.config.memory_limit", lambda device=None: 2**30)
    code, _, err = run_cli(capsys, *args, "--steps", "60", "--run-dir", str(tmp_path / "r"))
    assert_one_line_error(code, err, needle, "more than the 1.0 GiB of memory")
    assert not (tmp_path / "r").exists()


def test_a_sweep_refuses_a_point_that_cannot_fit_before_it_starts(tmp_path, capsys,
                                                                   monkeypatch):
    monkeypatch.setattr("netmarl.config.memory_limit", lambda device=None: 2**30)
    code, _, err = run_cli(capsys, "sweep", "--root", str(tmp_path / "runs"), "--scenarios",
                           "cacc_catchup", "--algos", "ia2c", "--steps", "60",
                           "--set", "num_envs=10000000", "--no-progress")
    assert_one_line_error(code, err, "sweep point cacc_catchup/ia2c/seed0", "num_envs=10000000")
    assert not (tmp_path / "runs").exists()


def test_evaluate_refuses_sizes_that_cannot_fit_and_keeps_its_evaluation(trained, capsys,
                                                                         monkeypatch):
    before = (trained / "eval" / "summary.json").read_bytes()
    monkeypatch.setattr("netmarl.config.memory_limit", lambda device=None: 2**30)
    for args, needle in ((["--envs", "10000000"], "num_envs=10000000 platoons"),
                         (["--set", "env.episode_seconds=1e12"], "10,000,000,000,000 steps")):
        code, _, err = run_cli(capsys, "evaluate", str(trained), "--episodes", "2", *args)
        assert_one_line_error(code, err, needle, "GiB")
    assert (trained / "eval" / "summary.json").read_bytes() == before
    assert not (trained / "conditions").exists()


def test_check_memory_compares_with_the_limit_and_names_the_size(monkeypatch):
    from netmarl.config import check_memory

    monkeypatch.setattr("netmarl.config.memory_limit", lambda device=None: 2**30)
    check_memory(2**30, "exactly the limit")
    with pytest.raises(ConfigError, match=r"^three arrays: needs 3\.0 GiB, more than the 1\.0 "
                       r"GiB of memory this machine has$"):
        check_memory(3 * 2**30, "three arrays")


def test_a_rollout_buffer_too_large_for_memory_is_refused_before_allocating():
    from netmarl.learners.batch import RolloutBuffer

    # 10^12 step-copies of 8 agents: some 10^14 bytes, beyond any machine's memory
    with pytest.raises(ConfigError, match="a rollout batch of 1000000 steps x num_envs=1000000"):
        RolloutBuffer(10**6, 10**6, 8, 5, 4)


@pytest.mark.parametrize("envs", ["0", "-5"])
def test_zero_or_negative_env_copies_are_refused(envs, trained, tmp_path, capsys):
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r"), "--envs", envs)
    assert_one_line_error(code, err, f"num_envs={envs}")
    code, _, err = run_cli(capsys, "evaluate", str(trained), "--envs", envs)
    assert_one_line_error(code, err, f"--envs must be >= 1, got {envs}")
    code, _, err = run_cli(capsys, "evaluate", "--controller", "greedy", "--scenario",
                           "cacc_catchup", "--root", str(tmp_path / "runs"), "--envs", envs)
    assert_one_line_error(code, err, f"--envs must be >= 1, got {envs}")
    assert not (tmp_path / "r").exists() and not (tmp_path / "runs").exists()


#: bad evaluation seeds and the words of their one-line refusal
BAD_SEEDS = [("99999999999999999999:1e20", "expected START:STOP[:STEP]"),
             ("99999999999999999999:100000000000000000001",
              "seed 99999999999999999999 is outside 0..2,147,483,647"),
             ("0:100000000000000000000", "one evaluation plays at most 100,000"),
             ("5,5,6", "lists seed 5 more than once"),
             ("5:5", "gives no seeds"),
             ("3,-1", "seed -1 is outside")]


@pytest.mark.parametrize("seeds, needle", BAD_SEEDS)
def test_bad_evaluation_seeds_are_one_line_for_evaluate_and_sweep(seeds, needle, trained,
                                                                  tmp_path, capsys):
    before = (trained / "eval" / "summary.json").read_bytes()
    code, _, err = run_cli(capsys, "evaluate", str(trained), "--seeds", seeds)
    assert_one_line_error(code, err, f"--seeds {seeds!r}", needle)
    assert (trained / "eval" / "summary.json").read_bytes() == before
    code, _, err = run_cli(capsys, "sweep", "--root", str(tmp_path / "runs"), "--scenarios",
                           "cacc_catchup", "--algos", "ia2c", "--steps", "60",
                           "--eval-seeds", seeds, "--no-progress")
    assert_one_line_error(code, err, f"sweep: eval_seeds {seeds!r}", needle)
    assert not (tmp_path / "runs").exists()


def test_duplicate_seeds_are_refused_by_the_python_api_too(trained):
    from netmarl.evaluate import check_seeds, evaluate

    assert check_seeds(range(2000, 2030, 10)) == [2000, 2010, 2020]
    with pytest.raises(ValueError, match="lists seed 2000 more than once"):
        evaluate(trained, [2000, 2010, 2000])
    with pytest.raises(ValueError, match="one evaluation plays at most 100,000"):
        check_seeds(range(200_000))


def test_too_many_episodes_and_too_large_training_seeds_are_one_line(trained, tmp_path, capsys):
    code, _, err = run_cli(capsys, "evaluate", str(trained), "--episodes", "10000000")
    assert_one_line_error(code, err, "--episodes 10000000 gives 10,000,000 episodes")
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r"), "--seed", "99999999999999999999")
    assert_one_line_error(code, err, "seed=99999999999999999999", "largest episode seed")
    code, _, err = run_cli(capsys, "sweep", "--root", str(tmp_path / "runs"), "--scenarios",
                           "cacc_catchup", "--algos", "ia2c", "--steps", "60",
                           "--seeds", "99999999999999999999:1e20", "--no-progress")
    assert_one_line_error(code, err, "--seeds '99999999999999999999:1e20'")
    assert not (tmp_path / "r").exists() and not (tmp_path / "runs").exists()


# ---------------------------------------------------------------------------------------------
# 4. safe files: nothing executes code from a file it reads; no ``..`` escapes
# ---------------------------------------------------------------------------------------------


class _Bomb:
    """Unpickling this runs ``touch <marker>``; weights_only loading must refuse it."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_pickle_bomb_checkpoint_is_refused_and_never_runs(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=60))
    marker = tmp_path / "pwned"
    bomb = run.checkpoint_path(10_000)
    torch.save({"policy": _Bomb(marker)}, bomb)
    with pytest.raises(CheckpointError, match="refuses"):
        run.load_checkpoint(bomb)
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "1",
                           "--checkpoint", str(bomb))
    assert_one_line_error(code, err, "weights_only loading refuses")
    for ckpt in run.checkpoints():  # only bombs left: resume refuses them all
        torch.save({"policy": _Bomb(marker)}, ckpt)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "120", "--run-dir", str(run.path))
    assert code == 2 and "no checkpoint in" in err
    assert not marker.exists()


def test_yaml_with_python_tags_is_refused_and_never_runs(tmp_path, capsys):
    marker = tmp_path / "pwned"
    payload = f"!!python/object/apply:os.system ['touch {marker}']\n"
    run = RunDir(tiny_run(tmp_path, steps=60))
    run.config_path.write_text(payload)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60", "--run-dir", str(run.path))
    assert_one_line_error(code, err, "malformed YAML", "python/object/apply")
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "1")
    assert_one_line_error(code, err, "malformed YAML")
    sweep = tmp_path / "sweep.yaml"
    sweep.write_text("grid:\n  seed: " + payload)
    with pytest.raises(ConfigError, match="malformed YAML"):
        load_yaml(str(sweep))
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60",
                           "--run-dir", str(tmp_path / "r2"), "--set", "a2c.lr=" + payload.strip())
    assert_one_line_error(code, err, "a2c.lr")
    assert not marker.exists()


@pytest.mark.parametrize("flag, value", [("--run-dir", "runs/../../escape"),
                                         ("--root", "../escape"), ("--run-dir", "")])
def test_cli_accepts_only_plain_run_paths(flag, value, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "60", flag, value)
    assert_one_line_error(code, err, flag, "'..'")
    assert not (tmp_path.parent / "escape").exists()


def test_run_dir_refuses_escapes_from_its_root(tmp_path):
    root = tmp_path / "runs"
    (tmp_path / "outside").mkdir()
    with pytest.raises(RunDirError, match="outside the run root"):
        RunDir("../outside", root=root)
    (root).mkdir()
    (root / "link").symlink_to(tmp_path / "outside")
    with pytest.raises(RunDirError, match="outside the run root"):
        RunDir("link/seed0", root=root)
    with pytest.raises(RunDirError, match="plain folder name"):
        RunDir.standard(root, "..", "ia2c", 0)
    assert RunDir("cacc/ia2c/seed0", root=root).path == (root / "cacc/ia2c/seed0").resolve()


@pytest.mark.parametrize("key", ["cache_dir", "work_dir"])
def test_env_folders_that_are_written_refuse_dotdot(key, tmp_path):
    with pytest.raises(ConfigError, match=f"env.{key}"):
        resolve_config("atsc_grid", "ia2c", {f"env.{key}": "cache/../../etc"})
    resolve_config("atsc_grid", "ia2c", {f"env.{key}": str(tmp_path / "cache")})  # absolute: ok


# ---------------------------------------------------------------------------------------------
# 5. resources: no file-descriptor or child-process leak
# ---------------------------------------------------------------------------------------------


def open_fds() -> list[str]:
    """Targets of this process's open file descriptors."""
    out = []
    for fd in os.listdir("/proc/self/fd"):
        try:
            out.append(os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:  # the fd of the listing itself
            continue
    return sorted(out)


def child_pids() -> set[int]:
    """Live (non-zombie) children of this process, from ``/proc``."""
    kids: set[int] = set()
    for task in Path("/proc/self/task").iterdir():
        try:
            kids.update(int(p) for p in (task / "children").read_text().split())
        except OSError:
            continue
    return kids


@pytest.mark.slow
def test_no_fd_or_process_leak_across_cacc_runs(tmp_path):
    # each run: Trainer create/close, lock, CSV, TensorBoard, test-episode envs, checkpoints
    tiny_run(tmp_path, "warmup", steps=60, log_test_episodes=True)  # lazy imports open files
    fds, kids = open_fds(), child_pids()
    for k in range(20):
        tiny_run(tmp_path, f"r{k}", steps=60, num_envs=2, log_test_episodes=True)
    assert open_fds() == fds
    assert child_pids() == kids


@pytest.mark.slow
def test_no_fd_or_process_leak_across_atsc_worker_envs():
    from netmarl.envs import make

    try:
        env = make("atsc_grid", num_envs=2, episode_seconds=100)
        env.reset(seed=1)
        env.close()
    except Exception as err:  # noqa: BLE001 - any SUMO start-up failure means: cannot test here
        pytest.skip(f"SUMO environments cannot be created on this machine: {err}")
    fds, kids = open_fds(), child_pids()
    for cycle in range(5):
        env = make("atsc_grid", num_envs=2, episode_seconds=100)
        env.reset(seed=cycle)
        for _ in range(3):
            env.step(np.zeros((2, env.spec.n_agents), dtype=np.int64))
        env.close()
    wait_for(lambda: child_pids() == kids, 10, "worker processes to exit", interval=0.05)
    assert open_fds() == fds


@pytest.mark.slow
def test_dead_sumo_worker_is_a_clear_error_not_a_hang():
    from netmarl.envs import make
    from netmarl.envs.atsc.workers import WorkerError

    before = child_pids()
    try:
        env = make("atsc_grid", num_envs=2, episode_seconds=100, worker_timeout=30)
        env.reset(seed=3)
    except Exception as err:  # noqa: BLE001 - any SUMO start-up failure means: cannot test here
        pytest.skip(f"SUMO environments cannot be created on this machine: {err}")
    workers = sorted(child_pids() - before)
    assert len(workers) == 2
    os.kill(workers[1], signal.SIGKILL)  # libsumo runs inside the worker: SUMO dies with it
    actions = np.zeros((2, env.spec.n_agents), dtype=np.int64)
    t0 = time.monotonic()
    with pytest.raises(WorkerError, match=r"worker 1 \(episode seed \d+\).*died"):
        env.step(actions)
    assert time.monotonic() - t0 < 10  # noticed at once, not after the 30 s timeout
    env.close()
    wait_for(lambda: child_pids() == before, 10, "the other worker to be stopped", interval=0.05)


def failing_cacc_step(monkeypatch, fail_from: int, fail_until: int | None) -> None:
    """Make ``CACCEnv.step`` raise ``WorkerError`` on calls ``fail_from``..``fail_until``."""
    from netmarl.envs.atsc.workers import WorkerError
    from netmarl.envs.cacc import CACCEnv

    real_step, calls = CACCEnv.step, {"n": 0}

    def step(self, actions):
        calls["n"] += 1
        if calls["n"] >= fail_from and (fail_until is None or calls["n"] <= fail_until):
            raise WorkerError(f"ATSC worker 0 (episode seed 1) failed in step: injected {calls}")
        return real_step(self, actions)

    monkeypatch.setattr(CACCEnv, "step", step)


def test_a_simulator_failure_restarts_the_episodes_and_training_goes_on(tmp_path, capsys,
                                                                        monkeypatch):
    failing_cacc_step(monkeypatch, fail_from=75, fail_until=75)  # one failure in update 3
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "240", "--run-dir",
                           str(tmp_path / "r"), "--set", "log_test_episodes=false")
    assert code == 0, err
    assert "restarting the environment (restart 1, env step 60)" in err
    rows = (tmp_path / "r" / "train.csv").read_text().splitlines()
    header = rows[0].split(",")
    restarts = [int(r.split(",")[header.index("env_restarts")]) for r in rows[1:]]
    assert restarts[0] == 0 and restarts[-1] == 1
    state = RunDir(tmp_path / "r").load_checkpoint()
    assert state["counters"]["env_steps"] == 240 and state["counters"]["env_restarts"] == 1


def test_consecutive_simulator_failures_stop_with_a_clear_error(tmp_path, capsys, monkeypatch):
    failing_cacc_step(monkeypatch, fail_from=75, fail_until=None)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "240", "--run-dir",
                           str(tmp_path / "r"), "--set", "log_test_episodes=false",
                           "--set", "max_env_restarts=2")
    notes, error = err.strip().splitlines()[:-1], err.strip().splitlines()[-1]
    assert code == 2 and len(notes) == 2 and all("restarting" in n for n in notes)
    assert_one_line_error(code, error + "\n", "failed 3 times in a row at env step 60",
                          "max_env_restarts=2", "injected")
    assert RunDir(tmp_path / "r").latest_checkpoint() == RunDir(tmp_path / "r").checkpoint_path(60)


def test_an_old_train_csv_gets_the_env_restarts_column_on_resume(tmp_path, capsys):
    path = tiny_run(tmp_path, steps=120)
    csv_path = path / "train.csv"
    lines = csv_path.read_text().splitlines()
    old = [",".join(lines[0].split(",")[:-1])] + [r.rsplit(",", 1)[0] for r in lines[1:]]
    csv_path.write_text("\n".join(old) + "\n")  # as written before the column existed
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "180", "--run-dir", str(path))
    assert code == 0, err
    assert csv_path.read_text().splitlines()[0] == lines[0]


@pytest.mark.slow
def test_killed_sumo_worker_during_atsc_training_is_restarted(tmp_path, capsys):
    import threading

    before = child_pids()
    run = RunDir(tmp_path / "r")
    killed: list[int] = []

    def kill_one_worker() -> None:  # once the first episode is logged
        wait_for(lambda: run.train_csv.is_file() and
                 len(run.train_csv.read_text().splitlines()) > 1, 300, "a first episode",
                 interval=0.05)
        killed.append(sorted(child_pids() - before)[0])
        os.kill(killed[0], signal.SIGKILL)

    killer = threading.Thread(target=kill_one_worker, daemon=True)
    killer.start()
    code, _, err = run_cli(capsys, "train", "--scenario", "atsc_grid", "--algo", "ia2c",
                           "--envs", "2", "--steps", "400", "--no-progress",
                           "--run-dir", str(run.path), "--set", "env.episode_seconds=100",
                           "--set", "a2c.batch_size=20", "--set", "checkpoint_every=1")
    killer.join(timeout=10)
    if code == 2 and "SUMO" in err and not killed:
        pytest.skip(f"SUMO cannot run here: {err.strip()}")
    assert code == 0, err
    assert killed and "restarting the environment (restart 1" in err and "died" in err
    rows = run.train_csv.read_text().splitlines()
    assert rows[-1].split(",")[-1] == "1"  # env_restarts of the last episode
    assert run.load_checkpoint()["counters"]["env_steps"] == 400
    assert child_pids() == before


# ---------------------------------------------------------------------------------------------
# 6. concurrency: one trainer per run folder
# ---------------------------------------------------------------------------------------------


def test_second_trainer_on_the_same_run_folder_refuses(tmp_path):
    run = RunDir(tmp_path / "r")
    cmd = cli_command("train", *TINY, "--steps", "1000000", "--run-dir", str(run.path))
    first = spawn(cmd)
    try:
        wait_for(lambda: lock_holder(run) == first.pid, 120, "the first trainer's lock")
        second = spawn(cmd)
        _, err = second.communicate(timeout=120)
        assert_one_line_error(second.returncode, err, f"in use by PID {first.pid}",
                              str(run.path))
        assert first.poll() is None  # the first one trains on, undisturbed
    finally:
        first.kill()
        first.communicate(timeout=60)


# ---------------------------------------------------------------------------------------------
# 8. nothing lost: a missing config, stop signals, a full disk, which checkpoint is evaluated
# ---------------------------------------------------------------------------------------------


def test_checkpoints_without_a_config_are_refused_and_kept(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=180))
    before = {p.name: p.read_bytes() for p in run.checkpoints()}
    rows = run.train_csv.read_text()
    run.config_path.unlink()
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "240", "--run-dir", str(run.path))
    assert_one_line_error(code, err, "no config.yaml", "restore its config.yaml", "--fresh",
                          max(before))
    assert {p.name: p.read_bytes() for p in run.checkpoints()} == before
    assert run.train_csv.read_text() == rows
    code, out, _ = run_cli(capsys, "train", *TINY, "--steps", "60", "--run-dir", str(run.path),
                           "--fresh")
    assert code == 0 and "new run in" in out


def test_an_unreadable_config_names_the_way_out(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=60))
    run.config_path.write_text("seed: [unclosed\n")
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "120", "--run-dir", str(run.path))
    assert_one_line_error(code, err, "malformed YAML", "repair it to resume", "--fresh")


def test_every_start_says_whether_it_resumed(tmp_path, capsys):
    path = str(tmp_path / "run")
    code, out, _ = run_cli(capsys, "train", *TINY, "--steps", "60", "--run-dir", path)
    assert code == 0 and "netmarl train: new run in" in out and "(60 control steps)" in out
    code, out, _ = run_cli(capsys, "train", *TINY, "--steps", "100", "--run-dir", path)
    assert code == 0
    assert "resumed" in out and "from ckpt_0000000060.pt (step 60;" in out
    assert "100 control steps, trained to 120: whole updates of 30" in out


def test_a_budget_that_ends_mid_episode_says_where_atsc_stops():
    from types import SimpleNamespace

    from netmarl.envs.base import EnvSpec
    from netmarl.train import _budget_text

    cfg = resolve_config("cacc_catchup", "neurcomm", {"total_steps": 1500,
                                                       "a2c.batch_size": 120})
    spec = EnvSpec("atsc_like", ("a",), (1,), (2,), 5.0, 720, "sumo")
    trainer = SimpleNamespace(config=cfg, env=SimpleNamespace(spec=spec))  # no state_dict
    assert _budget_text(trainer) == ("1,500 control steps, trained to 2,160: whole updates of "
                                     "120 that end on an episode end (720 steps over the "
                                     "copies)")


@pytest.mark.parametrize("sig, code", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_stop_signal_finishes_the_update_and_checkpoints(tmp_path, sig, code):
    run = RunDir(tmp_path / "r")
    cmd = cli_command("train", *TINY, "--steps", "1000000", "--run-dir", str(run.path),
                      "--set", "checkpoint_every=100000")  # no periodic checkpoint
    proc = spawn(cmd)
    try:
        wait_for(lambda: logged_episodes(run) >= 2 or proc.poll() is not None, 180,
                 "two logged episodes")
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == code, err
    assert f"stopped by {sig.name}" in err and "the same command resumes" in err
    (ckpt,) = run.checkpoints()
    state = run.load_checkpoint(ckpt)
    assert state["counters"]["env_steps"] % 30 == 0 and state["counters"]["env_steps"] >= 120
    assert str(ckpt) in err


def test_a_second_stop_signal_exits_at_once(capsys):
    from netmarl.stopping import StopOnSignal

    now = [100.0]
    stop = StopOnSignal(clock=lambda: now[0])
    stop._handle(signal.SIGTERM, None)
    assert stop.signum == signal.SIGTERM
    now[0] += 0.5  # the same group-wide SIGTERM, passed on by a sweep: still one stop
    stop._handle(signal.SIGTERM, None)
    assert "second" not in capsys.readouterr().err
    now[0] += StopOnSignal.DUPLICATE_S
    with pytest.raises(SystemExit) as exit_info:
        stop._handle(signal.SIGTERM, None)
    assert exit_info.value.code == 143
    assert "second SIGTERM: stopping now" in capsys.readouterr().err

    stop = StopOnSignal(clock=lambda: now[0])
    stop._handle(signal.SIGINT, None)
    with pytest.raises(SystemExit) as exit_info:  # a second Ctrl-C is never a duplicate
        stop._handle(signal.SIGINT, None)
    assert exit_info.value.code == 130


def test_a_full_disk_is_one_line_and_keeps_the_last_checkpoint(tmp_path, capsys, monkeypatch):
    import errno

    import netmarl.runs.checkpoints as checkpoints

    path = tiny_run(tmp_path, steps=60)
    real_write = checkpoints.atomic_write

    def full_disk(target, write):
        if target.suffix == ".pt":
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        real_write(target, write)

    monkeypatch.setattr(checkpoints, "atomic_write", full_disk)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "120", "--run-dir", str(path))
    assert_one_line_error(code, err, "cannot write", "ckpt_0000000120.pt",
                          "No space left on device", "the previous checkpoint is kept")
    assert RunDir(path).load_checkpoint()["counters"]["env_steps"] == 60


def test_the_next_start_prunes_what_a_kill_left_beyond_keep_checkpoints(tmp_path, capsys,
                                                                        monkeypatch):
    import netmarl.train as training

    run = RunDir(tiny_run(tmp_path, steps=180))  # checkpoints at 60, 120, 180 (keep 3)
    extra = run.checkpoint_path(30)  # as a kill between a rename and the retention leaves it
    extra.write_bytes(run.checkpoint_path(60).read_bytes())
    (run.checkpoint_dir / ".tmp-ckpt_0000000240.pt.x").write_bytes(b"torn")
    seen = []

    def loop_that_crashes(trainer, run, *args):  # the restarted training dies at once
        seen.append([p.name for p in run.checkpoint_dir.iterdir()])
        raise RuntimeError("crashed before its first checkpoint")

    monkeypatch.setattr(training, "_loop", loop_that_crashes)
    code, _, err = run_cli(capsys, "train", *TINY, "--steps", "240", "--run-dir", str(run.path))
    assert code == 2 and "crashed" in err
    assert sorted(seen[0]) == [run.checkpoint_path(s).name for s in (60, 120, 180)]


def test_evaluate_names_its_checkpoint_and_the_ones_it_skipped(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=120))
    older, newest = run.checkpoints()[-2:]
    newest.write_bytes(b"garbage")
    code, out, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "2")
    assert code == 0
    assert f"skipped unreadable checkpoint {newest.name}" in err
    assert f"of {older.name} (step 60)" in out
    summary = load_yaml(str(run.eval_dir / "summary.json"))  # JSON is YAML
    assert summary["checkpoint"] == str(older) and summary["trained_steps"] == 60
    assert summary["checkpoint_sha256"] == hashlib.sha256(older.read_bytes()).hexdigest()


#: ``netmarl ARGS`` that SIGKILLs itself in the middle of writing eval/: ``write`` after half
#: of traffic.csv is written, ``rename`` right after the previous eval/ is renamed aside
KILLED_EVALUATE = ("import os, signal, sys\n"
                   "import netmarl.evaluate as ev\n"
                   "mode = sys.argv[1]\n"
                   "real_rows, real_rename = ev.write_rows, os.rename\n"
                   "def write_rows(path, rows):\n"
                   "    if mode == 'write' and path.name == 'traffic.csv':\n"
                   "        real_rows(path, rows[: len(rows) // 2])\n"
                   "        os.kill(os.getpid(), signal.SIGKILL)\n"
                   "    real_rows(path, rows)\n"
                   "def rename(src, dst):\n"
                   "    real_rename(src, dst)\n"
                   "    if mode == 'rename' and os.path.basename(src) == 'eval':\n"
                   "        os.kill(os.getpid(), signal.SIGKILL)\n"
                   "ev.write_rows, os.rename = write_rows, rename\n"
                   "from netmarl.cli import main\n"
                   "sys.exit(main(sys.argv[2:]))\n")


def eval_files(run: RunDir) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(run.eval_dir.iterdir())}


@pytest.mark.parametrize("moment", ["write", "rename"])
def test_kill_9_during_evaluate_leaves_the_previous_evaluation_whole(tmp_path, capsys, moment):
    run = RunDir(tiny_run(tmp_path, steps=60))
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "3")
    assert code == 0, err
    before = eval_files(run)
    proc = spawn([sys.executable, "-c", KILLED_EVALUATE, moment, "evaluate", str(run.path),
                  "--episodes", "2"])
    proc.communicate(timeout=120)
    assert proc.returncode == -signal.SIGKILL
    if moment == "write":  # the new files were only ever in a folder beside eval/
        assert eval_files(run) == before
    else:  # killed between the two renames: eval/ is missing, never mixed
        assert not run.eval_dir.exists()
        code, out, err = run_cli(capsys, "report", str(tmp_path), "--out",
                                 str(tmp_path / "report.md"))
        assert code == 0 and "not evaluated" in (tmp_path / "report.md").read_text()
    assert [p.name for p in run.path.glob(".tmp-eval.*")]  # the killed write's leftovers
    code, _, err = run_cli(capsys, "evaluate", str(run.path), "--episodes", "2")
    assert code == 0, err
    assert not list(run.path.glob(".tmp-eval.*"))  # cleaned up by the next evaluation
    summary = load_yaml(str(run.eval_dir / "summary.json"))
    traffic_rows = len((run.eval_dir / "traffic.csv").read_text().splitlines()) - 1
    assert summary["episodes"] == 2 and summary["rows"]["traffic.csv"] == traffic_rows
    assert len((run.eval_dir / "episodes.csv").read_text().splitlines()) == 3


def test_an_eval_folder_whose_files_disagree_is_refused(tmp_path, capsys):
    run = RunDir(tiny_run(tmp_path, steps=60))
    assert run_cli(capsys, "evaluate", str(run.path), "--episodes", "3")[0] == 0
    good = eval_files(run)
    torn = {  # each as a kill -9 of an evaluate that wrote file by file would leave it
        "traffic.csv": good["traffic.csv"][: len(good["traffic.csv"]) // 3],
        "episodes.csv": b"\n".join(good["episodes.csv"].split(b"\n")[:2]) + b"\n",
    }
    for name, needle in (("traffic.csv", "traffic.csv"), ("episodes.csv", "episodes.csv has 1")):
        for path, data in good.items():
            (run.eval_dir / path).write_bytes(data)
        (run.eval_dir / name).write_bytes(torn[name])
        for command in ("report", "plot"):
            out = tmp_path / f"out-{command}"
            code, _, err = run_cli(capsys, command, str(tmp_path), "--out", str(out))
            assert_one_line_error(code, err, str(run.eval_dir), needle, "evaluate the run again")
    (run.eval_dir / "summary.json").unlink()  # results files without their summary
    code, _, err = run_cli(capsys, "report", str(tmp_path), "--out", str(tmp_path / "r.md"))
    assert_one_line_error(code, err, "without a summary.json")


def test_report_plot_and_export_write_temp_names_and_rename(tmp_path, capsys, monkeypatch):
    from matplotlib.figure import Figure

    import netmarl.experiments.collect as collect

    run = RunDir(tiny_run(tmp_path, "runs/r", steps=60))
    assert run_cli(capsys, "evaluate", str(run.path), "--episodes", "2")[0] == 0

    def dies_half_way(self, fname, **kwargs):
        Path(fname).write_bytes(b"")  # a file begun under its (temp) name, then a crash
        raise OSError("disk went away")

    monkeypatch.setattr(Figure, "savefig", dies_half_way)
    code, _, err = run_cli(capsys, "plot", str(tmp_path / "runs"), "--out", str(tmp_path / "f"))
    assert code == 2 and "disk went away" in err
    assert not [p for p in (tmp_path / "f").iterdir()]  # no empty PNG under any name

    real_writer = collect.csv.DictWriter

    class DiesAfterTheHeader(real_writer):
        def writerows(self, rows):
            raise OSError("disk went away")

    monkeypatch.setattr(collect.csv, "DictWriter", DiesAfterTheHeader)
    code, _, err = run_cli(capsys, "report", str(tmp_path / "runs"), "--out",
                           str(tmp_path / "report.md"), "--export-csv", str(tmp_path / "csv"))
    assert code == 2 and "disk went away" in err
    assert not list((tmp_path / "csv").iterdir()) and not (tmp_path / "report.md").exists()
    monkeypatch.undo()
    code, _, err = run_cli(capsys, "report", str(tmp_path / "runs"), "--out",
                           str(tmp_path / "report.md"), "--export-csv", str(tmp_path / "csv"))
    assert code == 0, err
    assert (tmp_path / "csv" / "runs.csv").read_text().count("\n") == 2
    assert not list(tmp_path.rglob(".tmp-*"))


@pytest.mark.parametrize("command", ["report", "plot"])
def test_report_and_plot_on_a_root_without_runs(tmp_path, capsys, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "empty").mkdir()
    args = [command, str(tmp_path / "empty"), "--out", str(tmp_path / "out")]
    code, _, err = run_cli(capsys, *args)
    assert_one_line_error(code, err, "holds no runs")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty"]


def test_a_killed_worker_is_named_by_its_signal():
    from netmarl.envs.atsc.workers import _exit_text

    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    proc.send_signal(signal.SIGKILL)
    assert _exit_text(proc) == "killed by signal 9 (SIGKILL)"
    done = subprocess.Popen([sys.executable, "-c", "raise SystemExit(3)"])
    assert _exit_text(done) == "exit code 3"


@pytest.mark.slow
@pytest.mark.parametrize("to_group", [False, True], ids=["to-sweep", "to-process-group"])
def test_a_stopped_sweep_passes_the_stop_to_its_workers(tmp_path, to_group):
    """Seed 1 is already queued to the one worker when the stop comes (the pool hands out a
    task ahead); it must not start. A SIGTERM to the whole process group (a scheduler's stop)
    reaches the training twice, directly and from the sweep: one stop, with a checkpoint. (The
    two often arrive before the training's handler runs and count once anyway;
    test_a_second_stop_signal_exits_at_once checks the case where they do not.)"""
    root = tmp_path / "sweep"
    cmd = cli_command("sweep", "--root", str(root), "--scenarios", "cacc_catchup", "--algos",
                      "neurcomm", "--seeds", "0,1", "--workers", "1", "--steps", "1000000",
                      "--no-progress",
                      *[a for pair in zip(["--set"] * 4, ["checkpoint_every=100000",
                                                          "env.episode_seconds=6",
                                                          "env.done_granularity=30",
                                                          "a2c.batch_size=30"]) for a in pair])
    run = RunDir(root / "cacc_catchup" / "neurcomm" / "seed0")
    proc = spawn(cmd, new_session=to_group)
    try:
        wait_for(lambda: logged_episodes(run) >= 2 or proc.poll() is not None, 240,
                 "the sweep's first episodes")
        if to_group:
            os.killpg(proc.pid, signal.SIGTERM)
        else:
            proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "asking the running points to checkpoint" in err
    assert "without a checkpoint" not in err
    (ckpt,) = run.checkpoints()  # written at the stop: periodic checkpoints are off
    assert run.load_checkpoint(ckpt)["counters"]["env_steps"] >= 120
    assert not (root / "cacc_catchup" / "neurcomm" / "seed1").exists(), err
