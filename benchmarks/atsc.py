"""ATSC (SUMO): environment and training throughput, training against SUMO alone (the floor),
where a training step's time goes, and scaling in the grid size.

The floor is the ``sumo`` binary alone on the same network and demand under the network's
static signal programs (detectors writing to SUMO's null device), as control steps per second
(simulated seconds / delta_time / wall seconds). Training runs SUMO under the policy's signals,
whose traffic SUMO may simulate more slowly; so the figures also read the time spent inside
SUMO's own stepping in the same run (the environment's ``sumo_step_wall_s``, libsumo at B = 1),
which separates netmarl's own work from the traffic. B = 1 runs SUMO in a worker process (the
environment's default) unless ``--in-process`` says otherwise.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from common import (
    JEMALLOC,
    RESULTS,
    CallTimer,
    loglog_slope,
    median_range,
    params_digest,
    sumo_seconds,
    write_result,
)

#: the two SUMO scenarios every measurement here covers
SCENARIOS = ("atsc_grid", "atsc_monaco")


def child_env(lib: str | None) -> dict[str, str]:
    """This process's environment with ``LD_PRELOAD`` set to ``lib`` (None: removed)."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    return env | ({"LD_PRELOAD": lib} if lib else {})


def library_label(lib: str) -> str:
    """``/usr/lib/x86_64-linux-gnu/libjemalloc.so.2`` -> ``jemalloc``."""
    return Path(lib).name.split(".so")[0].removeprefix("lib")


# ---------------------------------------------------------------------------- SUMO alone
def sumo_alone(scenario: str, seconds: int, detector_file: bool = False,
               env: dict[str, str] | None = None) -> dict[str, float]:
    """The ``sumo`` binary alone under static programs: wall time and control steps/s.

    ``scenario``: ``"grid"`` or ``"monaco"``. ``detector_file``: the reference's detector
    output instead (one XML interval per detector per second, to a real file), whose size is
    returned. ``env``: the binary's environment (default: this process's)."""
    from netmarl.envs.atsc.config import SCENARIO_DEFAULTS, ATSCConfig
    from netmarl.envs.atsc.env import scenario_parts
    from netmarl.envs.atsc.sim import sumo_binary

    cfg = ATSCConfig(scenario=scenario, **SCENARIO_DEFAULTS[scenario])
    _, files, routes, _ = scenario_parts(cfg)
    with tempfile.TemporaryDirectory() as tmp:
        rou = Path(tmp) / "routes.rou.xml"
        rou.write_text(routes)
        cmd = [sumo_binary(), "-n", files.net_file, "-r", str(rou), "--begin", "0", "--end",
               str(seconds), "--seed", "10000", "--time-to-teleport", "600", "--no-step-log",
               "true", "--no-warnings", "true", "--duration-log.disable", "true"]
        out_file = Path(tmp) / "ild.out"
        if files.additional_file:
            add = files.additional_file
            if detector_file:  # the reference: period 1 s, written to a real file
                text = Path(add).read_text().replace('period="86400"', 'period="1"')
                add = str(Path(tmp) / "det.add.xml")
                Path(add).write_text(text.replace('file="NUL"', f'file="{out_file}"'))
            cmd += ["-a", add]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=env)
        wall = time.perf_counter() - t0
        size = out_file.stat().st_size if out_file.exists() else 0
    return {"wall_s": wall, "control_steps_per_s": seconds / cfg.delta_time / wall,
            "detector_bytes": size}


# ---------------------------------------------------------------------------- environment
def env_run(scenario: str, seconds: int, num_envs: int, backend: str,
            in_process: bool | None = None) -> dict[str, Any]:
    """Random actions over one episode: steps/s of the batched step loop (reset excluded) and,
    where it means something (:func:`common.sumo_seconds`), the share of SUMO's stepping.
    ``in_process``: the environment's option (None: its default, a worker process)."""
    from netmarl.envs import make

    here = {} if in_process is None else {"in_process": in_process}
    env = make(scenario, num_envs=num_envs, backend=backend, episode_seconds=seconds,
               autoreset=False, traci_listen_all=backend == "traci", **here)
    try:
        sizes = np.asarray(env.spec.action_sizes)
        rng = np.random.default_rng(0)
        env.reset(seed=10000)
        sumo0 = sumo_seconds(env)
        t0 = time.perf_counter()
        for _ in range(env.spec.episode_steps):
            env.step(rng.integers(0, sizes, (num_envs, env.spec.n_agents)))
        wall = time.perf_counter() - t0
        share = None if sumo0 is None else (sumo_seconds(env) - sumo0) / wall
    finally:
        env.close()
    sps = env.spec.episode_steps / wall
    return {"wall_s": wall, "steps_per_s": sps, "copy_steps_per_s": sps * num_envs,
            "sim_share": share}


# ---------------------------------------------------------------------------- training
def training_config(scenario: str, seconds: int, num_envs: int, backend: str, compiled: bool,
                    from_run: str | None, in_process: bool | None,
                    sumo_preload: str | None) -> tuple[Any, dict | None]:
    """The config of :func:`train_run` and the checkpoint state to start from (``from_run``)."""
    from netmarl.runconfig import resolve_config

    if not from_run:
        here: dict[str, Any] = {} if in_process is None else {"env.in_process": in_process}
        here |= {"env.sumo_preload": sumo_preload} if sumo_preload else {}
        return resolve_config(scenario, "neurcomm", {
            "num_envs": num_envs, "env.backend": backend, "env.episode_seconds": seconds,
            "env.traci_listen_all": backend == "traci", "compile": compiled, **here}), None
    from netmarl.evaluate import load_run

    _, cfg, steps, state, _ = load_run(Path(from_run))
    cfg = cfg.model_copy(update={"compile": compiled, "total_steps": steps + 10 ** 6})
    if in_process is not None:
        cfg = cfg.model_copy(update={"env": {**cfg.env, "in_process": in_process}})
    if cfg.scenario != scenario or cfg.num_envs != num_envs or cfg.env.get(
            "episode_seconds", seconds) != seconds:
        raise ValueError(f"{from_run} is not a {scenario} run at B = {num_envs} with "
                         f"{seconds} s episodes")
    return cfg, state


def keep_static_programs(trainer: Any) -> None:
    """Drop the environment's signal commands, so that SUMO runs the network's static programs
    (the floor's traffic) while everything else of training runs unchanged."""
    copies = getattr(trainer.env._copies, "copies", None)
    if not copies or trainer.env.num_envs != 1:
        raise ValueError("static_signals needs the in-process libsumo backend at B = 1")
    copies[0]._show = lambda strings: False


def train_run(scenario: str, seconds: int, num_envs: int, backend: str, compiled: bool = False,
              from_run: str | None = None, static_signals: bool = False,
              timed_episodes: int = 1, before_each: Callable[[], dict] | None = None,
              in_process: bool | None = None, sumo_preload: str | None = None
              ) -> dict[str, Any]:
    """NeurComm training steps/s (control steps per wall second over whole iterations).

    The first episode warms up (with ``compiled``, torch.compile builds its graphs there); the
    next ``timed_episodes`` are timed one by one (medians returned, every episode under
    ``episodes``). ``before_each`` runs before each timed episode and its dict joins that
    episode's entry (a floor run, so that floor and training alternate and share the
    machine's drift). ``sim_share``: the fraction of the timed wall time inside SUMO's
    stepping, on the traffic the training itself makes.

    ``from_run``: continue that run folder's training (its algorithm and settings) from its
    newest checkpoint instead, so that the traffic is a trained policy's. ``static_signals``
    (in-process libsumo, B = 1): see :func:`keep_static_programs`; only the
    ``setRedYellowGreenState`` calls are missing. ``in_process`` and ``sumo_preload``: the
    environment's options of those names (None: the defaults).
    """
    from netmarl.train import Trainer

    cfg, state = training_config(scenario, seconds, num_envs, backend, compiled, from_run,
                                 in_process, sumo_preload)
    trainer = Trainer(cfg)
    if state is not None:
        trainer.load_state_dict(state)
    if static_signals:
        keep_static_programs(trainer)
    iters = max(1, (seconds // 5) // cfg.a2c.batch_size)  # one episode
    try:
        t0 = time.perf_counter()
        for _ in range(iters):
            trainer.iteration()
        warmup = time.perf_counter() - t0
        episodes = [timed_episode(trainer, iters, cfg.a2c.batch_size * num_envs, before_each)
                    for _ in range(timed_episodes)]
    except Exception as err:  # report, do not hide, a failing run
        return {"error": f"{type(err).__name__}: {err}"}
    finally:
        trainer.close()
    keys = ["wall_s", "train_steps_per_s"] + (["sim_share"] if episodes[0]["sim_share"] else [])
    median = {k: float(np.median([e[k] for e in episodes])) for k in keys}
    return {"sim_share": None, **median, "warmup_s": warmup, "episodes": episodes}


def timed_episode(trainer: Any, iters: int, steps: int,
                  before: Callable[[], dict] | None) -> dict[str, Any]:
    """One timed episode of :func:`train_run` (``steps`` env steps per iteration)."""
    extra = before() if before else {}
    sumo0 = sumo_seconds(trainer.env)
    t0 = time.perf_counter()
    for _ in range(iters):
        trainer.iteration()
    wall = time.perf_counter() - t0
    share = None if sumo0 is None else (sumo_seconds(trainer.env) - sumo0) / wall
    return {"wall_s": wall, "train_steps_per_s": iters * steps / wall, "sim_share": share,
            **extra}


# ---------------------------------------------------------------------------- throughput
def throughput(short: bool, env_only: bool, no_compiled: bool,
               in_process: bool) -> dict[str, Any]:
    """The floors, then per scenario, backend (libsumo, TraCI) and B (1, 2): the environment
    with random actions and (unless ``env_only``) NeurComm training, eager and, for libsumo at
    B = 1, compiled. ``in_process``: B = 1 with SUMO in this process."""
    seconds = 900 if short else 3600
    floors, rows = {}, []
    for scenario in SCENARIOS:
        key = scenario.removeprefix("atsc_")
        floors[scenario] = sumo_alone(key, seconds)
        if key == "grid":
            floors["atsc_grid_detector_files"] = sumo_alone(key, seconds, detector_file=True)
        for backend in ("libsumo", "traci"):
            for num_envs in (1, 2):
                here = True if in_process and num_envs == 1 else None
                r = env_run(scenario, seconds, num_envs, backend, in_process=here)
                r.update(scenario=scenario, backend=backend, num_envs=num_envs,
                         vs_floor=floors[scenario]["control_steps_per_s"] / r["steps_per_s"])
                if not env_only:
                    r["train"] = train_run(scenario, seconds, num_envs, backend, in_process=here)
                if not (env_only or no_compiled) and backend == "libsumo" and num_envs == 1:
                    r["train_compiled"] = train_run(scenario, seconds, num_envs, backend,
                                                    compiled=True, in_process=here)
                print_env_row(r)
                rows.append(r)
    return {"episode_seconds": seconds, "in_process": in_process, "sumo_alone": floors,
            "env": rows}


def print_env_row(r: dict[str, Any]) -> None:
    def rate(run: dict | None) -> str:
        return f"{run['train_steps_per_s']:.1f}" if run and "train_steps_per_s" in run else "-"

    print(f"{r['scenario']:12s} {r['backend']:8s} B={r['num_envs']} env {r['steps_per_s']:6.1f} "
          f"steps/s ({r['vs_floor']:.2f}x the floor's time); training {rate(r.get('train'))}, "
          f"compiled {rate(r.get('train_compiled'))}", flush=True)


# ---------------------------------------------------------------------------- scaling
def scaling(sizes: tuple[int, ...], seconds: int, in_process: bool) -> dict[str, Any]:
    """Cost per agent-step as the grid grows (n x n intersections, B = 1): the environment
    alone (random actions, one episode) and NeurComm training (whole iterations over the same
    episode length). The demand follows the grid's flow groups, so bigger grids also carry
    more vehicles."""
    from netmarl.envs import make
    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    here = {"in_process": True} if in_process else {}
    rows = []
    for n in sizes:
        env = make("atsc_grid", num_envs=1, episode_seconds=seconds, autoreset=False,
                   n_rows=n, n_cols=n, **here)
        try:
            sizes_ = np.asarray(env.spec.action_sizes)
            rng = np.random.default_rng(0)
            env.reset(seed=10000)
            t0 = time.perf_counter()
            for _ in range(env.spec.episode_steps):
                env.step(rng.integers(0, sizes_, (1, env.spec.n_agents)))
            env_sps = env.spec.episode_steps / (time.perf_counter() - t0)
        finally:
            env.close()
        cfg = resolve_config("atsc_grid", "neurcomm", {
            "env.episode_seconds": seconds, "env.n_rows": n, "env.n_cols": n,
            "log_test_episodes": False, **{f"env.{k}": v for k, v in here.items()}})
        trainer = Trainer(cfg)
        try:
            iters = max(1, (seconds // 5) // cfg.a2c.batch_size)
            t0 = time.perf_counter()
            for _ in range(iters):
                trainer.iteration()
            train_sps = iters * cfg.a2c.batch_size / (time.perf_counter() - t0)
        finally:
            trainer.close()
        rows.append({"grid": f"{n}x{n}", "n_agents": n * n, "env_steps_per_s": env_sps,
                     "train_steps_per_s": train_sps,
                     "env_us_per_agent_step": 1e6 / env_sps / (n * n),
                     "train_us_per_agent_step": 1e6 / train_sps / (n * n)})
        print(rows[-1], flush=True)
    out: dict[str, Any] = {"episode_seconds": seconds, "in_process": in_process, "rows": rows}
    for key in ("env_us_per_agent_step", "train_us_per_agent_step"):
        out[f"loglog_slope_{key}"] = loglog_slope([r["n_agents"] for r in rows],
                                                  [r[key] for r in rows])
    return out


# ---------------------------------------------------------------------------- breakdown
#: the parts of a training step that :func:`breakdown_run` times, as (owner, attribute) getters
BREAKDOWN_PARTS: dict[str, Callable] = {
    "sumo": lambda tr, copy: (copy.handle.api.simulation, "step"),
    "acting": lambda tr, copy: (tr.policy, "act"),
    "update": lambda tr, copy: (tr.learner, "update"),
    "observation_reward": lambda tr, copy: (copy, "_measure"),
    "signal_commands": lambda tr, copy: (copy, "_show"),
}


def breakdown_run(scenario: str, episodes: int = 2, compiled: bool = True) -> dict[str, Any]:
    """Milliseconds per control step of NeurComm training at B = 1, by part: SUMO's
    ``simulation.step``, acting (with the bootstrap values), the update, observation and
    reward, the signal commands, and ``other`` (the rollout loop and the environment's own
    bookkeeping). Timed wrappers, so SUMO runs in this process; ``episodes`` whole episodes
    after a warm-up one, on the policy's own traffic. ``params_sha256``: the trained
    parameters' digest at the end."""
    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    cfg = resolve_config(scenario, "neurcomm", {"num_envs": 1, "env.in_process": True,
                                                "compile": compiled})
    trainer = Trainer(cfg)
    copy = trainer.env._copies.copies[0]
    timer = CallTimer()
    iters = trainer.env.spec.episode_steps // cfg.a2c.batch_size  # one episode
    steps = iters * cfg.a2c.batch_size
    rows = []
    try:
        for key, where in BREAKDOWN_PARTS.items():
            timer.wrap(key, *where(trainer, copy))
        for episode in range(episodes + 1):
            timer.reset()
            t0 = time.perf_counter()
            for _ in range(iters):
                trainer.iteration()
            total = 1e3 * (time.perf_counter() - t0) / steps
            if episode:  # the first episode warms up (and compiles)
                ms = {k: 1e3 * v / steps for k, v in timer.spent.items()}
                rows.append({"total": total, **ms, "other": total - sum(ms.values())})
        digest = params_digest(trainer.policy)
    finally:
        timer.restore()
        trainer.close()
    median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    return {"scenario": scenario, "compiled": compiled, "steps_per_episode": steps,
            "ms_per_step": median, "episodes": rows, "params_sha256": digest}


def breakdown(episodes: int, scenarios: tuple[str, ...]) -> dict[str, Any]:
    rows = [breakdown_run(scenario, episodes) for scenario in scenarios]
    for r in rows:
        print(r["scenario"], {k: round(v, 2) for k, v in r["ms_per_step"].items()}, flush=True)
    return {"episodes": episodes, "in_process": True, "rows": rows}


# ---------------------------------------------------------------------------- floor
def floor_sampler(scenario: str, library: str | None) -> Callable[[], dict[str, float]]:
    """Runs the floor before a timed episode: the stock ``sumo`` binary (no ``LD_PRELOAD``)
    and, with ``library``, the binary with it preloaded too."""
    key = scenario.removeprefix("atsc_")

    def sample() -> dict[str, float]:
        out = {"floor_steps_per_s": sumo_alone(key, 3600, env=child_env(None))[
            "control_steps_per_s"]}
        if library:
            out["preloaded_floor_steps_per_s"] = sumo_alone(key, 3600, env=child_env(library))[
                "control_steps_per_s"]
        return out

    return sample


def ratio_fields(name: str, values: list[float]) -> dict[str, Any]:
    """``{name: median, name_range: [min, max]}``."""
    median, span = median_range(values)
    return {name: median, f"{name}_range": span}


def floor_row(scenario: str, compiled: bool, from_run: str | None, train: dict[str, Any],
              options: dict[str, Any]) -> dict[str, Any]:
    """One case of :func:`floor`: training time over the floor's, per timed episode."""
    episodes = train["episodes"]
    row = {"scenario": scenario, "compiled": compiled, "from_run": from_run, **options,
           "floor_steps_per_s": float(np.median([e["floor_steps_per_s"] for e in episodes])),
           "train_steps_per_s": train["train_steps_per_s"],
           **ratio_fields("vs_floor", [e["floor_steps_per_s"] / e["train_steps_per_s"]
                                       for e in episodes]), "train": train}
    if episodes[0]["sim_share"]:
        row |= ratio_fields("vs_own_traffic", [1 / e["sim_share"] for e in episodes])
    if "preloaded_floor_steps_per_s" in episodes[0]:
        row |= ratio_fields("vs_preloaded_floor", [
            e["preloaded_floor_steps_per_s"] / e["train_steps_per_s"] for e in episodes])
    return row


def floor(from_runs: list[str], static_signals: bool, pairs: int, compiled_only: bool,
          in_process: bool, sumo_preload: str | None) -> dict[str, Any]:
    """Training at B = 1 against SUMO alone: fresh NeurComm eager and compiled (or each named
    run continued, compiled), ``pairs`` timed training episodes per case, each right after
    its own floor run (SUMO's wall time on this machine drifts by 10-30 % between runs minutes
    apart); the ratios are per pair, reported as median and range. ``vs_floor``: over the
    stock floor; ``vs_preloaded_floor`` (with a library in play, ``sumo_preload`` or this
    process's ``LD_PRELOAD``): over the floor with that library; ``vs_own_traffic``: over
    SUMO's own stepping in the same run."""
    from netmarl.runs import RunDir

    cases = ([(RunDir(r).read_config()["scenario"], True, r) for r in from_runs] if from_runs
             else [(s, c, None) for s in SCENARIOS
                   for c in ((True,) if compiled_only else (False, True))])
    library = sumo_preload or os.environ.get("LD_PRELOAD")
    options = {"static_signals": static_signals, "in_process": in_process,
               "sumo_preload": sumo_preload, "preload": os.environ.get("LD_PRELOAD")}
    rows = []
    for scenario, compiled, from_run in cases:
        train = train_run(scenario, 3600, 1, "libsumo", compiled=compiled, from_run=from_run,
                          static_signals=static_signals, timed_episodes=pairs,
                          before_each=floor_sampler(scenario, library),
                          in_process=True if in_process else None, sumo_preload=sumo_preload)
        if "error" in train:
            raise RuntimeError(f"{scenario} training failed: {train['error']}")
        rows.append(floor_row(scenario, compiled, from_run, train, options))
        r = rows[-1]
        print(f"{from_run or scenario:12s} {'compiled' if compiled else 'eager':8s} floor "
              f"{r['floor_steps_per_s']:6.1f} steps/s, training {r['train_steps_per_s']:6.1f}: "
              f"{r['vs_floor']:.2f}x the floor's time, "
              f"{r.get('vs_own_traffic', float('nan')):.2f}x SUMO's own stepping", flush=True)
    return {"reps": pairs, **options, "rows": rows}


def floor_name(args: argparse.Namespace) -> str:
    """``atsc_floor_{worker|in_process}[_static][_trained][_LIBRARY].json``."""
    parts = ["atsc_floor", "in_process" if args.in_process else "worker"]
    parts += ["static"] if args.static_signals else []
    parts += ["trained"] if args.from_run else []
    library = args.sumo_preload or os.environ.get("LD_PRELOAD")
    parts += [library_label(library)] if library else []
    return "_".join(parts) + ".json"


# ---------------------------------------------------------------------------- command line
def positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def check_floor_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """The combinations :func:`floor` cannot measure, as parser errors."""
    if args.static_signals and (args.from_run or not args.in_process):
        parser.error("--static-signals measures fresh NeurComm with SUMO in this process: "
                     "add --in-process, drop --from-run")
    if args.sumo_preload and (args.in_process or args.from_run or os.environ.get("LD_PRELOAD")):
        parser.error("--sumo-preload needs SUMO in its worker (no --in-process), a fresh "
                     "NeurComm (no --from-run) and no LD_PRELOAD on this process")
    if args.sumo_preload:  # the environment's own check, before any floor runs
        from pydantic import ValidationError

        from netmarl.envs.atsc.config import ATSCConfig

        try:
            ATSCConfig(sumo_preload=args.sumo_preload)
        except ValidationError as err:
            parser.error(f"--sumo-preload: {err.errors()[0]['msg']}")


def run_floor(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    check_floor_args(parser, args)
    res = floor(args.from_run, args.static_signals, args.pairs, args.compiled_only,
                args.in_process, args.sumo_preload)
    write_result(args.out or RESULTS / floor_name(args), res, args.command_line)


def add_throughput(p: argparse.ArgumentParser) -> None:
    p.add_argument("--short", action="store_true", help="900 s episodes instead of 3600 s")
    p.add_argument("--env-only", action="store_true", help="the environment only, no training")
    p.add_argument("--no-compiled", action="store_true",
                   help="skip the compiled training case (its first compilation takes minutes)")
    p.add_argument("--in-process", action="store_true",
                   help="B = 1 with SUMO in this process (env.in_process=true)")
    p.add_argument("--out", type=Path, default=RESULTS / "atsc_throughput.json",
                   help="result file (default: %(default)s)")
    p.set_defaults(run=lambda args: write_result(args.out, throughput(
        args.short, args.env_only, args.no_compiled, args.in_process), args.command_line))


def add_scaling(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sizes", type=lambda s: tuple(int(x) for x in s.split(",")),
                   default=(3, 5, 7, 10), help="grid sides, comma-separated (default 3,5,7,10)")
    p.add_argument("--seconds", type=positive, default=600, help="episode length (default 600)")
    p.add_argument("--in-process", action="store_true",
                   help="SUMO in this process (env.in_process=true)")
    p.add_argument("--out", type=Path, default=RESULTS / "atsc_scaling.json",
                   help="result file (default: %(default)s)")
    p.set_defaults(run=lambda args: write_result(args.out, scaling(
        args.sizes, args.seconds, args.in_process), args.command_line))


def add_floor(p: argparse.ArgumentParser) -> None:
    p.add_argument("--pairs", type=positive, default=3,
                   help="timed training episodes per case, each after its own floor run")
    p.add_argument("--compiled-only", action="store_true", help="skip the eager cases")
    p.add_argument("--in-process", action="store_true",
                   help="SUMO in the training process (env.in_process=true) instead of its "
                   "worker")
    p.add_argument("--static-signals", action="store_true",
                   help="with --in-process: drop the agents' signal commands, so that SUMO runs "
                   "the floor's static programs (netmarl's cost on the floor's own traffic)")
    p.add_argument("--from-run", action="append", default=[], metavar="RUN_DIR",
                   help="continue this ATSC run (B = 1) from its newest checkpoint instead of a "
                   "fresh NeurComm, compiled (repeatable): a trained policy's traffic")
    p.add_argument("--sumo-preload", metavar="LIB", default=None,
                   help=f"preload LIB into SUMO's worker only (env.sumo_preload, e.g. {JEMALLOC}); "
                   "each pair also times the floor with LIB")
    p.add_argument("--out", type=Path, default=None,
                   help="result file (default: benchmarks/results/atsc_floor_{worker|in_process}"
                   "[_static][_trained][_LIBRARY].json)")
    p.set_defaults(run=lambda args: run_floor(p, args))


def add_breakdown(p: argparse.ArgumentParser) -> None:
    p.add_argument("--episodes", type=positive, default=3, help="timed episodes (default 3)")
    p.add_argument("--scenario", choices=SCENARIOS, default=None,
                   help="this scenario only (default both)")
    p.add_argument("--out", type=Path, default=RESULTS / "atsc_breakdown.json",
                   help="result file (default: %(default)s)")
    p.set_defaults(run=lambda args: write_result(args.out, breakdown(
        args.episodes, (args.scenario,) if args.scenario else SCENARIOS), args.command_line))


SUBJECTS: dict[str, tuple[Callable[[argparse.ArgumentParser], None], str]] = {
    "throughput": (add_throughput, "the environment with random actions (libsumo and TraCI, "
                   "B = 1 and 2) and NeurComm training, against SUMO alone"),
    "floor": (add_floor, "training at B = 1 against SUMO alone under static programs, in "
              "pairs, and against SUMO's own stepping in the same run"),
    "breakdown": (add_breakdown, "compiled NeurComm training at B = 1, ms per control step by "
                  "part (SUMO, acting, update, observation and reward, signal commands, "
                  "other); SUMO runs in this process for the timed wrappers"),
    "scaling": (add_scaling, "cost per agent-step of the environment and of NeurComm training "
                "on n x n grids"),
}


def add_parser(subject: str, families: argparse._SubParsersAction) -> None:
    """``bench.py SUBJECT atsc``."""
    add, text = SUBJECTS[subject]
    add(families.add_parser("atsc", help=text, description=f"ATSC: {text}."))
