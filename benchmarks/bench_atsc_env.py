"""Environment-only throughput of ATSC Grid and ATSC Monaco (issue 4, "Performance").

For each scenario it measures, in the same run:

* the floor: the ``sumo`` binary alone running the same network and demand under its static
  signal programs (grid detectors writing to SUMO's null device), as control steps per second
  (simulated seconds / delta_time / wall seconds);
* for the grid, the same with the reference's detector output (one XML interval per detector per
  second to a real file) and the size of that file;
* the environment with uniformly random actions: B = 1 and 2, libsumo and TraCI. ``steps/s`` counts
  batched ``env.step`` calls; ``copy-steps/s`` = B x steps/s. Random signals congest the network
  more than the static programs, so SUMO itself runs slower than in the floor run; for the
  B = 1 libsumo runs the script therefore also reads the time spent in SUMO's
  ``simulation.step`` (the environment's ``sumo_step_wall_s``) and reports ``sim_share``, the
  fraction of env time spent simulating (the rest is the environment's own overhead).

With ``--train`` it also times NeurComm training (rollout + update, the paper's T_B = 120) on the
same settings, as control steps per second over the second episode (the first warms up), and for
the in-process libsumo B = 1 case also with ``compile``; there it reports the share of SUMO's
own stepping in the training time. ``--grid-scaling`` instead measures the cost per
agent-step of the environment and of NeurComm training on 3x3, 5x5, 7x7 and 10x10 grids;
``--breakdown`` splits compiled B = 1 training's time per control step into SUMO, acting, the
update, observation and reward, signal commands and the rest (timed wrappers);
``--allocator-pairs LIB`` repeats the floor and the breakdown with and without
``LD_PRELOAD=LIB`` in fresh processes, alternating. Under ``LD_PRELOAD`` the target's pairs also
time the stock floor (the ``sumo`` binary without it); ``--target --worker --sumo-preload LIB``
preloads LIB into SUMO's worker only (the environment's ``sumo_preload``) and times the floor
both ways. ``--process-pairs`` times compiled B = 1 training with SUMO in a worker process (the
environment's default, reproducible) against SUMO in this process (``in_process=True``),
alternating in fresh processes. ``--thread-pairs N`` times the same training (SUMO in its
worker) with one torch thread and with the update on N threads (``update_threads``), alternating
in fresh processes, and compares netmarl's own time per step (everything but SUMO's stepping).
Apart from ``--worker``, ``--process-pairs`` and ``--thread-pairs``, every B = 1 figure here runs
SUMO in this process, as in every suite before the default changed.

Usage::

    python benchmarks/bench_atsc_env.py                    # full 3600 s episodes
    python benchmarks/bench_atsc_env.py --short            # 900 s episodes (quick check)
    python benchmarks/bench_atsc_env.py --short --train    # plus NeurComm training steps/s
    python benchmarks/bench_atsc_env.py --grid-scaling     # grid sizes 3x3 .. 10x10
    python benchmarks/bench_atsc_env.py --target           # the floor against B = 1 training
    python benchmarks/bench_atsc_env.py --target --from-run runs/repro/atsc_grid/commnet/seed0
    python benchmarks/bench_atsc_env.py --target --static-signals  # on the floor's own traffic
    LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2 \
        python benchmarks/bench_atsc_env.py --target --compiled-only --out jemalloc_target.json
    python benchmarks/bench_atsc_env.py --target --compiled-only --worker \
        --sumo-preload /usr/lib/x86_64-linux-gnu/libjemalloc.so.2
    python benchmarks/bench_atsc_env.py --breakdown        # training's time per step by part
    python benchmarks/bench_atsc_env.py --allocator-pairs /usr/lib/x86_64-linux-gnu/libjemalloc.so.2
    python benchmarks/bench_atsc_env.py --process-pairs    # the worker's cost at B = 1
    python benchmarks/bench_atsc_env.py --thread-pairs 2   # the update on two threads

Prints a table and writes ``benchmarks/results/atsc_env.json``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from pydantic import ValidationError

from netmarl.envs import make
from netmarl.envs.atsc.config import SCENARIO_DEFAULTS, ATSCConfig
from netmarl.envs.atsc.env import scenario_parts
from netmarl.envs.atsc.grid import sumo_version
from netmarl.envs.atsc.sim import sumo_binary

RESULTS = Path(__file__).parent / "results" / "atsc_env.json"
#: the two SUMO scenarios every measurement here covers
SCENARIOS = ("atsc_grid", "atsc_monaco")


def preload() -> str | None:
    """The allocator (or other library) preloaded into this process and its children, if any:
    ``LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libjemalloc.so.2`` speeds SUMO up (analysis.md)."""
    return os.environ.get("LD_PRELOAD") or None


def child_env(lib: str | None) -> dict[str, str]:
    """This process's environment with ``LD_PRELOAD`` set to ``lib`` (None: removed)."""
    env = {k: v for k, v in os.environ.items() if k != "LD_PRELOAD"}
    return env | ({"LD_PRELOAD": lib} if lib else {})


def sumo_alone(scenario: str, seconds: int, detector_file: bool = False,
               env: dict[str, str] | None = None) -> dict:
    """Run the ``sumo`` binary alone under static programs; returns wall time and steps/s.

    The binary gets ``env`` (default: this process's, ``LD_PRELOAD`` included; the stock floor,
    glibc's allocator, is ``env=child_env(None)``)."""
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
    steps = seconds / cfg.delta_time
    return {"wall_s": wall, "control_steps_per_s": steps / wall, "detector_bytes": size}


class CallTimer:
    """Wall seconds spent inside chosen callables, by name (``spent``).

    :meth:`wrap` replaces ``owner.attr`` by a timed wrapper until :meth:`restore`, which puts a
    class attribute back (libsumo's ``simulation.step``) and removes an instance attribute so
    that the method of the class shows again.
    """

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self._originals: list[tuple[object, str, Callable, bool]] = []

    def wrap(self, key: str, owner: object, attr: str) -> None:
        real = getattr(owner, attr)
        self._originals.append((owner, attr, real, attr in vars(owner)))
        self.spent[key] = 0.0

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                self.spent[key] += time.perf_counter() - t

        setattr(owner, attr, timed)

    def reset(self) -> None:
        self.spent = dict.fromkeys(self.spent, 0.0)

    def restore(self) -> None:
        for owner, attr, real, own in reversed(self._originals):
            if own:
                setattr(owner, attr, real)
            else:
                delattr(owner, attr)
        self._originals = []


class SumoStepTimer:
    """Wall seconds spent inside SUMO's stepping since :meth:`reset` (``seconds``), read from
    the environment's own counter (``metrics()["sumo_step_wall_s"]``), so it works with SUMO
    in this process or in its worker; active for libsumo at B = 1 only (a share of the wall
    time means nothing for copies stepping in parallel, and TraCI's counter holds the round
    trips)."""

    def __init__(self, env):
        self.env = env
        self.active = env.num_envs == 1 and env.config.backend == "libsumo"
        self.reset()

    def _total(self) -> float:
        return float(self.env.metrics()["sumo_step_wall_s"][0]) if self.active else 0.0

    def reset(self) -> None:
        self._start = self._total()

    @property
    def seconds(self) -> float:
        return self._total() - self._start


def env_run(scenario: str, seconds: int, num_envs: int, backend: str,
            in_process: bool | None = None) -> dict:
    """Random actions over one episode; steps/s of the batched step loop (reset excluded).
    ``in_process``: the environment's option (None: its default, a worker process)."""
    here = {} if in_process is None else {"in_process": in_process}
    env = make(scenario, num_envs=num_envs, backend=backend, episode_seconds=seconds,
               autoreset=False, **here)
    try:
        sizes = np.asarray(env.spec.action_sizes)
        rng = np.random.default_rng(0)
        env.reset(seed=10000)
        timer = SumoStepTimer(env)
        t0 = time.perf_counter()
        for _ in range(env.spec.episode_steps):
            env.step(rng.integers(0, sizes, (num_envs, env.spec.n_agents)))
        wall = time.perf_counter() - t0
        share = timer.seconds / wall if timer.active else None
    finally:
        env.close()
    sps = env.spec.episode_steps / wall
    return {"wall_s": wall, "steps_per_s": sps, "copy_steps_per_s": sps * num_envs,
            "sim_share": share}


def train_run(scenario: str, seconds: int, num_envs: int, backend: str,
              compiled: bool = False, from_run: str | None = None,
              static_signals: bool = False, timed_episodes: int = 1,
              before_each: Callable[[], dict] | None = None,
              in_process: bool | None = None, sumo_preload: str | None = None) -> dict:
    """NeurComm training steps/s (env steps per wall second over whole iterations).

    The first episode is a warm-up (with ``compiled``, torch.compile builds its graphs there);
    the next ``timed_episodes`` are timed one by one (medians returned, every episode under
    ``episodes``), so eager and compiled runs are measured on the same stretch. ``before_each``
    runs before each timed episode and its dict joins that episode's entry (the floor run, so
    floor and training alternate and share the machine's drift).
    For libsumo at B = 1 it also reports ``sim_share``, the fraction of the timed
    wall time spent inside SUMO's ``simulation.step`` on the traffic the training itself
    makes: ``1 / sim_share`` is training's cost over SUMO alone *on the same traffic*, which
    separates netmarl's own work (environment, networks, update) from how congested the policy
    makes the network (the static-program floor congests it less).

    ``from_run``: instead of a fresh NeurComm, continue that run folder's training (its
    algorithm and settings) from its newest checkpoint, so that the traffic is a trained
    policy's.

    ``static_signals`` (in-process libsumo, B = 1): the environment's signal commands are dropped,
    so SUMO runs the network's static programs, exactly as in the floor run, while everything else
    (observations, rewards, the policy's acting and sampling, the updates) runs unchanged. The
    traffic is then the floor's, so the wall time over the floor's is netmarl's own cost on
    equal traffic. Only the ``setRedYellowGreenState`` calls are missing (at most one per agent
    and half-step).

    ``in_process``: the environment's option (None: its default, a worker process;
    ``static_signals`` needs True). ``sumo_preload``: the environment's option
    of that name (a library preloaded into SUMO's worker), for a fresh NeurComm.
    """
    from netmarl.train import Trainer, resolve_config

    state = None
    if from_run:
        from netmarl.evaluate import load_run

        _, cfg, steps, state, _ = load_run(Path(from_run))
        cfg = cfg.model_copy(update={"compile": compiled, "total_steps": steps + 10 ** 6})
        if in_process is not None:
            cfg = cfg.model_copy(update={"env": {**cfg.env, "in_process": in_process}})
        if cfg.scenario != scenario or cfg.num_envs != num_envs or cfg.env.get(
                "episode_seconds", seconds) != seconds:
            raise ValueError(f"{from_run} is not a {scenario} run at B = {num_envs} with "
                             f"{seconds} s episodes")
    else:
        here = {} if in_process is None else {"env.in_process": in_process}
        if sumo_preload:
            here["env.sumo_preload"] = sumo_preload
        cfg = resolve_config(scenario, "neurcomm", {"num_envs": num_envs, "env.backend": backend,
                                                    "env.episode_seconds": seconds,
                                                    "compile": compiled, **here})
    trainer = Trainer(cfg)
    if state is not None:
        trainer.load_state_dict(state)
    if static_signals:
        copies = getattr(trainer.env._copies, "copies", None)
        if not copies or num_envs != 1:
            raise ValueError("static_signals needs the in-process libsumo backend at B = 1")
        copies[0]._show = lambda strings: False  # SUMO keeps its static programs
    timer = SumoStepTimer(trainer.env)
    episodes = []
    try:
        steps = cfg.a2c.batch_size * num_envs
        iters = max(1, (seconds // 5) // cfg.a2c.batch_size)  # one episode
        t0 = time.perf_counter()
        for _ in range(iters):
            trainer.iteration()
        warmup = time.perf_counter() - t0
        for _ in range(timed_episodes):
            extra = before_each() if before_each else {}
            timer.reset()
            t0 = time.perf_counter()
            for _ in range(iters):
                trainer.iteration()
            wall = time.perf_counter() - t0
            episodes.append({"wall_s": wall, "train_steps_per_s": iters * steps / wall,
                             "sim_share": timer.seconds / wall if timer.active else None, **extra})
    except Exception as err:  # report, do not hide, a failing algorithm
        return {"error": f"{type(err).__name__}: {err}"}
    finally:
        trainer.close()
    keys = ("wall_s", "train_steps_per_s") + (("sim_share",) if timer.active else ())
    median = {k: float(np.median([e[k] for e in episodes])) for k in keys}
    return {"sim_share": None, **median, "warmup_s": warmup, "episodes": episodes}


def grid_scaling(sizes: tuple[int, ...], seconds: int) -> dict:
    """Cost per agent-step as the grid grows (n x n intersections, libsumo in this process as in
    the earlier suites, B = 1).

    For each size: the environment alone (random actions, one episode) and NeurComm training
    (whole iterations of T_B = 120 over the same episode length). The demand follows the grid's
    flow groups (``netmarl.envs.atsc.grid``), so bigger grids also carry more vehicles.
    """
    rows = []
    for n in sizes:
        over = {"n_rows": n, "n_cols": n}
        env = make("atsc_grid", num_envs=1, episode_seconds=seconds, autoreset=False,
                   in_process=True, **over)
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
        from netmarl.train import Trainer, resolve_config

        cfg = resolve_config("atsc_grid", "neurcomm", {
            "env.episode_seconds": seconds, "env.n_rows": n, "env.n_cols": n,
            "env.in_process": True, "log_test_episodes": False})
        trainer = Trainer(cfg)
        try:
            iters = max(1, (seconds // 5) // cfg.a2c.batch_size)
            t0 = time.perf_counter()
            for _ in range(iters):
                trainer.iteration()
            train_sps = iters * cfg.a2c.batch_size / (time.perf_counter() - t0)
        finally:
            trainer.close()
        agents = n * n
        rows.append({"grid": f"{n}x{n}", "n_agents": agents, "env_steps_per_s": env_sps,
                     "train_steps_per_s": train_sps,
                     "env_us_per_agent_step": 1e6 / env_sps / agents,
                     "train_us_per_agent_step": 1e6 / train_sps / agents})
        print(json.dumps(rows[-1]), flush=True)
    x = np.log([r["n_agents"] for r in rows])
    out = {"episode_seconds": seconds, "rows": rows}
    for key in ("env_us_per_agent_step", "train_us_per_agent_step"):
        out[f"loglog_slope_{key}"] = float(np.polyfit(x, np.log([r[key] for r in rows]), 1)[0])
    return out


#: the parts of a training step that :func:`breakdown_run` times, as (owner, attribute) getters
BREAKDOWN_PARTS: dict[str, Callable] = {
    "sumo": lambda tr, copy: (copy.handle.api.simulation, "step"),
    "acting": lambda tr, copy: (tr.policy, "act"),
    "update": lambda tr, copy: (tr.learner, "update"),
    "observation_reward": lambda tr, copy: (copy, "_measure"),
    "signal_commands": lambda tr, copy: (copy, "_show"),
}


def params_digest(policy) -> str:
    """First 16 hex digits of the SHA-256 of a policy's parameters (equal trajectories give equal
    digests: fixed seeds, one thread)."""
    return hashlib.sha256(b"".join(p.detach().numpy().tobytes()
                                   for p in policy.parameters())).hexdigest()[:16]


def breakdown_run(scenario: str, episodes: int = 2, compiled: bool = True) -> dict:
    """Milliseconds per control step of NeurComm training at B = 1 (libsumo in-process), by
    part: SUMO's ``simulation.step``, acting (with the bootstrap values), the update,
    observation and reward, the signal commands, and ``other`` (the rollout loop and the
    environment's own bookkeeping). Timed wrappers over ``episodes`` whole episodes after a
    warm-up episode; the policy's own traffic, so SUMO's part moves with training.
    ``params_sha256``: a digest of the trained parameters at the end, equal between two runs
    exactly when their trajectories were (fixed seeds, one thread)."""
    from netmarl.train import Trainer, resolve_config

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
            wall = time.perf_counter() - t0
            if episode:  # the first episode warms up (and compiles)
                ms = {k: 1e3 * v / steps for k, v in timer.spent.items()}
                rows.append({"total": 1e3 * wall / steps, **ms,
                             "other": 1e3 * wall / steps - sum(ms.values())})
        digest = params_digest(trainer.policy)
    finally:
        timer.restore()
        trainer.close()
    median = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    return {"scenario": scenario, "compiled": compiled, "steps_per_episode": steps,
            "ms_per_step": median, "episodes": rows, "params_sha256": digest}


def write_breakdown(out: Path, episodes: int,
                    scenarios: tuple[str, ...] = SCENARIOS) -> None:
    """:func:`breakdown_run` for ``scenarios``, printed as a table and written to ``out``."""
    rows = [breakdown_run(scenario, episodes) for scenario in scenarios]
    keys = list(rows[0]["ms_per_step"])
    print("ms per control step, compiled NeurComm training, B = 1, libsumo in-process "
          f"(median of {episodes} episodes)")
    print(f"{'scenario':12s} " + " ".join(f"{k:>18s}" for k in keys))
    for r in rows:
        print(f"{r['scenario']:12s} " + " ".join(f"{r['ms_per_step'][k]:18.3f}" for k in keys))
    out.write_text(json.dumps({
        "date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "sumo_version": sumo_version(), "cpus": os.cpu_count(), "machine": platform.platform(),
        "preload": preload(), "rows": rows}, indent=2) + "\n")
    print(f"wrote {out}")


def alternating_pairs(reps: int, first, second):
    """``(pair, scenario, order)`` for ``reps`` pairs of both scenarios; ``order`` is
    ``(first, second)``, flipped every other pair so that neither side always runs first."""
    for pair in range(reps):
        for scenario in SCENARIOS:
            yield pair, scenario, (first, second) if pair % 2 == 0 else (second, first)


def allocator_pairs(lib: str, out: Path, reps: int = 3) -> None:
    """The floor (the ``sumo`` binary alone) and the compiled B = 1 training breakdown with and
    without ``LD_PRELOAD=lib``, alternating in fresh processes (the order flips every pair), for
    both scenarios. Per pair: stock time over preloaded time for the floor, SUMO's stepping
    inside training and training's whole step, and whether the trained parameters came out the
    same (the allocator must not change a trajectory)."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for rep, scenario, order in alternating_pairs(reps, None, lib):
            res = {}
            for lib_or_none in order:
                env = child_env(lib_or_none)
                floor = sumo_alone(scenario.removeprefix("atsc_"), 3600, env=env)
                part = Path(tmp) / "breakdown.json"
                subprocess.run([sys.executable, __file__, "--breakdown", "--reps", "2",
                                "--scenario", scenario, "--out", str(part)], check=True,
                               env=env, stdout=subprocess.DEVNULL)
                bd = json.loads(part.read_text())["rows"][0]
                res["preloaded" if lib_or_none else "stock"] = {
                    "floor_wall_s": floor["wall_s"], "ms_per_step": bd["ms_per_step"],
                    "params_sha256": bd["params_sha256"]}
            st, pre = res["stock"], res["preloaded"]
            ms_st, ms_pre = st["ms_per_step"], pre["ms_per_step"]
            row = {"scenario": scenario, "pair": rep, **res,
                   "floor_speedup": st["floor_wall_s"] / pre["floor_wall_s"],
                   "sumo_step_speedup": ms_st["sumo"] / ms_pre["sumo"],
                   "train_speedup": ms_st["total"] / ms_pre["total"],
                   "same_params": st["params_sha256"] == pre["params_sha256"]}
            rows.append(row)
            print(f"{scenario:12s} pair {rep}: stock / preloaded time: floor "
                  f"{row['floor_speedup']:.2f}x, SUMO in training "
                  f"{row['sumo_step_speedup']:.2f}x, training step "
                  f"{row['train_speedup']:.2f}x ({ms_st['total']:.2f} -> "
                  f"{ms_pre['total']:.2f} ms); same parameters: {row['same_params']}",
                  flush=True)
    summary = {f"{s}_{k}_median": float(np.median([r[k] for r in rows if r["scenario"] == s]))
               for s in SCENARIOS
               for k in ("floor_speedup", "sumo_step_speedup", "train_speedup")}
    out.write_text(json.dumps({"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                               "sumo_version": sumo_version(), "cpus": os.cpu_count(),
                               "preloaded": lib, **summary, "rows": rows}, indent=2) + "\n")
    print(json.dumps(summary, indent=1))
    print(f"wrote {out}")


def target_run(out: Path, from_runs: list[str], static_signals: bool = False,
               reps: int = 3, compiled_only: bool = False, worker: bool = False,
               sumo_preload: str | None = None) -> None:
    """Training time over the static-program floor: fresh NeurComm eager and compiled, or
    (``from_runs``) each named run continued, compiled; ``static_signals``: the fresh NeurComm
    cases on the floor's own traffic (see train_run). Per case, ``reps`` timed training episodes,
    each right after its own floor run (SUMO's wall time on this machine drifts by 10-30 %
    between runs minutes apart); the ratios are per pair, reported as median and range.
    ``compiled_only``: skip the eager cases. Under ``LD_PRELOAD`` (see :func:`preload`) each
    pair also runs the stock floor, and the rows carry ``vs_stock_floor`` beside ``vs_floor``
    (the floor with the same library preloaded). ``worker``: SUMO in the default worker process
    instead of this one (the path users get; the worker times SUMO's stepping itself).
    ``sumo_preload`` (with ``worker``): the environment's option, a library such as jemalloc
    preloaded into SUMO's worker only; ``vs_floor`` stays the stock floor's, and each pair also
    runs the floor with the library preloaded (``vs_preloaded_floor``)."""
    from netmarl.runs import RunDir

    # the scenario from each run's config (train_run loads its checkpoint)
    cases = ([(RunDir(r).read_config()["scenario"], True, r) for r in from_runs] if from_runs else
             [(s, c, None) for s in SCENARIOS
              for c in ((True,) if compiled_only else (False, True))])
    rows = []
    for scenario, compiled, from_run in cases:
        def floor(key: str = scenario.removeprefix("atsc_")) -> dict:
            f = {"floor_steps_per_s": sumo_alone(key, 3600)["control_steps_per_s"]}
            if preload():
                f["stock_floor_steps_per_s"] = sumo_alone(key, 3600, env=child_env(None))[
                    "control_steps_per_s"]
            if sumo_preload:
                f["preloaded_floor_steps_per_s"] = sumo_alone(
                    key, 3600, env=child_env(sumo_preload))["control_steps_per_s"]
            return f

        train = train_run(scenario, 3600, 1, "libsumo", compiled=compiled, from_run=from_run,
                          static_signals=static_signals, timed_episodes=reps, before_each=floor,
                          in_process=not worker, sumo_preload=sumo_preload)
        if "error" in train:
            raise RuntimeError(f"{scenario} training failed: {train['error']}")
        vs_floor = [e["floor_steps_per_s"] / e["train_steps_per_s"] for e in train["episodes"]]
        vs_own = [1 / e["sim_share"] for e in train["episodes"]]
        row = {"scenario": scenario, "compiled": compiled, "from_run": from_run,
               "static_signals": static_signals, "in_process": not worker,
               "sumo_preload": sumo_preload,
               "floor_steps_per_s": float(np.median([e["floor_steps_per_s"]
                                                     for e in train["episodes"]])),
               "train_steps_per_s": train["train_steps_per_s"],
               "vs_floor": float(np.median(vs_floor)), "vs_floor_range": [min(vs_floor),
                                                                          max(vs_floor)],
               "train": train}
        row.update(vs_own_traffic=float(np.median(vs_own)),
                   vs_own_traffic_range=[min(vs_own), max(vs_own)])
        if preload():
            vs_stock = [e["stock_floor_steps_per_s"] / e["train_steps_per_s"]
                        for e in train["episodes"]]
            row.update(vs_stock_floor=float(np.median(vs_stock)),
                       vs_stock_floor_range=[min(vs_stock), max(vs_stock)])
        if sumo_preload:
            vs_pre = [e["preloaded_floor_steps_per_s"] / e["train_steps_per_s"]
                      for e in train["episodes"]]
            row.update(vs_preloaded_floor=float(np.median(vs_pre)),
                       vs_preloaded_floor_range=[min(vs_pre), max(vs_pre)])
        mode = "compiled" if compiled else "eager"
        own = (f", {row['vs_own_traffic']:.2f}x SUMO's own stepping "
               f"({min(vs_own):.2f}-{max(vs_own):.2f})" + (" in a worker" if worker else ""))
        print(f"{from_run or scenario:12s} {mode:8s} floor {row['floor_steps_per_s']:6.1f} "
              f"steps/s, training {row['train_steps_per_s']:6.1f}: {row['vs_floor']:.2f}x the "
              f"floor's time ({min(vs_floor):.2f}-{max(vs_floor):.2f}){own}; medians of {reps}",
              flush=True)
        if preload():
            print(f"{'':21s} with {preload()}: {row['vs_stock_floor']:.2f}x the stock floor's "
                  f"time ({min(vs_stock):.2f}-{max(vs_stock):.2f})", flush=True)
        if sumo_preload:
            print(f"{'':21s} SUMO's worker with {sumo_preload}; the floor with it too: "
                  f"{row['vs_preloaded_floor']:.2f}x ({min(vs_pre):.2f}-{max(vs_pre):.2f})",
                  flush=True)
        rows.append(row)
    out.write_text(json.dumps({"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                               "sumo_version": sumo_version(), "cpus": os.cpu_count(),
                               "reps": reps, "load_1min_at_end": os.getloadavg()[0],
                               "preload": preload(), "sumo_preload": sumo_preload,
                               "rows": rows}, indent=2) + "\n")
    print(f"wrote {out}")


def process_run(scenario: str, in_process: bool, episodes: int = 2,
                update_threads: int | None = None) -> dict:
    """Compiled NeurComm training at B = 1 with SUMO in this process or in the default worker
    process: ms per control step over ``episodes`` timed episodes after a warm-up episode, the
    part spent in ``env.step`` (SUMO with the environment's own work, plus the worker's round
    trip), the part inside SUMO's stepping (``sumo_step``) and the rest (``netmarl``: everything
    but SUMO's stepping), and the trained parameters' digest. ``update_threads``: the training
    option of that name (None: one thread throughout)."""
    from netmarl.train import Trainer, resolve_config

    cfg = resolve_config(scenario, "neurcomm", {"num_envs": 1, "env.in_process": in_process,
                                                "compile": True,
                                                "update_threads": update_threads})
    trainer = Trainer(cfg)
    timer, sumo = CallTimer(), SumoStepTimer(trainer.env)
    iters = trainer.env.spec.episode_steps // cfg.a2c.batch_size
    steps = iters * cfg.a2c.batch_size
    rows = []
    try:
        timer.wrap("env_step", trainer.env, "step")
        for episode in range(episodes + 1):
            timer.reset()
            sumo.reset()
            t0 = time.perf_counter()
            for _ in range(iters):
                trainer.iteration()
            if episode:  # the first episode warms up (and compiles)
                total = 1e3 * (time.perf_counter() - t0) / steps
                in_sumo = 1e3 * sumo.seconds / steps
                rows.append({"total": total, "env_step": 1e3 * timer.spent["env_step"] / steps,
                             "sumo_step": in_sumo, "netmarl": total - in_sumo})
        digest = params_digest(trainer.policy)
    finally:
        timer.restore()
        trainer.close()
    return {"scenario": scenario, "in_process": in_process, "update_threads": update_threads,
            "ms_per_step": {k: float(np.median([r[k] for r in rows])) for k in rows[0]},
            "episodes": rows, "params_sha256": digest}


def fresh_process_pairs(reps: int, sides: dict[str, list[str]]
                        ) -> Iterator[tuple[int, str, dict[str, dict]]]:
    """:func:`process_run` once per side in a fresh process of its own, ``reps`` pairs of both
    scenarios, the order flipping every pair. ``sides``: name -> the ``--process-one``
    arguments after the scenario. Yields ``(pair, scenario, {name: result})``."""
    first, second = sides
    with tempfile.TemporaryDirectory() as tmp:
        for rep, scenario, order in alternating_pairs(reps, first, second):
            res = {}
            for name in order:
                part = Path(tmp) / "run.json"
                subprocess.run([sys.executable, __file__, "--process-one", scenario,
                                *sides[name], "--out", str(part)],
                               check=True, stdout=subprocess.DEVNULL)
                res[name] = json.loads(part.read_text())
            yield rep, scenario, res


def write_pairs(out: Path, rows: list[dict], ratio: str, extra: dict | None = None) -> None:
    """The pairs' rows and the per-scenario median of the rows' ``ratio`` key, to ``out``."""
    summary = {f"{s}_{ratio}_median": float(np.median(
        [r[ratio] for r in rows if r["scenario"] == s])) for s in SCENARIOS}
    out.write_text(json.dumps({"date": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                               "sumo_version": sumo_version(), "cpus": os.cpu_count(),
                               "preload": preload(), **(extra or {}), **summary,
                               "rows": rows}, indent=2) + "\n")
    print(json.dumps(summary, indent=1))
    print(f"wrote {out}")


def process_pairs(out: Path, reps: int = 2) -> None:
    """:func:`process_run` with SUMO in a worker (the default) and in this process, alternating in
    fresh processes (the order flips every pair), both scenarios: what the reproducible default
    costs. Per pair the worker's time over the in-process time and both parameter digests (the
    in-process ones may differ between runs: ``ATSCConfig.in_process``)."""
    rows = []
    for rep, scenario, res in fresh_process_pairs(reps, {"worker": ["worker"],
                                                         "in_process": ["here"]}):
        wk, ip = res["worker"]["ms_per_step"], res["in_process"]["ms_per_step"]
        row = {"scenario": scenario, "pair": rep, **res,
               "worker_over_in_process": wk["total"] / ip["total"]}
        rows.append(row)
        print(f"{scenario:12s} pair {rep}: worker {wk['total']:.2f} ms/step (env.step "
              f"{wk['env_step']:.2f}), in this process {ip['total']:.2f} "
              f"({ip['env_step']:.2f}): {row['worker_over_in_process']:.2f}x; digests "
              f"{res['worker']['params_sha256']} / {res['in_process']['params_sha256']}",
              flush=True)
    write_pairs(out, rows, "worker_over_in_process")


def thread_pairs(out: Path, threads: int, reps: int = 3) -> None:
    """:func:`process_run` (SUMO in its worker) with one torch thread throughout and with the
    update on ``threads`` threads (``update_threads``; acting keeps one), alternating in fresh
    processes, both scenarios. Per pair netmarl's own ms per control step (everything but SUMO's
    stepping, which moves with each run's traffic) on both sides and their ratio."""
    many = f"update_threads_{threads}"
    rows = []
    for rep, scenario, res in fresh_process_pairs(reps, {
            "one_thread": ["worker"],
            many: ["worker", "--process-update-threads", str(threads)]}):
        one, more = res["one_thread"]["ms_per_step"], res[many]["ms_per_step"]
        row = {"scenario": scenario, "pair": rep, **res,
               "netmarl_ratio": more["netmarl"] / one["netmarl"]}
        rows.append(row)
        print(f"{scenario:12s} pair {rep}: netmarl's own ms/step {one['netmarl']:.2f} with one "
              f"thread, {more['netmarl']:.2f} with the update on {threads} "
              f"({row['netmarl_ratio']:.2f}x); SUMO's stepping {one['sumo_step']:.2f} / "
              f"{more['sumo_step']:.2f}", flush=True)
    write_pairs(out, rows, "netmarl_ratio", {"update_threads": threads})


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--short", action="store_true", help="900 s episodes instead of 3600 s")
    parser.add_argument("--train", action="store_true", help="also time NeurComm training")
    parser.add_argument("--no-compiled", action="store_true",
                        help="with --train: skip the compiled training case (its first "
                        "compilation takes minutes)")
    parser.add_argument("--grid-scaling", action="store_true",
                        help="only the grid-size scaling (3x3, 5x5, 7x7, 10x10; 600 s episodes)"
                        " to benchmarks/results/atsc_scaling.json")
    parser.add_argument("--from-run", action="append", default=[], metavar="RUN_DIR",
                        help="with --target: continue this ATSC run (B = 1) from its newest "
                        "checkpoint instead of a fresh NeurComm (repeatable), to "
                        "atsc_target_trained.json")
    parser.add_argument("--static-signals", action="store_true",
                        help="with --target: drop the agents' signal commands so SUMO runs the "
                        "floor's static programs (netmarl's cost on the floor's own traffic), to "
                        "atsc_target_static.json")
    parser.add_argument("--target", action="store_true",
                        help="only the issue's ATSC target: SUMO alone against NeurComm training "
                        "at B = 1 (libsumo, eager and compiled), full episodes, to "
                        "benchmarks/results/atsc_target.json")
    parser.add_argument("--breakdown", action="store_true",
                        help="only the time per control step of compiled NeurComm training at "
                        "B = 1 by part (SUMO, acting, update, observation and reward, signal "
                        "commands, other), both scenarios, to atsc_breakdown.json")
    parser.add_argument("--reps", type=int, default=3,
                        help="with --target: timed training episodes per case, each after its "
                        "own floor run; with --breakdown: timed episodes; with "
                        "--allocator-pairs, --process-pairs or --thread-pairs: pairs per "
                        "scenario (default 3)")
    parser.add_argument("--scenario", choices=SCENARIOS, default=None,
                        help="with --breakdown: this scenario only (default both)")
    parser.add_argument("--allocator-pairs", metavar="LIB", default=None,
                        help="only the floor and --breakdown with and without LD_PRELOAD=LIB "
                        "(for example /usr/lib/x86_64-linux-gnu/libjemalloc.so.2), --reps "
                        "alternating pairs per scenario, to atsc_allocator.json")
    parser.add_argument("--process-pairs", action="store_true",
                        help="only compiled B = 1 training with SUMO in a worker process (the "
                        "default) and in this process, --reps alternating pairs per scenario "
                        "(default 3), to atsc_process.json")
    parser.add_argument("--thread-pairs", type=int, metavar="N", default=None,
                        help="only compiled B = 1 training (SUMO in its worker) with one torch "
                        "thread and with the update on N threads (update_threads), --reps "
                        "alternating pairs per scenario, to atsc_threads.json")
    parser.add_argument("--process-one", nargs=2, metavar=("SCENARIO", "WHERE"), default=None,
                        help=argparse.SUPPRESS)  # one side of a --process-pairs pair
    parser.add_argument("--process-update-threads", type=int, default=None,
                        help=argparse.SUPPRESS)  # with --process-one
    parser.add_argument("--compiled-only", action="store_true",
                        help="with --target: skip the eager training cases")
    parser.add_argument("--worker", action="store_true",
                        help="with --target: SUMO in the default worker process instead of "
                        "this one (the path users get)")
    parser.add_argument("--sumo-preload", metavar="LIB", default=None,
                        help="with --target --worker: preload LIB (for example "
                        "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2) into SUMO's worker only "
                        "(env.sumo_preload); each pair also times the floor with LIB")
    parser.add_argument("--out", type=Path, default=None,
                        help="with --target, --breakdown, --allocator-pairs, --process-pairs "
                        "or --thread-pairs: write the JSON here instead of benchmarks/results/")
    args = parser.parse_args()
    if args.reps < 1:
        parser.error(f"--reps must be at least 1, got {args.reps}")
    if args.target:
        if args.static_signals and args.from_run:
            parser.error("--static-signals measures fresh NeurComm; drop --from-run")
        if args.static_signals and args.worker:
            parser.error("--static-signals needs SUMO in this process; drop --worker")
        if args.sumo_preload and not (args.worker and not args.from_run and not preload()):
            parser.error("--sumo-preload needs --worker, a fresh NeurComm (no --from-run) and "
                         "no LD_PRELOAD on this process")
        if args.sumo_preload:  # the environment's own check, before any floor runs
            try:
                ATSCConfig(sumo_preload=args.sumo_preload)
            except ValidationError as err:
                parser.error(f"--sumo-preload: {err.errors()[0]['msg']}")
        name = ("atsc_target_trained.json" if args.from_run else
                "atsc_target_static.json" if args.static_signals else "atsc_target.json")
        target_run(args.out or RESULTS.with_name(name), args.from_run, args.static_signals,
                   args.reps, args.compiled_only, args.worker, args.sumo_preload)
        return
    if args.process_one:
        scenario, where = args.process_one
        if scenario not in SCENARIOS or where not in ("here", "worker"):
            parser.error(f"--process-one: got {scenario} {where}")
        result = process_run(scenario, where == "here",
                             update_threads=args.process_update_threads)
        (args.out or RESULTS.with_name("atsc_process_one.json")).write_text(
            json.dumps(result, indent=2) + "\n")
        return
    if args.process_pairs:
        process_pairs(args.out or RESULTS.with_name("atsc_process.json"), args.reps)
        return
    if args.thread_pairs is not None:
        if args.thread_pairs < 2:
            parser.error(f"--thread-pairs must be at least 2, got {args.thread_pairs}")
        thread_pairs(args.out or RESULTS.with_name("atsc_threads.json"), args.thread_pairs,
                     args.reps)
        return
    if args.allocator_pairs:
        if not Path(args.allocator_pairs).is_file():
            parser.error(f"--allocator-pairs: no such library: {args.allocator_pairs}")
        allocator_pairs(args.allocator_pairs,
                        args.out or RESULTS.with_name("atsc_allocator.json"), args.reps)
        return
    if args.breakdown:
        write_breakdown(args.out or RESULTS.with_name("atsc_breakdown.json"),
                        episodes=args.reps,
                        scenarios=(args.scenario,) if args.scenario else SCENARIOS)
        return
    if args.grid_scaling:
        res = grid_scaling((3, 5, 7, 10), 600)
        res.update(sumo_version=sumo_version(), machine=platform.platform())
        out = RESULTS.with_name("atsc_scaling.json")
        out.write_text(json.dumps(res, indent=2) + "\n")
        print(f"wrote {out}")
        return
    seconds = 900 if args.short else 3600
    rows, floors = [], {}
    for scenario in SCENARIOS:
        key = scenario.removeprefix("atsc_")
        floors[scenario] = sumo_alone(key, seconds)
        if key == "grid":
            floors["atsc_grid_detector_files"] = sumo_alone(key, seconds, detector_file=True)
        for backend in ("libsumo", "traci"):
            for num_envs in (1, 2):
                here = num_envs == 1 or None  # B = 1 in this process, as in every earlier suite
                r = env_run(scenario, seconds, num_envs, backend, in_process=here)
                r.update(scenario=scenario, backend=backend, num_envs=num_envs,
                         vs_floor=floors[scenario]["control_steps_per_s"] / r["steps_per_s"])
                if args.train:
                    r["train"] = train_run(scenario, seconds, num_envs, backend, in_process=here)
                    if backend == "libsumo" and num_envs == 1 and not args.no_compiled:
                        r["train_compiled"] = train_run(scenario, seconds, num_envs, backend,
                                                        compiled=True, in_process=True)
                rows.append(r)
    print(f"episode {seconds} s, SUMO {sumo_version()}, {os.cpu_count()} CPUs")
    for name, f in floors.items():
        extra = f", detector XML {f['detector_bytes'] / 1e6:.0f} MB" if f["detector_bytes"] else ""
        print(f"SUMO alone {name:26s} {f['wall_s']:6.2f} s  {f['control_steps_per_s']:7.1f} "
              f"steps/s{extra}")
    print(f"{'scenario':12s} {'backend':8s} {'B':>2s} {'steps/s':>8s} {'copy-steps/s':>13s} "
          f"{'floor/env':>9s} {'sim_share':>9s}")
    for r in rows:
        share = f"{r['sim_share']:9.2f}" if r["sim_share"] else f"{'-':>9s}"
        train = r.get("train", {})
        tr = (f" train {train['train_steps_per_s']:6.1f} steps/s" if "train_steps_per_s" in train
              else f" train failed: {train['error'][:60]}" if train else "")
        if train.get("sim_share"):
            tr += f" (SUMO {train['sim_share']:.2f} of it)"
        comp = r.get("train_compiled", {})
        if "train_steps_per_s" in comp:
            tr += (f"; compiled {comp['train_steps_per_s']:6.1f} steps/s (SUMO "
                   f"{comp['sim_share']:.2f} of it)")
        print(f"{r['scenario']:12s} {r['backend']:8s} {r['num_envs']:2d} {r['steps_per_s']:8.1f} "
              f"{r['copy_steps_per_s']:13.1f} {r['vs_floor']:9.2f} {share}{tr}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({
        "episode_seconds": seconds, "sumo_version": sumo_version(), "cpus": os.cpu_count(),
        "machine": platform.platform(), "sumo_alone": floors, "env": rows}, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
