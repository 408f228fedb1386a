"""Diagnostic: CACC runs evaluated with sampled actions beside their arg-max evaluation.

The paper's CACC protocol (docs/algorithms.md, "Evaluation") evaluates the arg-max action. A policy that is still
close to uniform can score well when it samples and badly when its arg-max is one fixed action;
this script measures both on the same 50 held-out seeds, and the policy entropy at the end of
training (mean of the last 100 training episodes, out of ln 4 = 1.386 for four actions).

    python results/diagnostics/sampled_eval.py runs/repro --out results/diagnostics/sampled_eval.csv
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np
import torch

from netmarl.algos import build_policy
from netmarl.evaluate import DEFAULT_SEEDS, load_run, play
from netmarl.train import load_policy_state


def final_entropy(train_csv: Path, last: int = 100) -> float:
    with train_csv.open() as fh:
        values = [float(r["entropy"]) for r in csv.DictReader(fh) if r.get("entropy")]
    return float(np.mean(values[-last:])) if values else math.nan


def sampled_mean_reward(run_dir: Path) -> tuple[float, int]:
    """Mean per-step reward and collision count over the 50 seeds, sampled actions."""
    run, cfg, _, state, source = load_run(run_dir)

    def frozen_policy(env):
        policy = build_policy(cfg.algo, env.spec, env.graph, hidden=cfg.model.hidden,
                              options=cfg.protocol, seed=cfg.seed)
        load_policy_state(policy, state["policy"], source)
        return policy.eval()

    results, _, _ = play(frozen_policy, cfg.scenario, cfg.env, DEFAULT_SEEDS, None, False,
                         torch.Generator().manual_seed(0), read_out="sampled")
    return (float(np.mean([r.mean_reward for r in results])),
            int(sum(r.collided for r in results)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("root", type=Path)
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    rows = []
    for summary_path in sorted(args.root.glob("cacc_*/*/seed*/eval/summary.json")):
        run_dir = summary_path.parent.parent
        if not (run_dir / "config.yaml").is_file():
            continue  # a controller's evaluation, nothing to sample
        summary = json.loads(summary_path.read_text())
        sampled, collisions = sampled_mean_reward(run_dir)
        rows.append({"scenario": summary["scenario"], "method": run_dir.parent.name,
                     "seed": summary["seed"], "trained_steps": summary["trained_steps"],
                     "argmax_reward": round(summary["mean_reward"], 2),
                     "argmax_collisions": summary["collisions"],
                     "sampled_reward": round(sampled, 2), "sampled_collisions": collisions,
                     "final_entropy": round(final_entropy(run_dir / "train.csv"), 3)})
        print(rows[-1], flush=True)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    with args.out.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
