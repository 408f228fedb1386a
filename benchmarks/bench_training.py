"""Training-side benchmarks: CACC env throughput, training throughput per algorithm, the compute
floor, a time breakdown, peak memory and scaling in the number of agents.

Every figure is the median of ``reps`` repetitions with min and max beside it. Run through
``benchmarks/run.py`` (``make bench`` / ``make bench-quick``), or alone:
``python benchmarks/bench_training.py --quick``.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from netmarl.algos import algorithm_names
from netmarl.envs import make
from netmarl.train import Trainer, resolve_config


def stats(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "reps": len(values)}


def repeat(fn: Callable[[], float], reps: int) -> dict[str, float]:
    return stats([fn() for _ in range(reps)])


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def current_rss_mb() -> float:
    """Resident set size of this process now (``VmRSS``), MB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


#: RSS of this process at the end of each training case (its trainer still alive), MB
CASE_RSS: dict[str, float] = {}


# ---------------------------------------------------------------------------- environment
def cacc_env_rate(B: int, steps: int, n_vehicles: int = 8) -> float:
    """Platoon-steps per second with random actions (actions drawn before timing)."""
    env = make("cacc_catchup", num_envs=B, mode="train", n_vehicles=n_vehicles)
    env.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 4, size=(steps, B, n_vehicles))
    t0 = time.perf_counter()
    for a in acts:
        env.step(a)
    return steps * B / (time.perf_counter() - t0)


# ---------------------------------------------------------------------------- training
def trainer_for(scenario: str, algo: str, B: int, **extra: Any) -> Trainer:
    over = {"num_envs": B, "log_test_episodes": False, **extra}
    return Trainer(resolve_config(scenario, algo, over))


def training_rates(scenario: str, algo: str, B: int, updates: int, reps: int = 1,
                   **extra: Any) -> list[float]:
    """Env steps per second of the full loop (rollout + update): ``reps`` timed stretches of
    ``updates`` iterations on one trainer, after two warm-up iterations (with ``compile``,
    they include the compilation)."""
    tr = trainer_for(scenario, algo, B, **extra)
    for _ in range(2):
        tr.iteration()
    rates = []
    for _ in range(reps):
        start, t0 = tr.env_steps, time.perf_counter()
        for _ in range(updates):
            tr.iteration()
        rates.append((tr.env_steps - start) / (time.perf_counter() - t0))
    CASE_RSS[case_key(scenario, algo, B, bool(extra.get("compile")),
                      int(extra.get("torch_threads", 1)))] = current_rss_mb()
    tr.close()
    return rates


def fresh_training_rates(scenario: str, algo: str, B: int, updates: int, reps: int = 1,
                         **extra: Any) -> list[float]:
    """:func:`training_rates` in a fresh interpreter, as ``netmarl train`` runs one training per
    process; the case's RSS is that process's own. Used for the compiled cases: in one long
    benchmark process, the torch.compile state left by earlier cases (dynamo's caches and
    guards for shared code, the heap) sits under every later case, which no user's run has."""
    case = {"scenario": scenario, "algo": algo, "B": B, "updates": updates, "reps": reps,
            "extra": extra}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "case.json"
        subprocess.run([sys.executable, __file__, "--one-case", json.dumps(case),
                        "--out", str(out)], check=True, stdout=subprocess.DEVNULL)
        done = json.loads(out.read_text())
    CASE_RSS.update(done["case_rss_mb"])
    return done["rates"]


def training_rate(scenario: str, algo: str, B: int, updates: int, **extra: Any) -> float:
    """One stretch of :func:`training_rates`."""
    return training_rates(scenario, algo, B, updates, 1, **extra)[0]


def compute_floors(scenario: str, algo: str, B: int, updates: int, reps: int = 1,
                   **extra: Any) -> list[float]:
    """Env steps per second of the bare batched forward + backward on random tensors."""
    tr = trainer_for(scenario, algo, B, reuse_rollout_graph=False, **extra)
    tr.collect()
    batch = tr.buffer.batch(tr._bootstrap, tr._start_state)
    batch.obs.normal_()
    returns, adv = torch.randn_like(batch.values), torch.randn_like(batch.values)
    params = list(tr.policy.parameters())

    def once() -> None:
        terms, _ = tr.learner.losses(batch, returns, adv)
        grads = torch.autograd.grad(sum(terms.values()), params, allow_unused=True)
        del grads

    once()
    rates = []
    for _ in range(reps):
        t0 = time.perf_counter()
        for _ in range(updates):
            once()
        rates.append(updates * tr.config.a2c.batch_size * B / (time.perf_counter() - t0))
    tr.close()
    return rates


def breakdown(scenario: str, algo: str, B: int, updates: int) -> dict[str, float]:
    """Share of wall time in env, policy forward (acting), update forward, backward, optimiser
    and everything else (Python bookkeeping), measured by wrapping each call with a timer."""
    tr = trainer_for(scenario, algo, B)
    tr.iteration()
    spent = {"env": 0.0, "act": 0.0, "update_forward": 0.0, "backward": 0.0, "optimizer": 0.0}

    def timed(key: str, fn: Callable) -> Callable:
        def wrapper(*a: Any, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[key] += time.perf_counter() - t
        return wrapper

    tr.env.step = timed("env", tr.env.step)
    tr.policy.act = timed("act", tr.policy.act)
    tr.policy.act_tracked = timed("act", tr.policy.act_tracked)
    tr.learner.losses = timed("update_forward", tr.learner.losses)
    tr.learner.optimizer.step = timed("optimizer", tr.learner.optimizer.step)
    orig_backward = torch.Tensor.backward
    torch.Tensor.backward = timed("backward", orig_backward)
    try:
        t0 = time.perf_counter()
        for _ in range(updates):
            tr.iteration()
        total = time.perf_counter() - t0
    finally:
        torch.Tensor.backward = orig_backward
    spent["other"] = total - sum(spent.values())
    out = {k: round(v / total, 4) for k, v in spent.items()}
    out["steps_per_s"] = updates * tr.config.a2c.batch_size * B / total
    tr.close()
    return out


def profile_top_ops(scenario: str, algo: str, B: int, updates: int, top: int = 8
                    ) -> list[dict[str, Any]]:
    """The operators with the most self CPU time over ``updates`` training iterations
    (``torch.profiler``), as shares of the profiled total: where the time goes inside torch."""
    from torch.profiler import ProfilerActivity, profile

    tr = trainer_for(scenario, algo, B)
    tr.iteration()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(updates):
            tr.iteration()
    tr.close()
    events = [e for e in prof.key_averages() if e.self_cpu_time_total > 0]
    total = sum(e.self_cpu_time_total for e in events)
    events.sort(key=lambda e: e.self_cpu_time_total, reverse=True)
    return [{"op": e.key, "share": e.self_cpu_time_total / total, "calls": e.count,
             "us_per_call": e.self_cpu_time_total / e.count} for e in events[:top]]


# ---------------------------------------------------------------------------- suites
#: batch sizes of the training table: 1 is the paper's setting; the largest is the best here
TRAIN_BATCHES = (1, 16, 64)


def case_key(scenario: str, algo: str, B: int, compiled: bool, threads: int = 1) -> str:
    return (f"{scenario}/{algo}/B={B}" + (" compiled" if compiled else "")
            + (f" threads={threads}" if threads > 1 else ""))


def run_training_suite(quick: bool) -> dict[str, Any]:
    reps = 3 if quick else 5
    upd = 8 if quick else 25
    algos = ["ia2c", "neurcomm", "imagcomm"] if quick else algorithm_names()
    scenarios = ["cacc_catchup"] if quick else ["cacc_catchup", "cacc_slowdown"]
    res: dict[str, Any] = {"cacc_env": {}, "training": {}, "floor": {}, "breakdown": {}}
    for B in (1, 4, 16, 64):
        res["cacc_env"][f"B={B}"] = repeat(
            lambda B=B: cacc_env_rate(B, 400 if quick else 2000), reps)
    cases = [(sc, algo, B, False, 1) for sc in scenarios for algo in algos
             for B in TRAIN_BATCHES]
    # torch.compile (about a minute of compilation per case, cached on disk afterwards)
    cases += [("cacc_catchup", algo, B, True, 1) for algo in ("neurcomm", "imagcomm")
              for B in ((1,) if quick else (1, 16))]
    # both cores of a 2-core machine for the large batches (the best B is beyond 64 here)
    cases += [("cacc_catchup", algo, B, False, 2) for algo in ("neurcomm", "imagcomm")
              for B in ((64,) if quick else (64, 128, 256))]
    for scenario, algo, B, compiled, threads in cases:
        key = case_key(scenario, algo, B, compiled, threads)
        extra: dict[str, Any] = {"compile": True} if compiled else {}
        if threads > 1:
            extra["torch_threads"] = threads
        iters = max(2, upd // (1 if B == 1 else 4 if B == 16 else 8))
        rates = fresh_training_rates if compiled else training_rates
        res["training"][key] = stats(rates(scenario, algo, B, iters, reps, **extra))
        if B < 64:
            res["floor"][key] = stats(compute_floors(scenario, algo, B, upd, reps, **extra))
    for algo in ("neurcomm", "imagcomm"):
        for B in (1, 16):
            res["breakdown"][f"cacc_catchup/{algo}/B={B}"] = breakdown("cacc_catchup", algo, B,
                                                                      upd)
    res["profile"] = {f"cacc_catchup/neurcomm/B={B}": profile_top_ops("cacc_catchup", "neurcomm",
                                                                      B, 4)
                      for B in (1, 16)}
    res["peak_rss_mb"] = peak_rss_mb()
    res["case_rss_mb"] = {k: CASE_RSS[k] for k in res["training"] if k in CASE_RSS}
    return res


def run_scaling_suite(quick: bool) -> dict[str, Any]:
    """NeurComm training cost per env step and per agent-step as N grows (CACC)."""
    sizes = (8, 32, 128) if quick else (8, 32, 128, 512)
    out: dict[str, Any] = {"cacc_neurcomm": {}}
    for B in (1, 16):
        rows = []
        for n in sizes:
            upd = 3 if n >= 128 else 6
            rate = statistics.median([training_rate(
                "cacc_catchup", "neurcomm", B, upd, **{"env.n_vehicles": n})
                for _ in range(2 if quick else 3)])
            rows.append({"n_agents": n, "env_steps_per_s": rate,
                         "us_per_env_step": 1e6 / rate, "us_per_agent_step": 1e6 / rate / n})
        slope = float(np.polyfit(np.log([r["n_agents"] for r in rows]),
                                 np.log([r["us_per_agent_step"] for r in rows]), 1)[0])
        out["cacc_neurcomm"][f"B={B}"] = {"rows": rows, "loglog_slope_per_agent_step": slope}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", default="benchmarks/results/training.json")
    parser.add_argument("--one-case", metavar="JSON", help=argparse.SUPPRESS)  # fresh_training_rates
    args = parser.parse_args()
    torch.set_num_threads(1)
    if args.one_case:
        case = json.loads(args.one_case)
        rates = training_rates(case["scenario"], case["algo"], case["B"], case["updates"],
                               case["reps"], **case["extra"])
        Path(args.out).write_text(json.dumps({"rates": rates, "case_rss_mb": CASE_RSS}))
        return
    res = {"training": run_training_suite(args.quick), "scaling": run_scaling_suite(args.quick)}
    with open(args.out, "w") as fh:
        json.dump(res, fh, indent=2)
    print(json.dumps(res, indent=2)[:3000])


if __name__ == "__main__":
    main()
