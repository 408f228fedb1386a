"""The linear CACC controllers beside the constant levels and the learned controllers.

Reads a runs root written by the commands of README.md (``gains.json`` of every
``linear_<region>[_per_follower]`` folder, ``seed0/eval/summary.json`` of those and of
``ovm_0..3``), writes one row per controller to ``linear.csv`` here, and prints the markdown
tables of README.md. The learned methods' numbers are not recomputed: they are read from
``../tuned/data/runs.csv`` (the tuned preset, 500k control steps, 5 training seeds, the same 50
held-out episodes 2000..2490) and aggregated as ``results/tuned/table1.md`` aggregates them
(IQM over training seeds, 95 % percentile-bootstrap interval)::

    PYTHONPATH=src python results/linear/table.py runs/linear > results/linear/table.md
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from netmarl.envs.cacc import ACTION_GAINS
from netmarl.experiments.stats import aggregate

HERE = Path(__file__).resolve().parent
TUNED = HERE.parent / "tuned" / "data" / "runs.csv"
SCENARIOS = {"cacc_catchup": "CACC Catch-up", "cacc_slowdown": "CACC Slow-down"}
LINEAR = {"linear_hull": "linear, in hull, shared pair",
          "linear_hull_per_follower": "linear, in hull, per follower",
          "linear_free": "linear, unrestricted, shared pair",
          "linear_free_per_follower": "linear, unrestricted, per follower"}
LEVELS = {f"ovm_{k}": f"`ovm_{k}` (constant level {k})" for k in range(len(ACTION_GAINS))}
LEARNED = {"imagcomm": "ImagComm", "neurcomm": "NeurComm", "commnet": "CommNet",
           "dial": "DIAL", "ia2c": "IA2C", "neurcomm_2hop": "NeurComm-2Hop"}
#: read-outs of runs.csv: its column of the mean reward, and how the table names it
READOUTS = {"mean_reward": "greedy", "mixed_mean_reward": "mixed", "sampled_mean_reward":
            "sampled"}
#: the linear controllers a learned seed is compared with
YARDSTICKS = ("linear_hull", "linear_free")


def gains_text(gains: list[list[float]]) -> str:
    """``(a, b)`` for a shared pair, else every follower's pair in order."""
    pairs = [f"({a:g}, {b:g})" for a, b in gains]
    return pairs[0] if len(pairs) == 1 else " ".join(pairs)


def controller_rows(root: Path) -> list[dict[str, object]]:
    """One row per (scenario, controller) found under ``root``: gains, validation and held-out
    scores, collided episodes."""
    rows = []
    for scenario in SCENARIOS:
        for method in (*LINEAR, *LEVELS):
            folder = root / scenario / method
            summary_file = folder / "seed0" / "eval" / "summary.json"
            if not summary_file.is_file():
                continue
            summary = json.loads(summary_file.read_text(encoding="utf-8"))
            if method in LEVELS:
                tuned: dict = {}
                gains = [ACTION_GAINS[int(method.removeprefix("ovm_"))].tolist()]
            else:
                tuned = json.loads((folder / "gains.json").read_text(encoding="utf-8"))
                gains = tuned["gains"]
            rows.append({
                "scenario": scenario, "controller": method, "gains": gains_text(gains),
                "grid": (f"{len(tuned['grid_alpha'])} x {len(tuned['grid_beta'])}"
                         if tuned else ""),
                "validation_mean_reward": tuned.get("validation_mean_reward"),
                "validation_collisions": tuned.get("validation_collisions"),
                "eval_episodes": summary["episodes"], "eval_mean_reward": summary["mean_reward"],
                "eval_std_reward": summary["std_reward"],
                "eval_collisions": summary["collisions"]})
    return rows


def learned_cell(picked: list[dict[str, str]], column: str) -> str:
    """IQM [CI] over the seeds of one method and read-out, with its collided episodes."""
    scores = np.array([float(r[column]) for r in picked])
    agg = aggregate(scores)
    hits = sum(int(float(r[column.replace("mean_reward", "collisions")])) for r in picked)
    episodes = sum(int(r["episodes"]) for r in picked)
    return f"{agg.iqm:.2f} [{agg.ci_low:.2f}, {agg.ci_high:.2f}]; {hits}/{episodes} collided"


def beaten_cell(picked: list[dict[str, str]], column: str, yardstick: float | None) -> str:
    """How many seeds of a method score better than a linear controller on held-out episodes."""
    if yardstick is None:
        return "—"
    return f"{sum(float(r[column]) > yardstick for r in picked)}/{len(picked)}"


def main(root: Path) -> None:
    rows = controller_rows(root)
    if not rows:
        sys.exit(f"{root}: no evaluated controller (run the commands of README.md first)")
    with open(HERE / "linear.csv", "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, list(rows[0]), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)
    with open(TUNED, newline="", encoding="utf-8") as fh:
        runs = [r for r in csv.DictReader(fh) if r["preset"] == "tuned"
                and r["total_steps"] == "500000"]
    for scenario, title in SCENARIOS.items():
        print(f"\n### {title}\n")
        print("| controller | (alpha, beta) | validation 5000..5490 | collided (validation) | "
              "held-out 2000..2490 (mean ± std over episodes) | collided (held-out) |")
        print("|---|---|---|---|---|---|")
        score: dict[str, float] = {}
        for r in (r for r in rows if r["scenario"] == scenario):
            method = str(r["controller"])
            score[method] = float(r["eval_mean_reward"])
            val = r["validation_mean_reward"]
            val_hits = r["validation_collisions"]
            print(f"| {LINEAR.get(method) or LEVELS[method]} | {r['gains']} | "
                  f"{f'{val:.2f}' if val is not None else '—'} | "
                  f"{f'{val_hits}/50' if val_hits is not None else '—'} | "
                  f"{r['eval_mean_reward']:.2f} ± {r['eval_std_reward']:.2f} | "
                  f"{r['eval_collisions']}/{r['eval_episodes']} |")
        print(f"\n| learned ({title}, tuned preset, 500k, 5 seeds) | "
              + " | ".join(f"{name}: IQM [95 % CI]" for name in READOUTS.values())
              + " | seeds above linear in hull, shared pair (greedy, mixed) | seeds above linear "
              "unrestricted, shared pair (greedy, mixed) |")
        print("|---" * (1 + len(READOUTS) + len(YARDSTICKS)) + "|")
        for method, name in LEARNED.items():
            picked = [r for r in runs if r["scenario"] == scenario and r["method"] == method]
            cells = [learned_cell(picked, column) for column in READOUTS]
            for yardstick in YARDSTICKS:
                cells.append(", ".join(beaten_cell(picked, column, score.get(yardstick))
                                       for column in ("mean_reward", "mixed_mean_reward")))
            print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python results/linear/table.py RUNS_ROOT")
    main(Path(sys.argv[1]))
