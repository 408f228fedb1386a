"""Experiment tooling: sweep expansion and executors (local pool, real local Ray), figures,
report statistics and tables."""

from __future__ import annotations

import csv
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from netmarl.cli import main
from netmarl.config import ConfigError
from netmarl.experiments.runner import run_sweep
from netmarl.experiments.sweep import SweepSpec, expand, load_spec, point_state
from netmarl.runconfig import resolve_config
from netmarl.train import train

TINY = {"a2c.batch_size": 30, "env.episode_seconds": 6.0, "env.done_granularity": 30}


def tiny_spec(root: Path, **extra) -> SweepSpec:
    """2 algorithms x 2 seeds, plus a 2-value alpha grid on ImagComm (alpha 1 = the preset)."""
    fields = dict(root=str(root), scenarios=["cacc_catchup"], algos=["ia2c", "imagcomm"],
                  seeds=[0, 1], steps=180, overrides=dict(TINY),
                  grid={"protocol.imag_weight": [1.0, 10.0]}, grid_algos=["imagcomm"],
                  eval_episodes=3, workers=2)
    fields.update(extra)
    return load_spec(None, **fields)


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def checkpoint_mtimes(root: Path) -> dict[str, int]:
    return {str(p): p.stat().st_mtime_ns for p in root.rglob("ckpt_*.pt")}


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """The tiny sweep, run once through the local pool (2 spawned workers)."""
    root = tmp_path_factory.mktemp("sweep")
    spec = tiny_spec(root)
    rows = run_sweep(spec, expand(spec), progress=False)
    assert [r["status"] for r in rows] == ["ok"] * 6, rows
    return root


# ------------------------------------------------------------------------------ expansion
def test_expansion_is_the_cartesian_product_with_safe_distinct_folders(tmp_path):
    spec = tiny_spec(tmp_path, grid={"protocol.imag_weight": [0.01, 1, 100]},
                     scenarios=["cacc_catchup", "cacc_slowdown"])
    points = expand(spec)
    # 2 scenarios x (ia2c + 3 imagcomm grid values) x 2 seeds
    assert len(points) == 2 * 4 * 2
    names = {p.name for p in points}
    assert len(names) == len(points)
    assert "cacc_slowdown/imagcomm__imag_weight=0.01/seed1" in names
    assert "cacc_catchup/imagcomm/seed0" in names  # alpha = 1 is the preset: the plain folder
    assert "cacc_catchup/imagcomm__imag_weight=100/seed0" in names
    assert all(p.total_steps == 180 and len(p.eval_seeds) == 3 for p in points)
    assert {p.grid.get("protocol.imag_weight") for p in points if p.algo == "ia2c"} == {None}
    assert all(p.overrides["seed"] == p.seed for p in points)


def test_expansion_from_a_sweep_file_and_flags_agree(tmp_path):
    path = tmp_path / "sweep.yaml"
    path.write_text(f"root: {tmp_path}\nscenarios: [cacc_catchup]\nalgos: [ia2c, imagcomm]\n"
                    "seeds: [0, 1]\nsteps: 180\noverrides:\n  a2c.batch_size: 30\n"
                    "  env.episode_seconds: 6.0\n  env.done_granularity: 30\n"
                    "grid: {protocol.imag_weight: [1.0, 10.0]}\ngrid_algos: [imagcomm]\n"
                    "eval_episodes: 3\nworkers: 2\n")
    assert expand(load_spec(str(path))) == expand(tiny_spec(tmp_path))


COMMITTED_SWEEPS = sorted((Path(__file__).parents[1] / "results" / "sweeps").glob("*.yaml"))


@pytest.mark.parametrize("path", COMMITTED_SWEEPS, ids=lambda p: p.name)
def test_committed_sweep_files_load_and_expand(path):
    """The sweep files the results README tells users to run stay valid as the schema moves."""
    spec = load_spec(str(path))
    points = expand(spec)
    grid_size = math.prod(len(v) for v in spec.grid.values()) if spec.grid else 1
    gridded = spec.grid_algos or spec.algos
    per_scenario_seed = sum(grid_size if a in gridded else 1 for a in spec.algos)
    assert len(points) == len(spec.scenarios) * len(spec.seeds) * per_scenario_seed
    assert len({p.run_dir for p in points}) == len(points)  # one folder per point


def test_there_are_committed_sweep_files():
    assert len(COMMITTED_SWEEPS) >= 4


@pytest.mark.parametrize("text, message", [
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\ngrid: {}\n", "grid is empty"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\ngrid: {protocol.imag_weight: []}\n",
     "has no values"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\noverrides: {protocol.imag_weight: 1}\n"
     "grid: {protocol.imag_weight: [1, 10]}\n", "both a fixed override and a grid key"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\nbogus: 1\n", "unknown key 'bogus'"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\noverrides: {a2c.lrr: 1}\n",
     "--set a2c.lrr: unknown key; did you mean a2c.lr?"),
    ("scenarios: [cacc_catchup]\nalgos: [ia2c]\ngrid: {protocol.imag_weight: [1, 10]}\n",
     "protocol (ia2c) takes no options"),
    ("scenarios: [cacc_catchup\nalgos: [ia2c]\n", "malformed YAML"),
    ("scenarios: [cacc_catchup]\nalgos: [nope]\n", "unknown algorithm 'nope'"),
    ("scenarios: [cacc_catchup]\nalgos: [ia2c]\ngrid_algos: [ia2c]\n", "without a grid"),
])
def test_bad_sweep_files_are_one_line_errors(tmp_path, capsys, text, message):
    path = tmp_path / "bad.yaml"
    path.write_text(f"root: {tmp_path}\n" + text)
    assert main(["sweep", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1, err
    assert not (tmp_path / "cacc_catchup").exists()  # nothing started


def test_a_sweep_needs_scenarios_and_algos():
    with pytest.raises(ConfigError, match="scenarios and algos"):
        load_spec(None, algos=["ia2c"])


# ------------------------------------------------------------------------------ local pool
def test_local_sweep_writes_runs_and_results(swept):
    rows = read_csv(swept / "sweep_results.csv")
    assert len(rows) == 6
    assert {r["label"] for r in rows} == {"ia2c", "imagcomm", "imagcomm__imag_weight=10"}
    assert {r["status"] for r in rows} == {"ok"}
    for row in rows:
        summary = json.loads((Path(row["run_dir"]) / "eval" / "summary.json").read_text())
        assert math.isclose(float(row["mean_reward"]), summary["mean_reward"])
        assert int(row["trained_steps"]) >= 180 and summary["episodes"] == 3
    weights = {r["label"]: r["protocol.imag_weight"] for r in rows}
    assert weights == {"ia2c": "", "imagcomm": "1.0", "imagcomm__imag_weight=10": "10.0"}


def test_rerunning_a_finished_sweep_skips_every_run(swept, capsys):
    before = checkpoint_mtimes(swept)
    spec = tiny_spec(swept)
    assert all(point_state(p) == "finished" for p in expand(spec))
    rows = run_sweep(spec, expand(spec), progress=False)
    assert {r["status"] for r in rows} == {"skipped"}
    assert checkpoint_mtimes(swept) == before  # nothing retrained or re-saved
    assert "6 already finished" in capsys.readouterr().out


def test_dry_run_lists_states_without_running(swept, capsys):
    args = ["sweep", "--root", str(swept), "--scenarios", "cacc_catchup", "--algos",
            "ia2c,imagcomm", "--seeds", "0,1", "--steps", "180", "--eval-episodes", "3",
            "--grid", "protocol.imag_weight=1,1e1", "--grid-algos", "imagcomm", "--dry-run"]
    args += [f"--set={k}={v}" for k, v in TINY.items()]
    before = checkpoint_mtimes(swept)
    assert main(args) == 0
    lines = capsys.readouterr().out.splitlines()
    assert sum(line.startswith("finished") for line in lines) == 6, lines
    assert "cacc_catchup/imagcomm__imag_weight=10/seed1" in "\n".join(lines)
    assert checkpoint_mtimes(swept) == before


def test_an_interrupted_run_is_resumed_and_finished(tmp_path):
    spec = tiny_spec(tmp_path, algos=["ia2c"], seeds=[0], grid=None, grid_algos=None, workers=1)
    (point,) = expand(spec)
    cfg = resolve_config(point.scenario, point.algo, point.overrides)
    train(cfg, point.run_dir, progress=False, stop_after_updates=1)
    assert point_state(point) == "started"
    episodes_before = len(read_csv(Path(point.run_dir) / "train.csv"))
    (row,) = run_sweep(spec, [point], progress=False)
    assert row["status"] == "ok" and row["trained_steps"] >= 180
    assert point_state(point) == "finished"
    episodes = read_csv(Path(point.run_dir) / "train.csv")
    assert len(episodes) > episodes_before
    assert [int(r["episode"]) for r in episodes] == list(range(1, len(episodes) + 1))


def test_a_failing_point_is_reported_and_the_others_finish(tmp_path, capsys):
    blocked = tmp_path / "cacc_catchup" / "ia2c" / "seed1"
    blocked.parent.mkdir(parents=True)
    blocked.write_text("not a folder")  # training this point must fail
    args = ["sweep", "--root", str(tmp_path), "--scenarios", "cacc_catchup", "--algos", "ia2c",
            "--seeds", "0,1", "--steps", "180", "--eval-episodes", "2", "--workers", "2",
            "--no-progress"] + [f"--set={k}={v}" for k, v in TINY.items()]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "FAILED  cacc_catchup/ia2c/seed1" in out and "1 failed" in out
    rows = {r["seed"]: r for r in read_csv(tmp_path / "sweep_results.csv")}
    assert rows["1"]["status"] == "failed" and rows["1"]["error"]
    assert rows["0"]["status"] == "ok" and len(rows) == 2
    report = tmp_path / "report.md"
    assert main(["report", str(tmp_path), "--out", str(report)]) == 0
    assert "- failed in the last sweep: cacc_catchup/ia2c/seed1: RunDirError" in \
        report.read_text()


def test_report_lists_only_failed_points_that_are_still_unevaluated(swept, tmp_path):
    """A point can fail in the last sweep (another process held its lock) and be evaluated by
    that other process; the report lists only failures whose run is not in the tables."""
    root = tmp_path / "root"
    shutil.copytree(swept, root)
    rows = read_csv(root / "sweep_results.csv")
    fields = list(rows[0])
    done = dict(rows[0], run_dir=str(root / rows[0]["scenario"] / rows[0]["label"] /
                                     f"seed{rows[0]['seed']}"),
                status="failed", error="RunLockedError: in use by PID 1")
    missing = dict(done, seed="7", run_dir=str(root / "cacc_catchup" / "ia2c" / "seed7"),
                   error="RunDirError: not a folder")
    with open(root / "sweep_results.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fields, lineterminator="\n")
        writer.writeheader()
        writer.writerows([done, missing])
    report = tmp_path / "report.md"
    assert main(["report", str(root), "--out", str(report)]) == 0
    text = section(report.read_text(), "Runs that are missing from the tables:")
    assert "- failed in the last sweep: cacc_catchup/ia2c/seed7: RunDirError" in text
    assert "RunLockedError" not in text


def test_a_run_folder_with_another_config_is_a_failed_point(swept, tmp_path):
    shutil.copytree(swept / "cacc_catchup" / "ia2c" / "seed0",
                    tmp_path / "cacc_catchup" / "ia2c" / "seed0")
    spec = tiny_spec(tmp_path, algos=["ia2c"], seeds=[0], grid=None, grid_algos=None,
                     overrides={**TINY, "a2c.lr": 0.123})
    (row,) = run_sweep(spec, expand(spec), progress=False)
    assert row["status"] == "failed" and "does not match" in row["error"]


HOLD_LOCK = ("import sys, time\n"
             "from netmarl.runs import FileLock\n"
             "assert FileLock(sys.argv[1]).acquire()\n"
             "print('held', flush=True)\n"
             "time.sleep(120)\n")


def test_a_second_sweep_on_a_root_is_refused_and_a_killed_ones_lock_taken_over(swept, tmp_path,
                                                                              capsys):
    import os
    import signal
    import socket
    import subprocess
    import sys

    root = tmp_path / "root"
    shutil.copytree(swept, root)
    results = (root / "sweep_results.csv").read_text()
    src = str(Path(__file__).resolve().parents[1] / "src")
    holder = subprocess.Popen([sys.executable, "-c", HOLD_LOCK, str(root / ".sweep.lock")],
                              stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": src})
    args = ["sweep", "--root", str(root), "--scenarios", "cacc_catchup", "--algos", "ia2c",
            "--seeds", "0,1", "--steps", "180", "--eval-episodes", "3", "--no-progress"] + [
                f"--set={k}={v}" for k, v in TINY.items()]
    try:
        assert holder.stdout.readline().strip() == "held"
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and "Traceback" not in err
        assert f"in use by another sweep, PID {holder.pid} on host {socket.gethostname()}" in err
        assert (root / "sweep_results.csv").read_text() == results  # nothing touched
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.communicate(timeout=30)
    assert main(args) == 0  # the killed holder's lock went with it
    assert "2 already finished" in capsys.readouterr().out


def test_sweep_results_are_rebuilt_from_the_run_folders(swept, tmp_path):
    """A point this sweep failed on (another process held its lock) that the other process
    finished is filed with the numbers of its run folder, not as failed."""
    from netmarl.experiments.sweep import failed_result, rebuilt_result

    spec = tiny_spec(swept)
    point = expand(spec)[0]
    failed = failed_result(point, RuntimeError("run folder is in use by PID 1"))
    row = rebuilt_result(point, failed)
    summary = json.loads((Path(point.run_dir) / "eval" / "summary.json").read_text())
    assert row["status"] == "skipped" and row["mean_reward"] == summary["mean_reward"]
    assert row["error"] == ""
    unfinished = dict(failed, run_dir=str(tmp_path / "nowhere"))
    other = expand(tiny_spec(tmp_path))[0]  # a point without a run folder keeps its row
    assert rebuilt_result(other, unfinished) is unfinished


# ------------------------------------------------------------------------------ Ray
def test_a_local_ray_cluster_needs_its_open_ports_accepted(tmp_path, capsys):
    """Ray listens on every interface even with a loopback node address, so --ray-address
    local is refused (one line, before anything starts) unless --ray-listen-all says yes."""
    args = ["sweep", "--root", str(tmp_path), "--scenarios", "cacc_catchup", "--algos", "ia2c",
            "--ray-address", "local", "--dry-run"]
    assert main(args) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--ray-listen-all" in err and "every network" in err
    assert not list(tmp_path.iterdir())
    assert main([*args, "--ray-listen-all"]) == 0
    assert load_spec(None, scenarios=["cacc_catchup"], algos=["ia2c"], ray_address="auto"
                     ).ray_listen_all is False  # another cluster's ports are its own business


def test_ray_sweep_on_a_real_local_instance(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'netmarl[sweep]')")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False)
    try:
        spec = tiny_spec(tmp_path, ray_address="auto", workers=1, algos=["imagcomm"], grid=None,
                         grid_algos=None)
        rows = run_sweep(spec, expand(spec), progress=False)
        assert ray.is_initialized()  # the sweep reused the instance and left it to its owner
    finally:
        ray.shutdown()
    assert [r["status"] for r in rows] == ["ok"] * 2, rows
    assert len(read_csv(tmp_path / "sweep_results.csv")) == 2
    assert all((Path(r["run_dir"]) / "eval" / "summary.json").is_file() for r in rows)


# ------------------------------------------------------------------------------ statistics
def test_moving_average_and_std_against_hand_values():
    from netmarl.experiments.stats import moving_average, moving_std

    x = np.array([1.0, 2.0, 3.0, 4.0, 10.0])
    assert moving_average(x, 2).tolist() == [1.0, 1.5, 2.5, 3.5, 7.0]
    assert moving_average(x, 3).tolist() == [1.0, 1.5, 2.0, 3.0, 17.0 / 3.0]
    assert moving_average(x, 100).tolist() == [1.0, 1.5, 2.0, 2.5, 4.0]  # min_periods = 1
    assert np.allclose(moving_std(x, 2), [0.0, 0.5, 0.5, 0.5, 3.0])


def test_iqm_against_hand_values():
    from netmarl.experiments.stats import iqm

    assert iqm(np.array([5.0])) == 5.0
    assert iqm(np.array([1.0, 2.0, 9.0])) == 4.0                       # n < 4: the mean
    assert iqm(np.array([100.0, 1.0, 3.0, 2.0])) == 2.5                # middle two of four
    assert iqm(np.arange(1.0, 9.0)) == 4.5                             # mean of 3, 4, 5, 6
    assert iqm(np.array([0.0, 1, 2, 3, 4, 5, 6, 7, 8, 1000])) == 4.5   # 2 cut at each end


def test_bootstrap_ci_against_hand_computed_distributions():
    from netmarl.experiments.stats import aggregate, bootstrap_ci

    assert bootstrap_ci(np.array([3.0])) == (3.0, 3.0)
    assert bootstrap_ci(np.array([2.0, 2.0, 2.0])) == (2.0, 2.0)
    # two runs {0, 1}: resampled IQM (= mean) is 0, 0.5, 1 with probability 1/4, 1/2, 1/4
    assert bootstrap_ci(np.array([0.0, 1.0])) == (0.0, 1.0)
    assert bootstrap_ci(np.array([0.0, 1.0]), confidence=0.4) == (0.5, 0.5)
    # four runs {0, 0, 0, 1}: the IQM of a resample with K ones (K ~ Bin(4, 1/4)) is
    # 0 (K <= 1, p = 189/256), 0.5 (K = 2, p = 54/256), 1 (K >= 3, p = 13/256)
    x = np.array([0.0, 0.0, 0.0, 1.0])
    assert bootstrap_ci(x, confidence=0.95) == (0.0, 1.0)
    assert bootstrap_ci(x, confidence=0.80) == (0.0, 0.5)
    assert bootstrap_ci(x, statistic="mean", confidence=0.95, seed=3) == \
        bootstrap_ci(x, statistic="mean", confidence=0.95, seed=3)  # fixed seed: reproducible
    agg = aggregate(np.array([-700.0, -600.0, -500.0]))
    assert (agg.n, agg.mean, agg.iqm, agg.std) == (3, -600.0, -600.0, 100.0)
    assert (agg.ci_low, agg.ci_high) == (-700.0, -500.0)  # P(all three equal) = 1/27 > 2.5%


def test_mean_band_over_seeds_on_a_common_grid():
    from netmarl.experiments.plots import mean_band

    x = np.array([0.0, 10.0])
    curves = [(x, np.array([0.0, 10.0]), np.zeros(2)), (x, np.array([2.0, 12.0]), np.zeros(2)),
              (np.array([0.0, 5.0, 20.0]), np.array([4.0, 9.0, 24.0]), np.zeros(3))]
    grid, mean, low, high = mean_band(curves, points=3)
    assert grid.tolist() == [0.0, 5.0, 10.0]  # the range every seed covers
    assert np.allclose(mean, [2.0, 7.0, 12.0]) and np.allclose(high - mean, 2.0)
    single = mean_band(curves[:1])
    assert single[0] is x and np.allclose(single[2], single[1])


# ------------------------------------------------------------------------------ synthetic root
def write_run(root: Path, scenario: str, method: str, seed: int, summary: dict,
              algo: str | None = None, steps: int = 100_000, curve: int = 5) -> Path:
    """A run folder as train/evaluate leave it, with chosen numbers."""
    algo = algo or method.split("__")[0]
    path = root / scenario / method / f"seed{seed}"
    (path / "eval").mkdir(parents=True)
    (path / "config.yaml").write_text(json.dumps(
        {"scenario": scenario, "algo": algo, "seed": seed, "total_steps": steps,
         "protocol": {}}))
    (path / "train.csv").write_text("episode,env_steps,train_reward,test_reward,imag_rmse\n" +
                                    "".join(f"{k + 1},{720 * (k + 1)},{-900 + 10 * k + seed},,\n"
                                            for k in range(curve)))
    summary = {"scenario": scenario, "algo": algo, "seed": seed, "trained_steps": steps,
               "episodes": 50, "std_reward": 1.0, "collisions": 0,
               "versions": {"netmarl": "0.1.0", "torch": "2.13.0+cpu", "sumo": "1.28.0"},
               **summary}
    (path / "eval" / "summary.json").write_text(json.dumps(summary))
    return path


def write_atsc_traffic(path: Path, queue: float, wait: float) -> None:
    rows = ["copy,episode_seed,time_sec,avg_wait_sec,avg_speed_mps,avg_queue"]
    rows += [f"0,{ep},{t},{wait + ep - 2000},3.0,{queue + (ep - 2000) / 10}"
             for ep in (2000, 2010) for t in range(1, 121)]
    (path / "eval" / "traffic.csv").write_text("\n".join(rows) + "\n")


@pytest.fixture()
def synthetic_root(tmp_path) -> Path:
    """ATSC Grid IA2C on 3 seeds, ATSC Monaco ImagComm on 4 seeds, a greedy controller."""
    root = tmp_path / "runs"
    for seed, (reward, queue) in enumerate([(-600.0, 3.0), (-500.0, 4.0), (-700.0, 5.0)]):
        p = write_run(root, "atsc_grid", "ia2c", seed, {
            "mean_reward": reward, "avg_queue_length": queue, "avg_speed_mps": 1.0,
            "avg_intersection_delay_s": 20.0, "trip_delay_s": 900.0 + 50 * seed})
        write_atsc_traffic(p, queue, 10.0 * seed)
    for seed, reward in enumerate([-100.0, -200.0, -300.0, -1000.0]):
        write_run(root, "atsc_monaco", "imagcomm", seed, {"mean_reward": reward},
                  steps=1_000_000)
    write_run(root, "atsc_grid", "greedy", 0, {"mean_reward": -420.0, "trained_steps": 0},
              steps=0, curve=0)
    return root


def section(text: str, start: str, end: str = "\n## ") -> str:
    body = text.split(start, 1)[1]
    return body.split(end, 1)[0]


def test_report_tables_on_a_synthetic_root(synthetic_root, tmp_path):
    out = tmp_path / "results" / "report.md"
    assert main(["report", str(synthetic_root), "--out", str(out)]) == 0
    text = out.read_text()
    grid = section(text, "#### ATSC Grid", "####")
    # IA2C on 3 seeds: IQM = mean = -600, CI = [-700, -500], std 100; paper -615.85
    assert ("| IA2C | -600.00 [-700.00, -500.00] | -600.00 ± 100.00 | 3 | 100,000 | 50 | "
            "0 / 150 | -615.85 | +15.85 (+3%) |") in grid
    assert "| ImagComm | — | — | — | — | — | — | -240.91 | — |" in grid  # missing: a dash
    assert "| Greedy | -420.00 [-420.00, -420.00] | -420.00 (1 seed) | 1 | no training" in grid
    monaco = section(text, "#### ATSC Monaco", "####")
    # ImagComm on 4 seeds: IQM = mean(-300, -200) = -250 (the mean is -400); paper -168.18
    assert "| ImagComm | -250.00 [" in monaco and "-400.00 ± " in monaco
    assert "| -168.18 | -81.82 (-49%) |" in monaco
    table2 = section(text, "## Table 2")
    assert "| avg queue length [veh] | IA2C | 4.00 [3.00, 5.00] | 4.00 ± 1.00 | 3 |" in table2
    assert "| 3.84 | +0.16 (+4%) |" in table2
    assert "| trip delay [s] | IA2C | 950.00 [900.00, 1000.00] |" in table2
    budget = section(text, "## Budget and coverage")
    assert "ATSC Grid / IA2C: 100,000 training steps = 10% of the paper's 1,000,000" in budget
    assert "ATSC Monaco / ImagComm" not in budget.split("Cells evaluated")[0]  # 1M steps
    assert "Greedy: 1 seed" in budget and "Greedy: 0" not in budget
    assert "| 0.1.0 | 2.13.0+cpu | — | — | 1.28.0 | 8 |" in text


def test_report_sets_the_cacc_read_outs_beside_the_arg_max(tmp_path):
    for seed, (greedy, sampled, hits) in enumerate([(-90.0, -60.0, 2), (-70.0, -50.0, 0)]):
        write_run(tmp_path, "cacc_catchup", "ia2c", seed, {
            "mean_reward": greedy, "sampled_mean_reward": sampled, "sampled_collisions": hits,
            "mixed_mean_reward": sampled + 10, "mixed_collisions": 0})
    out = tmp_path / "report.md"
    assert main(["report", str(tmp_path), "--out", str(out)]) == 0
    catchup = section(out.read_text(), "#### CACC Catch-up", "####")
    assert ("sampled actions: IQM [95% CI] (collided) | mixed read-out: IQM [95% CI] "
            "(collided) |") in catchup
    # two seeds: IQM = mean; sampled -55 with 2 of 100 episodes collided, mixed -45 with none
    assert "| -55.00 [-60.00, -50.00] (2 / 100) | -45.00 [-50.00, -40.00] (0 / 100) |" in catchup


def write_condition(run: Path, name: str, overrides: dict, mean: float, hits: int = 0) -> None:
    """An evaluation under changed conditions as `netmarl evaluate --set` leaves it."""
    folder = run / "conditions" / name
    folder.mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({
        "scenario": run.parent.parent.name, "algo": run.parent.name, "seed": 0,
        "trained_steps": 0, "episodes": 50, "mean_reward": mean, "collisions": hits,
        "condition": name, "env_overrides": overrides}))


def test_report_sets_each_condition_beside_the_default_evaluation(tmp_path):
    harder = {"initial_low": 2.5}
    for seed, (default, changed, hits) in enumerate([(-50.0, -100.0, 1), (-70.0, -140.0, 0)]):
        run = write_run(tmp_path, "cacc_catchup", "imagcomm", seed, {"mean_reward": default})
        write_condition(run, "initial_low=2.5", harder, changed, hits)
    ovm_3 = write_run(tmp_path, "cacc_catchup", "ovm_3", 0, {"mean_reward": -80.0})
    write_condition(ovm_3, "initial_low=2.5", harder, -200.0)
    # a controller evaluated only under the condition is found too
    write_condition(tmp_path / "cacc_catchup" / "ovm_1" / "seed0", "initial_low=2.5", harder,
                    -900.0)
    data = tmp_path / "data"
    out = tmp_path / "report.md"
    assert main(["report", str(tmp_path), "--out", str(out), "--export-csv", str(data)]) == 0
    table = section(out.read_text(), "## Under changed conditions")
    assert "| method | seeds | default | `initial_low=2.5` |" in table
    assert "| ImagComm | 2 | -60.00 | -120.00 (1 / 100 collided) |" in table
    assert "| ovm_3 | 1 | -80.00 | -200.00 |" in table
    assert "| ovm_1 | 1 | — | -900.00 |" in table
    assert '- `initial_low=2.5`: {"initial_low": 2.5}' in table
    assert len(read_csv(data / "conditions.csv")) == 4
    again = tmp_path / "again.md"  # the exported tables give the same section
    assert main(["report", str(data), "--out", str(again)]) == 0
    assert section(again.read_text(), "## Under changed conditions") == table


def test_plot_and_export_on_a_synthetic_root(synthetic_root, tmp_path, capsys):
    figures = tmp_path / "figures"
    assert main(["plot", str(synthetic_root), "--out", str(figures)]) == 0
    names = sorted(p.name for p in figures.iterdir())
    assert names == ["fig3_learning_curves.png", "fig3_learning_curves.svg",
                     "fig5_atsc_traffic.png", "fig5_atsc_traffic.svg"]
    out = capsys.readouterr().out
    for skipped in ("fig4_alpha_study", "fig7_imagination_loss", "cacc_trajectories"):
        assert f"skipped {skipped}:" in out
    data = tmp_path / "data"
    assert main(["report", str(synthetic_root), "--out", str(tmp_path / "r.md"),
                 "--export-csv", str(data)]) == 0
    traffic = read_csv(data / "atsc_traffic.csv")
    first = [r for r in traffic if r["time_sec"] == "1"]
    # seed s, episode e: queue = q_s + (e - 2000) / 10 -> mean over seeds 3, 4, 5 and 2 episodes
    assert len(first) == 1 and math.isclose(float(first[0]["avg_queue"]), 4.5)
    assert {r["n_runs"] for r in traffic} == {"3"}
    assert len(read_csv(data / "runs.csv")) == 8
    assert main(["plot", str(data), "--out", str(tmp_path / "again")]) == 0
    assert sorted(p.name for p in (tmp_path / "again").iterdir()) == names


def test_plot_and_report_from_the_tiny_sweep(swept, tmp_path, capsys):
    figures = tmp_path / "figures"
    assert main(["plot", str(swept), "--out", str(figures), "--formats", "png,pdf"]) == 0
    names = sorted(p.name for p in figures.iterdir())
    expected = ["cacc_trajectories_cacc_catchup", "fig3_learning_curves", "fig4_alpha_study",
                "fig7_imagination_loss"]
    assert names == sorted(f"{n}.{ext}" for n in expected for ext in ("pdf", "png"))
    assert all((figures / n).stat().st_size > 1000 for n in names)
    out = capsys.readouterr().out
    assert "skipped fig5_atsc_traffic" in out and "skipped fig8_imagcomm_vs_neurcomm_2hop" in out
    report = tmp_path / "report.md"
    assert main(["report", str(swept), "--out", str(report), "--figures", str(figures)]) == 0
    text = report.read_text()
    rows = read_csv(swept / "sweep_results.csv")
    ia2c = np.array([float(r["mean_reward"]) for r in rows if r["label"] == "ia2c"])
    catchup = section(text, "#### CACC Catch-up", "####")
    assert f"| IA2C | {ia2c.mean():.2f} [{ia2c.min():.2f}, {ia2c.max():.2f}] | " in catchup
    assert "| -449.27 |" in catchup and "| -196.60 |" in catchup  # the paper's Table 1
    for paper in ("-240.91", "-2483.48", "-1732.46"):
        assert paper in section(text, "## Table 1")
    assert "| 0.94 | " not in text  # nothing invented: Table 2 cells stay empty
    budget = section(text, "## Budget and coverage")
    assert "CACC Catch-up / IA2C: 180 training steps = 0.018% of the paper's 1,000,000" in budget
    assert "CACC Catch-up / IA2C: 2 seeds" in budget and "3 episodes" in budget
    assert "![fig3_learning_curves](figures/fig3_learning_curves.png)" in text
    variants = section(text, "## Sweep variants")
    assert "ImagComm (imag_weight=10) | 10.000 |" in variants


def test_cacc_curve_uses_test_episodes_only_when_every_episode_has_one(tmp_path):
    from netmarl.experiments.collect import collect_tables

    root = tmp_path / "runs"
    full = write_run(root, "cacc_catchup", "ia2c", 0, {"mean_reward": -10.0}, curve=0)
    partial = write_run(root, "cacc_catchup", "ia2c", 1, {"mean_reward": -10.0}, curve=0)
    header = "episode,env_steps,train_reward,test_reward,imag_rmse\n"
    (full / "train.csv").write_text(header + "1,60,-500,-50,\n2,120,-400,-40,\n")
    (partial / "train.csv").write_text(header + "1,60,-500,-50,\n2,120,-400,,\n")
    curves = collect_tables(root)["curves"]
    last = {row["seed"]: row["reward"] for row in curves if row["episode"] == 2}
    assert last[0] == pytest.approx(-45.0)  # moving average of the two test episodes
    assert last[1] == pytest.approx(-450.0)  # training episodes throughout, never a mix


def test_table_of_effects_sets_each_variant_beside_its_base(tmp_path, capsys):
    from netmarl.experiments.effects import study_variants

    for seed, (base, var) in enumerate([(-50.0, -80.0), (-70.0, -100.0)]):
        write_run(tmp_path, "cacc_catchup", "imagcomm", seed,
                  {"mean_reward": base, "sampled_mean_reward": base - 5,
                   "mixed_mean_reward": base + 5})
        run = write_run(tmp_path, "cacc_catchup", "imagcomm__advantage_norm=false", seed,
                        {"mean_reward": var, "collisions": 3})
        collided = ["True", "False", "False", "False", "False"][:5 - 5 * seed] + \
            ["False"] * 5 * seed  # 1 of 5 training episodes on seed 0, none on seed 1
        (run / "train.csv").write_text("episode,env_steps,train_reward,collided\n" + "".join(
            f"{k + 1},{720 * (k + 1)},-900,{c}\n" for k, c in enumerate(collided)))
    stopped = write_run(tmp_path, "cacc_catchup", "imagcomm__advantage_norm=false", 2, {})
    (stopped / "eval" / "summary.json").unlink()  # stopped before its budget: not evaluated
    (stopped / "train.csv").write_text("episode,env_steps,train_reward,entropy,collided\n" +
                                       "".join(f"{k},{720 * k},-900,1.3,True\n"
                                               for k in range(1, 9)))
    (tmp_path / "cacc_catchup" / "ovm_3" / "seed0" / "eval").mkdir(parents=True)
    (tmp_path / "cacc_catchup" / "ovm_3" / "seed0" / "eval" / "summary.json").write_text(
        json.dumps({"scenario": "cacc_catchup", "algo": "ovm_3", "seed": 0,
                    "mean_reward": -78.24, "episodes": 50, "collisions": 0}))
    variants, controllers = study_variants(tmp_path)
    assert [(v.lever, v.mean("mean_reward")) for v in variants] == [
        ("", -60.0), ("advantage_norm=false", -90.0)]
    assert controllers == {("cacc_catchup", "ovm_3"): -78.24}
    assert main(["effects", str(tmp_path), "--out", str(tmp_path / "e.md")]) == 0
    text = (tmp_path / "e.md").read_text()
    assert ("| **base** | imagcomm | -60.00 | -50.0 / -70.0 | — | 0 / 100 | -65.00 | -55.00 "
            "| — |") in text
    assert ("| advantage_norm=false | imagcomm | -90.00 | -80.0 / -100.0 (+1 not evaluated) | "
            "-30.00 | 6 / 100 | — | — | 10 % | — |") in text  # the stopped run's 100 % left out
    assert "`ovm_3` -78.24" in text
    variant = next(v for v in variants if v.lever)
    assert len(variant.runs) == 3 and variant.episode_mean("entropy") is None  # only seed 2 has it
