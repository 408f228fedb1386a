"""Training throughput of two netmarl versions, measured side by side in one run.

The older version is checked out into a temporary git worktree; every repetition runs each
version in a fresh subprocess, one after the other and in alternating order, so that machine
load hits both alike. Writes
``benchmarks/results/before_after.json``; ``benchmarks/run.py`` puts it into ``BENCHMARKS.md``.

    python benchmarks/before_after.py --before c44b290 --reps 3
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: (label, scenario, algo, overrides, versions) measured; the compiled cases measure "before"
#: too when the older revision has the compile option
CASES = [
    ("neurcomm B=1", "cacc_catchup", "neurcomm", {"num_envs": 1}, ("before", "after")),
    ("neurcomm B=16", "cacc_catchup", "neurcomm", {"num_envs": 16}, ("before", "after")),
    ("imagcomm B=1", "cacc_catchup", "imagcomm", {"num_envs": 1}, ("before", "after")),
    ("imagcomm B=16", "cacc_catchup", "imagcomm", {"num_envs": 16}, ("before", "after")),
    ("neurcomm B=64", "cacc_catchup", "neurcomm", {"num_envs": 64}, ("before", "after")),
    ("imagcomm B=64 threads=2", "cacc_catchup", "imagcomm", {"num_envs": 64, "torch_threads": 2},
     ("before", "after")),
    ("neurcomm B=1 compiled", "cacc_catchup", "neurcomm", {"num_envs": 1, "compile": True},
     ("after",)),
    ("imagcomm B=1 compiled", "cacc_catchup", "imagcomm", {"num_envs": 1, "compile": True},
     ("after",)),
    # SUMO-bound: two 720-step episodes timed per measurement (about a minute each)
    ("neurcomm atsc_grid B=1 compiled", "atsc_grid", "neurcomm",
     {"num_envs": 1, "compile": True}, ("after",)),
    ("neurcomm atsc_monaco B=1 compiled", "atsc_monaco", "neurcomm",
     {"num_envs": 1, "compile": True}, ("after",)),
]

#: run inside the measured version: warm up (includes compilation), then time whole iterations
SNIPPET = """
import json, sys, time, torch
from netmarl.train import Trainer, resolve_config
torch.set_num_threads(1)
scenario, algo, over, iters = json.loads(sys.argv[1])
tr = Trainer(resolve_config(scenario, algo, {"log_test_episodes": False, **over}))
for _ in range(3):
    tr.iteration()
start, t0 = tr.env_steps, time.perf_counter()
for _ in range(iters):
    tr.iteration()
print(json.dumps((tr.env_steps - start) / (time.perf_counter() - t0)))
"""


def measure(src: Path, scenario: str, algo: str, over: dict, iters: int) -> float:
    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run([sys.executable, "-c", SNIPPET, json.dumps([scenario, algo, over,
                                                                     iters])],
                         env=env, capture_output=True, text=True, check=True, timeout=1800)
    return float(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="git revision of the older version")
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--out", default=str(HERE / "results" / "before_after.json"))
    parser.add_argument("--no-compiled", action="store_true",
                        help="skip the compiled cases (minutes of compilation each)")
    parser.add_argument("--cases", help="comma list of case labels to run (default: all), "
                        "e.g. 'imagcomm B=1 compiled,neurcomm B=1'")
    args = parser.parse_args()
    cases = [c for c in CASES if not (args.no_compiled and c[3].get("compile"))]
    if args.cases:
        wanted = [w.strip() for w in args.cases.split(",")]
        unknown = sorted(set(wanted) - {c[0] for c in CASES})
        if unknown:
            parser.error(f"unknown case(s) {unknown}; valid: {[c[0] for c in CASES]}")
        cases = [c for c in cases if c[0] in wanted]
    rev = subprocess.run(["git", "rev-parse", "--short", args.before], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.strip()
    after = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, check=True,
                           capture_output=True, text=True).stdout.strip()
    with tempfile.TemporaryDirectory(prefix="netmarl-before-") as tmp:
        tree = Path(tmp) / "tree"
        subprocess.run(["git", "worktree", "add", "--detach", str(tree), rev], cwd=ROOT,
                       check=True, capture_output=True)
        try:
            sources = {"before": tree / "src", "after": ROOT / "src"}
            # a compiled case runs both versions once the older one has the compile option
            before_compiles = "compile: bool" in (tree / "src/netmarl/train.py").read_text()
            rows = []
            for label, scenario, algo, over, versions in cases:
                if over.get("compile") and before_compiles:
                    versions = ("before", "after")
                iters = (12 if scenario.startswith("atsc") else
                         {1: 30, 16: 6}.get(over["num_envs"], 3))
                rates: dict[str, list[float]] = {v: [] for v in versions}
                for rep in range(args.reps):  # alternate the order: no version always first
                    for v in (versions if rep % 2 == 0 else versions[::-1]):
                        rates[v].append(measure(sources[v], scenario, algo, over, iters))
                row = {"case": label, **{v: statistics.median(r) for v, r in rates.items()},
                       "runs": rates}
                if "before" in row and "after" in row:
                    row["speedup"] = row["after"] / row["before"]
                rows.append(row)
                print(json.dumps(row), flush=True)
        finally:
            subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                           check=False, capture_output=True)
    load = os.getloadavg()[0]
    result = {"date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
              "before": rev, "after": after, "reps": args.reps, "load_1min_at_end": load,
              "rows": rows}
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
