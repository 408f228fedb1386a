"""Run the benchmark suite and write ``benchmarks/results/*.json`` and ``BENCHMARKS.md``.

``make bench-quick`` (a few minutes) or ``make bench`` (full, about an hour and a half). The
SUMO part runs ``benchmarks/bench_atsc_env.py`` in a subprocess; the training part is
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


def run_atsc_script(flags: list[str], result: str, what: str) -> dict | None:
    """Run ``bench_atsc_env.py`` with ``flags`` in a subprocess; its JSON ``result``, or None."""
    try:
        subprocess.run([sys.executable, str(HERE / "bench_atsc_env.py"), *flags], check=True,
                       cwd=ROOT, timeout=3600)
    except (subprocess.SubprocessError, OSError) as err:
        print(f"{what} failed: {err}")
        return None
    return json.loads((HERE / "results" / result).read_text())


def run_atsc(quick: bool) -> dict | None:
    flags = ["--train"] + (["--short", "--no-compiled"] if quick else [])
    return run_atsc_script(flags, "atsc_env.json", "ATSC benchmark")


def run_atsc_target(static_signals: bool) -> dict | None:
    """The ATSC target, paired floor and training episodes (3 each per case)."""
    flags = ["--target", "--reps", "3"] + (["--static-signals"] if static_signals else [])
    name = "atsc_target_static.json" if static_signals else "atsc_target.json"
    return run_atsc_script(flags, name, "ATSC target benchmark")


#: the allocator that ``run_atsc_allocator`` compares with glibc's (Debian's ``libjemalloc2``)
JEMALLOC = Path("/usr/lib/x86_64-linux-gnu/libjemalloc.so.2")


def run_atsc_target_worker(preload: bool) -> dict | None:
    """The ATSC target on the default path (SUMO in a worker process), compiled, 3 pairs per
    scenario; with ``preload``, jemalloc in SUMO's worker (``env.sumo_preload``), if installed."""
    flags = ["--target", "--compiled-only", "--worker", "--reps", "3"]
    if preload and not JEMALLOC.is_file():
        print(f"ATSC target with jemalloc skipped: {JEMALLOC} not installed")
        return None
    name = "atsc_target_worker_jemalloc.json" if preload else "atsc_target_worker.json"
    flags += ["--sumo-preload", str(JEMALLOC)] if preload else []
    return run_atsc_script(flags + ["--out", str(HERE / "results" / name)], name,
                           "ATSC target benchmark (worker)")


def run_atsc_allocator() -> dict | None:
    """The floor and the ATSC breakdown with and without jemalloc preloaded (two alternating
    pairs per scenario), if the library is installed; None otherwise."""
    if not JEMALLOC.is_file():
        print(f"ATSC allocator pairs skipped: {JEMALLOC} not installed (apt install libjemalloc2)")
        return None
    return run_atsc_script(["--allocator-pairs", str(JEMALLOC), "--reps", "2"],
                           "atsc_allocator.json", "ATSC allocator pairs")


def run_atsc_process() -> dict | None:
    """Compiled B = 1 ATSC training with SUMO in a worker process (the default) and in this
    process, two alternating pairs per scenario."""
    return run_atsc_script(["--process-pairs", "--reps", "2"], "atsc_process.json",
                           "ATSC process pairs")


def run_atsc_breakdown() -> dict | None:
    """Compiled B = 1 ATSC training's time per control step by part (two timed episodes)."""
    return run_atsc_script(["--breakdown", "--reps", "2"], "atsc_breakdown.json",
                           "ATSC breakdown")


def run_atsc_scaling() -> dict | None:
    return run_atsc_script(["--grid-scaling"], "atsc_scaling.json",
                           "ATSC grid-scaling benchmark")


def fmt(s: dict) -> str:
    return f"{s['median']:,.0f} ({s['min']:,.0f}-{s['max']:,.0f})"


def markdown(res: dict) -> str:
    tr, sc = res["training"], res["scaling"]
    lines = [
        "# Benchmarks", "",
        f"Measured {res['machine']['date']} on {res['machine']['platform']}, "
        f"{res['machine']['cpus']} CPUs, torch {res['machine']['torch']}, one torch thread "
        "unless a case says threads=2, "
        f"{'quick' if res['quick'] else 'full'} mode. Figures are medians of "
        "repetitions (min-max in brackets). Regenerate with `make bench` (or `make bench-quick`)"
        "; raw numbers are in `benchmarks/results/`.", "",
        *([f"Conditions: {res['note']}", ""] if res.get("note") else []),
        "## Reference column", "",
        "Measured with the reference code base (deeprl_network) on this kind of machine, as "
        "given in the issue that asked for this suite; not re-run here.", "",
        "| figure | reference |", "|---|---|",
        *[f"| {k} | {v:,} |" for k, v in REFERENCE.items()], "",
        *targets_markdown(res), "",
        "## CACC environment alone (random actions, platoon-steps/s)", "",
        "| B | platoon-steps/s | x reference (6,000) |", "|---|---|---|",
        *[f"| {k[2:]} | {fmt(v)} | {v['median'] / 6000:.0f}x |"
          for k, v in tr["cacc_env"].items()], "",
        "## Training throughput (env steps/s, rollout + update) and the compute floor", "",
        "The floor is the bare batched forward + backward of the same networks on random "
        "tensors (no environment, no rollout), in the same mode (eager or compiled). From "
        "B = 4 on, training reuses the rollout's autograd graph instead of recomputing the "
        "batch, so it can beat this floor. `compiled`: `compile: true` (torch.compile, "
        "inductor); its one-off compilation (about 1-2 minutes, then cached on disk) is "
        "excluded, and each compiled case trains in a fresh process of its own (as "
        "`netmarl train` does), not after the other cases in the benchmark process.", "",
        "`x reference`: against the reference's IA2C rate (79) for IA2C and its variants, its "
        "NeurComm rate (44) for every communicating method (the reference was timed on these "
        "two only). `RSS`: resident memory of the benchmark process at the end of the case, its "
        "trainer alive (the process's earlier cases included, so an upper bound per case; a "
        "compiled case's own process).", "",
        "| scenario / algorithm / B | training | x reference | floor | training / floor | "
        "RSS (MB) |", "|---|---|---|---|---|---|",
    ]
    for key, v in tr["training"].items():
        floor = tr["floor"].get(key)
        ref = 79.0 if "/ia2c" in key else 44.0  # IA2C and its variants; the rest vs NeurComm
        rss = tr.get("case_rss_mb", {}).get(key)
        rss_cell = f"{rss:,.0f}" if rss is not None else ""
        floor_cells = ("not measured | " if floor is None else
                       f"{fmt(floor)} | {v['median'] / floor['median']:.2f}")
        lines.append(f"| {key} | {fmt(v)} | {v['median'] / ref:.0f}x | {floor_cells} | "
                     f"{rss_cell} |")
    lines += ["", "## Where the time goes (share of wall time per training iteration)", "",
              "| run | env | act (rollout forward) | update forward | backward | optimiser | "
              "other | steps/s |", "|---|---|---|---|---|---|---|---|"]
    for key, b in tr["breakdown"].items():
        lines.append(f"| {key} | {b['env']:.0%} | {b['act']:.0%} | {b['update_forward']:.0%} | "
                     f"{b['backward']:.0%} | {b['optimizer']:.0%} | {b['other']:.0%} | "
                     f"{b['steps_per_s']:,.0f} |")
    for key, ops in tr.get("profile", {}).items():
        lines += ["", f"Top operators by self CPU time, {key} (torch.profiler over whole "
                  "training iterations; the profiler adds its own overhead per call):", "",
                  "| operator | share | calls | us per call |", "|---|---|---|---|"]
        lines += [f"| `{o['op']}` | {o['share']:.0%} | {o['calls']:,} | {o['us_per_call']:.1f} |"
                  for o in ops]
    lines += atsc_breakdown_markdown(res.get("atsc_breakdown"))
    lines += atsc_allocator_markdown(res.get("atsc_allocator"))
    lines += atsc_process_markdown(res.get("atsc_process"))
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
    lines += atsc_scaling_markdown(res.get("atsc_scaling"))
    lines += before_after_markdown(res.get("before_after"))
    if res.get("atsc"):
        lines += atsc_markdown(res["atsc"])
    analysis = HERE / "analysis.md"  # hand-written reading of the run, if any
    if analysis.exists():
        lines += [analysis.read_text().strip(), ""]
    return "\n".join(lines) + "\n"


def batch_of(key: str) -> int:
    """``"cacc_catchup/neurcomm/B=16 compiled"`` -> 16."""
    return int(key.split("B=")[1].split()[0])


def best(training: dict, prefix: str, batch: int | None = None) -> tuple[str, float]:
    """The fastest training case whose key starts with ``prefix`` (at ``batch``, if given)."""
    cases = {k: v["median"] for k, v in training.items()
             if k.startswith(prefix) and (batch is None or batch_of(k) == batch)}
    key = max(cases, key=cases.get)
    return key, cases[key]


def targets_markdown(res: dict) -> list[str]:
    """The targets of issue 5 against this run's figures."""
    tr, ref = res["training"]["training"], 44.0
    lines = ["## Targets (issue 5)", "",
             "CACC figures against the reference's NeurComm training rate (44 env steps/s); "
             "ImagComm is not in the reference code base and is held to the same number.", "",
             "| target | measured | x reference | met |", "|---|---|---|---|"]
    for algo in ("neurcomm", "imagcomm"):
        prefix = f"cacc_catchup/{algo}/"
        k1, v1 = best(tr, prefix, batch=1)
        kb, vb = best(tr, prefix)
        lines.append(f"| {algo} training at B = 1 >= 20x | {v1:,.0f} steps/s ({k1}) | "
                     f"{v1 / ref:.1f}x | {'yes' if v1 / ref >= 20 else 'no'} |")
        lines.append(f"| {algo} training at the best B >= 200x | {vb:,.0f} steps/s ({kb}) | "
                     f"{vb / ref:.0f}x | {'yes' if vb / ref >= 200 else 'no'} |")
    atsc = res.get("atsc")
    if res.get("atsc_target"):  # paired floor / training episodes: these replace the single shot
        lines += atsc_target_rows(res["atsc_target"]["rows"], "")
        if res.get("atsc_target_static"):
            lines += atsc_target_rows(res["atsc_target_static"]["rows"],
                                      " on the floor's traffic (static programs kept)")
        for key in ("atsc_target_worker", "atsc_target_worker_jemalloc"):
            if res.get(key):
                lines += atsc_target_rows(res[key]["rows"], "")
    elif atsc:
        for r in atsc["env"]:
            train = (r.get("train") or {}).get("train_steps_per_s")
            if r["backend"] == "libsumo" and r["num_envs"] == 1 and train:
                floor = atsc["sumo_alone"][r["scenario"]]["control_steps_per_s"]
                lines.append(f"| {r['scenario']} training at B = 1 within 1.3x of SUMO alone | "
                             f"{train:.1f} steps/s vs {floor:.1f} | {floor / train:.2f}x the "
                             f"floor's time | {'yes' if floor / train <= 1.3 else 'no'} |")
                comp = (r.get("train_compiled") or {}).get("train_steps_per_s")
                if comp:
                    lines.append(f"| {r['scenario']} training at B = 1 (compiled) within 1.3x "
                                 f"of SUMO alone | {comp:.1f} steps/s vs {floor:.1f} | "
                                 f"{floor / comp:.2f}x the floor's time | "
                                 f"{'yes' if floor / comp <= 1.3 else 'no'} |")
                for label, run in (("", r["train"]), (" (compiled)", r.get("train_compiled"))):
                    share = (run or {}).get("sim_share")
                    if share:  # the same comparison on the traffic the training itself makes
                        lines.append(f"| {r['scenario']} training{label} over SUMO on the same "
                                     f"traffic (diagnostic) | SUMO {share:.0%} of training "
                                     f"time | {1 / share:.2f}x SUMO's time | "
                                     f"{'yes' if share >= 1 / 1.3 else 'no'} |")
    sc = res["scaling"]["cacc_neurcomm"]
    for bkey, block in sc.items():
        slope = block["loglog_slope_per_agent_step"]
        lines.append(f"| CACC cost per agent-step flat or falling in N ({bkey}) | log-log slope "
                     f"{slope:+.2f} | | {'yes' if slope <= 0.05 else 'no'} |")
    grid = res.get("atsc_scaling")
    if grid:
        slope = grid["loglog_slope_train_us_per_agent_step"]
        lines.append(f"| ATSC grid training cost per agent-step flat or falling | log-log "
                     f"slope {slope:+.2f} | | {'yes' if slope <= 0.05 else 'no'} |")
    lines += ["", "No GPU was lent to the session that ran this suite: there is no CUDA "
              "column."]
    return lines


def atsc_target_rows(rows: list[dict], traffic: str) -> list[str]:
    """Target lines from ``bench_atsc_env.py --target`` rows: medians (range) of the pairs."""
    def span(row: dict, key: str) -> str:
        low, high = row.get(f"{key}_range", (row[key], row[key]))
        return f"{row[key]:.2f}x ({low:.2f}-{high:.2f})"

    lines = []
    for r in rows:
        mode = "compiled" if r["compiled"] else "eager"
        if not r.get("in_process", True):
            mode += ", SUMO in a worker"
        if r.get("sumo_preload"):
            mode += f" with `{Path(r['sumo_preload']).name}`"
        pairs = len(r["train"].get("episodes", [None]))
        lines.append(f"| {r['scenario']} training at B = 1 ({mode}){traffic} within 1.3x of "
                     f"SUMO alone | {r['train_steps_per_s']:.1f} steps/s vs "
                     f"{r['floor_steps_per_s']:.1f}, median of {pairs} | "
                     f"{span(r, 'vs_floor')} the floor's time | "
                     f"{'yes' if r['vs_floor'] <= 1.3 else 'no'} |")
        if r.get("vs_preloaded_floor"):
            floor = np.median([e["preloaded_floor_steps_per_s"] for e in r["train"]["episodes"]])
            lines.append(f"| {r['scenario']} training ({mode}) over SUMO alone with the same "
                         f"library (diagnostic) | {r['train_steps_per_s']:.1f} steps/s vs "
                         f"{floor:.1f} | {span(r, 'vs_preloaded_floor')} that floor's time | "
                         f"{'yes' if r['vs_preloaded_floor'] <= 1.3 else 'no'} |")
        if "vs_own_traffic" not in r:  # SUMO in a worker: its stepping is not timed
            continue
        lines.append(f"| {r['scenario']} training ({mode}){traffic} over SUMO's own stepping in "
                     f"the same run (diagnostic) | SUMO {1 / r['vs_own_traffic']:.0%} of "
                     f"training time | {span(r, 'vs_own_traffic')} SUMO's time | "
                     f"{'yes' if r['vs_own_traffic'] <= 1.3 else 'no'} |")
    return lines


def table_header(intro: str, columns: list[str]) -> list[str]:
    """An intro paragraph, then a markdown table header (the rows follow)."""
    return [intro, "", "| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]


def table_section(title: str, intro: str, columns: list[str]) -> list[str]:
    """A ``## title`` section: its intro paragraph, then a markdown table header."""
    return [f"## {title}", "", *table_header(intro, columns)]


def atsc_breakdown_markdown(bd: dict | None) -> list[str]:
    """The ATSC time-per-step table (``bench_atsc_env.py --breakdown``), if measured."""
    if not bd:
        return []
    lines = ["", *table_header(
        "ATSC, compiled NeurComm training at B = 1 (libsumo in-process, the policy's own "
        f"traffic), ms per control step by part (timed wrappers, {bd['date']}; median of the "
        "timed episodes):",
        ["scenario", "total", "SUMO", "acting", "update", "observation and reward",
         "signal commands", "other"])]
    for r in bd["rows"]:
        m = r["ms_per_step"]
        lines.append(f"| {r['scenario']} | {m['total']:.2f} | {m['sumo']:.2f} | "
                     f"{m['acting']:.2f} | {m['update']:.2f} | {m['observation_reward']:.2f} | "
                     f"{m['signal_commands']:.2f} | {m['other']:.2f} |")
    return lines


def atsc_allocator_markdown(al: dict | None) -> list[str]:
    """The allocator pairs (``bench_atsc_env.py --allocator-pairs``), if measured."""
    if not al:
        return []
    lines = ["", *table_header(
        f"The same with `LD_PRELOAD={al['preloaded']}` against glibc's allocator (fresh "
        f"processes, alternating, {al['date']}): stock time over preloaded time per pair, and "
        "whether both trained the same parameters:",
        ["scenario", "pair", "floor (`sumo` alone)", "SUMO in training", "training step",
         "training ms per step, stock -> preloaded", "same parameters"])]
    for r in al["rows"]:
        lines.append(f"| {r['scenario']} | {r['pair']} | {r['floor_speedup']:.2f}x | "
                     f"{r['sumo_step_speedup']:.2f}x | {r['train_speedup']:.2f}x | "
                     f"{r['stock']['ms_per_step']['total']:.2f} -> "
                     f"{r['preloaded']['ms_per_step']['total']:.2f} | "
                     f"{'yes' if r['same_params'] else 'no'} |")
    return lines


def atsc_process_markdown(pp: dict | None) -> list[str]:
    """The process pairs (``bench_atsc_env.py --process-pairs``), if measured."""
    if not pp:
        return []
    lines = ["", *table_header(
        "Compiled NeurComm training at B = 1 with SUMO in a worker process (the default since "
        "in-process SUMO proved not reproducible) and in the training process "
        f"(`env.in_process=true`), fresh processes, alternating ({pp['date']}); ms per control "
        "step, the part inside `env.step`, and the trained parameters' digest:",
        ["scenario", "pair", "worker", "in this process", "worker / in-process",
         "digest, worker", "digest, in-process"])]
    for r in pp["rows"]:
        wk, ip = r["worker"], r["in_process"]
        lines.append(f"| {r['scenario']} | {r['pair']} | {wk['ms_per_step']['total']:.2f} "
                     f"(env {wk['ms_per_step']['env_step']:.2f}) | "
                     f"{ip['ms_per_step']['total']:.2f} (env {ip['ms_per_step']['env_step']:.2f})"
                     f" | {r['worker_over_in_process']:.2f}x | `{wk['params_sha256']}` | "
                     f"`{ip['params_sha256']}` |")
    return lines


def atsc_scaling_markdown(grid: dict | None) -> list[str]:
    if not grid:
        return []
    lines = table_section(
        "Scaling in the grid size (ATSC Grid, libsumo, B = 1)",
        f"Episodes of {grid['episode_seconds']} simulated seconds; NeurComm training "
        "(rollout + update, T_B = 120). Bigger grids carry more traffic as well.",
        ["grid", "agents", "env steps/s", "env us per agent-step", "training steps/s",
         "training us per agent-step"])
    for r in grid["rows"]:
        lines.append(f"| {r['grid']} | {r['n_agents']} | {r['env_steps_per_s']:.1f} | "
                     f"{r['env_us_per_agent_step']:.0f} | {r['train_steps_per_s']:.1f} | "
                     f"{r['train_us_per_agent_step']:.0f} |")
    lines += [f"| log-log slope | | | {grid['loglog_slope_env_us_per_agent_step']:+.2f} | | "
              f"{grid['loglog_slope_train_us_per_agent_step']:+.2f} |", ""]
    return lines


def before_after_markdown(ba: dict | None) -> list[str]:
    if not ba:
        return []
    lines = table_section(
        "Before / after this round of speed work (one run, alternating versions)",
        f"`{ba['before']}` against `{ba['after']}`, measured {ba['date']}: each repetition "
        "runs both versions in fresh processes, one after the other "
        f"(median of {ba['reps']}; load average at the end {ba['load_1min_at_end']:.1f}). "
        "CACC Catch-up, env steps/s of whole training iterations.",
        ["case", "before", "after", "after / before"])
    for r in ba["rows"]:
        before = f"{r['before']:,.0f}" if "before" in r else "(not available)"
        ratio = f"{r['speedup']:.2f}x" if "speedup" in r else ""
        lines.append(f"| {r['case']} | {before} | {r['after']:,.0f} | {ratio} |")
    return lines + [""]


def scaling_plot(res: dict, path: Path) -> None:
    """``benchmarks/scaling.png``: cost per agent-step against the number of agents."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    grid = res.get("atsc_scaling")
    fig, axes = plt.subplots(1, 2 if grid else 1, figsize=(10 if grid else 5.5, 4),
                             squeeze=False)
    ax = axes[0, 0]
    for bkey, block in res["scaling"]["cacc_neurcomm"].items():
        n = [r["n_agents"] for r in block["rows"]]
        ax.loglog(n, [r["us_per_agent_step"] for r in block["rows"]], "o-",
                  label=f"{bkey} (slope {block['loglog_slope_per_agent_step']:+.2f})")
    ax.set(xlabel="vehicles N", ylabel="training cost per agent-step (us)",
           title="CACC, NeurComm training")
    ax.legend()
    if grid:
        ax = axes[0, 1]
        n = [r["n_agents"] for r in grid["rows"]]
        for key, label in (("env_us_per_agent_step", "environment"),
                           ("train_us_per_agent_step", "NeurComm training")):
            ax.loglog(n, [r[key] for r in grid["rows"]], "o-",
                      label=f"{label} (slope {grid['loglog_slope_' + key]:+.2f})")
        ax.set(xlabel="intersections (3x3 .. 10x10)", ylabel="cost per agent-step (us)",
               title="ATSC Grid, libsumo, B = 1")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def atsc_markdown(atsc: dict) -> list[str]:
    lines = table_section(
        "ATSC (SUMO)",
        f"Episodes of {atsc['episode_seconds']} simulated seconds, SUMO "
        f"{atsc['sumo_version']}. `vs floor`: env steps/s over SUMO alone under its static "
        "programs on the same demand. `SUMO share`: fraction of the wall time spent "
        "inside SUMO's `simulation.step` (in-process libsumo runs only), for the "
        "environment with random actions and for NeurComm training on its own traffic.",
        ["scenario", "backend", "B", "env steps/s", "copy-steps/s", "vs floor",
         "SUMO share (env)", "NeurComm training steps/s", "SUMO share (training)",
         "compiled training steps/s", "SUMO share (compiled)"])

    def share(x: float | None) -> str:
        return f"{x:.2f}" if x else "-"

    def rate(run: dict | None) -> str:
        return f"{run['train_steps_per_s']:.0f}" if run and "train_steps_per_s" in run else "-"

    for r in atsc["env"]:
        train = r.get("train") or {}
        lines.append(f"| {r['scenario']} | {r['backend']} | {r['num_envs']} | "
                     f"{r['steps_per_s']:.0f} | {r['copy_steps_per_s']:.0f} | "
                     f"{r['vs_floor']:.2f} | {share(r.get('sim_share'))} | "
                     f"{train.get('train_steps_per_s', float('nan')):.0f} | "
                     f"{share(train.get('sim_share'))} | {rate(r.get('train_compiled'))} | "
                     f"{share((r.get('train_compiled') or {}).get('sim_share'))} |")
    lines += ["", "| SUMO alone | control steps/s | detector output |", "|---|---|---|"]
    for k, v in atsc["sumo_alone"].items():
        lines.append(f"| {k} | {v['control_steps_per_s']:.0f} | {v['detector_bytes']:,} B |")
    return lines + [""]


def main() -> None:
    parser = argparse.ArgumentParser(description="netmarl benchmark suite")
    parser.add_argument("--quick", action="store_true",
                        help="a few minutes instead of about an hour and a half")
    parser.add_argument("--no-atsc", action="store_true", help="skip the SUMO benchmarks")
    parser.add_argument("--render", metavar="JSON", help="only rewrite BENCHMARKS.md and "
                        "scaling.png from a saved suite result (with the current "
                        "before_after.json)")
    parser.add_argument("--note", help="conditions of this run, written under the header "
                        "(for example other work on the machine)")
    args = parser.parse_args()
    before_after = HERE / "results" / "before_after.json"
    if args.render:
        res = json.loads(Path(args.render).read_text())
        res["before_after"] = (json.loads(before_after.read_text()) if before_after.is_file()
                               else None)
        scaling_plot(res, HERE / "scaling.png")
        (ROOT / "BENCHMARKS.md").write_text(markdown(res))
        print(f"rewrote BENCHMARKS.md from {args.render}")
        return
    torch.set_num_threads(1)
    (HERE / "results").mkdir(exist_ok=True)
    res = {"machine": machine(), "quick": args.quick, "note": args.note,
           "training": bench_training.run_training_suite(args.quick),
           "scaling": bench_training.run_scaling_suite(args.quick)}
    res["atsc"] = None if args.no_atsc else run_atsc(args.quick)
    for static in (False, True):
        key = "atsc_target_static" if static else "atsc_target"
        res[key] = None if args.no_atsc or args.quick else run_atsc_target(static)
    for preload in (False, True):
        key = "atsc_target_worker_jemalloc" if preload else "atsc_target_worker"
        res[key] = None if args.no_atsc or args.quick else run_atsc_target_worker(preload)
    res["atsc_breakdown"] = None if args.no_atsc or args.quick else run_atsc_breakdown()
    res["atsc_allocator"] = None if args.no_atsc or args.quick else run_atsc_allocator()
    res["atsc_process"] = None if args.no_atsc or args.quick else run_atsc_process()
    res["atsc_scaling"] = None if args.no_atsc or args.quick else run_atsc_scaling()
    res["before_after"] = (json.loads(before_after.read_text()) if before_after.is_file()
                           else None)
    scaling_plot(res, HERE / "scaling.png")
    name = "quick" if args.quick else "full"
    (HERE / "results" / f"suite_{name}.json").write_text(json.dumps(res, indent=2) + "\n")
    (ROOT / "BENCHMARKS.md").write_text(markdown(res))
    print(f"wrote benchmarks/results/suite_{name}.json and BENCHMARKS.md")


if __name__ == "__main__":
    main()
