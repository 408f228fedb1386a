"""CACC (numpy platoons): environment and training throughput, the compute floor, where a
training iteration's time goes, and scaling in the number of vehicles.

Every figure is the median of several repetitions with min and max beside it; torch runs on
one thread unless a case says ``threads=2``. Compiled cases train in a fresh process each (as
``netmarl train`` does): in one long benchmark process the torch.compile state of earlier cases
(dynamo's caches and guards for shared code, the heap) sits under every later one.
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from common import RESULTS, in_fresh_process, loglog_slope, stats, write_result

#: batch sizes of the training table: 1 is the paper's setting
TRAIN_BATCHES = (1, 16, 64)


@dataclass(frozen=True)
class Case:
    """One training configuration of the throughput table."""

    scenario: str
    algo: str
    B: int
    compiled: bool = False
    threads: int = 1
    ppo: bool = False  # the PPO-style update of the tuned preset, every control step decided

    @property
    def key(self) -> str:
        """``"cacc_catchup/neurcomm/B=16 compiled"``, the table's row label."""
        return (f"{self.scenario}/{self.algo}/B={self.B}" + (" ppo" if self.ppo else "")
                + (" compiled" if self.compiled else "")
                + (f" threads={self.threads}" if self.threads > 1 else ""))

    @property
    def extra(self) -> dict[str, Any]:
        """The case's training overrides beyond the batch size."""
        out: dict[str, Any] = {"compile": True} if self.compiled else {}
        if self.ppo:  # the tuned update (4 epochs, 2 minibatches where B allows) at T_B = 60
            out |= {"learner": "ppo", "update.epochs": 4,
                    "update.minibatches": 2 if self.B % 2 == 0 else 1, "update.clip_ratio": 0.2,
                    "update.gae_lambda": 0.95, "update.advantage_norm": True}
        return out | ({"torch_threads": self.threads} if self.threads > 1 else {})

    def iterations(self, updates: int) -> int:
        """Timed iterations per repetition: fewer for larger batches."""
        return max(2, updates // (1 if self.B == 1 else 4 if self.B == 16 else 8))


def training_cases(quick: bool) -> list[Case]:
    """The throughput table's cases: every algorithm eager at B = 1, 16, 64; NeurComm and
    ImagComm compiled; both on two threads at the large batches (the best B here is 256)."""
    from netmarl.algos import algorithm_names

    algos = ["ia2c", "neurcomm", "imagcomm"] if quick else algorithm_names()
    scenarios = ["cacc_catchup"] if quick else ["cacc_catchup", "cacc_slowdown"]
    cases = [Case(sc, algo, B) for sc in scenarios for algo in algos for B in TRAIN_BATCHES]
    cases += [Case("cacc_catchup", algo, B, compiled=True) for algo in ("neurcomm", "imagcomm")
              for B in ((1,) if quick else (1, 16))]
    cases += [Case("cacc_catchup", algo, B, threads=2) for algo in ("neurcomm", "imagcomm")
              for B in ((64,) if quick else (64, 128, 256))]
    # the PPO-style update path beside A2C's: B = 1 compiled, B = 8 (the tuned preset's) and
    # the large batch on two threads
    cases += [Case("cacc_catchup", algo, B, ppo=True, compiled=compiled, threads=threads)
              for algo in ("neurcomm", "imagcomm")
              for B, compiled, threads in (((1, True, 1),) if quick else
                                           ((1, True, 1), (8, False, 1), (256, False, 2)))]
    return cases


def current_rss_mb() -> float:
    """Resident set size of this process now (``VmRSS``), MB."""
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


# ---------------------------------------------------------------------------- measurements
def env_rate(B: int, steps: int, n_vehicles: int = 8) -> float:
    """Platoon-steps per second with random actions (actions drawn before timing)."""
    from netmarl.envs import make

    env = make("cacc_catchup", num_envs=B, mode="train", n_vehicles=n_vehicles)
    env.reset(seed=0)
    acts = np.random.default_rng(0).integers(0, 4, size=(steps, B, n_vehicles))
    t0 = time.perf_counter()
    for a in acts:
        env.step(a)
    return steps * B / (time.perf_counter() - t0)


def trainer_for(scenario: str, algo: str, B: int, **extra: Any):
    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    over = {"num_envs": B, "log_test_episodes": False, **extra}
    return Trainer(resolve_config(scenario, algo, over))


def training_rates(scenario: str, algo: str, B: int, updates: int, reps: int = 1,
                   extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """Env steps per second of the full loop (rollout + update): ``reps`` timed stretches of
    ``updates`` iterations on one trainer after two warm-up iterations (with ``compile``, they
    include the compilation); ``rss_mb``: this process's RSS at the end, the trainer alive."""
    tr = trainer_for(scenario, algo, B, **(extra or {}))
    for _ in range(2):
        tr.iteration()
    rates = []
    for _ in range(reps):
        start, t0 = tr.env_steps, time.perf_counter()
        for _ in range(updates):
            tr.iteration()
        rates.append((tr.env_steps - start) / (time.perf_counter() - t0))
    rss = current_rss_mb()
    tr.close()
    return {"rates": rates, "rss_mb": rss}


def compute_floors(scenario: str, algo: str, B: int, updates: int, reps: int = 1,
                   extra: dict[str, Any] | None = None) -> list[float]:
    """Env steps per second of the bare batched forward + backward on random tensors."""
    import torch

    tr = trainer_for(scenario, algo, B, reuse_rollout_graph=False, **(extra or {}))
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


def time_shares(scenario: str, algo: str, B: int, updates: int) -> dict[str, float]:
    """Share of wall time in env, policy forward (acting), update forward, backward, optimiser
    and everything else (Python bookkeeping), measured by wrapping each call with a timer."""
    import torch
    from common import CallTimer

    tr = trainer_for(scenario, algo, B)
    tr.iteration()
    timer = CallTimer()
    for key, owner, attr in (("env", tr.env, "step"), ("act", tr.policy, "act"),
                             ("act", tr.policy, "act_tracked"),
                             ("update_forward", tr.learner, "losses"),
                             ("optimizer", tr.learner.optimizer, "step"),
                             ("backward", torch.Tensor, "backward")):
        timer.wrap(key, owner, attr)
    try:
        t0 = time.perf_counter()
        for _ in range(updates):
            tr.iteration()
        total = time.perf_counter() - t0
    finally:
        timer.restore()
    out = {k: round(v / total, 4) for k, v in timer.spent.items()}
    out["other"] = round(1 - sum(timer.spent.values()) / total, 4)
    out["steps_per_s"] = updates * tr.config.a2c.batch_size * B / total
    tr.close()
    return out


def profile_top_ops(scenario: str, algo: str, B: int, updates: int, top: int = 8
                    ) -> list[dict[str, Any]]:
    """The operators with the most self CPU time over ``updates`` training iterations
    (``torch.profiler``), as shares of the profiled total."""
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


# ---------------------------------------------------------------------------- subjects
def reps_and_updates(quick: bool) -> tuple[int, int]:
    return (3, 8) if quick else (5, 25)


def run_case(case: Case, reps: int, updates: int) -> dict[str, Any]:
    """:func:`training_rates` for ``case``; compiled cases in a fresh process."""
    kwargs = {"scenario": case.scenario, "algo": case.algo, "B": case.B,
              "updates": case.iterations(updates), "reps": reps, "extra": case.extra}
    if case.compiled:
        return in_fresh_process("cacc.training_rates", kwargs)
    return training_rates(**kwargs)


def throughput(quick: bool) -> dict[str, Any]:
    """The environment alone at B = 1 .. 64 and every training case, with its RSS."""
    import torch

    torch.set_num_threads(1)
    reps, updates = reps_and_updates(quick)
    res: dict[str, Any] = {"quick": quick, "cacc_env": {}, "training": {}, "case_rss_mb": {}}
    for B in (1, 4, 16, 64):
        res["cacc_env"][f"B={B}"] = stats(env_rate(B, 400 if quick else 2000)
                                          for _ in range(reps))
    for case in training_cases(quick):
        done = run_case(case, reps, updates)
        res["training"][case.key] = stats(done["rates"])
        res["case_rss_mb"][case.key] = done["rss_mb"]
        print(f"{case.key:45s} {res['training'][case.key]['median']:10,.0f} env steps/s",
              flush=True)
    res["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return res


def floor(quick: bool) -> dict[str, Any]:
    """The compute floor of every training case below B = 64."""
    import torch

    torch.set_num_threads(1)
    reps, updates = reps_and_updates(quick)
    out: dict[str, Any] = {}
    for case in training_cases(quick):
        if case.B < 64:
            out[case.key] = stats(compute_floors(case.scenario, case.algo, case.B, updates, reps,
                                                 case.extra))
            print(f"{case.key:45s} {out[case.key]['median']:10,.0f} env steps/s", flush=True)
    return {"quick": quick, "floor": out}


def breakdown(quick: bool) -> dict[str, Any]:
    """Time shares of NeurComm and ImagComm at B = 1 and 16, and NeurComm's top operators."""
    import torch

    torch.set_num_threads(1)
    _, updates = reps_and_updates(quick)
    shares = {f"cacc_catchup/{algo}/B={B}": time_shares("cacc_catchup", algo, B, updates)
              for algo in ("neurcomm", "imagcomm") for B in (1, 16)}
    profile = {f"cacc_catchup/neurcomm/B={B}": profile_top_ops("cacc_catchup", "neurcomm", B, 4)
               for B in (1, 16)}
    return {"quick": quick, "breakdown": shares, "profile": profile}


def scaling(quick: bool) -> dict[str, Any]:
    """NeurComm training cost per env step and per agent-step as the platoon grows."""
    import torch

    torch.set_num_threads(1)
    sizes = (8, 32, 128) if quick else (8, 32, 128, 512)
    batches: dict[str, Any] = {}
    for B in (1, 16):
        rows = []
        for n in sizes:
            updates = 3 if n >= 128 else 6
            rate = statistics.median(
                training_rates("cacc_catchup", "neurcomm", B, updates,
                               extra={"env.n_vehicles": n})["rates"][0]
                for _ in range(2 if quick else 3))
            rows.append({"n_agents": n, "env_steps_per_s": rate,
                         "us_per_env_step": 1e6 / rate, "us_per_agent_step": 1e6 / rate / n})
        slope = loglog_slope([r["n_agents"] for r in rows], [r["us_per_agent_step"] for r in rows])
        batches[f"B={B}"] = {"rows": rows, "loglog_slope_per_agent_step": slope}
    return {"quick": quick, "scenario": "cacc_catchup", "algo": "neurcomm", "batches": batches}


SUBJECTS: dict[str, tuple[Callable[[bool], dict[str, Any]], str]] = {
    "throughput": (throughput, "the environment alone (random actions, B = 1 .. 64) and "
                   "training (rollout + update) of every algorithm at B = 1, 16, 64, "
                   "compiled cases, and B = 64 .. 256 on two threads"),
    "floor": (floor, "the compute floor: the bare batched forward + backward of the same "
              "networks on random tensors, per training case below B = 64"),
    "breakdown": (breakdown, "share of a training iteration's wall time in env, acting, "
                  "update forward, backward, optimiser and the rest; top torch operators"),
    "scaling": (scaling, "NeurComm training cost per agent-step for N = 8 .. 512 vehicles, "
                "B = 1 and 16"),
}


def add_parser(subject: str, families: argparse._SubParsersAction) -> None:
    """``bench.py SUBJECT cacc``."""
    measure, text = SUBJECTS[subject]
    p = families.add_parser("cacc", help=text, description=f"CACC: {text}.")
    p.add_argument("--quick", action="store_true",
                   help="fewer cases and repetitions (minutes instead of tens of minutes)")
    p.add_argument("--out", type=Path, default=RESULTS / f"cacc_{subject}.json",
                   help="result file (default: %(default)s)")
    p.set_defaults(run=lambda args: write_result(args.out, measure(args.quick),
                                                 args.command_line))
