"""Memory over a long training run: RSS sampled while ``netmarl train`` runs, and its slope
(``bench.py memory``).

Runs the real command line in a child process (so logging, TensorBoard, checkpoints and, for
ATSC, the SUMO worker processes are all included) and samples, every ``--interval`` seconds, the
resident set size of the child and all its descendants (from ``/proc``) together with the number
of env steps done so far (the last row of ``train.csv``). The slope of a least-squares line
through the samples after warm-up is reported in MB per 100k env steps (and per minute); flat
memory is a slope near zero. ``train.csv`` gets a row per finished episode, so
ATSC runs use short episodes to get enough distinct step counts.

Examples::

    python benchmarks/bench.py memory --scenario cacc_catchup --algo neurcomm --envs 16 \\
        --steps 1000000 --max-seconds 300
    python benchmarks/bench.py memory --scenario atsc_grid --algo neurcomm --envs 2 \\
        --steps 100000 --max-seconds 300 --set env.episode_seconds=300
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

PAGE_MB = os.sysconf("SC_PAGE_SIZE") / 2**20


@dataclass(frozen=True)
class Sample:
    """One measurement: seconds since start, env steps done, RSS (MB) of the process tree and
    of the trainer process alone (the rest is SUMO workers)."""

    wall_s: float
    env_steps: int
    rss_mb: float
    main_rss_mb: float


def _children(pid: int) -> list[int]:
    """Direct children of ``pid``, read from ``/proc/<pid>/task/*/children``."""
    out: list[int] = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            continue
    return out


def rss_mb(pid: int) -> float:
    """Resident memory of one process in MB (0 if it has vanished)."""
    try:
        return int(Path(f"/proc/{pid}/statm").read_text().split()[1]) * PAGE_MB
    except (OSError, IndexError, ValueError):
        return 0.0


def tree_rss_mb(pid: int) -> float:
    """Resident memory in MB of ``pid`` and all its descendants."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        total += rss_mb(p)
        todo += _children(p)
    return total


def last_env_steps(csv_path: Path) -> int | None:
    """``env_steps`` of the last complete row of ``train.csv`` (None before the first row)."""
    try:
        with open(csv_path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(0, fh.tell() - 8192))
            lines = fh.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    for line in reversed(lines[:-1] if lines else []):  # the last line may be torn
        fields = line.split(",")
        if len(fields) > 1 and fields[1].isdigit():
            return int(fields[1])
    return None


def run_and_sample(cmd: list[str], csv_path: Path, interval: float, max_seconds: float
                   ) -> tuple[list[Sample], int]:
    """Run ``cmd``, sampling until it exits or ``max_seconds`` pass; returns samples and rc."""
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    samples: list[Sample] = []
    t0 = time.monotonic()
    try:
        while proc.poll() is None and time.monotonic() - t0 < max_seconds:
            time.sleep(interval)
            steps = last_env_steps(csv_path)
            main_rss = rss_mb(proc.pid)
            if steps is not None and main_rss > 0:  # 0: the run has just exited
                samples.append(Sample(time.monotonic() - t0, steps, tree_rss_mb(proc.pid),
                                      main_rss))
    finally:
        if proc.poll() is None:
            proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    rc = proc.returncode
    if rc not in (0, -15) and proc.stderr is not None:
        print(proc.stderr.read().decode("utf-8", "replace")[-2000:], file=sys.stderr)
    return samples, rc


def summarise(samples: list[Sample], warmup: float) -> dict[str, float]:
    """Slope (MB per 100k env steps) after dropping the first ``warmup`` fraction of samples."""
    if len(samples) < 4:
        raise SystemExit(f"only {len(samples)} samples: run longer or sample more often")
    kept = samples[int(len(samples) * warmup):]
    x = np.array([s.env_steps for s in kept], dtype=float)
    y = np.array([s.rss_mb for s in kept])
    t = np.array([s.wall_s for s in kept])
    slope = float(np.polyfit(x, y, 1)[0]) if np.ptp(x) > 0 else float("nan")
    per_minute = float(np.polyfit(t, y, 1)[0]) * 60 if np.ptp(t) > 0 else float("nan")
    quarter = max(1, len(kept) // 4)
    return {"samples": len(samples), "env_steps": samples[-1].env_steps,
            "wall_s": round(samples[-1].wall_s, 1),
            "rss_first_mb": round(samples[0].rss_mb, 1),
            "rss_after_warmup_mb": round(kept[0].rss_mb, 1),
            "rss_last_mb": round(samples[-1].rss_mb, 1),
            "rss_max_mb": round(max(s.rss_mb for s in samples), 1),
            "rss_median_first_quarter_mb": round(float(np.median(y[:quarter])), 1),
            "rss_median_last_quarter_mb": round(float(np.median(y[-quarter:])), 1),
            "main_rss_first_mb": round(kept[0].main_rss_mb, 1),
            "main_rss_last_mb": round(samples[-1].main_rss_mb, 1),
            "slope_mb_per_100k_steps": round(slope * 1e5, 3),
            "slope_mb_per_minute": round(per_minute, 3)}


def run(args: argparse.Namespace) -> None:
    with tempfile.TemporaryDirectory(prefix="netmarl-bench-memory-") as tmp:
        run_dir = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "netmarl.cli", "train", "--scenario", args.scenario,
               "--algo", args.algo, "--envs", str(args.envs), "--steps", str(args.steps),
               "--run-dir", str(run_dir), "--no-progress"]
        for pair in args.set:
            cmd += ["--set", pair]
        samples, rc = run_and_sample(cmd, run_dir / "train.csv", args.interval,
                                     args.max_seconds)
    summary = {"scenario": args.scenario, "algo": args.algo, "num_envs": args.envs,
               "exit": rc, **summarise(samples, args.warmup)}
    print(json.dumps(summary, indent=2))
    if args.out:
        Path(args.out).write_text(json.dumps(
            {"command": args.command_line, **summary, "trace": [s.__dict__ for s in samples]},
            indent=1) + "\n")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``bench.py memory``."""
    ap = sub.add_parser("memory", help="RSS over a long netmarl train run and its slope",
                        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", default="cacc_catchup")
    ap.add_argument("--algo", default="neurcomm")
    ap.add_argument("--envs", type=int, default=16, help="env copies B")
    ap.add_argument("--steps", type=int, default=1_000_000, help="total env steps")
    ap.add_argument("--max-seconds", type=float, default=300.0, help="stop the run after this")
    ap.add_argument("--interval", type=float, default=2.0, help="seconds between samples")
    ap.add_argument("--warmup", type=float, default=0.1, help="fraction of samples dropped")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="extra `netmarl train --set` overrides")
    ap.add_argument("--out", help="write the summary and samples as JSON here")
    ap.set_defaults(run=run)
