"""Two variants of one training, in alternating fresh processes, and their paired ratio.

A variant is a set of training overrides (``--a-set KEY=VALUE``, read as ``netmarl train
--set`` reads them), environment variables for its process (``--a-env VAR=VALUE``, for
example ``LD_PRELOAD=...``) and optionally a git revision (``--a-rev REV``: that revision's
``src/``, checked out into a temporary worktree). ``--set`` applies to both. Each pair runs
each variant once per scenario, each in a fresh process of its own (as ``netmarl train`` runs
one training per process), the order flipping every pair so that neither always runs first:
the machine's drift (10-30 % between runs here) then hits both alike, and the ratio within a
pair is what to read.

One run of a variant: ``--warmup-episodes`` episodes (compilation included), then
``--episodes`` timed episodes, and per control step (all copies together) the wall time
(``total``), the part inside ``env.step`` (``env_step``), and for ATSC at B = 1 with libsumo
the part inside SUMO's own stepping (``sumo_step``) and the rest (``netmarl``: everything but
SUMO's stepping, which moves with each run's traffic); the trained parameters' digest at the
end (equal digests: equal trajectories). ``--floor`` (ATSC): before each timed episode, the
``sumo`` binary alone on the same network and demand under static programs, in the variant's
environment (its ``LD_PRELOAD`` included; with ``env.sumo_preload`` it also times the binary
with that library). The ratio is b's ``--metric`` over a's: below 1, b is faster.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    RESULTS,
    ROOT,
    CallTimer,
    in_fresh_process,
    median_range,
    params_digest,
    parse_assignments,
    parse_overrides,
    sumo_seconds,
    write_result,
)

#: the per-step figures a ratio can be read from (milliseconds per control step)
METRICS = ("total", "netmarl", "sumo_step", "env_step")


@dataclass
class Variant:
    """One side of the comparison."""

    name: str
    overrides: dict[str, Any] = field(default_factory=dict)
    env: dict[str, str] = field(default_factory=dict)
    rev: str | None = None

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "set": self.overrides, "env": self.env, "rev": self.rev}


# ---------------------------------------------------------------------------- one side
def check_preloaded() -> None:
    """Every library in ``LD_PRELOAD`` is mapped into this process (``ld.so`` only warns when
    it cannot preload one, and the run would measure the stock allocator)."""
    libs = os.environ.get("LD_PRELOAD", "").replace(":", " ").split()
    maps = Path("/proc/self/maps").read_text()
    missing = [lib for lib in libs if os.path.realpath(lib) not in maps]
    if missing:
        raise RuntimeError(f"LD_PRELOAD named {missing}, not loaded")


def floor_sampler(trainer: Any, scenario: str) -> Callable[[], dict[str, float]]:
    """The floor before a timed episode (``--floor``), in ms per control step."""
    import atsc

    seconds = int(trainer.env.config.episode_seconds)
    key = scenario.removeprefix("atsc_")
    library = trainer.config.env.get("sumo_preload")

    def sample() -> dict[str, float]:
        out = {"floor_ms": 1e3 / atsc.sumo_alone(key, seconds)["control_steps_per_s"]}
        if library:
            out["preloaded_floor_ms"] = 1e3 / atsc.sumo_alone(
                key, seconds, env=atsc.child_env(library))["control_steps_per_s"]
        return out

    return sample


def timed_episode(trainer: Any, timer: CallTimer, iters: int,
                  floor: Callable[[], dict[str, float]] | None) -> dict[str, float]:
    """One timed episode of :func:`measure_side`, ms per control step by part."""
    row = floor() if floor else {}
    timer.reset()
    sumo0, env_steps0 = sumo_seconds(trainer.env), trainer.env_steps
    t0 = time.perf_counter()
    for _ in range(iters):
        trainer.iteration()
    wall = time.perf_counter() - t0
    steps = (trainer.env_steps - env_steps0) / trainer.config.num_envs  # control steps
    out = {"total": 1e3 * wall / steps, "env_step": 1e3 * timer.spent["env_step"] / steps,
           "env_steps_per_s": (trainer.env_steps - env_steps0) / wall}
    if sumo0 is not None:
        out["sumo_step"] = 1e3 * (sumo_seconds(trainer.env) - sumo0) / steps
        out["netmarl"] = out["total"] - out["sumo_step"]
    if "floor_ms" in row:
        row["vs_floor"] = out["total"] / row["floor_ms"]
    return out | row


def measure_side(scenario: str, algo: str, overrides: dict[str, Any], warmup_episodes: int,
                 episodes: int, floor: bool) -> dict[str, Any]:
    """One variant's training in this process (:func:`run_pairs` calls it in a fresh one)."""
    from netmarl.train import Trainer

    try:
        from netmarl.runconfig import resolve_config
    except ImportError:  # a revision from before the config moved out of netmarl.train
        from netmarl.train import resolve_config  # type: ignore[attr-defined, no-redef]

    check_preloaded()
    cfg = resolve_config(scenario, algo, {"log_test_episodes": False, **overrides})
    trainer = Trainer(cfg)
    timer = CallTimer()
    try:
        timer.wrap("env_step", trainer.env, "step")
        per_update = cfg.a2c.batch_size * getattr(cfg, "decision_interval", 1)  # control steps
        iters = max(1, trainer.env.spec.episode_steps // per_update)
        t0 = time.perf_counter()
        for _ in range(iters * warmup_episodes):
            trainer.iteration()
        warmup = time.perf_counter() - t0
        sampler = floor_sampler(trainer, scenario) if floor else None
        rows = [timed_episode(trainer, timer, iters, sampler) for _ in range(episodes)]
        digest = params_digest(trainer.policy)
    finally:
        timer.restore()
        trainer.close()
    return {"ms_per_step": {k: float(np.median([r[k] for r in rows])) for k in rows[0]
                            if k not in ("vs_floor", "env_steps_per_s")},
            "env_steps_per_s": float(np.median([r["env_steps_per_s"] for r in rows])),
            "steps_per_episode": iters * per_update, "warmup_s": warmup,
            "episodes": rows, "params_sha256": digest,
            "ld_preload": os.environ.get("LD_PRELOAD")}


# ---------------------------------------------------------------------------- pairs
@contextlib.contextmanager
def source_trees(variants: list[Variant]) -> Iterator[list[Path | None]]:
    """Per variant, the ``src/`` of its revision in a temporary git worktree (None: this
    checkout's)."""
    with tempfile.TemporaryDirectory(prefix="netmarl-ab-") as tmp:
        trees: list[Path | None] = []
        try:
            for i, v in enumerate(variants):
                tree = Path(tmp) / f"tree{i}" if v.rev else None
                if tree:
                    subprocess.run(["git", "worktree", "add", "--detach", str(tree), v.rev],
                                   cwd=ROOT, check=True, capture_output=True)
                trees.append(tree)
            yield [t / "src" if t else None for t in trees]
        finally:
            for t in trees:
                if t:
                    subprocess.run(["git", "worktree", "remove", "--force", str(t)], cwd=ROOT,
                                   check=False, capture_output=True)


def run_pairs(args: argparse.Namespace, variants: list[Variant], shared: dict[str, Any],
              sources: list[Path | None]) -> Iterator[dict[str, Any]]:
    """``args.pairs`` pairs per scenario; yields a row per pair and scenario."""
    for pair in range(args.pairs):
        for scenario in args.scenario:
            order = (0, 1) if pair % 2 == 0 else (1, 0)
            res: dict[str, Any] = {}
            for i in order:
                v = variants[i]
                res["ab"[i]] = in_fresh_process("ab.measure_side", {
                    "scenario": scenario, "algo": args.algo, "overrides": shared | v.overrides,
                    "warmup_episodes": args.warmup_episodes, "episodes": args.episodes,
                    "floor": args.floor}, env=v.env, src=sources[i])
            row = {"scenario": scenario, "pair": pair, "first": "ab"[order[0]], **res,
                   "ratio": ratio(res, args.metric)}
            print(f"{scenario:12s} pair {pair}: {args.metric}, ms per step: "
                  f"{variants[0].name} {shown(res['a'], args.metric)}, "
                  f"{variants[1].name} {shown(res['b'], args.metric)}; digests "
                  f"{res['a']['params_sha256']} / {res['b']['params_sha256']}", flush=True)
            yield row


def shown(side: dict[str, Any], metric: str) -> str:
    value = side["ms_per_step"].get(metric)
    return "-" if value is None else f"{value:.2f}"


def ratio(row: dict[str, Any], metric: str) -> float | None:
    """b's ``metric`` over a's in one pair (None where a side lacks it)."""
    a, b = row["a"]["ms_per_step"].get(metric), row["b"]["ms_per_step"].get(metric)
    return b / a if a and b else None


def episode_values(rows: list[dict[str, Any]], side: str, key: str) -> list[float]:
    """``key`` of every timed episode of ``side`` in ``rows``."""
    return [e[key] for r in rows for e in r[side].get("episodes", []) if key in e]


def spread(values: Iterable[float | None]) -> dict[str, Any] | None:
    """``{"median", "range"}`` of the values that are not None (None if there are none)."""
    values = [v for v in values if v is not None]
    if not values:
        return None
    median, span = median_range(values)
    return {"median": median, "range": span}


def summarise(rows: list[dict[str, Any]], metric: str) -> dict[str, dict[str, Any]]:
    """Per scenario: each side's ``metric`` (the pairs' median), the pairs' ratios of it, of
    SUMO's stepping and of the floor, each side's time over the floor per timed episode, the
    number of distinct parameter digests per side and of pairs whose digests agree."""
    out = {}
    for scenario in dict.fromkeys(r["scenario"] for r in rows):
        mine = [r for r in rows if r["scenario"] == scenario]
        out[scenario] = {
            "pairs": len(mine),
            **{side: spread(r[side]["ms_per_step"].get(metric) for r in mine) for side in "ab"},
            "ratio": spread(ratio(r, metric) for r in mine),
            "sumo_ratio": spread(ratio(r, "sumo_step") for r in mine),
            "floor_ratio": spread(ratio(r, "floor_ms") for r in mine),
            **{f"{side}_vs_floor": spread(episode_values(mine, side, "vs_floor"))
               for side in "ab"},
            **digests(mine)}
    return out


def digests(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """How many distinct parameter digests each side gave and in how many pairs they agree
    (empty where a run recorded none)."""
    if not all(r[side].get("params_sha256") for r in rows for side in "ab"):
        return {}
    return {"digests": {side: len({r[side]["params_sha256"] for r in rows}) for side in "ab"},
            "same_params": sum(r["a"]["params_sha256"] == r["b"]["params_sha256"] for r in rows)}


# ---------------------------------------------------------------------------- command line
def variant(parser: argparse.ArgumentParser, args: argparse.Namespace, side: str) -> Variant:
    """One side from its ``--SIDE-*`` options, checked."""
    try:
        v = Variant(getattr(args, f"{side}_name"),
                    parse_overrides(getattr(args, f"{side}_set"), f"--{side}-set"),
                    parse_assignments(getattr(args, f"{side}_env"), f"--{side}-env"),
                    getattr(args, f"{side}_rev"))
    except ValueError as err:
        parser.error(str(err))
    for lib in v.env.get("LD_PRELOAD", "").replace(":", " ").split():
        if not Path(lib).is_file():
            parser.error(f"--{side}-env LD_PRELOAD: no such library: {lib}")
    if v.rev:
        v.rev = subprocess.run(["git", "rev-parse", "--short", v.rev], cwd=ROOT, check=True,
                               capture_output=True, text=True).stdout.strip()
    return v


def run(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    variants = [variant(parser, args, "a"), variant(parser, args, "b")]
    if args.floor and not all(s.startswith("atsc_") for s in args.scenario):
        parser.error("--floor times SUMO alone: ATSC scenarios only")
    shared = parse_overrides(args.set)
    with source_trees(variants) as sources:
        rows = list(run_pairs(args, variants, shared, sources))
    summary = summarise(rows, args.metric)
    for scenario, s in summary.items():
        if s["ratio"]:
            print(f"{scenario}: b / a {s['ratio']['median']:.3f} "
                  f"({s['ratio']['range'][0]:.3f}-{s['ratio']['range'][1]:.3f})")
    doc = {"title": args.title or f"{variants[1].name} against {variants[0].name}",
           "algo": args.algo, "scenarios": args.scenario, "set": shared,
           "a": variants[0].describe(), "b": variants[1].describe(), "metric": args.metric,
           "pairs": args.pairs, "episodes": args.episodes,
           "warmup_episodes": args.warmup_episodes, "floor": args.floor, "summary": summary,
           "rows": rows}
    write_result(args.out or RESULTS / f"ab_{args.name}.json", doc, args.command_line)


def positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``bench.py ab``."""
    p = sub.add_parser("ab", help="two variants of a training in alternating fresh processes; "
                       "the paired ratio", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--name", required=True,
                   help="the question's name: the result goes to benchmarks/results/ab_NAME.json")
    p.add_argument("--title", help="one line for BENCHMARKS.md (default: 'B against A')")
    p.add_argument("--scenario", action="append", required=True,
                   help="scenario (repeatable: each pair runs every one)")
    p.add_argument("--algo", default="neurcomm", help="algorithm (default neurcomm)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="training override for both variants")
    for side in "ab":
        p.add_argument(f"--{side}-name", default=side, help=f"variant {side}'s label")
        p.add_argument(f"--{side}-set", action="append", default=[], metavar="KEY=VALUE",
                       help=f"training override for variant {side} (repeatable)")
        p.add_argument(f"--{side}-env", action="append", default=[], metavar="VAR=VALUE",
                       help=f"environment variable of variant {side}'s process (repeatable)")
        p.add_argument(f"--{side}-rev", metavar="REV",
                       help=f"git revision whose src/ variant {side} trains with")
    p.add_argument("--pairs", type=positive, default=3, help="pairs per scenario (default 3)")
    p.add_argument("--episodes", type=positive, default=2,
                   help="timed episodes per run (default 2)")
    p.add_argument("--warmup-episodes", type=int, default=1,
                   help="untimed episodes first (default 1; compilation happens there)")
    p.add_argument("--metric", choices=METRICS, default="total",
                   help="the ms per control step the ratio compares (default total)")
    p.add_argument("--floor", action="store_true",
                   help="ATSC: time SUMO alone before each timed episode")
    p.add_argument("--out", type=Path, help="result file (default: benchmarks/results/"
                   "ab_NAME.json)")
    p.set_defaults(run=lambda args: run(p, args))
