"""The compiled acting step three ways, in one process: ``torch.compile`` with inductor's Python
wrapper, with its C++ wrapper, and compiled ahead of time (AOTInductor, ``netmarl.nn.aot``).

``NetworkedPolicy.enable_compile`` runs acting without autograd through the AOT step; this
measurement shows why. For each algorithm it compiles the same B = 1 step each way, checks
that they return the same tensors, then times them in alternating blocks (so that machine load
hits all alike) and writes ``benchmarks/results/act_step.json``.

    python benchmarks/bench.py act-step --algos neurcomm,imagcomm --reps 7
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from common import RESULTS, write_result

WRAPPERS = {"python": {}, "cpp": {"cpp_wrapper": True}}  # torch.compile options


def time_steps(algo: str, scenario: str, reps: int, calls: int) -> dict:
    """Microseconds per compiled step call for each variant (median and all repetitions)."""
    import torch

    from netmarl.nn import allow_recompiles
    from netmarl.nn.aot import AOTStep
    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    trainer = Trainer(resolve_config(scenario, algo, {"num_envs": 1, "log_test_episodes": False}))
    policy = trainer.policy
    allow_recompiles()
    steps = {name: torch.compile(policy._decide_tensors, dynamic=False, options=opts)
             for name, opts in WRAPPERS.items()}
    steps["aot"] = AOTStep(policy, policy._decide_tensors)
    N, B = policy.ctx.n_agents, 1
    gen = torch.Generator().manual_seed(0)
    obs = torch.randn(B, N, policy.ctx.obs_dim, generator=gen)  # [B, N, S]
    fingerprints = torch.rand(B, N, policy.ctx.n_actions, generator=gen)  # [B, N, A]
    first = torch.zeros(B, dtype=torch.bool)  # [B]
    h, c = policy.initial_state(B)  # [N, B, H] each
    uniforms = torch.rand(N, B, 1, generator=gen)  # [N, B, 1]
    args = (obs, fingerprints, first, h, c, uniforms)
    compile_s, outputs = {}, {}
    with torch.no_grad():
        for name, step in steps.items():
            t0 = time.perf_counter()
            outputs[name] = step(*args)
            compile_s[name] = round(time.perf_counter() - t0, 1)
        for a, b in zip(outputs["python"][:7], outputs["cpp"][:7]):
            torch.testing.assert_close(a, b, rtol=0, atol=0)
        for a, b in zip(outputs["python"][:7], outputs["aot"][:7]):  # another kernel build:
            torch.testing.assert_close(a, b)  # equal up to float rounding
        runs: dict[str, list[float]] = {name: [] for name in steps}
        for rep in range(reps):
            for name in (list(steps) if rep % 2 == 0 else list(steps)[::-1]):  # alternate
                for _ in range(calls // 10):  # warm the caches for this variant
                    steps[name](*args)
                t0 = time.perf_counter()
                for _ in range(calls):
                    steps[name](*args)
                runs[name].append((time.perf_counter() - t0) / calls * 1e6)
    trainer.close()
    median = {name: statistics.median(v) for name, v in runs.items()}
    return {"algo": algo, "scenario": scenario, "us_per_step": median, "runs": runs,
            "speedup": median["python"] / median["cpp"],
            "aot_speedup_over_cpp": median["cpp"] / median["aot"], "compile_s": compile_s}


def run(args: argparse.Namespace) -> None:
    import torch

    torch.set_num_threads(1)
    rows = []
    for algo in args.algos.split(","):
        row = time_steps(algo.strip(), args.scenario, args.reps, args.calls)
        print(json.dumps({k: row[k] for k in ("algo", "us_per_step", "speedup",
                                             "aot_speedup_over_cpp", "compile_s")}), flush=True)
        rows.append(row)
    write_result(args.out, {"torch": torch.__version__, "reps": args.reps, "calls": args.calls,
                            "rows": rows}, args.command_line)


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``bench.py act-step``."""
    p = sub.add_parser("act-step", help="the compiled B = 1 acting step three ways (Python and "
                       "C++ wrapper, ahead of time)", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", default="neurcomm,imagcomm", help="comma-separated algorithms")
    p.add_argument("--scenario", default="cacc_catchup")
    p.add_argument("--reps", type=int, default=7, help="alternating timed blocks per variant")
    p.add_argument("--calls", type=int, default=300, help="step calls per timed block")
    p.add_argument("--out", type=Path, default=RESULTS / "act_step.json",
                   help="result file (default: %(default)s)")
    p.set_defaults(run=run)
