"""The robustness tables: every method's score at the default conditions and under each changed one.

Reads the CSVs that ``netmarl report ROOT --export-csv results/robustness/data`` writes
(``runs.csv``: each run's evaluation at its own conditions; ``conditions.csv``: its evaluations
under ``--set env.KEY=VALUE``) and writes one long CSV per family, one row per (method,
condition): ``cacc.csv`` and ``atsc.csv``. Prints the same as markdown tables, the reward per step
by method and condition, for the README.

    python results/robustness/tables.py
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent
DEFAULT = "default"
COLUMNS = {
    "cacc": ["mean_reward", "std_reward", "collisions", "sampled_mean_reward", "sampled_collisions",
             "mixed_mean_reward", "mixed_collisions"],
    "atsc": ["mean_reward", "std_reward", "avg_queue_length", "avg_speed_mps",
             "avg_intersection_delay_s", "trip_delay_s", "finished_trips"],
}


def read(name: str) -> list[dict[str, str]]:
    """The rows of one exported table; none where the export wrote no such file."""
    path = HERE / "data" / name
    if not path.exists():
        return []
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def rows_by_family() -> dict[str, list[dict[str, str]]]:
    """One row per (scenario, method, condition), the default evaluation first."""
    out: dict[str, list[dict[str, str]]] = {family: [] for family in COLUMNS}
    default = [{**r, "condition": DEFAULT, "overrides": "{}"} for r in read("runs.csv")]
    for r in default + read("conditions.csv"):
        family = r["scenario"].split("_")[0]
        out[family].append({"scenario": r["scenario"], "method": r["method"],
                            "condition": r["condition"], "overrides": r["overrides"],
                            "episodes": r["episodes"], "trained_steps": r["trained_steps"],
                            **{k: r.get(k, "") for k in COLUMNS[family]}})
    return out


def markdown(rows: list[dict[str, str]], family: str) -> str:
    """Reward per step by method (rows) and condition (columns); CACC adds collided episodes."""
    conditions = [DEFAULT] + sorted({r["condition"] for r in rows} - {DEFAULT})
    methods = list(dict.fromkeys(r["method"] for r in rows))
    cell = {(r["method"], r["condition"]): r for r in rows}
    lines = ["| method | " + " | ".join(f"`{c}`" for c in conditions) + " |",
             "|---" * (len(conditions) + 1) + "|"]
    for m in methods:
        texts = []
        for c in conditions:
            r = cell.get((m, c))
            if r is None:
                texts.append("-")
                continue
            text = f"{float(r['mean_reward']):.2f}"
            if family == "cacc" and r["collisions"] not in ("", "0"):
                text += f" ({r['collisions']}/{r['episodes']} collided)"
            texts.append(text)
        lines.append(f"| {m} | " + " | ".join(texts) + " |")
    overrides = {r["condition"]: json.loads(r["overrides"]) for r in rows}
    lines += [""] + [f"- `{c}`: " + (", ".join(f"env.{k}={v}" for k, v in overrides[c].items())
                                     or "the scenario's own settings") for c in conditions]
    return "\n".join(lines)


def main() -> None:
    for family, rows in rows_by_family().items():
        if not rows:
            continue
        header = ["scenario", "method", "condition", "overrides", "episodes", "trained_steps"] \
            + COLUMNS[family]
        with open(HERE / f"{family}.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=header)
            writer.writeheader()
            writer.writerows(rows)
        print(f"## {family}\n\n{markdown(rows, family)}\n")


if __name__ == "__main__":
    main()
