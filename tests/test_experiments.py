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
from netmarl.runs import RunDir
from netmarl.train import resolve_config, train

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


@pytest.mark.parametrize("text, message", [
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\ngrid: {}\n", "grid is empty"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\ngrid: {protocol.imag_weight: []}\n",
     "has no values"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\noverrides: {protocol.imag_weight: 1}\n"
     "grid: {protocol.imag_weight: [1, 10]}\n", "both a fixed override and a grid key"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\nbogus: 1\n", "unknown key 'bogus'"),
    ("scenarios: [cacc_catchup]\nalgos: [imagcomm]\noverrides: {a2c.lrr: 1}\n",
     "unknown key 'a2c.lrr'"),
    ("scenarios: [cacc_catchup]\nalgos: [ia2c]\ngrid: {protocol.imag_weight: [1, 10]}\n",
     "unknown key 'imag_weight'"),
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


def test_an_interrupted_run_is_resumed_and_finished(tmp_path):
    spec = tiny_spec(tmp_path, algos=["ia2c"], seeds=[0], grid=None, grid_algos=None)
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
            "--seeds", "0,1,2", "--steps", "180", "--eval-episodes", "2", "--workers", "2",
            "--no-progress"] + [f"--set={k}={v}" for k, v in TINY.items()]
    assert main(args) == 1
    out = capsys.readouterr().out
    assert "FAILED  cacc_catchup/ia2c/seed1" in out and "1 failed" in out
    rows = {r["seed"]: r for r in read_csv(tmp_path / "sweep_results.csv")}
    assert rows["1"]["status"] == "failed" and rows["1"]["error"]
    assert rows["0"]["status"] == rows["2"]["status"] == "ok"


def test_a_run_folder_with_another_config_is_a_failed_point(swept, tmp_path):
    shutil.copytree(swept / "cacc_catchup" / "ia2c" / "seed0",
                    tmp_path / "cacc_catchup" / "ia2c" / "seed0")
    spec = tiny_spec(tmp_path, algos=["ia2c"], seeds=[0], grid=None, grid_algos=None,
                     overrides={**TINY, "a2c.lr": 0.123})
    (row,) = run_sweep(spec, expand(spec), progress=False)
    assert row["status"] == "failed" and "does not match" in row["error"]


# ------------------------------------------------------------------------------ Ray
def test_ray_sweep_on_a_real_local_instance(tmp_path):
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'netmarl[sweep]')")
    ray.init(num_cpus=2, include_dashboard=False, _node_ip_address="127.0.0.1",
             log_to_driver=False)
    try:
        spec = tiny_spec(tmp_path, ray_address="auto", workers=1, grid=None, grid_algos=None)
        rows = run_sweep(spec, expand(spec), progress=False)
        assert ray.is_initialized()  # the sweep reused the instance and left it to its owner
    finally:
        ray.shutdown()
    assert [r["status"] for r in rows] == ["ok"] * 4, rows
    assert len(read_csv(tmp_path / "sweep_results.csv")) == 4
    assert all((Path(r["run_dir"]) / "eval" / "summary.json").is_file() for r in rows)
