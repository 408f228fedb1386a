"""``bench.py device``: training throughput on a device (a GPU, or the CPU for the baseline).

CACC NeurComm and ImagComm with the torch platoon (``env.backend=torch``, float32) on the
device at B = 1, 64, 1024 and 4096, and ATSC Grid NeurComm at B = 1 (SUMO on the CPU, the
networks on the device). Every case trains in a fresh process (compiled state and CUDA context
of one case never leak into the next), times ``--updates`` iterations after two warm-up ones and
reports env steps per second; the JSON names the device (``torch.cuda.get_device_name``).

Run on a GPU machine::

    python benchmarks/bench.py device --device cuda --out benchmarks/results/device_cuda.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from common import RESULTS, in_fresh_process, machine, stats, write_result

#: (scenario, algo, B) of the table; ATSC keeps SUMO on the CPU
CASES = ([("cacc_catchup", algo, B) for algo in ("neurcomm", "imagcomm")
          for B in (1, 64, 1024, 4096)] + [("atsc_grid", "neurcomm", 1)])


def device_name(device: str) -> str:
    import torch

    if device.startswith("cuda") and torch.cuda.is_available():
        return torch.cuda.get_device_name(0)
    return "cpu"


def case_rate(scenario: str, algo: str, B: int, device: str, updates: int, reps: int
              ) -> dict[str, Any]:
    """Env steps per second of ``reps`` stretches of ``updates`` iterations (one process)."""
    import torch

    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    over: dict[str, Any] = {"num_envs": B, "log_test_episodes": False, "device": device}
    if scenario.startswith("cacc"):
        over |= {"env.backend": "torch", "env.dtype": "float32"}
    trainer = Trainer(resolve_config(scenario, algo, over))
    for _ in range(2):
        trainer.iteration()
    rates = []
    for _ in range(reps):
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        start, t0 = trainer.env_steps, time.perf_counter()
        for _ in range(updates):
            trainer.iteration()
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        rates.append((trainer.env_steps - start) / (time.perf_counter() - t0))
    trainer.close()
    return {"rates": rates}


def measure(device: str, updates: int, reps: int, quick: bool) -> dict[str, Any]:
    cases = CASES[:2] + CASES[4:6] if quick else CASES
    out: dict[str, Any] = {"device": device, "device_name": device_name(device),
                           "machine": machine(), "updates": updates, "training": {}}
    for scenario, algo, B in cases:
        done = in_fresh_process("device.case_rate", {
            "scenario": scenario, "algo": algo, "B": B, "device": device,
            "updates": updates, "reps": reps})
        key = f"{scenario}/{algo}/B={B}"
        out["training"][key] = stats(done["rates"])
        print(f"{key:32s} {out['training'][key]['median']:12,.0f} env steps/s", flush=True)
    return out


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("device", help="training throughput on a device (GPU), torch platoon",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--device", default="cuda", help="cuda (default), cpu or auto")
    p.add_argument("--updates", type=int, default=10, help="timed iterations per repetition")
    p.add_argument("--reps", type=int, default=3, help="repetitions per case")
    p.add_argument("--quick", action="store_true", help="B = 1 and 64 of each algorithm only")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (default: benchmarks/results/device_<device>.json)")

    def run(args: argparse.Namespace) -> None:
        out = args.out or RESULTS / f"device_{args.device}.json"
        write_result(out, measure(args.device, args.updates, args.reps, args.quick),
                     args.command_line)

    p.set_defaults(run=run)
