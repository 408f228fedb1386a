"""Frozen-policy evaluation on held-out seeds and the paper's metrics (docs/algorithms.md,
"Evaluation").

``evaluate(run_dir)`` loads the run's config and newest checkpoint, plays one test-mode episode
per seed (default 2000, 2010, ..., 2490: the reference's 50 evaluation seeds), CACC with arg-max
actions and ATSC with sampled actions (the reference's on-policy test policy), and writes to
``<run_dir>/eval/``:

* ``episodes.csv``: one row per episode (seed, steps, mean and std of the global reward per step,
  collision flag);
* ``summary.json``: mean and std over episodes of the per-step global reward (Table 1's R-bar),
  for CACC also the same policy's sampled and mixed read-outs on the same seeds
  (``sampled_*``, ``mixed_*``), and for ATSC the time-averaged queue, speed and intersection
  delay and the mean trip delay (Table 2);
* CACC ``traffic.csv``: headway, speed and acceleration of every vehicle at every step; ATSC
  ``traffic.csv`` (per simulated second) and ``trip.csv`` (per finished trip); columns in
  docs/environments.md, "CACC: recorded metrics" and "ATSC: recorded metrics".
"""

from __future__ import annotations

import csv
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

import netmarl
from netmarl.config import build
from netmarl.envs import make, scenario_entry
from netmarl.envs.hold import HeldActions
from netmarl.rollout import EpisodeResult, run_episodes

__all__ = ["evaluate", "parse_seeds", "DEFAULT_SEEDS", "write_rows"]

DEFAULT_SEEDS = tuple(range(2000, 2500, 10))


def parse_seeds(text: str) -> list[int]:
    """``"2000:2500:10"`` (start:stop:step, Python range) or ``"1,2,3"`` -> list of seeds."""
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            seeds = list(range(*parts))
        else:
            seeds = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--seeds {text!r}: expected START:STOP[:STEP] or a comma list") from None
    if not seeds or min(seeds) < 0:
        raise ValueError(f"--seeds {text!r} gives no non-negative seeds")
    return seeds


def write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write dict rows as CSV (columns in first-seen order)."""
    fields: dict[str, None] = {}
    for row in rows:
        fields.update(dict.fromkeys(row))
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, list(fields), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def _cacc_frame(env: Any) -> dict[str, np.ndarray]:
    m = env.metrics()
    return {"headway": m["headway"], "speed": m["speed"], "accel": m["accel"]}


def _cacc_traffic_rows(results: list[EpisodeResult], dt: float) -> list[dict[str, Any]]:
    rows = []
    for res in results:
        s = res.series
        for t in range(len(s["headway"])):
            row: dict[str, Any] = {"episode_seed": res.seed, "step": t,
                                   "time_sec": round(t * dt, 6)}
            for k in range(s["headway"].shape[1]):
                row[f"headway_{k + 1}_m"] = float(s["headway"][t, k])
                row[f"velocity_{k + 1}_mps"] = float(s["speed"][t, k])
                row[f"accel_{k + 1}_mps2"] = float(s["accel"][t, k])
            rows.append(row)
    return rows


def traffic_summary(traffic: list[dict[str, Any]], trips: list[dict[str, Any]]
                    ) -> dict[str, float]:
    """Table 2 from ATSC records: per-second series averaged over episodes, then over time."""
    out: dict[str, float] = {}
    if traffic:
        by_time: dict[float, list[dict[str, Any]]] = {}
        for row in traffic:
            by_time.setdefault(row["time_sec"], []).append(row)
        for key, name in (("avg_queue", "avg_queue_length"), ("avg_speed_mps", "avg_speed_mps"),
                          ("avg_wait_sec", "avg_intersection_delay_s")):
            series = [np.mean([r[key] for r in rows]) for _, rows in sorted(by_time.items())]
            out[name] = float(np.mean(series))
    if trips:
        out["trip_delay_s"] = float(np.mean([t["wait_sec"] for t in trips]))
        out["trip_duration_s"] = float(np.mean([t["duration_sec"] for t in trips]))
        out["finished_trips"] = len(trips)
    return out


def load_run(run_dir: Path, checkpoint: str | None = None
             ) -> tuple[Any, Any, int, dict[str, Any], Path]:
    """Run folder, config, trained steps, checkpoint state and the checkpoint's path (the
    newest checkpoint that loads unless ``checkpoint`` names one)."""
    from netmarl.runconfig import TrainConfig, upgrade_saved
    from netmarl.runs import CheckpointError, RunDir

    run = RunDir(run_dir)
    if not run.config_path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
    cfg = build(TrainConfig, upgrade_saved(run.read_config()), where=str(run.config_path))
    if checkpoint is not None:
        state, source = run.load_checkpoint(checkpoint), Path(checkpoint)
    else:
        loaded = run.load_latest_valid()
        if loaded is None:
            raise FileNotFoundError(f"{run.checkpoint_dir} holds no checkpoint to evaluate")
        state, source = loaded.state, loaded.path
        for path, reason in loaded.skipped:
            print(f"netmarl evaluate: note: skipped unreadable checkpoint {path.name} "
                  f"(newer than the one evaluated): {reason}", file=sys.stderr)
    try:
        steps = int(state["counters"]["env_steps"])
        state["policy"]
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {source} is not a netmarl training checkpoint "
                              f"(no {err})") from None
    return run, cfg, steps, state, source


def evaluate(run_dir: str | Path, seeds: Sequence[int] = DEFAULT_SEEDS,
             num_envs: int | None = None, checkpoint: str | None = None,
             record: bool = True) -> dict[str, Any]:
    """Evaluate the run in ``run_dir`` on ``seeds``; returns (and writes) the summary.

    Args:
        run_dir: a training run folder.
        seeds: one episode per seed.
        num_envs: copies evaluated together (default: all seeds at once for CACC, 1 for ATSC).
        checkpoint: a checkpoint file (default: the newest that loads).
        record: write the per-step / per-second traffic series.
    """
    from netmarl.runconfig import make_policy
    from netmarl.train import load_policy_state

    run, cfg, trained_steps, state, source = load_run(Path(run_dir), checkpoint)
    platoon = scenario_entry(cfg.scenario).records == "platoon"

    def frozen_policy(env: Any) -> Any:
        policy = make_policy(cfg, env)
        load_policy_state(policy, state["policy"], source)
        return policy.eval()

    generator = torch.Generator().manual_seed(0)  # the reference evaluates with torch seed 0
    t0 = time.perf_counter()
    results, traffic, trips = play(frozen_policy, cfg.scenario, cfg.env, seeds, num_envs,
                                   record, generator, decision_interval=cfg.decision_interval)
    meta = {"scenario": cfg.scenario, "algo": cfg.algo, "seed": cfg.seed,
            "trained_steps": trained_steps, "checkpoint": source.name,
            "decision_interval": cfg.decision_interval}
    if platoon:  # the same policy sampled (torch seed 0) and mixed, beside the arg-max
        for name, how in (("sampled", {"greedy": False}), ("mixed", {"mixed": True})):
            other, _, _ = play(frozen_policy, cfg.scenario, cfg.env, seeds, num_envs, False,
                               torch.Generator().manual_seed(0),
                               decision_interval=cfg.decision_interval, **how)
            means = np.array([r.mean_reward for r in other])
            meta.update({f"{name}_mean_reward": float(means.mean()),
                         f"{name}_std_reward": float(means.std()),
                         f"{name}_collisions": int(sum(r.collided for r in other))})
    return write_evaluation(run.eval_dir, meta, cfg.env, results, traffic, trips,
                            platoon and record, time.perf_counter() - t0)


def play(actor: Any, scenario: str, env_overrides: dict[str, Any], seeds: Sequence[int],
         num_envs: int | None, record: bool, generator: torch.Generator | None = None,
         greedy: bool | None = None, decision_interval: int = 1, mixed: bool = False
         ) -> tuple[list[EpisodeResult], list[dict[str, Any]], list[dict[str, Any]]]:
    """Episodes of ``actor`` (a policy, a controller or a factory ``env -> controller``) on
    ``seeds``, chunked over ``num_envs`` copies; returns results and ATSC traffic / trip rows.

    ``greedy``: arg-max actions (True) or sampled (False); default the reference's choice,
    arg-max for CACC and sampled for ATSC (docs/algorithms.md, "Evaluation"). ``mixed``: a
    policy acts with its whole distribution as a mixed action (CACC's expected OVM gains).
    ``decision_interval``: hold every action that many control steps, as the policy was
    trained (:mod:`netmarl.envs.hold`); recorded series then have one frame per decision.
    """
    entry = scenario_entry(scenario)
    platoon = entry.records == "platoon"
    greedy = entry.eval_actions == "argmax" if greedy is None else greedy
    # platoons are cheap numpy copies, evaluated all at once; a SUMO copy per seed is not
    B = num_envs or (min(len(seeds), 64) if entry.simulator == "numpy" else 1)
    opts = dict(env_overrides)
    if not platoon and record:
        opts["record_metrics"] = True
    env = make(scenario, num_envs=B, mode="test", **opts)
    if decision_interval > 1:
        env = HeldActions(env, decision_interval)
    results, traffic, trips = [], [], []
    try:
        if callable(actor) and not hasattr(actor, "act"):
            actor = actor(env)
        for i in range(0, len(seeds), B):
            chunk = list(seeds[i:i + B])
            n_real = len(chunk)
            chunk += [chunk[-1]] * (B - n_real)  # pad the last chunk, drop the extras
            res = run_episodes(actor, env, chunk, greedy=greedy, generator=generator,
                               record=_cacc_frame if (platoon and record) else None,
                               mixed=mixed)
            results += res[:n_real]
            if not platoon and record:
                recs = env.pop_records()
                traffic += [r for r in recs["traffic"] if r["copy"] < n_real]
                trips += [r for r in recs["trips"] if r["copy"] < n_real]
    finally:
        env.close()
    return results, traffic, trips


def write_evaluation(eval_dir: Path, meta: dict[str, Any], env_overrides: dict[str, Any],
                     results: list[EpisodeResult], traffic: list[dict[str, Any]],
                     trips: list[dict[str, Any]], cacc_traffic: bool, wall_s: float
                     ) -> dict[str, Any]:
    """Write ``episodes.csv``, the traffic series and ``summary.json`` into ``eval_dir``."""
    eval_dir.mkdir(parents=True, exist_ok=True)
    scenario = meta["scenario"]
    write_rows(eval_dir / "episodes.csv", [
        {"episode_seed": r.seed, "steps": r.steps, "mean_reward": r.mean_reward,
         "std_reward": r.std_reward, "collided": r.collided} for r in results])
    if cacc_traffic:
        # one recorded frame per decision (a held decision spans decision_interval steps)
        dt = make(scenario, **env_overrides).spec.control_interval * meta.get(
            "decision_interval", 1)
        write_rows(eval_dir / "traffic.csv", _cacc_traffic_rows(results, dt))
    if traffic:
        write_rows(eval_dir / "traffic.csv", traffic)
    if trips:
        write_rows(eval_dir / "trip.csv", trips)
    means = np.array([r.mean_reward for r in results])
    summary = {
        **meta, "episodes": len(results),
        "eval_seeds": [r.seed for r in results],
        "mean_reward": float(means.mean()), "std_reward": float(means.std()),
        "collisions": int(sum(r.collided for r in results)),
        **traffic_summary(traffic, trips),
        "wall_s": round(wall_s, 2),
        "versions": _versions(),
    }
    (eval_dir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _versions() -> dict[str, str]:
    out = {"netmarl": netmarl.__version__, "torch": torch.__version__,
           "numpy": np.__version__, "python": platform.python_version()}
    try:
        from importlib.metadata import version

        out["sumo"] = version("eclipse-sumo")
    except Exception:  # noqa: BLE001 - SUMO is optional for CACC-only use
        pass
    return out
