"""Table 1 of CACC beside itself: the paper, the paper preset here (B = 8 and B = 1), the tuned
preset (500k steps, and the 1M-step budget check), the constant controllers; IQM over
training seeds of the greedy evaluation on the 50 held-out seeds, from the committed CSVs.

    netmarl report runs/tuned --out results/tuned/report.md --export-csv results/tuned/data
    netmarl report runs/tuned_1m_check --out results/tuned/budget_check/report.md \
        --export-csv results/tuned/budget_check/data
    python results/tuned/compare.py > results/tuned/table1.md
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from netmarl.experiments.report import PAPER_TABLE1
from netmarl.experiments.stats import aggregate

HERE = Path(__file__).resolve().parent
SOURCES = {  # column -> runs.csv of the runs it aggregates
    "paper preset, B = 8, 1M": HERE.parent / "data" / "runs.csv",
    "paper preset, B = 1, 1M": HERE.parent / "b1_1m" / "data" / "runs.csv",
    "tuned preset, 500k": HERE / "data" / "runs.csv",
    "tuned preset, 1M (budget check)": HERE / "budget_check" / "data" / "runs.csv",
}
METHODS = ("imagcomm", "neurcomm", "commnet", "dial", "ia2c", "neurcomm_2hop")
NAMES = {"imagcomm": "ImagComm", "neurcomm": "NeurComm", "commnet": "CommNet", "dial": "DIAL",
         "ia2c": "IA2C", "neurcomm_2hop": "NeurComm-2Hop"}
SCENARIOS = {"cacc_catchup": "CACC Catch-up", "cacc_slowdown": "CACC Slow-down"}


def read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def cell(rows: list[dict[str, str]], scenario: str, method: str, key: str = "mean_reward"
         ) -> str:
    """``IQM [CI] (n seeds, collided / evaluated episodes, seeds with at least 90 % of their
    episodes free of collision)`` of one method, or a dash; ``key``
    is ``mean_reward`` (greedy), ``sampled_mean_reward`` or ``mixed_mean_reward``."""
    picked = [r for r in rows if r["scenario"] == scenario and r["method"] == method
              and r.get(key) not in (None, "")]
    if not picked:
        return "—"
    agg = aggregate(np.array([float(r[key]) for r in picked]))
    hit_key = key.replace("mean_reward", "collisions")
    hits = sum(int(float(r[hit_key])) for r in picked if r.get(hit_key))
    episodes = sum(int(float(r["episodes"])) for r in picked)
    seeds = f"{len(picked)} seed" + ("s" if len(picked) > 1 else "")
    clean = sum(1 for r in picked  # seeds with at least 90 % of their episodes collision-free
                if float(r.get(hit_key) or 0) <= 0.1 * float(r["episodes"]))
    return (f"{agg.iqm:.2f} [{agg.ci_low:.2f}, {agg.ci_high:.2f}]; {seeds}; "
            f"{hits}/{episodes} collided; {clean}/{len(picked)} clean")


LEGEND = ("Each cell: IQM over training seeds [95 % bootstrap CI] of the mean reward per step on "
          "the 50 held-out episodes (greedy unless the column says sampled or mixed); the seeds; "
          "the "
          "episodes that ended in a collision; *clean*: seeds with at least 90 % (45 of 50) of "
          "their episodes free of collision.")


def main() -> None:
    print(LEGEND)
    tables = {name: read(path) for name, path in SOURCES.items()}
    tuned = tables["tuned preset, 500k"]
    for scenario, title in SCENARIOS.items():
        print(f"\n### {title}\n")
        cols = ["method", "paper (Table 1)", *SOURCES, "tuned preset, sampled actions",
                "tuned preset, mixed read-out"]
        print("| " + " | ".join(cols) + " |")
        print("|" + "---|" * len(cols))
        for m in METHODS:
            paper = PAPER_TABLE1.get(scenario, {}).get(m)
            row = [NAMES[m], f"{paper:.2f}" if paper is not None else "—"]
            row += [cell(rows, scenario, m) for rows in tables.values()]
            row += [cell(tuned, scenario, m, "sampled_mean_reward"),
                    cell(tuned, scenario, m, "mixed_mean_reward")]
            print("| " + " | ".join(row) + " |")
        for level in range(4):
            name = f"ovm_{level}"
            row = [f"`{name}` (constant)", "—"] + [cell(rows, scenario, name)
                                                  for rows in tables.values()] + ["—", "—"]
            print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
