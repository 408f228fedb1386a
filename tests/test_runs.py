"""Run folders: atomic checkpoints, retention, safe loading, RNG, locks, config and logs."""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from netmarl import runs
from netmarl.runs import (
    CheckpointError,
    CsvLog,
    RunDir,
    RunDirError,
    RunLockedError,
    ScalarLog,
    checkpoints,
    resolve_under,
    rng_state,
    set_rng_state,
)


@pytest.fixture
def run(tmp_path: Path) -> RunDir:
    return RunDir.standard(tmp_path / "runs", "cacc_catchup", "imagcomm", seed=3).create()


class Custom:
    """An arbitrary class: weights_only loading must refuse to unpickle it."""


# ---------------------------------------------------------------------------------------------
# Layout and path safety
# ---------------------------------------------------------------------------------------------


def test_standard_layout(tmp_path: Path, run: RunDir) -> None:
    assert run.path == (tmp_path / "runs" / "cacc_catchup" / "imagcomm" / "seed3").resolve()
    for folder in (run.tb_dir, run.checkpoint_dir, run.eval_dir):
        assert folder.is_dir() and folder.parent == run.path
    assert run.config_path.name == "config.yaml" and run.train_csv.name == "train.csv"
    assert not run.exists


@pytest.mark.parametrize("bad", ["../outside", "a/../../outside", "/etc"])
def test_path_escape_rejected(tmp_path: Path, bad: str) -> None:
    with pytest.raises(RunDirError, match="outside the run root") as info:
        RunDir(bad, root=tmp_path / "root")
    assert "\n" not in str(info.value)


def test_symlink_escape_rejected(tmp_path: Path) -> None:
    root = tmp_path / "root"
    root.mkdir()
    (root / "link").symlink_to(tmp_path)
    with pytest.raises(RunDirError, match="outside the run root"):
        resolve_under(root, "link/elsewhere")
    assert resolve_under(root, "a/../b") == (root / "b").resolve()


@pytest.mark.parametrize(
    "scenario, algo, seed",
    [("..", "ia2c", 0), ("a/b", "ia2c", 0), ("cacc", "", 0), ("cacc", "ia2c", -1)],
)
def test_standard_rejects_bad_names(tmp_path: Path, scenario: str, algo: str, seed: int) -> None:
    with pytest.raises(RunDirError):
        RunDir.standard(tmp_path, scenario, algo, seed)


def test_unwritable_folder_under_a_file(tmp_path: Path) -> None:
    blocker = tmp_path / "plain_file"
    blocker.write_text("not a folder")
    with pytest.raises(RunDirError, match="cannot create run folder") as info:
        RunDir(blocker / "run").create()
    assert str(blocker / "run") in str(info.value) and "\n" not in str(info.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="chmod does not bind for root")
def test_unwritable_folder_chmod(tmp_path: Path) -> None:
    parent = tmp_path / "ro"
    parent.mkdir()
    parent.chmod(0o500)
    try:
        with pytest.raises(RunDirError, match=str(parent / "run")):
            RunDir(parent / "run").create()
    finally:
        parent.chmod(0o700)


# ---------------------------------------------------------------------------------------------
# Checkpoints
# ---------------------------------------------------------------------------------------------


def test_checkpoint_round_trip_of_a_training_state(run: RunDir) -> None:
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.RMSprop(model.parameters(), lr=1e-3, alpha=0.99, eps=1e-5)
    model(torch.ones(4, 3)).sum().backward()
    opt.step()
    state = {
        "model": model.state_dict(),
        "optim": opt.state_dict(),
        "step": 7,
        "episode": 2,
        "name": "x",
        "hist": [1.5, None, (1, 2)],
        "rng": rng_state(np.random.default_rng(0)),
    }
    path = run.save_checkpoint(state, step=7)
    assert path.name == "ckpt_0000000007.pt" and run.latest_checkpoint() == path
    loaded = run.load_checkpoint()
    torch.testing.assert_close(loaded["model"]["weight"], model.weight.detach())
    fresh = torch.optim.RMSprop(torch.nn.Linear(3, 2).parameters(), lr=1e-3)
    fresh.load_state_dict(loaded["optim"])
    assert loaded["step"] == 7 and loaded["name"] == "x" and loaded["hist"][0] == 1.5


def test_save_refuses_non_plain_values(run: RunDir) -> None:
    with pytest.raises(CheckpointError, match=r"state\.opt\.lr is a numpy float64.*float\(\)"):
        run.save_checkpoint({"opt": {"lr": np.float64(0.1)}}, step=1)
    with pytest.raises(CheckpointError, match="Custom"):
        run.save_checkpoint({"x": [Custom()]}, step=1)
    assert run.checkpoints() == []


def test_crash_in_torch_save_leaves_previous_checkpoint(run: RunDir, monkeypatch) -> None:
    first = run.save_checkpoint({"step": 1}, step=1)

    def torn_save(obj, f, *args, **kwargs):
        f.write(b"PK\x03\x04 half a zip archive")
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(torch, "save", torn_save)
    with pytest.raises(KeyboardInterrupt):
        run.save_checkpoint({"step": 2}, step=2)
    assert sorted(p.name for p in run.checkpoint_dir.iterdir()) == [first.name]
    assert run.latest_checkpoint() == first and run.load_checkpoint()["step"] == 1


def test_crash_in_replace_leaves_no_partial_file(run: RunDir, monkeypatch) -> None:
    first = run.save_checkpoint({"step": 1}, step=1)

    def failing_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(RunDirError, match="No space left"):
        run.save_checkpoint({"step": 2}, step=2)
    monkeypatch.undo()
    assert [p.name for p in run.checkpoint_dir.iterdir()] == [first.name]
    assert run.load_checkpoint()["step"] == 1


def test_latest_ignores_temp_files_and_next_save_removes_them(run: RunDir) -> None:
    run.save_checkpoint({"step": 5}, step=5)
    stale = run.checkpoint_dir / ".tmp-ckpt_0000000009.pt.abc123"  # left by a kill -9
    stale.write_bytes(b"partial")
    (run.checkpoint_dir / "ckpt_9.pt").write_bytes(b"not our name pattern")
    assert run.latest_checkpoint() == run.checkpoint_path(5)
    run.save_checkpoint({"step": 6}, step=6)
    assert not stale.exists() and run.latest_checkpoint() == run.checkpoint_path(6)


def test_retention_keeps_newest(run: RunDir) -> None:
    for step in (10, 20, 30, 40, 50):
        run.save_checkpoint({"step": step}, step=step, keep=3)
    assert run.checkpoints() == [run.checkpoint_path(s) for s in (30, 40, 50)]
    run.save_checkpoint({"step": 60}, step=60, keep=1)
    assert run.checkpoints() == [run.checkpoint_path(60)]


def test_save_after_resuming_earlier_drops_abandoned_newer(run: RunDir) -> None:
    for step in (10, 20, 30):
        run.save_checkpoint({"step": step}, step=step, keep=5)
    run.save_checkpoint({"step": 15}, step=15, keep=5)
    assert run.checkpoints() == [run.checkpoint_path(10), run.checkpoint_path(15)]


def test_corrupted_checkpoint_and_fallback(run: RunDir) -> None:
    good = run.save_checkpoint({"step": 1}, step=1, keep=5)
    truncated = run.save_checkpoint({"step": 2, "w": torch.zeros(1000)}, step=2, keep=5)
    garbage = run.save_checkpoint({"step": 3}, step=3, keep=5)
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])
    garbage.write_bytes(b"\x00" * 64)
    with pytest.raises(CheckpointError, match=garbage.name) as info:
        run.load_checkpoint()
    assert "\n" not in str(info.value)
    with pytest.raises(CheckpointError, match=truncated.name):
        run.load_checkpoint(truncated)
    result = run.load_latest_valid()
    assert result is not None and result.path == good and result.state == {"step": 1}
    assert [p for p, _ in result.skipped] == [garbage, truncated]
    good.write_bytes(b"")
    with pytest.raises(CheckpointError, match="loads"):
        run.load_latest_valid()


def test_no_checkpoint(run: RunDir) -> None:
    assert run.latest_checkpoint() is None and run.load_latest_valid() is None
    with pytest.raises(CheckpointError, match="no checkpoint"):
        run.load_checkpoint()
    with pytest.raises(CheckpointError, match="does not exist"):
        run.load_checkpoint(run.checkpoint_path(4))


def test_weights_only_refuses_pickled_objects(run: RunDir) -> None:
    path = run.checkpoint_path(8)
    torch.save({"step": 8, "payload": Custom()}, path)  # raw torch.save, bypassing the check
    with pytest.raises(CheckpointError, match=path.name) as info:
        run.load_checkpoint(path)
    assert "refuses (Unsupported global: GLOBAL" in str(info.value) and "Custom" in str(info.value)
    assert "\n" not in str(info.value)
    torch.save([1, 2], run.checkpoint_path(9))
    with pytest.raises(CheckpointError, match="not a dict"):
        run.load_checkpoint()


# ---------------------------------------------------------------------------------------------
# RNG states
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("bit_generator", [np.random.PCG64, np.random.MT19937, np.random.Philox])
def test_rng_round_trip_through_checkpoint(run: RunDir, bit_generator) -> None:
    np_rng = np.random.Generator(bit_generator(123))
    gen, py_rng = torch.Generator().manual_seed(7), random.Random(5)
    np_rng.normal(size=3), torch.rand(3, generator=gen), py_rng.random()  # advance past the seed
    run.save_checkpoint({"rng": rng_state(np_rng, gen, py_rng)}, step=1)
    expected = (
        np_rng.integers(0, 2**62, size=4),
        torch.rand(4, generator=gen),
        torch.rand(4),
        [py_rng.random() for _ in range(3)],
    )

    np_new = np.random.Generator(bit_generator(999))
    gen_new, py_new = torch.Generator().manual_seed(999), random.Random(999)
    torch.manual_seed(999)
    set_rng_state(run.load_checkpoint()["rng"], np_new, gen_new, py_new)
    np.testing.assert_array_equal(np_new.integers(0, 2**62, size=4), expected[0])
    torch.testing.assert_close(torch.rand(4, generator=gen_new), expected[1])
    torch.testing.assert_close(torch.rand(4), expected[2])
    assert [py_new.random() for _ in range(3)] == expected[3]


def test_set_rng_state_requires_the_captured_entry() -> None:
    with pytest.raises(CheckpointError, match="numpy"):
        set_rng_state(rng_state(torch_global=False), np_rng=np.random.default_rng(0))


# ---------------------------------------------------------------------------------------------
# Locking
# ---------------------------------------------------------------------------------------------

#: hold the lock until killed: the child waits on its stdin, which the test never writes or
#: closes before the kill, so no timing on a loaded machine can make it let go early
HOLDER = textwrap.dedent(
    """
    import sys
    from netmarl.runs import RunDir
    run = RunDir(sys.argv[1])
    run.acquire()
    print("locked", flush=True)
    sys.stdin.read()
    """
)


def test_lock_held_by_another_process_then_killed(run: RunDir) -> None:
    env = {**os.environ, "PYTHONPATH": str(Path(runs.__file__).parents[2])}
    child = subprocess.Popen([sys.executable, "-c", HOLDER, str(run.path)], env=env,
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "locked"
        with pytest.raises(RunLockedError, match=f"in use by PID {child.pid}") as info:
            run.acquire()
        assert str(run.lock_path) in str(info.value) and not run.locked
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait() == -signal.SIGKILL  # SIGKILL cannot be caught: wait needs no limit
    finally:
        _reap(child)
    with run.lock():  # flock died with the process: no stale lock
        assert run.locked and f"pid={os.getpid()}" in run.lock_path.read_text()
    assert not run.locked


def _reap(child: subprocess.Popen) -> None:
    """Kill ``child`` if it still runs and close its pipe (test clean-up)."""
    if child.poll() is None:
        child.kill()
        child.wait()
    for pipe in (child.stdin, child.stdout):
        if pipe is not None:
            pipe.close()


#: save checkpoints 0, 1, 2, ... with keep=3 and SIGKILL the writer at one moment of the
#: save of step 5: before the rename of its temp file, or after the rename but before the
#: retention that deletes the oldest (the moment that leaves the most files)
KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sys, torch
    from netmarl.runs import RunDir
    run, moment = RunDir(sys.argv[1]), sys.argv[2]
    real_replace, real_prune = os.replace, RunDir._prune
    def replace(src, dst):
        if moment == "before-rename" and str(dst).endswith("ckpt_0000000005.pt"):
            os.kill(os.getpid(), signal.SIGKILL)
        real_replace(src, dst)
    def prune(self, written, step, keep):
        if moment == "before-retention" and step == 5:
            os.kill(os.getpid(), signal.SIGKILL)
        real_prune(self, written, step, keep)
    os.replace, RunDir._prune = replace, prune
    run.acquire()
    for step in range(10):
        run.save_checkpoint({"step": step, "w": torch.full((1000,), float(step))}, step, keep=3)
    """
)


@pytest.mark.parametrize("moment, left", [("before-rename", [2, 3, 4]),
                                          ("before-retention", [2, 3, 4, 5])])
def test_kill_9_during_checkpoint_writes_leaves_only_complete_files(run: RunDir, moment: str,
                                                                    left: list[int]) -> None:
    """The guarantee: after a kill at any moment, only complete checkpoints are listed, at
    most ``keep + 1`` of them (a kill between the rename and the retention), and the next
    start (:meth:`RunDir.apply_retention`, called by every training start) prunes them back
    to ``keep`` and removes the torn write's temp file."""
    env = {**os.environ, "PYTHONPATH": str(Path(runs.__file__).parents[2])}
    child = subprocess.run([sys.executable, "-c", KILLED_WRITER, str(run.path), moment],
                           env=env, timeout=600, capture_output=True, text=True)
    assert child.returncode == -signal.SIGKILL, child.stderr
    assert [checkpoints._checkpoint_step(p) for p in run.checkpoints()] == left
    assert len(run.checkpoints()) <= 3 + 1
    assert bool(list(run.checkpoint_dir.glob(".tmp-*"))) == (moment == "before-rename")
    for path in run.checkpoints():
        state = run.load_checkpoint(path)
        assert bool((state["w"] == state["step"]).all())
    result = run.load_latest_valid()
    assert result is not None and result.skipped == ()
    with run.lock():
        run.apply_retention(keep=3)
    assert [checkpoints._checkpoint_step(p) for p in run.checkpoints()] == left[-3:]
    assert not list(run.checkpoint_dir.glob(".tmp-*"))


def test_a_replaced_folder_holds_its_lock_until_it_is_in_place(tmp_path: Path) -> None:
    """Writers of one ``eval/`` take turns: while one fills its new folder, the folder's lock
    is taken (another writer would wait on it), and released once the folder is in place."""
    target = tmp_path / "eval"
    lock_file = tmp_path / ".eval.lock"
    with runs.replaced_folder(target) as new:
        (new / "summary.json").write_text("{}")
        assert not runs.FileLock(lock_file).acquire()
        assert not target.exists()
    assert (target / "summary.json").read_text() == "{}"
    other = runs.FileLock(lock_file)
    assert other.acquire()
    other.release()


def test_second_rundir_in_same_process_is_refused(run: RunDir) -> None:
    other = RunDir(run.path)
    with run.lock():
        with pytest.raises(RunLockedError, match=f"PID {os.getpid()}"):
            other.acquire()
        with pytest.raises(RuntimeError, match="already holds"):
            run.acquire()
    with other.lock():
        pass


def test_clear_needs_the_lock(run: RunDir) -> None:
    run.write_config({"a": 1})
    run.save_checkpoint({"step": 1}, step=1)
    (run.path / "notes.txt").write_text("keep me")
    with pytest.raises(RuntimeError, match="lock"):
        run.clear()
    with run.lock():
        run.clear()
    assert not run.exists and run.latest_checkpoint() is None and run.checkpoint_dir.is_dir()
    assert (run.path / "notes.txt").exists()


# ---------------------------------------------------------------------------------------------
# Config
# ---------------------------------------------------------------------------------------------

CONFIG = {
    "scenario": "cacc_catchup",
    "seed": 3,
    "total_steps": 1000,
    "algo": {"name": "imagcomm", "lr": 0.0005, "hidden": (64, 64)},
}


def test_config_round_trip_and_order(run: RunDir) -> None:
    run.write_config(CONFIG)
    text = run.config_path.read_text()
    assert text.index("scenario") < text.index("seed") < text.index("algo")
    assert run.exists and run.read_config()["algo"] == {**CONFIG["algo"], "hidden": [64, 64]}
    run.check_config_matches(CONFIG)
    run.check_config_matches({**CONFIG, "total_steps": 5000})


def test_config_mismatch_names_keys(run: RunDir) -> None:
    run.write_config(CONFIG)
    changed = {**CONFIG, "seed": 4, "algo": {**CONFIG["algo"], "lr": 0.001, "extra": True}}
    with pytest.raises(RunDirError) as info:
        run.check_config_matches(changed)
    msg = str(info.value)
    assert "algo.lr: 0.0005 in the run folder vs 0.001 now" in msg
    assert "seed: 3 in the run folder vs 4 now" in msg
    assert "algo.extra: missing in the run folder vs True now" in msg and "\n" not in msg
    run.check_config_matches(changed, ignore={"seed", "algo"})


def test_config_bad_inputs(run: RunDir) -> None:
    with pytest.raises(RunDirError, match="algo.device"):
        run.write_config({"algo": {"device": torch.device("cpu")}})
    with pytest.raises(RunDirError, match="cannot read"):
        run.read_config()
    run.config_path.write_text("a: [1, 2\nb: 3\n")
    with pytest.raises(RunDirError, match=r"malformed YAML .*line") as info:
        run.read_config()
    assert "\n" not in str(info.value)
    run.config_path.write_text('x: !!python/object/apply:os.system ["echo pwned"]\n')
    with pytest.raises(RunDirError, match="malformed YAML"):
        run.read_config()
    run.config_path.write_text("- 1\n- 2\n")
    with pytest.raises(RunDirError, match="not a mapping"):
        run.read_config()


# ---------------------------------------------------------------------------------------------
# Logs
# ---------------------------------------------------------------------------------------------

FIELDS = ["episode", "env_steps", "reward"]


def _episodes(path: Path) -> list[str]:
    return [line.split(",")[0] for line in path.read_text().splitlines()[1:]]


def test_csv_rows_are_flushed_and_checked(run: RunDir) -> None:
    log = CsvLog(run.train_csv, FIELDS)
    log.write({"episode": 1, "env_steps": 100, "reward": -3.5})
    assert run.train_csv.read_text() == "episode,env_steps,reward\n1,100,-3.5\n"  # before close
    log.write({"episode": 2})
    with pytest.raises(ValueError, match="unknown fields.*'rewrd'"):
        log.write({"episode": 3, "rewrd": 1.0})
    log.close()
    assert run.train_csv.read_text().endswith("2,,\n")
    with pytest.raises(ValueError, match="has columns"):
        CsvLog(run.train_csv, ["episode", "reward"])


def test_csv_resume_drops_later_rows_and_torn_line(run: RunDir) -> None:
    with CsvLog(run.train_csv, FIELDS) as log:
        for ep in range(1, 7):
            log.write({"episode": ep, "env_steps": 100 * ep, "reward": -ep})
    with open(run.train_csv, "a") as fh:
        fh.write("7,70")  # a write cut short by kill -9
    with CsvLog.resume(run.train_csv, FIELDS, keep_until=4) as log:
        assert _episodes(run.train_csv) == ["1", "2", "3", "4"]
        for ep in (5, 6):
            log.write({"episode": ep, "env_steps": 100 * ep, "reward": -ep})
    assert _episodes(run.train_csv) == ["1", "2", "3", "4", "5", "6"]
    assert not list(run.path.glob(".tmp-*"))


def test_csv_open_drops_torn_tail_and_resume_of_missing_file(run: RunDir) -> None:
    run.train_csv.write_text("episode,env_steps,reward\n1,100,-1\n2,2")
    CsvLog(run.train_csv, FIELDS).close()
    assert _episodes(run.train_csv) == ["1"]
    run.train_csv.write_text("episode,env_st")  # killed while writing the header
    CsvLog(run.train_csv, FIELDS).close()
    assert run.train_csv.read_text() == "episode,env_steps,reward\n"
    fresh = run.path / "other.csv"
    CsvLog.resume(fresh, FIELDS, keep_until=10).close()
    assert fresh.read_text() == "episode,env_steps,reward\n"
    with pytest.raises(ValueError, match="not one of the fieldnames"):
        CsvLog.resume(fresh, FIELDS, keep_until=1, key="update")


def test_scalar_log_writes_events(run: RunDir) -> None:
    with ScalarLog(run.tb_dir) as log:
        assert log.enabled
        log.scalars(10, reward=-1.0, **{"loss/policy": 0.5}, skipped=None)
    assert any(p.name.startswith("events.out.tfevents") for p in run.tb_dir.iterdir())


def test_scalar_log_degrades_without_tensorboard(run: RunDir, monkeypatch) -> None:
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)
    with pytest.warns(RuntimeWarning, match="TensorBoard logging disabled"):
        log = ScalarLog(run.tb_dir)
    log.scalars(1, reward=1.0)
    log.close()
    assert not log.enabled and list(run.tb_dir.iterdir()) == []


def test_files_written_whole_get_the_permissions_a_plain_write_would(run: RunDir,
                                                                      tmp_path: Path) -> None:
    """Atomic writes go through temp files (0600) and folders (0700); what they leave under the
    final names is readable as a plain ``open`` / ``mkdir`` would make it under the umask."""
    from netmarl.runs import replaced_file, replaced_folder

    old = os.umask(0o022)
    try:
        with replaced_file(tmp_path / "table.csv") as tmp:
            tmp.write_text("a,b\n")
        with replaced_folder(tmp_path / "eval") as new:
            (new / "summary.json").write_text("{}")
        checkpoint = run.save_checkpoint({"step": 1}, step=1)
    finally:
        os.umask(old)
    assert (tmp_path / "table.csv").stat().st_mode & 0o777 == 0o644
    assert (tmp_path / "eval").stat().st_mode & 0o777 == 0o755
    assert (tmp_path / "eval" / "summary.json").stat().st_mode & 0o777 == 0o644
    assert checkpoint.stat().st_mode & 0o777 == 0o644
