"""Run the benchmark suite and write ``benchmarks/results/*.json`` and ``BENCHMARKS.md``.

``make bench-quick`` (a few minutes) or ``make bench`` (full). The SUMO part runs
``benchmarks/bench_atsc_env.py`` in a subprocess; the training part is
``benchmarks/bench_training.py``.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

import bench_training  # noqa: E402

#: measured with the reference code base (deeprl_network) on this kind of machine (issue 5)
REFERENCE = {
    "CACC env alone (steps/s)": 6000, "NeurComm training, CACC (steps/s)": 44,
    "IA2C training, CACC (steps/s)": 79, "ATSC Grid env, TraCI (steps/s)": 18,
    "ATSC Grid env, libsumo (steps/s)": 29, "NeurComm training, Grid (steps/s)": 11.5,
    "NeurComm training, Monaco (steps/s)": 16, "Monaco env, libsumo (steps/s)": 84,
}


def machine() -> dict[str, str]:
    import netmarl

    return {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
            "platform": platform.platform(), "processor": platform.processor(),
            "cpus": str(os.cpu_count()), "python": platform.python_version(),
            "torch": torch.__version__, "numpy": np.__version__,
            "netmarl": netmarl.__version__, "torch_threads": str(torch.get_num_threads())}


def run_atsc(quick: bool) -> dict | None:
    args = [sys.executable, str(HERE / "bench_atsc_env.py"), "--train"]
    if quick:
        args.append("--short")
    try:
        subprocess.run(args, check=True, cwd=ROOT, timeout=3600)
    except (subprocess.SubprocessError, OSError) as err:
        print(f"ATSC benchmark failed: {err}")
        return None
    return json.loads((HERE / "results" / "atsc_env.json").read_text())


def fmt(s: dict) -> str:
    return f"{s['median']:,.0f} ({s['min']:,.0f}-{s['max']:,.0f})"


def markdown(res: dict) -> str:
    tr, sc = res["training"], res["scaling"]
    lines = [
        "# Benchmarks", "",
        f"Measured {res['machine']['date']} on {res['machine']['platform']}, "
        f"{res['machine']['cpus']} CPUs, torch {res['machine']['torch']}, one torch thread, "
        f"{'quick' if res['quick'] else 'full'} mode. Figures are medians of "
        "repetitions (min-max in brackets). Regenerate with `make bench` (or `make bench-quick`)"
        "; raw numbers are in `benchmarks/results/`.", "",
        "## Reference column", "",
        "Measured with the reference code base (deeprl_network) on this kind of machine, as "
        "given in the issue that asked for this suite; not re-run here.", "",
        "| figure | reference |", "|---|---|",
        *[f"| {k} | {v:,} |" for k, v in REFERENCE.items()], "",
        "## CACC environment alone (random actions, platoon-steps/s)", "",
        "| B | platoon-steps/s | x reference (6,000) |", "|---|---|---|",
        *[f"| {k[2:]} | {fmt(v)} | {v['median'] / 6000:.0f}x |"
          for k, v in tr["cacc_env"].items()], "",
        "## Training throughput (env steps/s, rollout + update) and the compute floor", "",
        "The floor is the bare batched forward + backward of the same networks on random "
        "tensors (no environment, no rollout).", "",
        "| scenario / algorithm / B | training | floor | training / floor |",
        "|---|---|---|---|",
    ]
    for key, v in tr["training"].items():
        floor = tr["floor"][key]
        lines.append(f"| {key} | {fmt(v)} | {fmt(floor)} | "
                     f"{v['median'] / floor['median']:.2f} |")
    lines += ["", "## Where the time goes (share of wall time per training iteration)", "",
              "| run | env | act (rollout forward) | update forward | backward | optimiser | "
              "other | steps/s |", "|---|---|---|---|---|---|---|---|"]
    for key, b in tr["breakdown"].items():
        lines.append(f"| {key} | {b['env']:.0%} | {b['act']:.0%} | {b['update_forward']:.0%} | "
                     f"{b['backward']:.0%} | {b['optimizer']:.0%} | {b['other']:.0%} | "
                     f"{b['steps_per_s']:,.0f} |")
    lines += ["", f"Peak RSS of the training benchmark process: {tr['peak_rss_mb']:.0f} MB.", "",
              "## Scaling in the number of agents (CACC, NeurComm)", "",
              "| B | N | env steps/s | us per env step | us per agent-step |",
              "|---|---|---|---|---|"]
    for bkey, block in sc["cacc_neurcomm"].items():
        for r in block["rows"]:
            lines.append(f"| {bkey[2:]} | {r['n_agents']} | {r['env_steps_per_s']:,.0f} | "
                         f"{r['us_per_env_step']:,.0f} | {r['us_per_agent_step']:,.1f} |")
        lines.append(f"| {bkey[2:]} | log-log slope of cost per agent-step vs N | "
                     f"{block['loglog_slope_per_agent_step']:+.2f} | | |")
    lines += ["", "A negative slope means the cost per agent-step falls as N grows (agents are "
              "batched).", ""]
    if res.get("atsc"):
        lines += atsc_markdown(res["atsc"])
    return "\n".join(lines) + "\n"


def atsc_markdown(atsc: dict) -> list[str]:
    lines = ["## ATSC (SUMO)", "",
             f"Episodes of {atsc['episode_seconds']} simulated seconds, SUMO "
             f"{atsc['sumo_version']}. `vs floor`: env steps/s over SUMO alone under its static "
             "programs on the same demand.", "",
             "| scenario | backend | B | env steps/s | copy-steps/s | vs floor | "
             "NeurComm training steps/s |", "|---|---|---|---|---|---|---|"]
    for r in atsc["env"]:
        train = r.get("train") or {}
        lines.append(f"| {r['scenario']} | {r['backend']} | {r['num_envs']} | "
                     f"{r['steps_per_s']:.0f} | {r['copy_steps_per_s']:.0f} | "
                     f"{r['vs_floor']:.2f} | {train.get('train_steps_per_s', float('nan')):.0f} |")
    lines += ["", "| SUMO alone | control steps/s | detector output |", "|---|---|---|"]
    for k, v in atsc["sumo_alone"].items():
        lines.append(f"| {k} | {v['control_steps_per_s']:.0f} | {v['detector_bytes']:,} B |")
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description="netmarl benchmark suite")
    parser.add_argument("--quick", action="store_true", help="a few minutes instead of ~30")
    parser.add_argument("--no-atsc", action="store_true", help="skip the SUMO benchmarks")
    args = parser.parse_args()
    torch.set_num_threads(1)
    (HERE / "results").mkdir(exist_ok=True)
    res = {"machine": machine(), "quick": args.quick,
           "training": bench_training.run_training_suite(args.quick),
           "scaling": bench_training.run_scaling_suite(args.quick)}
    res["atsc"] = None if args.no_atsc else run_atsc(args.quick)
    name = "quick" if args.quick else "full"
    (HERE / "results" / f"suite_{name}.json").write_text(json.dumps(res, indent=2) + "\n")
    (ROOT / "BENCHMARKS.md").write_text(markdown(res))
    print(f"wrote benchmarks/results/suite_{name}.json and BENCHMARKS.md")


if __name__ == "__main__":
    main()
