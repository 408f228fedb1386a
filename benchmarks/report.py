"""Render ``BENCHMARKS.md`` and ``benchmarks/scaling.png`` from the stored results.

Reads ``benchmarks/results/*.json`` as the subcommands wrote them (nothing is measured), then
appends the hand-written reading, ``benchmarks/analysis.md``. A table whose file is missing is
left out.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from common import HERE, RESULTS, ROOT, read_result

#: measured with the reference code base (deeprl_network) on this kind of machine
REFERENCE = {
    "CACC env alone (steps/s)": 6000, "NeurComm training, CACC (steps/s)": 44,
    "IA2C training, CACC (steps/s)": 79, "ATSC Grid env, TraCI (steps/s)": 18,
    "ATSC Grid env, libsumo (steps/s)": 29, "NeurComm training, Grid (steps/s)": 11.5,
    "NeurComm training, Monaco (steps/s)": 16, "Monaco env, libsumo (steps/s)": 84,
}
#: the floor files in the order of the floor table (others follow, sorted)
FLOOR_ORDER = ("atsc_floor_worker", "atsc_floor_in_process", "atsc_floor_in_process_static",
               "atsc_floor_in_process_trained")
#: the paired comparisons in the order of their sections (others follow, sorted)
AB_ORDER = ("ab_sumo_worker", "ab_sumo_jemalloc", "ab_in_process_jemalloc", "ab_update_threads")


def load(results: Path) -> dict[str, Any]:
    """Every result file under ``results``, by name without ``.json``."""
    return {p.stem: read_result(p) for p in sorted(results.glob("*.json"))}


def ordered(res: dict[str, Any], prefix: str, first: tuple[str, ...]) -> list[dict[str, Any]]:
    names = [n for n in first if n in res] + sorted(
        n for n in res if n.startswith(prefix) and n not in first)
    return [res[n] for n in names]


# ---------------------------------------------------------------------------- formatting
def fmt(s: dict[str, float]) -> str:
    return f"{s['median']:,.0f} ({s['min']:,.0f}-{s['max']:,.0f})"


def times(median: float, span: list[float] | None = None, digits: int = 2) -> str:
    """``1.32x (1.20-1.58)``."""
    text = f"{median:.{digits}f}x"
    return text + (f" ({span[0]:.{digits}f}-{span[1]:.{digits}f})" if span else "")


def spread(s: dict[str, Any] | None, unit: str = "") -> str:
    """A ``{"median", "range"}`` of :func:`ab.summarise`, or ``-``."""
    if not s:
        return "-"
    if unit == "x":
        return times(s["median"], s["range"])
    return f"{s['median']:.2f} ({s['range'][0]:.2f}-{s['range'][1]:.2f})"


def value(v: Any) -> str:
    """A setting as ``--set`` takes it (``true``, not ``True``)."""
    return str(v).lower() if isinstance(v, bool) else str(v)


def table(columns: list[str], rows: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
            + ["| " + " | ".join(r) + " |" for r in rows])


def without_empty_columns(columns: list[str], rows: list[list[str]]
                          ) -> tuple[list[str], list[list[str]]]:
    """Drop the columns that are ``-`` in every row."""
    keep = [i for i in range(len(columns)) if any(r[i] != "-" for r in rows)]
    return [columns[i] for i in keep], [[r[i] for i in keep] for r in rows]


def command(*docs: dict[str, Any] | None) -> list[str]:
    """The commands that reproduce ``docs``, one line."""
    cmds = [f"`{d['command']}`" for d in docs if d and d.get("command")]
    return ["", "Reproduce: " + "; ".join(cmds) + "."] if cmds else []


# ---------------------------------------------------------------------------- header, targets
def header(res: dict[str, Any]) -> list[str]:
    m = (res.get("cacc_throughput") or {}).get("machine", {})
    sumo = next((d["machine"]["sumo"] for d in res.values()
                 if isinstance(d.get("machine"), dict) and "sumo" in d["machine"]), "?")
    return ["# Benchmarks", "",
            f"Machine: {m.get('platform', '?')}, {m.get('cpus', '?')} CPUs, torch "
            f"{m.get('torch', '?')}, SUMO {sumo}; CPU only (no CUDA column). Figures are medians "
            "of repetitions (min-max in brackets); torch runs on one thread unless a case says "
            "threads=2. Each table names the command that measured it (`python "
            "benchmarks/bench.py ...`, raw numbers in `benchmarks/results/`); `python "
            "benchmarks/bench.py report` rewrites this page from them, `make bench` measures "
            "everything again (about two hours, the machine otherwise idle). On this machine "
            "figures drift by 10-30 % between runs: compare within a table, and read gains "
            "from the paired comparisons. After the tables: what bounds each scenario and why.",
            "", "## Reference column", "",
            "Measured with the reference code base (deeprl_network) on this kind of machine; not "
            "re-run here.", "", *table(["figure", "reference"],
                                       [[k, f"{v:,}"] for k, v in REFERENCE.items()])]


def batch_of(key: str) -> int:
    """``"cacc_catchup/neurcomm/B=16 compiled"`` -> 16."""
    return int(key.split("B=")[1].split()[0])


def best(training: dict[str, Any], prefix: str, batch: int | None = None) -> tuple[str, float]:
    """The fastest training case whose key starts with ``prefix`` (at ``batch``, if given)."""
    cases = {k: v["median"] for k, v in training.items()
             if k.startswith(prefix) and (batch is None or batch_of(k) == batch)}
    key = max(cases, key=cases.get)
    return key, cases[key]


def cacc_targets(tp: dict[str, Any] | None) -> list[list[str]]:
    if not tp:
        return []
    rows = []
    for algo in ("neurcomm", "imagcomm"):
        for label, batch, line in (("B = 1", 1, 20), ("the best B", None, 200)):
            key, rate = best(tp["training"], f"cacc_catchup/{algo}/", batch)
            rows.append([f"{algo} training at {label} >= {line}x", f"{rate:,.0f} steps/s ({key})",
                         f"{rate / 44:.{1 if batch else 0}f}x",
                         "yes" if rate / 44 >= line else "no"])
    return rows


def atsc_targets(fl: dict[str, Any] | None) -> list[list[str]]:
    """The default path's compiled rows of the floor measurement."""
    rows = []
    for r in (fl or {}).get("rows", []):
        if r["compiled"]:
            rows.append([f"{r['scenario']} training at B = 1 (compiled, SUMO in its worker) "
                         "within 1.3x of SUMO alone",
                         f"{r['train_steps_per_s']:.1f} steps/s vs {r['floor_steps_per_s']:.1f}",
                         times(r["vs_floor"], r.get("vs_floor_range")) + " the floor's time",
                         "yes" if r["vs_floor"] <= 1.3 else "no"])
    return rows


def scaling_targets(res: dict[str, Any]) -> list[list[str]]:
    rows = []
    for bkey, block in (res.get("cacc_scaling") or {}).get("batches", {}).items():
        slope = block["loglog_slope_per_agent_step"]
        rows.append([f"CACC cost per agent-step flat or falling in N ({bkey})",
                     f"log-log slope {slope:+.2f}", "", "yes" if slope <= 0.05 else "no"])
    grid = res.get("atsc_scaling")
    if grid:
        slope = grid["loglog_slope_train_us_per_agent_step"]
        rows.append(["ATSC grid training cost per agent-step flat or falling",
                     f"log-log slope {slope:+.2f}", "", "yes" if slope <= 0.05 else "no"])
    return rows


def targets(res: dict[str, Any]) -> list[str]:
    rows = (cacc_targets(res.get("cacc_throughput")) + atsc_targets(res.get("atsc_floor_worker"))
            + scaling_targets(res))
    return ["", "## Targets", "",
            "CACC against the reference's NeurComm training rate (44 env steps/s; ImagComm, not "
            "in the reference code base, is held to the same number); ATSC training at B = 1 "
            "against SUMO alone on the default path (all paths: \"Training against SUMO "
            "alone\"); cost per agent-step as the graph grows.", "",
            *table(["target", "measured", "x reference", "met"], rows)]


# ---------------------------------------------------------------------------- CACC
def cacc_env(tp: dict[str, Any]) -> list[str]:
    rows = [[k[2:], fmt(v), f"{v['median'] / 6000:.0f}x"] for k, v in tp["cacc_env"].items()]
    return ["", "## CACC", "", "### Environment alone (random actions, platoon-steps/s)", "",
            *table(["B", "platoon-steps/s", "x reference (6,000)"], rows)]


def training_row(key: str, v: dict[str, Any], floor: dict[str, Any] | None,
                 rss: float | None) -> list[str]:
    ref = 79.0 if "/ia2c" in key else 44.0  # IA2C and its variants; the rest against NeurComm
    floor_cells = (["not measured", ""] if floor is None else
                   [fmt(floor), f"{v['median'] / floor['median']:.2f}"])
    return [key, fmt(v), f"{v['median'] / ref:.0f}x", *floor_cells,
            f"{rss:,.0f}" if rss is not None else ""]


def cacc_training(tp: dict[str, Any], fl: dict[str, Any] | None) -> list[str]:
    floors = (fl or {}).get("floor", {})
    rows = [training_row(k, v, floors.get(k), tp.get("case_rss_mb", {}).get(k))
            for k, v in tp["training"].items()]
    return ["", "### Training throughput (env steps/s, rollout + update) and the compute floor",
            "", "The floor is the bare batched forward + backward of the same networks on random "
            "tensors (no environment, no rollout), in the same mode. From B = 4 on, training "
            "reuses the rollout's autograd graph instead of recomputing the batch, so it can beat "
            "the floor. `compiled`: `compile: true`; its one-off compilation (1-2 minutes, then "
            "cached on disk) is excluded, and each compiled case trains in a fresh process. `x "
            "reference`: against the reference's IA2C rate (79) for IA2C and its variants, its "
            "NeurComm rate (44) for every communicating method. `RSS`: resident memory of the "
            "benchmark process at the end of the case (earlier cases of the process included: an "
            "upper bound; a compiled case's own process).", "",
            *table(["scenario / algorithm / B", "training", "x reference", "floor",
                    "training / floor", "RSS (MB)"], rows),
            "", f"Peak RSS of the benchmark process: {tp['peak_rss_mb']:,.0f} MB.",
            *command(tp, fl)]


def cacc_breakdown(bd: dict[str, Any] | None) -> list[str]:
    if not bd:
        return []
    rows = [[k, *(f"{b[p]:.0%}" for p in ("env", "act", "update_forward", "backward",
                                         "optimizer", "other")), f"{b['steps_per_s']:,.0f}"]
            for k, b in bd["breakdown"].items()]
    lines = ["", "### Where a training iteration's time goes (share of wall time)", "",
             *table(["run", "env", "act (rollout forward)", "update forward", "backward",
                     "optimiser", "other", "steps/s"], rows)]
    for key, ops in bd.get("profile", {}).items():
        lines += ["", f"Top operators by self CPU time, {key} (torch.profiler over whole "
                  "iterations; the profiler adds its own overhead per call):", "",
                  *table(["operator", "share", "calls", "us per call"],
                         [[f"`{o['op']}`", f"{o['share']:.0%}", f"{o['calls']:,}",
                           f"{o['us_per_call']:.1f}"] for o in ops])]
    return lines + command(bd)


def act_step(doc: dict[str, Any] | None) -> list[str]:
    if not doc:
        return []
    rows = [[r["algo"], *(f"{r['us_per_step'][k]:.0f}" for k in ("python", "cpp", "aot")),
             f"{r['compile_s']['aot']:.0f}"] for r in doc["rows"]]
    return ["", "### The compiled acting step (B = 1, us per call)", "",
            "The same step compiled three ways in one process, timed in alternating blocks: "
            "`torch.compile` with inductor's Python wrapper, with its C++ wrapper, and ahead of "
            "time (AOTInductor, `netmarl.nn.aot`, what `compile: true` uses for acting).", "",
            *table(["algorithm", "Python wrapper", "C++ wrapper", "ahead of time",
                    "AOT build (s)"], rows), *command(doc)]


# ---------------------------------------------------------------------------- ATSC
def atsc_throughput(tp: dict[str, Any] | None) -> list[str]:
    if not tp:
        return []

    def share(x: float | None) -> str:
        return f"{x:.2f}" if x else "-"

    def rate(run: dict | None) -> str:
        return f"{run['train_steps_per_s']:.0f}" if run and "train_steps_per_s" in run else "-"

    rows = [[r["scenario"], r["backend"], str(r["num_envs"]), f"{r['steps_per_s']:.0f}",
             f"{r['copy_steps_per_s']:.0f}", f"{r['vs_floor']:.2f}", share(r.get("sim_share")),
             rate(r.get("train")), share((r.get("train") or {}).get("sim_share")),
             rate(r.get("train_compiled")),
             share((r.get("train_compiled") or {}).get("sim_share"))] for r in tp["env"]]
    where = "in the training process" if tp.get("in_process") else "in its worker process"
    return ["", "## ATSC", "", "### Environment and training throughput", "",
            f"Episodes of {tp['episode_seconds']} simulated seconds; B = 1 runs SUMO {where}. "
            "`vs floor`: the environment's time over SUMO alone under its static programs on the "
            "same demand. `SUMO share`: the fraction of wall time inside SUMO's stepping "
            "(libsumo at B = 1), for the environment with random actions and for NeurComm "
            "training on its own traffic.", "",
            *table(["scenario", "backend", "B", "env steps/s", "copy-steps/s", "vs floor",
                    "SUMO share (env)", "NeurComm training steps/s", "SUMO share (training)",
                    "compiled training steps/s", "SUMO share (compiled)"], rows), "",
            *table(["SUMO alone", "control steps/s", "detector output"],
                   [[k, f"{v['control_steps_per_s']:.0f}", f"{v['detector_bytes']:,} B"]
                    for k, v in tp["sumo_alone"].items()]), *command(tp)]


def floor_case(r: dict[str, Any]) -> tuple[str, str]:
    """The SUMO and policy columns of a floor row."""
    sumo = "in-process" if r.get("in_process", True) else "worker"
    if r.get("sumo_preload") or r.get("preload"):
        sumo += f" with `{Path(r.get('sumo_preload') or r['preload']).name}`"
    policy = f"trained (`{r['from_run']}`)" if r.get("from_run") else "fresh NeurComm"
    policy += ", compiled" if r["compiled"] else ", eager"
    if r.get("static_signals"):
        policy += ", static programs kept"
    return sumo, policy


def floor_rows(doc: dict[str, Any]) -> list[list[str]]:
    rows = []
    for r in doc["rows"]:
        pairs = len(r["train"].get("episodes") or [None])
        own = (times(r["vs_own_traffic"], r.get("vs_own_traffic_range"))
               if "vs_own_traffic" in r else "-")
        rows.append([r["scenario"], *floor_case(r), f"{r['train_steps_per_s']:.1f}",
                     f"{r['floor_steps_per_s']:.1f}", str(pairs),
                     times(r["vs_floor"], r.get("vs_floor_range")), own,
                     "yes" if r["vs_floor"] <= 1.3 else "no"])
    return rows


def atsc_floor(res: dict[str, Any]) -> list[str]:
    docs = ordered(res, "atsc_floor_", FLOOR_ORDER)
    if not docs:
        return []
    rows = [row for d in docs for row in floor_rows(d)]
    return ["", "### Training against SUMO alone (B = 1, libsumo)", "",
            "Each timed training episode runs right after its own floor run (the `sumo` binary "
            "alone under the static programs); the ratios are per pair, median (range). `x "
            "SUMO's own stepping`: training's time over the time spent inside SUMO's stepping in "
            "the same run, which leaves out how congested the policy makes the network. `static "
            "programs kept`: the agents' signal commands dropped, so that the traffic is the "
            "floor's while everything else of training runs unchanged.", "",
            *table(["scenario", "SUMO", "policy", "training steps/s", "floor steps/s", "pairs",
                    "x floor's time", "x SUMO's own stepping", "within 1.3x"], rows),
            *command(*docs)]


def atsc_breakdown(bd: dict[str, Any] | None) -> list[str]:
    if not bd:
        return []
    parts = ("total", "sumo", "acting", "update", "observation_reward", "signal_commands",
             "other")
    rows = [[r["scenario"], *(f"{r['ms_per_step'][p]:.2f}" for p in parts)] for r in bd["rows"]]
    return ["", "### Where a step's time goes (ms per control step)", "",
            "Compiled NeurComm training at B = 1, SUMO in the training process (the timed "
            "wrappers need it there), on the policy's own traffic; median of "
            f"{bd.get('episodes', len(bd['rows'][0]['episodes']))} timed episodes.", "",
            *table(["scenario", "total", "SUMO", "acting", "update", "observation and reward",
                    "signal commands", "other"], rows), *command(bd)]


# ---------------------------------------------------------------------------- scaling
def scaling(res: dict[str, Any], plot: str) -> list[str]:
    sc, grid = res.get("cacc_scaling"), res.get("atsc_scaling")
    if not (sc or grid):
        return []
    lines = ["", "## Scaling in the number of agents", "", f"![cost per agent-step]({plot})"]
    if sc:
        rows = []
        for bkey, block in sc["batches"].items():
            rows += [[bkey[2:], str(r["n_agents"]), f"{r['env_steps_per_s']:,.0f}",
                      f"{r['us_per_env_step']:,.0f}", f"{r['us_per_agent_step']:,.1f}"]
                     for r in block["rows"]]
            rows.append([bkey[2:], "log-log slope of cost per agent-step vs N",
                         f"{block['loglog_slope_per_agent_step']:+.2f}", "", ""])
        lines += ["", "CACC, NeurComm training; a negative slope means the cost per agent-step "
                  "falls as N grows (agents are batched).", "",
                  *table(["B", "N", "env steps/s", "us per env step", "us per agent-step"], rows),
                  *command(sc)]
    if grid:
        rows = [[r["grid"], str(r["n_agents"]), f"{r['env_steps_per_s']:.1f}",
                 f"{r['env_us_per_agent_step']:.0f}", f"{r['train_steps_per_s']:.1f}",
                 f"{r['train_us_per_agent_step']:.0f}"] for r in grid["rows"]]
        rows.append(["log-log slope", "", "", f"{grid['loglog_slope_env_us_per_agent_step']:+.2f}",
                     "", f"{grid['loglog_slope_train_us_per_agent_step']:+.2f}"])
        lines += ["", f"ATSC Grid, libsumo, B = 1, episodes of {grid['episode_seconds']} "
                  "simulated seconds, NeurComm training (T_B = 120); bigger grids also carry more "
                  "traffic.", "",
                  *table(["grid", "agents", "env steps/s", "env us per agent-step",
                          "training steps/s", "training us per agent-step"], rows),
                  *command(grid)]
    return lines


def scaling_plot(res: dict[str, Any], path: Path) -> None:
    """Cost per agent-step against the number of agents."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sc, grid = res.get("cacc_scaling"), res.get("atsc_scaling")
    panels = [p for p in (sc, grid) if p]
    if not panels:
        return
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels) + 0.5, 4), squeeze=False)
    if sc:
        ax = axes[0, 0]
        for bkey, block in sc["batches"].items():
            ax.loglog([r["n_agents"] for r in block["rows"]],
                      [r["us_per_agent_step"] for r in block["rows"]], "o-",
                      label=f"{bkey} (slope {block['loglog_slope_per_agent_step']:+.2f})")
        ax.set(xlabel="vehicles N", ylabel="training cost per agent-step (us)",
               title="CACC, NeurComm training")
        ax.legend()
    if grid:
        ax = axes[0, -1]
        for key, label in (("env_us_per_agent_step", "environment"),
                           ("train_us_per_agent_step", "NeurComm training")):
            ax.loglog([r["n_agents"] for r in grid["rows"]], [r[key] for r in grid["rows"]],
                      "o-", label=f"{label} (slope {grid['loglog_slope_' + key]:+.2f})")
        ax.set(xlabel="intersections", ylabel="cost per agent-step (us)",
               title="ATSC Grid, libsumo, B = 1")
        ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- paired
def describe(v: dict[str, Any]) -> str:
    """``name`` (its overrides, variables and revision), for a paired comparison."""
    what = [f"`{k}={value(val)}`" for k, val in v["set"].items()]
    what += [f"`{k}={val}`" for k, val in v["env"].items()]
    what += [f"revision `{v['rev']}`"] if v.get("rev") else []
    return f"`{v['name']}` ({', '.join(what) or 'the defaults'})"


def ab_row(scenario: str, s: dict[str, Any], floor: bool) -> list[str]:
    row = [scenario, str(s["pairs"]), spread(s["a"]), spread(s["b"]), spread(s["ratio"], "x"),
           spread(s.get("sumo_ratio"), "x")]
    if floor:
        row += [spread(s.get("floor_ratio"), "x"), spread(s.get("a_vs_floor"), "x"),
                spread(s.get("b_vs_floor"), "x")]
    if "digests" not in s:
        return row + ["not recorded", "-"]
    return row + [f"{s['digests']['a']} / {s['digests']['b']}",
                  f"{s['same_params']} of {s['pairs']}"]


def ab_section(doc: dict[str, Any]) -> list[str]:
    a, b, metric = doc["a"]["name"], doc["b"]["name"], doc["metric"]
    shared = ", ".join(f"`{k}={value(v)}`" for k, v in doc["set"].items()) or "the defaults"
    cols = ["scenario", "pairs", f"{a}: {metric} ms", f"{b}: {metric} ms", f"{b} / {a}",
            f"SUMO's stepping, {b} / {a}"]
    if doc["floor"]:
        cols += [f"floor, {b} / {a}", f"{a} x floor's time", f"{b} x floor's time"]
    cols += [f"digests {a} / {b}", "same parameters"]
    cols, rows = without_empty_columns(cols, [ab_row(scenario, s, doc["floor"])
                                              for scenario, s in doc["summary"].items()])
    title = doc["title"][:1].upper() + doc["title"][1:]
    lines = ["", f"### {title}", "",
             f"a = {describe(doc['a'])}, b = {describe(doc['b'])}; both {doc['algo']} with "
             f"{shared}. Per control step, medians over the pairs (range); a pair is one fresh "
             f"process per variant, {doc['episodes']} timed episodes after "
             f"{doc['warmup_episodes']} warm-up. `digests`: distinct trained-parameter digests "
             "per variant.", "", *table(cols, rows)]
    if doc.get("note"):
        lines += ["", doc["note"]]
    return lines + command(doc)


def paired(res: dict[str, Any]) -> list[str]:
    docs = ordered(res, "ab_", AB_ORDER)
    if not docs:
        return []
    lines = ["", "## Paired comparisons", "",
             "`python benchmarks/bench.py ab` runs two variants of one training in alternating "
             "fresh processes and reports b's time over a's within each pair."]
    for doc in docs:
        lines += ab_section(doc)
    return lines


def devices(res: dict[str, Any]) -> list[str]:
    """One table per ``device_*.json`` (``bench.py device``), beside the CPU figures above."""
    docs = [res[k] for k in sorted(res) if k.startswith("device_") and res[k]]
    if not docs:
        return ["", "### Training on a GPU", "",
                "No GPU measurement is stored: `python benchmarks/bench.py device --device "
                "cuda` on a GPU machine writes `benchmarks/results/device_cuda.json`, which "
                "this page then shows (CACC NeurComm and ImagComm with the torch platoon at "
                "B = 1 .. 4096, ATSC Grid NeurComm at B = 1)."]
    lines = ["", "### Training on a device (torch platoon, float32)"]
    for doc in docs:
        rows = [[key, fmt(v)] for key, v in doc["training"].items()]
        lines += ["", f"Device: {doc['device_name']} (`--device {doc['device']}`).", "",
                  *table(["case", "env steps/s"], rows), *command(doc)]
    return lines


# ---------------------------------------------------------------------------- the page
def markdown(res: dict[str, Any], plot: str, analysis: Path | None) -> str:
    lines = header(res) + targets(res)
    if res.get("cacc_throughput"):
        lines += cacc_env(res["cacc_throughput"])
        lines += cacc_training(res["cacc_throughput"], res.get("cacc_floor"))
    lines += cacc_breakdown(res.get("cacc_breakdown")) + act_step(res.get("act_step"))
    lines += atsc_throughput(res.get("atsc_throughput")) + atsc_floor(res)
    lines += atsc_breakdown(res.get("atsc_breakdown"))
    lines += scaling(res, plot) + paired(res) + devices(res)
    if analysis and analysis.is_file():
        lines += ["", analysis.read_text().strip()]
    return "\n".join(lines) + "\n"


def render(results: Path, out: Path, plot: Path, with_analysis: bool = True) -> None:
    res = load(results)
    scaling_plot(res, plot)
    rel = os.path.relpath(plot, out.parent)
    out.write_text(markdown(res, rel, HERE / "analysis.md" if with_analysis else None))
    print(f"wrote {out} and {plot} from {results}")


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``bench.py report``."""
    p = sub.add_parser("report", help="rewrite BENCHMARKS.md and scaling.png from the stored "
                       "results (measures nothing)", description=__doc__)
    p.add_argument("--results", type=Path, default=RESULTS,
                   help="folder of result files (default: %(default)s)")
    p.add_argument("--out", type=Path, default=ROOT / "BENCHMARKS.md",
                   help="the page (default: %(default)s)")
    p.add_argument("--plot", type=Path, default=HERE / "scaling.png",
                   help="the scaling figure (default: %(default)s)")
    p.add_argument("--no-analysis", action="store_true",
                   help="leave out the hand-written reading (benchmarks/analysis.md)")
    p.set_defaults(run=lambda args: render(args.results, args.out, args.plot,
                                           not args.no_analysis))
