"""The RESCO study's table: per map and controller, the reward and the traffic measures of the
evaluation episodes, from the exported ``data/runs.csv``.

    netmarl report runs/resco --out /dev/null --export-csv results/resco/data
    python results/resco/table.py
"""

from __future__ import annotations

import csv
from pathlib import Path

HERE = Path(__file__).resolve().parent
MAPS = {"atsc_cologne8": "Cologne 8 (8 signals)", "atsc_ingolstadt21": "Ingolstadt 21 (21 signals)"}
ORDER = ("fixed_time", "greedy", "max_pressure", "neurcomm", "imagcomm")
COLUMNS = ("controller", "training steps", "reward per step", "trip delay [s]",
           "trip duration [s]", "queue [veh per lane]", "speed [m/s]",
           "finished trips per episode", "episodes")


def _num(value: str, digits: int = 2) -> str:
    return "—" if value in ("", None) else f"{float(value):,.{digits}f}"


def row_of(run: dict[str, str]) -> list[str]:
    episodes = int(float(run["episodes"]))
    trained = int(float(run["trained_steps"] or 0))
    trips = run.get("finished_trips", "")
    per_episode = f"{float(trips) / episodes:,.0f}" if trips not in ("", None) else "—"
    return [run["method"], f"{trained:,}" if trained else "no training",
            _num(run["mean_reward"]), _num(run["trip_delay_s"]), _num(run["trip_duration_s"]),
            _num(run["avg_queue_length"]), _num(run["avg_speed_mps"]), per_episode,
            str(episodes)]


def main() -> None:
    with open(HERE / "data" / "runs.csv", newline="", encoding="utf-8") as fh:
        runs = list(csv.DictReader(fh))
    for scenario, title in MAPS.items():
        here = sorted((r for r in runs if r["scenario"] == scenario),
                      key=lambda r: (ORDER.index(r["algo"]) if r["algo"] in ORDER else 99,
                                     int(r["seed"])))
        if not here:
            continue
        print(f"\n### {title}: `{scenario}`\n")
        print("| " + " | ".join(COLUMNS) + " |")
        print("|" + "---|" * len(COLUMNS))
        for run in here:
            print("| " + " | ".join(row_of(run)) + " |")


if __name__ == "__main__":
    main()
